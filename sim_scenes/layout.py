"""Rule-based room layouts: rectangles and L-shapes, wall / corner / middle anchors, a support
graph for small objects, wall-hung pictures and clocks, no interpenetration, corridors.

A layout is plain data (Kubric's rule): the room outline and a list of placed objects with
oriented boxes. Physics and rendering consume it (`sim_scenes.build`). Floor furniture is placed
at yaw ∈ {0°, 90°, 180°, 270°} so footprints stay axis-aligned (ProcTHOR's simplification);
small objects on supports get any yaw.

Rules (thresholds named below):
- floor objects keep `CORRIDOR_M` of free floor to every other floor object, except members of
  one group (a table and its chairs) and neighbours along the same wall;
- after placement the floor left free for a robot (footprints inflated by `ROBOT_RADIUS_M`) must
  be one connected region covering ≥ `MIN_FREE_FRACTION` of the room;
- small objects rest on a support surface of their parent (exact contact, recorded as
  `parent`), inside the surface and apart from each other;
- every queryable category gets 2–6 instances, so same-class distractors exist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coquad.errors import CoquadError
from sim_scenes.assets import Asset, make_asset

CORRIDOR_M = 0.7
PARTITION_THICKNESS_M = 0.1
WALL_NEIGHBOUR_GAP_M = 0.1
GROUP_GAP_M = (0.05, 0.25)
ROBOT_RADIUS_M = 0.3
MIN_FREE_FRACTION = 0.35
GRID_M = 0.05
SUPPORT_GAP_M = 0.03
HANG_HEIGHT_M = {"picture": (1.1, 1.6), "clock": (1.6, 2.0)}
MIN_INSTANCES, MAX_INSTANCES = 2, 6


class LayoutError(CoquadError):
    """A layout that cannot be made with the requested rules."""


@dataclass(frozen=True)
class RoomType:
    """What a kind of room holds: unique landmarks and queryable categories with counts."""

    name: str
    shape: str  # "rect" | "L"
    size_range: tuple[float, float]  # metres per side
    landmarks: tuple[str, ...]  # one each (unique, good landmarks)
    queryable: dict  # category → (min, max) instances, within 2–6
    groups: tuple = ()  # (anchor category, member category, n members)


ROOM_TYPES: dict[str, RoomType] = {
    "living": RoomType(
        "living",
        "rect",
        (5.5, 8.0),
        ("sofa", "rug", "tv", "clock"),
        {
            "chair": (2, 4),
            "floor_lamp": (2, 3),
            "plant": (2, 4),
            "pillow": (2, 4),
            "vase": (2, 3),
            "book": (2, 4),
            "picture": (2, 4),
            "box": (2, 3),
            "table": (2, 2),
        },
        (("table", "chair", 2),),
    ),
    "bedroom": RoomType(
        "bedroom",
        "rect",
        (4.5, 6.5),
        ("bed", "rug", "desk", "clock", "wardrobe"),
        {
            "nightstand": (2, 2),
            "table_lamp": (2, 2),
            "cabinet": (2, 3),
            "floor_lamp": (2, 3),
            "pillow": (2, 4),
            "book": (2, 5),
            "picture": (2, 3),
            "mug": (2, 3),
            "plant": (2, 3),
            "bin": (2, 2),
            "box": (2, 3),
        },
    ),
    "office": RoomType(
        "office",
        "rect",
        (6.0, 9.0),
        ("shelf", "rug", "clock", "sofa"),
        {
            "desk": (2, 3),
            "chair": (3, 5),
            "monitor": (2, 3),
            "mug": (2, 4),
            "bin": (2, 3),
            "plant": (2, 3),
            "book": (2, 5),
            "box": (2, 3),
            "picture": (2, 3),
        },
        (("desk", "chair", 1),),
    ),
    "dining": RoomType(
        "dining",
        "L",
        (6.0, 9.0),
        ("shelf", "rug", "clock"),
        {
            "table": (2, 3),
            "chair": (4, 6),
            "vase": (2, 3),
            "mug": (2, 4),
            "bottle": (2, 4),
            "plant": (2, 4),
            "cabinet": (2, 3),
            "picture": (2, 3),
            "floor_lamp": (2, 2),
        },
        (("table", "chair", 2),),
    ),
    "study": RoomType(
        "study",
        "rect",
        (4.5, 7.0),
        ("desk", "armchair", "rug", "clock"),
        {
            "shelf": (2, 3),
            "book": (3, 6),
            "floor_lamp": (2, 3),
            "stool": (2, 3),
            "box": (2, 4),
            "vase": (2, 3),
            "picture": (2, 3),
            "plant": (2, 3),
            "mug": (2, 3),
        },
    ),
    "lounge": RoomType(
        "lounge",
        "L",
        (7.0, 10.0),
        ("tv", "rug", "clock", "bed"),
        {
            "sofa": (2, 3),
            "armchair": (2, 3),
            "table": (2, 3),
            "floor_lamp": (2, 4),
            "plant": (2, 4),
            "pillow": (2, 5),
            "picture": (2, 4),
            "bin": (2, 3),
            "vase": (2, 3),
        },
    ),
    "studio": RoomType(
        "studio",
        "L",
        (6.0, 8.5),
        ("bed", "sofa", "rug", "clock"),
        {
            "table": (2, 2),
            "chair": (2, 4),
            "cabinet": (2, 3),
            "stool": (2, 3),
            "floor_lamp": (2, 3),
            "plant": (2, 3),
            "mug": (2, 4),
            "book": (2, 4),
            "box": (2, 3),
            "picture": (2, 3),
        },
        (("table", "chair", 2),),
    ),
}


@dataclass
class Room:
    """Floor outline (axis-aligned, counter-clockwise) and wall height, in world metres."""

    kind: str
    outline: np.ndarray  # (K, 2) vertices, CCW
    height: float
    #: free-standing partition walls, each (x0, x1, y0, y1, height): an axis-aligned thin box.
    #: Rectangular rooms get one across the middle with a doorway, so the two robots see
    #: complementary halves with an overlap through the doorway (as in two adjoining rooms).
    partitions: list = field(default_factory=list)
    #: unit vector across the partition (or between the arms of an L): the paired-path split axis
    split_axis: np.ndarray | None = None

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (
            float(self.outline[:, 0].min()),
            float(self.outline[:, 0].max()),
            float(self.outline[:, 1].min()),
            float(self.outline[:, 1].max()),
        )

    def walls(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(start, end, inward normal) of each wall segment."""
        out = []
        K = len(self.outline)
        for i in range(K):
            a, b = self.outline[i], self.outline[(i + 1) % K]
            d = (b - a) / np.linalg.norm(b - a)
            out.append((a.copy(), b.copy(), np.array([-d[1], d[0]])))  # CCW: inside is on the left
        return out

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Points strictly inside the outline (even-odd rule)."""
        p = np.atleast_2d(xy)
        inside = np.zeros(len(p), dtype=bool)
        v = self.outline
        for i in range(len(v)):
            a, b = v[i], v[(i + 1) % len(v)]
            cond = (a[1] > p[:, 1]) != (b[1] > p[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                x = a[0] + (p[:, 1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            inside ^= cond & (p[:, 0] < x)
        return inside

    def area(self) -> float:
        x, y = self.outline[:, 0], self.outline[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    def to_json(self) -> dict:
        return {
            "kind": self.kind,
            "outline": self.outline.tolist(),
            "height": self.height,
            "partitions": [list(map(float, p)) for p in self.partitions],
            "split_axis": None if self.split_axis is None else self.split_axis.tolist(),
        }


@dataclass
class PlacedObject:
    """One instance: an asset at a pose. `pos` is the asset frame origin (bottom centre)."""

    id: int
    asset: Asset
    pos: np.ndarray  # (3,) world
    yaw: float  # rad about world z
    anchor: str  # wall | corner | middle | floor | support | wall_hanging | rug
    parent: int | None = None
    group: int | None = None
    wall: int | None = None

    @property
    def category(self) -> str:
        return self.asset.category

    def rotated_extents(self) -> np.ndarray:
        sx, sy, sz = self.asset.size
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        return np.array([c * sx + s * sy, s * sx + c * sy, sz])

    def footprint(self) -> tuple[float, float, float, float]:
        """Axis-aligned footprint (xmin, xmax, ymin, ymax) of the oriented box."""
        e = self.rotated_extents() / 2
        return (self.pos[0] - e[0], self.pos[0] + e[0], self.pos[1] - e[1], self.pos[1] + e[1])

    def obb(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(centre, full size along the box axes, yaw): the instance's `obb` (docs/FORMAT.md §9.1)."""
        sz = np.asarray(self.asset.size, dtype=float)
        return np.array([self.pos[0], self.pos[1], self.pos[2] + sz[2] / 2]), sz, self.yaw

    def to_json(self) -> dict:
        c, s, yaw = self.obb()
        return {
            "id": self.id,
            "category": self.category,
            "attributes": dict(self.asset.attributes),
            "anchor": self.anchor,
            "pos": self.pos.tolist(),
            "yaw_rad": yaw,
            "obb_center": c.tolist(),
            "obb_size": s.tolist(),
            "parent": self.parent,
            "group": self.group,
        }


