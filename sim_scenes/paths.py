"""Paired paths: robots covering complementary regions of one room with overlap bands.

Two robots (the default): the free floor (footprints and walls inflated by the robot radius) is
split by a random line into region A (one side) and region B (the other), with a band between
them that belongs to both and holds 20–40 % of the free floor.

N > 2 robots (`plan_paired_paths(..., agents=("A", "B", "C", ...))`): the free floor is split
into N geodesic Voronoi cells (distances along the free floor, 8-connected grid; seeds spread by
farthest-point sampling, then moved to their cells' centres by a few Lloyd steps), and a cell
belongs to every region whose seed is at most a margin farther than the nearest seed: each
region is connected (walkable: along a shortest path to its seed a cell's margin never grows),
and neighbouring regions share a band. The margin is chosen so that 25–35 % of the free floor
lies in two regions or more. The overlap graph has an edge between two agents whose regions
share at least `EDGE_MIN_SHARE` / N of the free floor; a plan is kept only when that graph is
connected (so every agent overlaps at least one other) and every region holds at least
`MIN_REGION_SHARE` / N of the free floor.

Each robot walks a path through its own region: waypoints spread by farthest-point sampling
(started deepest in its own part), one waypoint halfway into the far side of each band it shares,
ordered into a short tour, joined by A* on the occupancy grid, then shortened by line-of-sight.
Objects in a band are seen by each of its robots from its own side, so shared objects are seen
from view directions far apart (the left/right flip that cooperative queries need).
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
#: N > 2: two agents are neighbours in the overlap graph when their regions share at least this
#: fraction of an N-th of the free floor (`edge_min_fraction(N)`: 3.3 % of the floor for three
#: robots, 1.25 % for eight).
EDGE_MIN_SHARE = 0.1
#: N > 2: the share of the free floor lying in two regions or more (drawn per plan).
MULTI_OVERLAP_RANGE = (0.25, 0.35)
#: N > 2: every region holds at least this / N of the free floor.
MIN_REGION_SHARE = 0.4
#: N > 2: Lloyd steps moving the seeds to their cells' centres.
LLOYD_STEPS = 4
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
    overlap_fraction: float  # |A ∩ B| / |free| (N > 2: the fraction in two regions or more)
    split_dir: np.ndarray | None  # unit vector from A's side to B's side (None for N > 2)
    #: N > 2: the region seeds' world xy (agent → xy), and the overlap graph's edges
    seeds: dict[str, np.ndarray] | None = None
    edges: list | None = None  # [(X, Y, |X ∩ Y| / |free|)], X < Y, in order

    @property
    def agents(self) -> list[str]:
        return sorted(self.waypoints)

    def overlap_edges(self) -> list[tuple[str, str, float]]:
        """The overlap graph's edges (X, Y, |X ∩ Y| / |free|): for two agents the single edge A–B
        with `overlap_fraction`."""
        if self.edges is None:
            a, b = self.agents
            return [(a, b, self.overlap_fraction)]
        return list(self.edges)

    def overlap_graph(self) -> dict:
        """The overlap graph as scene.json records it (docs/FORMAT.md §6, `overlap_graph`)."""
        n_free = int(self.free.sum())
        return {
            "edges": [[x, y, float(f)] for x, y, f in self.overlap_edges()],
            "region_fraction": {a: int(self.region[a].sum()) / n_free for a in self.agents},
            "edge_min_fraction": edge_min_fraction(len(self.agents)),
        }

    def cell_xy(self, rc: np.ndarray) -> np.ndarray:
        rc = np.atleast_2d(rc)
        return self.origin + (rc[:, ::-1] + 0.5) * self.res

    def xy_cell(self, xy: np.ndarray) -> np.ndarray:
        xy = np.atleast_2d(xy)
        return np.floor((xy - self.origin) / self.res).astype(int)[:, ::-1]

    def to_json(self) -> dict:
        if self.split_dir is not None:  # two agents: as it always was
            return {
                "waypoints": {a: w.tolist() for a, w in self.waypoints.items()},
                "overlap_fraction": self.overlap_fraction,
                "split_dir": self.split_dir.tolist(),
                "grid_res_m": self.res,
            }
        from coquad.io import rle_encode

        return {
            "waypoints": {a: w.tolist() for a, w in self.waypoints.items()},
            "overlap_fraction": self.overlap_fraction,
            "split": "geodesic-voronoi",
            "seeds_xy": {a: self.seeds[a].tolist() for a in self.agents},
            "grid_res_m": self.res,
            # the grid: cell (r, c) has its corner at origin + (c, r) · res; COCO RLE masks
            "grid_origin_xy": self.origin.tolist(),
            "free": rle_encode(self.free),
            "regions": {a: rle_encode(self.region[a]) for a in self.agents},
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


def _waypoint_candidates(mask: np.ndarray, clear_m: np.ndarray) -> np.ndarray:
    """The region's cells (indices where `mask`) with the most clearance that still leaves a
    good part of the region (40 %) to spread waypoints in; `clear_m`: clearance per cell."""
    for c_m in CLEARANCE_M:
        cand = np.nonzero(mask & (clear_m >= c_m))[0]
        if len(cand) >= 0.4 * mask.sum():
            break
    return cand


def plan_paired_paths(
    layout: Layout,
    rng: np.random.Generator,
    agents: tuple[str, ...] = ("A", "B"),
    n_waypoints: int = 6,
    tries: int = 20,
) -> PairedPlan:
    """Regions and paths for two agents or more (see the module docstring)."""
    if len(agents) < 2 or len(set(agents)) != len(agents):
        raise PathError("paired paths are planned for two distinct agents or more")
    if len(agents) > 2:
        return _plan_regions(layout, rng, tuple(agents), n_waypoints, tries)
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
            cand = _waypoint_candidates(mask, clear[rc[:, 0], rc[:, 1]])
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
            route = _route(
                cand, first, [band_wp] if band_wp is not None else [], n_waypoints, xy, rc, region, comfort, free
            )
            if route is None:
                ok, last = False, "waypoints not connected"
                break
            waypoints[agent] = origin + (np.array(route)[:, ::-1] + 0.5) * res
        if not ok:
            continue
        return PairedPlan(waypoints, regions, free, origin, res, overlap, u)
    raise PathError(f"could not plan paired paths ({last})")


def _route(cand, first, band_wps, n_waypoints, xy, rc, region, comfort, free) -> list[tuple[int, int]] | None:
    """An agent's path (grid cells) through its candidate cells `cand` (indices into `xy` / `rc`):
    farthest-point waypoints from `first` (more while the path is under MIN_PATH_M), the band
    waypoints added, a short tour, A* legs that prefer room to spare, line-of-sight shortening.
    None when two waypoints cannot be joined."""
    k = n_waypoints
    while True:
        pick = [cand[i] for i in _farthest_points(xy[cand], k, first)]
        for wp in band_wps:
            if wp not in pick:
                pick.append(wp)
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
            return None
        # shortened leg by leg: over the whole loop, start and end would see each other
        seg = shortcut(comfort if all(comfort[c] for c in seg) else free, seg)
        short.extend(seg if not short else seg[1:])
    return short


def free_floor_graph(free: np.ndarray, res: float):
    """The 8-connected graph of the free cells (no corner cutting), edge weights in metres, as a
    scipy CSR matrix over `np.argwhere(free)` (row-major cell order), and those cells."""
    from scipy.sparse import coo_matrix

    H, W = free.shape
    rc = np.argwhere(free)
    idx = -np.ones(free.shape, int)
    idx[free] = np.arange(len(rc))
    rows, cols, wts = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1, c0, c1 = 0, H - dr, max(0, -dc), W - max(0, dc)
        m = free[r0:r1, c0:c1] & free[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        if dr and dc:
            m &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
        i, j = idx[r0:r1, c0:c1][m], idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc][m]
        rows.append(i)
        cols.append(j)
        wts.append(np.full(len(i), res * math.hypot(dr, dc)))
    n = len(rc)
    g = coo_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    return g, rc


def edge_min_fraction(n_agents: int) -> float:
    """The overlap graph's threshold for `n_agents` robots: EDGE_MIN_SHARE / N of the free floor."""
    return EDGE_MIN_SHARE / n_agents


