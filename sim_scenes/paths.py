"""Paired paths: two robots covering complementary regions of one room with an overlap band.

The free floor (footprints and walls inflated by the robot radius) is split by a random line into
region A (one side) and region B (the other), with a band between them that belongs to both and
holds 20–40 % of the free floor. Each robot walks a loop through its own region: waypoints spread
by farthest-point sampling, ordered into a short tour, joined by A* on the occupancy grid, then
shortened by line-of-sight. Objects in the band are seen by A from its side and by B from the
other, so shared objects are seen from view directions far apart (the left/right flip that
cooperative queries need).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from coquad.errors import CoquadError
from sim_scenes.layout import Layout

OVERLAP_RANGE = (0.2, 0.4)
#: Legs of a path keep this much more room than the robot radius where the floor allows.
COMFORT_M = 0.25
#: A robot's path is made at least this long (more waypoints) where its region allows.
MIN_PATH_M = 9.0
MAX_WAYPOINTS = 14
#: Waypoints stay at least this far from obstacles (beyond the robot radius already inflated), so
#: a robot arriving at one does not stare at a wall from 30 cm; relaxed step by step in tight rooms.
CLEARANCE_M = (0.5, 0.3, 0.15, 0.0)


class PathError(CoquadError):
    """No collision-free paths with the required coverage could be planned."""


@dataclass
class PairedPlan:
    waypoints: dict[str, np.ndarray]  # agent → (K, 2) world xy polyline (an open path)
    region: dict[str, np.ndarray]  # agent → bool grid of the cells it covers
    free: np.ndarray  # bool grid of the robot-free floor
    origin: np.ndarray  # world xy of grid cell (0, 0)'s corner
    res: float
    overlap_fraction: float  # |A ∩ B| / |free|
    split_dir: np.ndarray  # unit vector from A's side to B's side

    def cell_xy(self, rc: np.ndarray) -> np.ndarray:
        rc = np.atleast_2d(rc)
        return self.origin + (rc[:, ::-1] + 0.5) * self.res

    def xy_cell(self, xy: np.ndarray) -> np.ndarray:
        xy = np.atleast_2d(xy)
        return np.floor((xy - self.origin) / self.res).astype(int)[:, ::-1]

    def to_json(self) -> dict:
        return {
            "waypoints": {a: w.tolist() for a, w in self.waypoints.items()},
            "overlap_fraction": self.overlap_fraction,
            "split_dir": self.split_dir.tolist(),
            "grid_res_m": self.res,
        }


def astar(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """Shortest 8-connected path on a boolean grid (A*, octile heuristic).

    Written here because no dependency coquad already has does grid A*, and scikit-image's
    MCP would add a large one for thirty lines.
    """
    H, W = free.shape
    if not (free[start] and free[goal]):
        return None
    sq2 = math.sqrt(2.0)
    nbrs = [
        (-1, 0, 1.0),
        (1, 0, 1.0),
        (0, -1, 1.0),
        (0, 1, 1.0),
        (-1, -1, sq2),
        (-1, 1, sq2),
        (1, -1, sq2),
        (1, 1, sq2),
    ]

    def h(p):
        dr, dc = abs(p[0] - goal[0]), abs(p[1] - goal[1])
        return (dr + dc) + (sq2 - 2) * min(dr, dc)

    g = {start: 0.0}
    came: dict = {}
    openq = [(h(start), 0.0, start)]
    closed = set()
    while openq:
        _, gc, p = heapq.heappop(openq)
        if p in closed:
            continue
        if p == goal:
            out = [p]
            while p in came:
                p = came[p]
                out.append(p)
            return out[::-1]
        closed.add(p)
        for dr, dc, w in nbrs:
            q = (p[0] + dr, p[1] + dc)
            if not (0 <= q[0] < H and 0 <= q[1] < W) or not free[q] or q in closed:
                continue
            if dr and dc and not (free[p[0] + dr, p[1]] and free[p[0], p[1] + dc]):
                continue  # no corner cutting
            ng = gc + w
            if ng < g.get(q, math.inf):
                g[q] = ng
                came[q] = p
                heapq.heappush(openq, (ng + h(q), ng, q))
    return None


def _line_free(free: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Every cell the straight segment between two cell centres passes through is free
    (sampled every 1/16 cell, so no cell it crosses is skipped in practice)."""
    n = int(16 * max(abs(b[0] - a[0]), abs(b[1] - a[1]))) + 2
    t = np.linspace(0.0, 1.0, n)
    H, W = free.shape
    for er in (-1e-6, 1e-6):  # a sample on a cell corner counts for every cell that touches it
        for ec in (-1e-6, 1e-6):
            r = np.clip(np.floor(a[0] + 0.5 + er + t * (b[0] - a[0])).astype(int), 0, H - 1)
            c = np.clip(np.floor(a[1] + 0.5 + ec + t * (b[1] - a[1])).astype(int), 0, W - 1)
            if not free[r, c].all():
                return False
    return True