@dataclass
class Layout:
    room: Room
    objects: list[PlacedObject] = field(default_factory=list)
    room_type: str = ""

    def by_id(self, i: int) -> PlacedObject:
        return next(o for o in self.objects if o.id == i)

    def floor_objects(self) -> list[PlacedObject]:
        return [o for o in self.objects if o.anchor in ("wall", "corner", "middle", "floor")]

    def category_counts(self) -> dict[str, int]:
        return category_counts(self.objects)

    def occupancy(self, inflate: float = ROBOT_RADIUS_M, res: float = GRID_M):
        """Free-floor grid for a robot: (free bool (H, W), origin xy, res). Rugs are walkable."""
        xmin, xmax, ymin, ymax = self.room.bounds
        xs = np.arange(xmin + res / 2, xmax, res)
        ys = np.arange(ymin + res / 2, ymax, res)
        X, Y = np.meshgrid(xs, ys)
        pts = np.c_[X.ravel(), Y.ravel()]
        free = self.room.contains(pts).reshape(X.shape)
        # keep `inflate` from the walls
        for a, b, _n in self.room.walls():
            d = b - a
            L = np.linalg.norm(d)
            t = np.clip(((pts - a) @ d) / (L * L), 0, 1)
            dist = np.linalg.norm(pts - (a + t[:, None] * d), axis=1).reshape(X.shape)
            free &= dist > inflate
        for x0, x1, y0, y1, _ in self.room.partitions:
            dx = np.maximum(np.maximum(x0 - X, 0), X - x1)
            dy = np.maximum(np.maximum(y0 - Y, 0), Y - y1)
            free &= np.hypot(dx, dy) > inflate
        for o in self.floor_objects():
            x0, x1, y0, y1 = o.footprint()
            dx = np.maximum(np.maximum(x0 - X, 0), X - x1)
            dy = np.maximum(np.maximum(y0 - Y, 0), Y - y1)
            free &= np.hypot(dx, dy) > inflate
        return free, np.array([xmin, ymin]), res