def overlap_edges(regions: dict[str, np.ndarray], free: np.ndarray, min_fraction: float):
    """The overlap graph's edges [(X, Y, |X ∩ Y| / |free|)] with a fraction ≥ `min_fraction`,
    X < Y, in order."""
    n_free = int(free.sum())
    names = sorted(regions)
    out = []
    for i, x in enumerate(names):
        for y in names[i + 1 :]:
            f = int((regions[x] & regions[y]).sum()) / n_free
            if f >= min_fraction:
                out.append((x, y, f))
    return out


def graph_connected(agents, edges) -> bool:
    """Whether the graph over `agents` with `edges` [(X, Y, …)] is connected."""
    agents = list(agents)
    reach, todo = {agents[0]}, [agents[0]]
    while todo:
        a = todo.pop()
        for x, y, *_ in edges:
            for p, q in ((x, y), (y, x)):
                if p == a and q not in reach:
                    reach.add(q)
                    todo.append(q)
    return reach == set(agents)


def _plan_regions(
    layout, rng: np.random.Generator, agents: tuple[str, ...], n_waypoints: int, tries: int
) -> PairedPlan:
    """N > 2 agents: geodesic Voronoi regions with overlap bands (the module docstring)."""
    from scipy.sparse.csgraph import dijkstra

    N = len(agents)
    free, origin, res = layout.occupancy()
    lab, n = ndimage.label(free)
    if n == 0:
        raise PathError("no free floor for the robots")
    free = lab == (1 + int(np.argmax(np.bincount(lab.ravel())[1:])))
    if free.sum() < 4 * N * n_waypoints:
        raise PathError(f"too little free floor for {N} robots")
    clear = ndimage.distance_transform_edt(free) * res
    comfort = clear >= COMFORT_M
    g, rc = free_floor_graph(free, res)
    xy = origin + (rc[:, ::-1] + 0.5) * res
    last = "no attempt"
    for _ in range(tries):
        # seeds: farthest points (Euclidean) from a random cell, then Lloyd steps in geodesic cells
        seeds = [int(rng.integers(len(rc)))]
        d = np.linalg.norm(xy - xy[seeds[0]], axis=1)
        for _k in range(N - 1):
            i = int(np.argmax(d))
            seeds.append(i)
            d = np.minimum(d, np.linalg.norm(xy - xy[i], axis=1))
        for _k in range(LLOYD_STEPS):
            owner = np.argmin(dijkstra(g, directed=False, indices=seeds), axis=0)
            new = []
            for k in range(N):
                cells = np.nonzero(owner == k)[0]
                if not len(cells):
                    new.append(seeds[k])
                    continue
                c = xy[cells].mean(axis=0)
                new.append(int(cells[np.argmin(np.linalg.norm(xy[cells] - c, axis=1))]))
            seeds = new
        D = dijkstra(g, directed=False, indices=seeds)  # (N, cells) metres along the free floor
        if not np.all(np.isfinite(D)):
            raise PathError("the free floor is not connected")
        Ds = np.sort(D, axis=0)
        f = float(rng.uniform(*MULTI_OVERLAP_RANGE))
        margin = float(np.quantile(Ds[1] - Ds[0], f))
        member = D - Ds[0] <= margin  # (N, cells): a cell is in every region within the margin
        regions = {}
        for k, a in enumerate(agents):
            r = np.zeros_like(free)
            r[rc[member[k], 0], rc[member[k], 1]] = True
            regions[a] = r
        share = member.mean(axis=1)
        if share.min() < MIN_REGION_SHARE / N:
            last = f"region {agents[int(np.argmin(share))]} holds {share.min():.2f} of the floor"
            continue
        edges = overlap_edges(regions, free, edge_min_fraction(N))
        if not graph_connected(agents, edges):
            last = "overlap graph not connected"
            continue
        nbrs = {a: [y if x == a else x for x, y, _ in edges if a in (x, y)] for a in agents}
        multi = member.sum(axis=0) >= 2
        waypoints = {}
        ok = True
        for k, agent in enumerate(agents):
            mask = member[k]
            cand = _waypoint_candidates(mask, clear[rc[:, 0], rc[:, 1]])
            if len(cand) < n_waypoints:
                ok, last = False, f"region {agent} too narrow"
                break
            # how deep a cell lies in this agent's own part: the next seed's distance minus its own
            others = np.delete(D, k, axis=0)
            depth = others.min(axis=0) - D[k]
            # one waypoint halfway into the far side of each band this agent shares
            band_wps = []
            for b in nbrs[agent]:
                j = agents.index(b)
                far = cand[member[j][cand] & (D[j][cand] < D[k][cand])]
                if len(far):
                    band_wps.append(int(far[np.argsort(D[k][far] - D[j][far], kind="stable")[len(far) // 2]]))
            own = cand[~multi[cand]]
            if len(own) >= 0.4 * len(cand):
                cand = own
            first = int(np.argmax(depth[cand]))
            route = _route(cand, first, band_wps, n_waypoints, xy, rc, regions[agent], comfort, free)
            if route is None:
                ok, last = False, "waypoints not connected"
                break
            waypoints[agent] = origin + (np.array(route)[:, ::-1] + 0.5) * res
        if not ok:
            continue
        return PairedPlan(
            waypoints,
            regions,
            free,
            origin,
            res,
            float(multi.mean()),
            None,
            {a: xy[s] for a, s in zip(agents, seeds)},
            edges,
        )
    raise PathError(f"could not plan paths for {N} robots ({last})")


def path_length(waypoints: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1)))