def shortcut(free: np.ndarray, cells: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Drop intermediate cells while the straight segment stays in free space."""
    out = [cells[0]]
    i = 0
    while i < len(cells) - 1:
        j = len(cells) - 1
        while j > i + 1 and not _line_free(free, cells[i], cells[j]):
            j -= 1
        out.append(cells[j])
        i = j
    return out


def _farthest_points(cells: np.ndarray, k: int, first: int) -> list[int]:
    chosen = [first]
    d = np.linalg.norm(cells - cells[first], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(cells - cells[i], axis=1))
    return chosen


def _tour(points: np.ndarray) -> list[int]:
    """Nearest-neighbour tour improved by 2-opt (few points: exactness does not matter)."""
    n = len(points)
    order = [0]
    left = set(range(1, n))
    while left:
        last = points[order[-1]]
        nxt = min(left, key=lambda j: float(np.linalg.norm(points[j] - last)))
        order.append(nxt)
        left.remove(nxt)
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                a, b = points[order[i - 1]], points[order[i]]
                c, d = points[order[j]], points[order[(j + 1) % n]]
                if np.linalg.norm(a - c) + np.linalg.norm(b - d) < np.linalg.norm(a - b) + np.linalg.norm(c - d) - 1e-9:
                    order[i : j + 1] = order[i : j + 1][::-1]
                    improved = True
    return order


def plan_paired_paths(
    layout: Layout,
    rng: np.random.Generator,
    agents: tuple[str, ...] = ("A", "B"),
    n_waypoints: int = 6,
    tries: int = 20,
) -> PairedPlan:
    """Regions and loop paths for two agents (see the module docstring)."""
    if len(agents) != 2:
        raise PathError("paired paths are planned for exactly two agents")
    free, origin, res = layout.occupancy()
    lab, n = ndimage.label(free)
    if n == 0:
        raise PathError("no free floor for the robots")
    free = lab == (1 + int(np.argmax(np.bincount(lab.ravel())[1:])))
    clear = ndimage.distance_transform_edt(free) * res
    comfort = clear >= COMFORT_M
    rc = np.argwhere(free)
    xy = origin + (rc[:, ::-1] + 0.5) * res
    last = "no attempt"
    for _ in range(tries):
        if layout.room.split_axis is not None:
            # across the partition / between the arms of an L, with a little jitter
            base = math.atan2(layout.room.split_axis[1], layout.room.split_axis[0])
            ang = base + float(rng.normal(0, 0.08)) + (math.pi if rng.random() < 0.5 else 0.0)
        else:
            ang = float(rng.uniform(0, 2 * math.pi))
        u = np.array([math.cos(ang), math.sin(ang)])
        s = xy @ u
        f = float(rng.uniform(0.25, 0.35))
        qa, qb = np.quantile(s, (1 + f) / 2), np.quantile(s, (1 - f) / 2)
        in_a, in_b = s <= qa, s >= qb
        overlap = float(np.mean(in_a & in_b))
        if not OVERLAP_RANGE[0] <= overlap <= OVERLAP_RANGE[1]:
            last = f"overlap {overlap:.2f}"
            continue
        waypoints, regions = {}, {}
        ok = True
        for agent, mask in zip(agents, (in_a, in_b)):
            region = np.zeros_like(free)
            region[rc[mask, 0], rc[mask, 1]] = True
            regions[agent] = region
            # the most clearance that still leaves a good part of the region to spread waypoints in
            for c_m in CLEARANCE_M:
                cand = np.nonzero(mask & (clear[rc[:, 0], rc[:, 1]] >= c_m))[0]
                if len(cand) >= 0.4 * mask.sum():
                    break
            if len(cand) < n_waypoints:
                ok, last = False, f"region {agent} too narrow"
                break
            # waypoints in the agent's own part (not the shared band) where it has room, so each
            # robot looks at the band from its own side; start deepest in that side
            own = cand[(s[cand] < qb) if agent == agents[0] else (s[cand] > qa)]
            # and one waypoint deep in the shared band on the far side (through the doorway, round
            # the corner of an L), so that the overlap is walked, not only seen
            mid = (qa + qb) / 2
            far = cand[(s[cand] > mid) if agent == agents[0] else (s[cand] < mid)]
            band_wp = None
            if len(far):
                # halfway into the far side of the band: walked by both, without touring the other half
                depth = s[far] if agent == agents[0] else -s[far]
                band_wp = int(far[np.argsort(depth)[len(far) // 2]])
            if len(own) >= 0.4 * len(cand):
                cand = own
            side = s[cand] if agent == agents[0] else -s[cand]
            first = int(np.argmin(side))
            k = n_waypoints
            while True:
                pick = [cand[i] for i in _farthest_points(xy[cand], k, first)]
                if band_wp is not None and band_wp not in pick:
                    pick.append(band_wp)
                order = _tour(xy[pick])
                pts = xy[[pick[i] for i in order]]
                if path_length(pts) >= MIN_PATH_M or k >= MAX_WAYPOINTS or k >= len(cand):
                    break
                k += 2
            # an open path: a closed loop would end where it starts, and a walker stops at its goal
            cells = [tuple(rc[pick[i]]) for i in order]
            short: list[tuple[int, int]] = []
            for a, b in zip(cells[:-1], cells[1:]):
                # prefer paths with room to spare (the camera is 0.34 m ahead of the trunk centre)
                seg = astar(region & comfort, a, b) or astar(comfort, a, b) or astar(region, a, b) or astar(free, a, b)
                if seg is None:
                    ok, last = False, "waypoints not connected"
                    break
                # shortened leg by leg: over the whole loop, start and end would see each other
                seg = shortcut(comfort if all(comfort[c] for c in seg) else free, seg)
                short.extend(seg if not short else seg[1:])
            if not ok:
                break
            waypoints[agent] = origin + (np.array(short)[:, ::-1] + 0.5) * res
        if not ok:
            continue
        return PairedPlan(waypoints, regions, free, origin, res, overlap, u)
    raise PathError(f"could not plan paired paths ({last})")


def path_length(waypoints: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1)))