def category_counts(objects) -> dict[str, int]:
    """Instances per category, in the objects' order (a procedural or a scanned layout's)."""
    out: dict[str, int] = {}
    for o in objects:
        out[o.category] = out.get(o.category, 0) + 1
    return out


# --------------------------------------------------------------------------- geometry helpers


def _gap(a: tuple, b: tuple) -> float:
    """Euclidean gap between two axis-aligned rectangles (0 if they touch or overlap)."""
    dx = max(a[0] - b[1], b[0] - a[1], 0.0)
    dy = max(a[2] - b[3], b[2] - a[3], 0.0)
    return math.hypot(dx, dy)


def _overlap(a: tuple, b: tuple) -> bool:
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]


def _yaw_facing(inward: np.ndarray) -> float:
    """Yaw that puts an asset's back (+y) against a wall with this inward normal (front −y
    faces into the room): the asset's +y axis (−sin θ, cos θ) must equal −inward."""
    return math.atan2(inward[0], -inward[1])


def make_room(rng: np.random.Generator, kind: str, size_range: tuple[float, float]) -> Room:
    W = float(rng.uniform(*size_range))
    D = float(rng.uniform(max(4.0, size_range[0] * 0.8), min(10.0, size_range[1])))
    H = float(rng.uniform(2.6, 3.0))
    if kind == "rect":
        outline = np.array([[0, 0], [W, 0], [W, D], [0, D]], dtype=float)
    else:
        # L: the rectangle minus a corner rectangle of 35–50 % per side (never below 2.5 m of arm)
        cw = float(np.clip(rng.uniform(0.35, 0.5) * W, 1.5, W - 2.5))
        cd = float(np.clip(rng.uniform(0.35, 0.5) * D, 1.5, D - 2.5))
        outline = np.array([[0, 0], [W, 0], [W, D - cd], [W - cw, D - cd], [W - cw, D], [0, D]], dtype=float)
    centre = outline.mean(axis=0).round(2)
    outline -= centre  # roughly centred on the world origin
    room = Room(kind, outline, H)
    t = PARTITION_THICKNESS_M / 2
    h = float(min(H, rng.uniform(2.0, 2.4)))
    door = float(rng.uniform(1.1, 1.6))

    def partition(along_x: bool, pos: float, a_lo: float, a_hi: float) -> None:
        """Pieces of a partition at `pos` (x if along_x else y) spanning a_lo..a_hi, with a door."""
        span = a_hi - a_lo
        d0 = a_lo + 0.5 + float(rng.uniform(0.15, 0.85)) * max(0.0, span - door - 1.0)
        for p0, p1 in ((a_lo, d0), (d0 + door, a_hi)):
            if p1 - p0 < 0.3:
                continue
            if along_x:
                room.partitions.append((pos - t - centre[0], pos + t - centre[0], p0 - centre[1], p1 - centre[1], h))
            else:
                room.partitions.append((p0 - centre[0], p1 - centre[0], pos - t - centre[1], pos + t - centre[1], h))

    if kind == "rect":
        # across the longer side at 40–60 %: two adjoining halves joined by a doorway
        along_x = W >= D
        partition(along_x, float(rng.uniform(0.4, 0.6) * (W if along_x else D)), 0.0, D if along_x else W)
        room.split_axis = np.array([1.0, 0.0]) if along_x else np.array([0.0, 1.0])
    else:
        # between the arms of the L (the upper-left arm and the bottom one), with a doorway
        partition(False, D - cd, 0.0, W - cw)
        room.split_axis = np.array([0.0, 1.0])
    return room


# --------------------------------------------------------------------------- placement


class _Placer:
    def __init__(self, rng: np.random.Generator, room: Room):
        self.rng = rng
        self.room = room
        self.objects: list[PlacedObject] = []
        self.next_id = 1
        self.next_group = 1

    # -- floor
    def _fits_floor(self, fp: tuple, anchor: str, wall: int | None, group: int | None) -> bool:
        corners = np.array(
            [[fp[0], fp[2]], [fp[1], fp[2]], [fp[0], fp[3]], [fp[1], fp[3]], [(fp[0] + fp[1]) / 2, (fp[2] + fp[3]) / 2]]
        )
        inner = corners.copy()
        inner[:4] += np.sign(inner[4] - inner[:4]) * 0.01  # tolerate exact wall contact
        if not self.room.contains(inner).all():
            return False
        for p in self.room.partitions:
            pfp = (p[0], p[1], p[2], p[3])
            if _overlap(fp, pfp) or _gap(fp, pfp) < (
                WALL_NEIGHBOUR_GAP_M if anchor in ("wall", "corner") else CORRIDOR_M
            ):
                return False
        for a, b, _n in self.room.walls():
            # an L's inner corner can poke into a footprint while all its corners are inside
            for p in (a, b):
                if fp[0] + 0.01 < p[0] < fp[1] - 0.01 and fp[2] + 0.01 < p[1] < fp[3] - 0.01:
                    return False
        for o in self.objects:
            if o.anchor in ("support", "wall_hanging"):
                continue
            ofp = o.footprint()
            if o.anchor == "rug" or anchor == "rug":
                if _overlap(fp, ofp) or _gap(fp, ofp) < 0.1:
                    return False
                continue
            g = _gap(fp, ofp)
            if _overlap(fp, ofp):
                return False
            if group is not None and o.group == group:
                continue
            if wall is not None and o.wall == wall and g >= WALL_NEIGHBOUR_GAP_M:
                continue
            if g < CORRIDOR_M:
                return False
        return True

    def add(self, asset: Asset, pos: np.ndarray, yaw: float, anchor: str, **kw) -> PlacedObject:
        o = PlacedObject(self.next_id, asset, np.asarray(pos, dtype=float), float(yaw), anchor, **kw)
        self.objects.append(o)
        self.next_id += 1
        return o

    def place_against_wall(self, asset: Asset, corner: bool = False, tries: int = 60) -> PlacedObject | None:
        walls = self.room.walls()
        for _ in range(tries):
            wi = int(self.rng.integers(len(walls)))
            a, b, n = walls[wi]
            L = float(np.linalg.norm(b - a))
            yaw = _yaw_facing(n)
            probe = PlacedObject(0, asset, np.zeros(3), yaw, "wall")
            ext = probe.rotated_extents()
            along = ext[0] if abs(n[1]) > 0.5 else ext[1]  # extent along the wall
            depth = ext[1] if abs(n[1]) > 0.5 else ext[0]
            if along + 0.1 > L:
                continue
            if corner:
                t = along / 2 + 0.02 if self.rng.random() < 0.5 else L - along / 2 - 0.02
            else:
                t = float(self.rng.uniform(along / 2 + 0.05, L - along / 2 - 0.05))
            d = (b - a) / L
            xy = a + d * t + n * (depth / 2 + 0.005)
            probe.pos = np.array([xy[0], xy[1], 0.0])
            if self._fits_floor(probe.footprint(), "wall", wi, None):
                return self.add(asset, probe.pos, yaw, "corner" if corner else "wall", wall=wi)
        return None

    def place_free(
        self, asset: Asset, anchor: str, tries: int = 80, near: PlacedObject | None = None, group: int | None = None
    ) -> PlacedObject | None:
        xmin, xmax, ymin, ymax = self.room.bounds
        for _ in range(tries):
            if near is not None:
                # a group member: beside one side of the anchor, facing it
                side = int(self.rng.integers(4))
                nx0, nx1, ny0, ny1 = near.footprint()
                gap = float(self.rng.uniform(*GROUP_GAP_M))
                probe_yaw = [0.0, math.pi, math.pi / 2, -math.pi / 2][side]
                probe = PlacedObject(0, asset, np.zeros(3), probe_yaw, anchor)
                e = probe.rotated_extents() / 2
                cx = float(self.rng.uniform(nx0 + e[0], max(nx0 + e[0], nx1 - e[0])))
                cy = float(self.rng.uniform(ny0 + e[1], max(ny0 + e[1], ny1 - e[1])))
                # front (−y of the asset) towards the anchor
                xy = {
                    0: (cx, ny1 + gap + e[1]),
                    1: (cx, ny0 - gap - e[1]),
                    2: (nx0 - gap - e[0], cy),
                    3: (nx1 + gap + e[0], cy),
                }[side]
                yaw = {0: 0.0, 1: math.pi, 2: -math.pi / 2, 3: math.pi / 2}[side]
                probe.yaw = yaw
                probe.pos = np.array([xy[0], xy[1], 0.0])
            else:
                yaw = float(self.rng.integers(4)) * math.pi / 2
                probe = PlacedObject(0, asset, np.zeros(3), yaw, anchor)
                margin = 0.8 if anchor == "middle" else 0.35
                xy = (self.rng.uniform(xmin + margin, xmax - margin), self.rng.uniform(ymin + margin, ymax - margin))
                probe.pos = np.array([xy[0], xy[1], 0.0])
            if self._fits_floor(probe.footprint(), anchor, None, group):
                return self.add(asset, probe.pos, probe.yaw, anchor, group=group)
        return None

    # -- supports and walls
    def place_on_support(self, asset: Asset, tries: int = 40) -> PlacedObject | None:
        parents = [o for o in self.objects if o.category in asset.supported_by and o.asset.support_surfaces]
        if not parents:
            return None
        for _ in range(tries):
            p = parents[int(self.rng.integers(len(parents)))]
            surf = p.asset.support_surfaces[int(self.rng.integers(len(p.asset.support_surfaces)))]
            yaw_local = float(self.rng.uniform(-math.pi, math.pi))
            c, s = abs(math.cos(yaw_local)), abs(math.sin(yaw_local))
            ex = (c * asset.size[0] + s * asset.size[1]) / 2
            ey = (s * asset.size[0] + c * asset.size[1]) / 2
            x0, x1 = surf.x_range[0] + ex, surf.x_range[1] - ex
            y0, y1 = surf.y_range[0] + ey, surf.y_range[1] - ey
            if x0 > x1 or y0 > y1:
                continue
            # headroom under the next level of a shelf
            above = [t.z for t in p.asset.support_surfaces if t.z > surf.z + 1e-6]
            top_of_parent = min(above) - 0.02 if above else float("inf")
            if surf.z + asset.size[2] > top_of_parent:
                continue
            lx, ly = float(self.rng.uniform(x0, x1)), float(self.rng.uniform(y0, y1))
            cy, sy = math.cos(p.yaw), math.sin(p.yaw)
            wx = p.pos[0] + cy * lx - sy * ly
            wy = p.pos[1] + sy * lx + cy * ly
            probe = PlacedObject(
                0, asset, np.array([wx, wy, p.pos[2] + surf.z]), p.yaw + yaw_local, "support", parent=p.id
            )
            fp = probe.footprint()
            clash = False
            for o in self.objects:
                same_level = o.anchor == "support" and o.parent == p.id and abs(o.pos[2] - probe.pos[2]) < 1e-6
                if same_level and (_overlap(fp, o.footprint()) or _gap(fp, o.footprint()) < SUPPORT_GAP_M):
                    clash = True
                    break
            if not clash:
                return self.add(asset, probe.pos, probe.yaw, "support", parent=p.id)
        return None

    def place_on_wall(self, asset: Asset, tries: int = 60) -> PlacedObject | None:
        walls = self.room.walls()
        lo, hi = HANG_HEIGHT_M.get(asset.category, (1.1, 1.7))
        for _ in range(tries):
            wi = int(self.rng.integers(len(walls)))
            a, b, n = walls[wi]
            L = float(np.linalg.norm(b - a))
            w = asset.size[0]
            if w + 0.3 > L:
                continue
            t = float(self.rng.uniform(w / 2 + 0.15, L - w / 2 - 0.15))
            z = float(self.rng.uniform(lo, hi))
            d = (b - a) / L
            xy = a + d * t + n * (asset.size[1] / 2 + 0.002)
            probe = PlacedObject(0, asset, np.array([xy[0], xy[1], z]), _yaw_facing(n), "wall_hanging", wall=wi)
            fp = probe.footprint()
            ok = True
            for o in self.objects:
                ofp = o.footprint()
                if o.anchor == "wall_hanging" and o.wall == wi:
                    if _gap(fp, ofp) < 0.15 and not (z > o.pos[2] + o.asset.size[2] or z + asset.size[2] < o.pos[2]):
                        ok = False
                        break
                elif o.anchor != "wall_hanging" and (_overlap(fp, ofp) or _gap(fp, ofp) < 0.02):
                    top = o.pos[2] + o.asset.size[2]
                    if top + 0.1 > z:  # would hang into furniture standing below
                        ok = False
                        break
            if ok:
                return self.add(asset, probe.pos, probe.yaw, "wall_hanging", wall=wi)
        return None

    def place(self, asset: Asset) -> PlacedObject | None:
        p = asset.placement
        if p == "support":
            return self.place_on_support(asset)
        if p == "wall_hanging":
            return self.place_on_wall(asset)
        if p in ("wall", "corner"):
            return self.place_against_wall(asset, corner=(p == "corner")) or self.place_free(asset, "floor")
        if p == "rug":
            return self.place_free(asset, "rug")
        if p == "middle":
            return self.place_free(asset, "middle") or self.place_against_wall(asset)
        return self.place_free(asset, "floor") or self.place_against_wall(asset)


def _placement_order(cat_asset: Asset) -> int:
    return {"rug": 0, "wall": 1, "corner": 1, "middle": 2, "floor": 3, "wall_hanging": 4, "support": 5}.get(
        cat_asset.placement, 3
    )


def make_layout(
    rng: np.random.Generator, room_type: str, max_restarts: int = 30, n_objects: tuple[int, int] = (20, 40)
) -> Layout:
    """A layout of the given room type (see ROOM_TYPES) that satisfies every rule above."""
    rt = ROOM_TYPES[room_type]
    last = "no attempt"
    for _ in range(max_restarts):
        room = make_room(rng, rt.shape, rt.size_range)
        pl = _Placer(rng, room)
        want: list[tuple[str, bool]] = [(c, False) for c in rt.landmarks]
        for c, (lo, hi) in rt.queryable.items():
            want.extend((c, True) for _ in range(int(rng.integers(lo, hi + 1))))
        assets = [(make_asset(c, rng), q) for c, q in want]
        grouped = {g[0]: g for g in rt.groups}
        member_cats = {g[1] for g in rt.groups}
        assets.sort(key=lambda aq: (_placement_order(aq[0]), -aq[0].size[0] * aq[0].size[1]))
        failed = []
        member_assets: dict[str, list[Asset]] = {}
        for asset, _ in assets:
            if asset.category in member_cats:
                member_assets.setdefault(asset.category, []).append(asset)
        for asset, _ in assets:
            if asset.category in member_cats:
                continue
            o = pl.place(asset)
            if o is None:
                failed.append(asset.category)
                continue
            g = grouped.get(asset.category)
            if g is not None:
                gid = pl.next_group
                pl.next_group += 1
                o.group = gid
                for _k in range(g[2]):
                    pool = member_assets.get(g[1]) or []
                    if not pool:
                        break
                    m = pool.pop()
                    if pl.place_free(m, "floor", near=o, group=gid) is None:
                        pool.append(m)
                        break
        # members left over (not enough anchors): place them alone
        for c, pool in member_assets.items():
            for m in pool:
                if pl.place(m) is None:
                    failed.append(c)
        lay = Layout(room, pl.objects, room_type)
        counts = lay.category_counts()
        bad = [c for c in rt.queryable if not MIN_INSTANCES <= counts.get(c, 0) <= MAX_INSTANCES]
        if bad:
            last = f"too few {', '.join(bad)} placed"
            continue
        if not n_objects[0] <= len(lay.objects) <= n_objects[1]:
            last = f"{len(lay.objects)} objects"
            continue
        free, _, _ = lay.occupancy()
        from scipy import ndimage

        lab, nlab = ndimage.label(free)
        if nlab == 0:
            last = "no free floor"
            continue
        sizes = np.bincount(lab.ravel())[1:]
        if sizes.max() < 0.97 * sizes.sum() or sizes.max() * GRID_M**2 < MIN_FREE_FRACTION * room.area():
            last = "free floor not connected or too small"
            continue
        return lay
    raise LayoutError(f"could not make a {room_type} layout in {max_restarts} tries ({last})")


def queryable_categories(layout: Layout) -> list[str]:
    return sorted(c for c, n in layout.category_counts().items() if MIN_INSTANCES <= n <= MAX_INSTANCES)
