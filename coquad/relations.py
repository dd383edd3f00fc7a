"""Spatial relations between objects: the predicates behind CoQuad-Ref's queries.

Shared by the query generator (sim_scenes/queries.py) and by anyone who wants relation labels.
Every relation is a small function of two objects' geometry — oriented boxes that rotate only
about the world z axis (`Box`), plus the support graph where the layout knows it — and, for the
view-dependent ones, of the querying camera (`ViewFrame`). World frame: z up, metres.

Each relation has two forms:

* `holds(name, t, a, view=None) -> bool`: does "the t <relation> the a" hold?
* `margin(name, t, a, view=None) -> float`: a signed margin, > 0 when it holds with that much to
  spare and < 0 when it fails by that much. A compound rule ("A and not B") takes the minimum of
  its clauses' margins, "not B" contributing −margin(B), "A or B" the maximum. Margins are in
  metres (`Relation.unit == "m"`); overlap-fraction clauses are turned into metres by
  multiplying the fraction's excess by the footprint's width √area (roughly how far the object
  would have to slide to cross the threshold), less the footprint gap when the footprints are
  apart. Size comparisons are ratios; their margin is a log ratio (`unit == "log-ratio"`). A
  margin of exactly 0 is the boundary; trust `holds`.

The generator keeps a query only if exactly one instance of the target class satisfies it and
every same-class distractor fails by at least a margin: `unique_referent` (default margins per
relation in `Relation.distractor_margin`: 0.1 m for left/right/front/behind/higher/lower, 0.05 m
for on/above/beneath/inside, 0.15 m for next to, 0.3 m for far from, 20 % for bigger/smaller).

Relations (thresholds are the module constants named in brackets):

View-dependent, measured in the querying camera, ground-projected (f = camera forward, r = camera
right, both horizontal; intervals are those of the box's corners projected on r or f):

* ``left_of(t, a)``: ``max_r(t) < min_r(a) − δ`` with the lateral margin
  δ = max(0.05 m, 0.1 × mean r-width of the two boxes) [SEP_MARGIN_MIN_M, SEP_MARGIN_FRAC].
  ``right_of`` is the mirror image. Interval separation (not CLEVR's centre difference) so it
  stays right for big furniture.
* ``in_front_of(t, a)`` (closer to the viewer): ``max_f(t) < min_f(a) − δ_f`` (δ_f the same
  formula over the f-extents) and the r-intervals overlap by ≥ 30 % of the narrower one
  [FRONT_OVERLAP_MIN], so "in front" reads along the line of sight. ``behind`` is the mirror.

View-independent:

* ``on(t, a)``: t rests directly on a. If the support graph knows t's parent
  (``t.parent is not None``) it decides alone: ``t.parent == a.id`` (right for multi-level
  shelves, where t stands on a level inside a's box). Otherwise (floor objects, hung objects,
  unknown parents) geometry: ``|zmin(t) − zmax(a)| ≤ 0.02 m`` [ON_CONTACT_M] and the footprints
  overlap by ≥ 30 % of t's footprint [ON_OVERLAP_MIN] (so a chair standing on a rug is on it).
  A support-graph decision has margin ±1 m [PARENT_DECISION_MARGIN_M]: never borderline.
* ``above(t, a)``: ``zmin(t) − zmax(a) > 0.06 m`` [VERTICAL_GAP_M], footprint overlap ≥ 20 % of
  the smaller footprint [ABOVE_OVERLAP_MIN], and not ``on(t, a)``.
* ``beneath(t, a)`` (aliases ``under``, ``below``): footprint overlap ≥ 20 % of the smaller
  footprint, neither object supported by the other in the support graph, and either
  (i) strictly below: ``zmax(t) < zmin(a) − 0.06``, or
  (ii) under a's top: ``zmax(t) < zmax(a) − 0.06`` and ``zmin(t) ≤ zmin(a) + 0.02`` — t stands at
  or below a's base level and fits under a's top. (ii) exists because a table's box spans floor
  to top, so a cup on the floor under it is never strictly below the box; it also gives "the rug
  under the sofa". The support-graph exclusion keeps a book on a shelf's lower level from being
  "beneath the shelf" and the table from being "beneath" the cup on it.
  ``beneath`` is the phrase ``above`` turns into when the roles swap (``above(t, a)`` implies
  ``beneath(a, t)``), not its exact logical converse: (ii) has no "above" counterpart.
* ``inside(t, a)``: a is a container class [CONTAINER_CATEGORIES: shelf, cabinet, …],
  ``t.parent == a.id`` and ≥ 90 % of t's box volume lies in a's box [INSIDE_MIN] (things on a
  shelf's lower levels). Needs the support graph and the class: a box alone cannot tell a
  shelf's cavity from the solid under a table top, nor from a sofa's seat (a pillow's box lies
  inside the sofa's box too).
* ``next_to(t, a)``: the closest distance between the two boxes ≤ 0.5 m [NEXT_TO_M] (the
  footprint gap combined with the vertical gap, so a picture hung high on the wall is not "next
  to" the stool below it), and none of on / above / beneath / inside holds either way round.
  Symmetric.
* ``far_from(t, a)``: the horizontal gap between the footprints ≥ 2.0 m [FAR_FROM_M]. Symmetric.
* ``higher_than(t, a)``: centre height ``zc(t) > zc(a) + 0.1 m`` [HEIGHT_MARGIN_M];
  ``lower_than`` is the mirror.
* ``bigger_than(t, a)``: box volume ratio ``V(t) / V(a) ≥ 1.5`` [SIZE_RATIO_MIN]; margin
  ``ln(V(t)/V(a)) − ln 1.5``. ``smaller_than`` is the mirror.

Unary relations (`UNARY_RELATIONS`, `unique_unary`) pick one object among its same-class peers in
the querying view, with no anchor: leftmost / rightmost (box centre along r), the n-th from the
left / right, closest to / farthest from me (ground distance camera → box centre), biggest /
smallest (box volume), and the egocentric to my left / right (the whole box 0.05 m to that side
of the optical-axis line). Ranked ones need a margin between the answer and both its neighbours
[RANK_LATERAL_MARGIN_M 0.3 m, RANK_DISTANCE_MARGIN_M 0.4 m, RANK_SIZE_RATIO 1.5]. Negated queries
("the chair not next to the table") use `unique_negated_referent`, the mirror of
`unique_referent`: the target fails, every other candidate holds by the margin.

"Hanging on the wall" is not decidable from boxes alone without the room's walls, so it is not
here; "between", "closest to X" and "farthest from X" need more than two objects.

Footprint overlaps of oriented boxes are exact convex-polygon intersections (a Sutherland–Hodgman
clip, below), and since the boxes turn only about z, the volume shared by two boxes is exactly
footprint-intersection area × z-interval overlap.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from coquad.errors import CoquadError

if TYPE_CHECKING:  # pragma: no cover
    from coquad.dataset import Instance


class RelationError(CoquadError):
    """A box, camera pose or relation name that the relations cannot work with."""


# --------------------------------------------------------------------------- thresholds

#: Lateral / depth separation margin δ = max(SEP_MARGIN_MIN_M, SEP_MARGIN_FRAC × mean width).
SEP_MARGIN_MIN_M = 0.05
SEP_MARGIN_FRAC = 0.10
#: in front of / behind: the r-intervals overlap by at least this fraction of the narrower one.
FRONT_OVERLAP_MIN = 0.3
#: on (geometric rule): vertical contact tolerance and footprint overlap (fraction of t's area).
ON_CONTACT_M = 0.02
ON_OVERLAP_MIN = 0.3
#: above / beneath: the vertical gap must exceed this, footprint overlap ≥ ABOVE_OVERLAP_MIN of
#: the smaller footprint.
VERTICAL_GAP_M = 0.06
ABOVE_OVERLAP_MIN = 0.2
#: inside: the fraction of t's box volume inside a's box.
INSIDE_MIN = 0.9
#: inside: the anchor categories that have an interior (shelf levels, compartments). A box cannot
#: tell a shelf's levels from a sofa's seat (a pillow's box lies inside a sofa's box too).
CONTAINER_CATEGORIES = frozenset({"shelf", "bookshelf", "bookcase", "cabinet", "cupboard", "wardrobe"})
#: next to: closest box-to-box distance at most this.
NEXT_TO_M = 0.5
#: far from: horizontal footprint gap at least this.
FAR_FROM_M = 2.0
#: higher / lower than: centre heights differ by more than this.
HEIGHT_MARGIN_M = 0.1
#: bigger / smaller than: volume ratio at least this.
SIZE_RATIO_MIN = 1.5
#: The margin of a decision taken from the support graph (exact, never borderline), metres.
PARENT_DECISION_MARGIN_M = 1.0
#: A camera whose unit optical axis has a horizontal part below this (within ~2.9° of vertical)
#: has no usable ground-projected forward direction.
MIN_FORWARD_HORIZONTAL = 0.05
#: Tolerance on a camera pose's rotation part (max |RᵀR − I| entry).
POSE_ORTHO_TOL = 1e-4

_AREA_EPS = 1e-12


# --------------------------------------------------------------------------- planar geometry


def polygon_area(poly: np.ndarray) -> float:
    """Signed area of a simple polygon (n, 2) by the shoelace formula; > 0 when counter-clockwise."""
    p = np.asarray(poly, dtype=np.float64)
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _ccw(poly: np.ndarray) -> np.ndarray:
    return poly if polygon_area(poly) >= 0 else poly[::-1]


def clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Intersection of two convex polygons (n, 2), (m, 2) as a polygon (k, 2), k = 0 when empty.

    Sutherland–Hodgman: clip `subject` by each edge of `clip` in turn. Written out here because
    nothing in coquad's core dependencies (numpy, scipy) clips polygons, and shapely would be a
    new dependency for one 4×4 intersection.
    """
    out = _ccw(np.asarray(subject, dtype=np.float64))
    c = _ccw(np.asarray(clip, dtype=np.float64))
    for i in range(len(c)):
        if len(out) == 0:
            break
        e0, e1 = c[i], c[(i + 1) % len(c)]
        d = e1 - e0
        # side > 0: left of the edge, inside for a counter-clockwise clip polygon
        side = d[0] * (out[:, 1] - e0[1]) - d[1] * (out[:, 0] - e0[0])
        pts = []
        for j in range(len(out)):
            p, q = out[j], out[(j + 1) % len(out)]
            sp, sq = side[j], side[(j + 1) % len(out)]
            if sp >= 0:
                pts.append(p)
            if (sp >= 0) != (sq >= 0):
                pts.append(p + (q - p) * (sp / (sp - sq)))
        out = np.array(pts, dtype=np.float64).reshape(-1, 2)
    return out


def convex_overlap_area(p: np.ndarray, q: np.ndarray) -> float:
    """Area of the intersection of two convex polygons."""
    inter = clip_convex(p, q)
    return abs(polygon_area(inter)) if len(inter) >= 3 else 0.0


def _vertex_edge_dist(p: np.ndarray, q: np.ndarray) -> float:
    """Smallest distance from a vertex of p to an edge of q (vectorised over all pairs)."""
    a, d = q, np.roll(q, -1, axis=0) - q  # edges a + s d, s ∈ [0, 1]
    L2 = np.einsum("ij,ij->i", d, d)
    w = p[:, None, :] - a[None, :, :]  # (n, m, 2)
    s = np.clip(np.einsum("nmj,mj->nm", w, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    diff = w - s[..., None] * d[None, :, :]
    return float(np.sqrt(np.min(np.einsum("nmj,nmj->nm", diff, diff))))


def convex_gap(p: np.ndarray, q: np.ndarray) -> float:
    """Closest distance between two convex polygons; 0 when they touch or overlap.

    Disjoint convex polygons are closest at a vertex of one against an edge of the other; edges
    that cross would mean a positive overlap area, which is tested first.
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if convex_overlap_area(p, q) > _AREA_EPS:
        return 0.0
    return min(_vertex_edge_dist(p, q), _vertex_edge_dist(q, p))


def _interval_overlap(i: tuple[float, float], j: tuple[float, float]) -> float:
    """Signed overlap length of two intervals: < 0 is the gap between them."""
    return min(i[1], j[1]) - max(i[0], j[0])


def _interval_gap(i: tuple[float, float], j: tuple[float, float]) -> float:
    return max(0.0, -_interval_overlap(i, j))


# --------------------------------------------------------------------------- boxes


@dataclass(frozen=True, eq=False)
class Box:
    """An object's oriented box in the world: centre, full extents along its axes, yaw about z.

    `parent` is the id of the object it stands on (the layout's support graph), or None for
    the floor, a wall or unknown.
    """

    id: int
    category: str
    center: np.ndarray  # (3,) world, metres
    size: np.ndarray  # (3,) full extents along the box's x, y, z axes
    yaw: float = 0.0  # radians about world z
    parent: int | None = None

    def __post_init__(self) -> None:
        c = np.array(self.center, dtype=np.float64).reshape(-1)
        s = np.array(self.size, dtype=np.float64).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise RelationError(f"box {self.id}: center must be 3 finite numbers, got {self.center!r}")
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise RelationError(f"box {self.id}: size must be 3 positive extents, got {self.size!r}")
        if not math.isfinite(float(self.yaw)):
            raise RelationError(f"box {self.id}: yaw must be finite")
        c.setflags(write=False)
        s.setflags(write=False)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", s)
        object.__setattr__(self, "yaw", float(self.yaw))

    @staticmethod
    def from_instance(inst: Instance | Any) -> Box:
        """The box of a `coquad.dataset.Instance` (or anything with its fields)."""
        return Box(
            int(inst.id),
            str(inst.category),
            np.asarray(inst.center),
            np.asarray(inst.size),
            float(inst.yaw),
            inst.support_parent,
        )

    def __repr__(self) -> str:
        c = ", ".join(f"{v:.3g}" for v in self.center)
        s = ", ".join(f"{v:.3g}" for v in self.size)
        return f"Box({self.id}, {self.category!r}, center=({c}), size=({s}), yaw={self.yaw:.3g}, parent={self.parent})"

    # -- shape
    @cached_property
    def rotation2(self) -> np.ndarray:
        """2×2 rotation of the box's axes on the ground."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s], [s, c]])

    @cached_property
    def _fp_key(self) -> tuple[float, float, float, float, float]:
        return (float(self.center[0]), float(self.center[1]), float(self.size[0]), float(self.size[1]), self.yaw)

    @cached_property
    def footprint(self) -> np.ndarray:
        """The footprint polygon (4, 2), counter-clockwise."""
        fp = _footprint(self._fp_key)
        fp.setflags(write=False)
        return fp

    def corners(self) -> np.ndarray:
        """The 8 corners (8, 3): the bottom face (footprint order), then the top face."""
        fp = self.footprint
        lo, hi = self.z_interval()
        return np.vstack([np.column_stack([fp, np.full(4, lo)]), np.column_stack([fp, np.full(4, hi)])])

    @property
    def zmin(self) -> float:
        return float(self.center[2] - self.size[2] / 2)

    @property
    def zmax(self) -> float:
        return float(self.center[2] + self.size[2] / 2)

    def z_interval(self) -> tuple[float, float]:
        return self.zmin, self.zmax

    def interval(self, direction: Sequence[float]) -> tuple[float, float]:
        """(min, max) of the corners projected on a ground direction (2,) (normalised here)."""
        d = np.asarray(direction, dtype=np.float64).reshape(-1)[:2]
        n = float(np.linalg.norm(d))
        if n == 0 or not math.isfinite(n):
            raise RelationError(f"interval needs a non-zero ground direction, got {direction!r}")
        v = self.footprint @ (d / n)
        return float(v.min()), float(v.max())

    @property
    def footprint_area(self) -> float:
        return float(self.size[0] * self.size[1])

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))


def as_box(obj: Any) -> Box:
    """A `Box` as is; an `Instance` (anything with id, category, center, size, yaw,
    support_parent) converted."""
    if isinstance(obj, Box):
        return obj
    if all(hasattr(obj, k) for k in ("id", "category", "center", "size", "yaw", "support_parent")):
        return Box.from_instance(obj)
    raise RelationError(f"expected a Box or an Instance, got {type(obj).__name__}")


def _footprint(key: tuple[float, float, float, float, float]) -> np.ndarray:
    cx, cy, sx, sy, yaw = key
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = sx / 2, sy / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return local @ np.array([[c, -s], [s, c]]).T + np.array([cx, cy])


@lru_cache(maxsize=1 << 16)
def _footprint_pair(k1: tuple, k2: tuple) -> tuple[float, float]:
    """(overlap area, gap) of two footprints given by (cx, cy, sx, sy, yaw); both symmetric, so
    the callers sort the keys. Cached: the predicates ask for the same pair many times, and the
    key is the exact geometry, so a cached value can never be stale."""
    p, q = _footprint(k1), _footprint(k2)
    lo_p, hi_p, lo_q, hi_q = p.min(0), p.max(0), q.min(0), q.max(0)
    if np.any(lo_p > hi_q) or np.any(lo_q > hi_p):  # bounding boxes apart: no overlap
        area = 0.0
    else:
        area = convex_overlap_area(p, q)
    gap = 0.0 if area > _AREA_EPS else min(_vertex_edge_dist(p, q), _vertex_edge_dist(q, p))
    return area, gap


def _pair(t: Box, a: Box) -> tuple[float, float]:
    k1, k2 = t._fp_key, a._fp_key
    return _footprint_pair(k1, k2) if k1 <= k2 else _footprint_pair(k2, k1)


def footprint_overlap(t: Box, a: Box) -> float:
    """Area (m²) shared by the two footprints (exact, for any yaws)."""
    return _pair(t, a)[0]


def footprint_gap(t: Box, a: Box) -> float:
    """Horizontal gap (m) between the footprints; 0 when they touch or overlap."""
    return _pair(t, a)[1]


def vertical_gap(t: Box, a: Box) -> float:
    """Gap (m) between the z-intervals; 0 when they overlap."""
    return _interval_gap(t.z_interval(), a.z_interval())


def box_gap(t: Box, a: Box) -> float:
    """Closest distance (m) between the two boxes. Exact: boxes turning only about z are prisms
    (footprint × z-interval), whose distance is √(footprint gap² + vertical gap²)."""
    return math.hypot(footprint_gap(t, a), vertical_gap(t, a))


def shared_volume(t: Box, a: Box) -> float:
    """Volume (m³) shared by the two boxes (exact: footprint intersection × z overlap)."""
    return footprint_overlap(t, a) * max(0.0, _interval_overlap(t.z_interval(), a.z_interval()))


# --------------------------------------------------------------------------- the camera's ground frame


@dataclass(frozen=True, eq=False)
class ViewFrame:
    """The querying camera's directions on the ground: `forward` f and `right` r, unit (2,)
    vectors in the world xy plane with r = f × ẑ (r ⟂ f; it is the projected camera x axis when
    the camera has no roll). `position` is the camera centre in the world (or None)."""

    forward: np.ndarray
    right: np.ndarray
    position: np.ndarray | None = None

    @staticmethod
    def from_forward(forward_xy: Sequence[float], position: Sequence[float] | None = None) -> ViewFrame:
        """The frame of a viewer looking along a ground direction (its z part, if any, is dropped)."""
        f = np.asarray(forward_xy, dtype=np.float64).reshape(-1)
        if f.shape[0] not in (2, 3) or not np.all(np.isfinite(f)):
            raise RelationError(f"a forward direction needs 2 or 3 finite numbers, got {forward_xy!r}")
        f = f[:2]
        n = float(np.linalg.norm(f))
        if n < 1e-12:
            raise RelationError("the forward direction has no horizontal part")
        f = f / n
        r = np.array([f[1], -f[0]])
        pos = None if position is None else np.asarray(position, dtype=np.float64).reshape(3)
        return ViewFrame(f, r, pos)

    @staticmethod
    def from_yaw(yaw: float, position: Sequence[float] | None = None) -> ViewFrame:
        """A viewer looking along world heading `yaw` (radians from +x towards +y)."""
        return ViewFrame.from_forward([math.cos(yaw), math.sin(yaw)], position)

    @staticmethod
    def from_pose(T_W_C: Any) -> ViewFrame:
        """From a 4×4 OpenCV camera-to-world pose (camera x right, y down, z forward).

        f is the camera z axis with its world-z part removed, normalised; raises RelationError if
        the camera looks (within ~2.9°, MIN_FORWARD_HORIZONTAL) straight down or up.
        """
        T = np.asarray(T_W_C, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise RelationError(f"a camera pose must be a finite 4×4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if np.max(np.abs(R.T @ R - np.eye(3))) > POSE_ORTHO_TOL or np.linalg.det(R) < 0:
            raise RelationError("the camera pose's rotation part is not a rotation")
        z_c = R[:, 2]
        h = float(np.linalg.norm(z_c[:2]))
        if h < MIN_FORWARD_HORIZONTAL:
            raise RelationError(
                "the camera looks straight down (or up): its view has no ground-projected forward "
                f"direction (horizontal part of the optical axis {h:.3g} < {MIN_FORWARD_HORIZONTAL}), "
                "so left/right/front/behind are undefined"
            )
        return ViewFrame.from_forward(z_c[:2], T[:3, 3])

    def r_interval(self, b: Box) -> tuple[float, float]:
        """(min, max) of the box along r."""
        v = b.footprint @ self.right
        return float(v.min()), float(v.max())

    def f_interval(self, b: Box) -> tuple[float, float]:
        """(min, max) of the box along f (depth from the viewer, up to a constant)."""
        v = b.footprint @ self.forward
        return float(v.min()), float(v.max())


def _sep_margin(i: tuple[float, float], j: tuple[float, float]) -> float:
    w = 0.5 * ((i[1] - i[0]) + (j[1] - j[0]))
    return max(SEP_MARGIN_MIN_M, SEP_MARGIN_FRAC * w)


def lateral_margin(t: Box, a: Box, view: ViewFrame) -> float:
    """δ for left / right: max(0.05 m, 0.1 × the mean width of the two boxes along r)."""
    return _sep_margin(view.r_interval(t), view.r_interval(a))


def depth_margin(t: Box, a: Box, view: ViewFrame) -> float:
    """δ_f for in front / behind: the same formula over the extents along f."""
    return _sep_margin(view.f_interval(t), view.f_interval(a))


# --------------------------------------------------------------------------- predicates and margins
# Each relation: a boolean written as the definition reads, and a margin built from the same
# clauses; the tests check that their signs agree.


def _width(area: float) -> float:
    return math.sqrt(max(area, 0.0))


def _overlap_clause_m(frac: float, min_frac: float, area: float, t: Box, a: Box) -> float:
    """Margin of "the footprint overlap fraction ≥ min_frac" in metres: the fraction's excess
    times the footprint width √area, minus the footprint gap when they do not overlap at all (so
    it keeps falling as the boxes move apart)."""
    m = (frac - min_frac) * _width(area)
    return m - footprint_gap(t, a) if frac <= 0 else m


# -- left / right
def left_of(t: Box, a: Box, view: ViewFrame) -> bool:
    rt, ra = view.r_interval(t), view.r_interval(a)
    return rt[1] < ra[0] - lateral_margin(t, a, view)


def _left_of_m(t: Box, a: Box, view: ViewFrame) -> float:
    rt, ra = view.r_interval(t), view.r_interval(a)
    return (ra[0] - lateral_margin(t, a, view)) - rt[1]


def right_of(t: Box, a: Box, view: ViewFrame) -> bool:
    rt, ra = view.r_interval(t), view.r_interval(a)
    return rt[0] > ra[1] + lateral_margin(t, a, view)


def _right_of_m(t: Box, a: Box, view: ViewFrame) -> float:
    rt, ra = view.r_interval(t), view.r_interval(a)
    return rt[0] - (ra[1] + lateral_margin(t, a, view))


# -- in front / behind
def _r_overlap_ok(t: Box, a: Box, view: ViewFrame) -> bool:
    rt, ra = view.r_interval(t), view.r_interval(a)
    narrow = min(rt[1] - rt[0], ra[1] - ra[0])
    return max(0.0, _interval_overlap(rt, ra)) >= FRONT_OVERLAP_MIN * narrow


def _r_overlap_m(t: Box, a: Box, view: ViewFrame) -> float:
    rt, ra = view.r_interval(t), view.r_interval(a)
    narrow = min(rt[1] - rt[0], ra[1] - ra[0])
    return _interval_overlap(rt, ra) - FRONT_OVERLAP_MIN * narrow


def in_front_of(t: Box, a: Box, view: ViewFrame) -> bool:
    ft, fa = view.f_interval(t), view.f_interval(a)
    return ft[1] < fa[0] - depth_margin(t, a, view) and _r_overlap_ok(t, a, view)


def _in_front_of_m(t: Box, a: Box, view: ViewFrame) -> float:
    ft, fa = view.f_interval(t), view.f_interval(a)
    return min((fa[0] - depth_margin(t, a, view)) - ft[1], _r_overlap_m(t, a, view))


def behind(t: Box, a: Box, view: ViewFrame) -> bool:
    ft, fa = view.f_interval(t), view.f_interval(a)
    return ft[0] > fa[1] + depth_margin(t, a, view) and _r_overlap_ok(t, a, view)


def _behind_m(t: Box, a: Box, view: ViewFrame) -> float:
    ft, fa = view.f_interval(t), view.f_interval(a)
    return min(ft[0] - (fa[1] + depth_margin(t, a, view)), _r_overlap_m(t, a, view))


# -- on
def on(t: Box, a: Box) -> bool:
    if t.parent is not None:
        return t.parent == a.id
    return abs(t.zmin - a.zmax) <= ON_CONTACT_M and footprint_overlap(t, a) >= ON_OVERLAP_MIN * t.footprint_area


def _on_m(t: Box, a: Box) -> float:
    if t.parent is not None:
        return PARENT_DECISION_MARGIN_M if t.parent == a.id else -PARENT_DECISION_MARGIN_M
    frac = footprint_overlap(t, a) / t.footprint_area
    return min(ON_CONTACT_M - abs(t.zmin - a.zmax), _overlap_clause_m(frac, ON_OVERLAP_MIN, t.footprint_area, t, a))


# -- above / beneath
def _min_overlap_frac(t: Box, a: Box) -> tuple[float, float]:
    small = min(t.footprint_area, a.footprint_area)
    return footprint_overlap(t, a) / small, small


def above(t: Box, a: Box) -> bool:
    frac, _ = _min_overlap_frac(t, a)
    return t.zmin - a.zmax > VERTICAL_GAP_M and frac >= ABOVE_OVERLAP_MIN and not on(t, a)


def _above_m(t: Box, a: Box) -> float:
    frac, small = _min_overlap_frac(t, a)
    return min(t.zmin - a.zmax - VERTICAL_GAP_M, _overlap_clause_m(frac, ABOVE_OVERLAP_MIN, small, t, a), -_on_m(t, a))


def _support_linked(t: Box, a: Box) -> bool:
    return t.parent == a.id or a.parent == t.id


def beneath(t: Box, a: Box) -> bool:
    frac, _ = _min_overlap_frac(t, a)
    if frac < ABOVE_OVERLAP_MIN or _support_linked(t, a):
        return False
    strictly_below = t.zmax < a.zmin - VERTICAL_GAP_M
    under_top = t.zmax < a.zmax - VERTICAL_GAP_M and t.zmin <= a.zmin + ON_CONTACT_M
    return strictly_below or under_top


#: "under" is "beneath".
under = beneath


def _beneath_m(t: Box, a: Box) -> float:
    frac, small = _min_overlap_frac(t, a)
    m = _overlap_clause_m(frac, ABOVE_OVERLAP_MIN, small, t, a)
    if _support_linked(t, a):
        m = min(m, -PARENT_DECISION_MARGIN_M)
    strictly_below = (a.zmin - VERTICAL_GAP_M) - t.zmax
    under_top = min((a.zmax - VERTICAL_GAP_M) - t.zmax, (a.zmin + ON_CONTACT_M) - t.zmin)
    return min(m, max(strictly_below, under_top))


# -- inside
def inside(t: Box, a: Box) -> bool:
    return a.category in CONTAINER_CATEGORIES and t.parent == a.id and shared_volume(t, a) >= INSIDE_MIN * t.volume


def _inside_m(t: Box, a: Box) -> float:
    if a.category not in CONTAINER_CATEGORIES or t.parent != a.id:
        return -PARENT_DECISION_MARGIN_M
    return (shared_volume(t, a) / t.volume - INSIDE_MIN) * t.volume ** (1 / 3)


# -- next to / far from
def _stacked(t: Box, a: Box) -> bool:
    return any(f(x, y) for f in (on, above, beneath, inside) for x, y in ((t, a), (a, t)))


def _stacked_m(t: Box, a: Box) -> float:
    return max(f(x, y) for f in (_on_m, _above_m, _beneath_m, _inside_m) for x, y in ((t, a), (a, t)))


def next_to(t: Box, a: Box) -> bool:
    return box_gap(t, a) <= NEXT_TO_M and not _stacked(t, a)


def _next_to_m(t: Box, a: Box) -> float:
    return min(NEXT_TO_M - box_gap(t, a), -_stacked_m(t, a))


def far_from(t: Box, a: Box) -> bool:
    return footprint_gap(t, a) >= FAR_FROM_M


def _far_from_m(t: Box, a: Box) -> float:
    return footprint_gap(t, a) - FAR_FROM_M


# -- higher / lower
def higher_than(t: Box, a: Box) -> bool:
    return t.center[2] > a.center[2] + HEIGHT_MARGIN_M


def _higher_than_m(t: Box, a: Box) -> float:
    return float(t.center[2] - a.center[2] - HEIGHT_MARGIN_M)


def lower_than(t: Box, a: Box) -> bool:
    return t.center[2] < a.center[2] - HEIGHT_MARGIN_M


def _lower_than_m(t: Box, a: Box) -> float:
    return float(a.center[2] - t.center[2] - HEIGHT_MARGIN_M)


# -- bigger / smaller
def bigger_than(t: Box, a: Box) -> bool:
    return t.volume >= SIZE_RATIO_MIN * a.volume


def _bigger_than_m(t: Box, a: Box) -> float:
    return math.log(t.volume / a.volume) - math.log(SIZE_RATIO_MIN)


def smaller_than(t: Box, a: Box) -> bool:
    return a.volume >= SIZE_RATIO_MIN * t.volume


def _smaller_than_m(t: Box, a: Box) -> float:
    return math.log(a.volume / t.volume) - math.log(SIZE_RATIO_MIN)


# --------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class Relation:
    """One relation of the vocabulary.

    `test(t, a, view)` and `margin_fn(t, a, view)` take the view for every relation (ignored by the
    view-independent ones). `inverse` is the relation that says the same with target and anchor
    swapped (left_of ↔ right_of …), None when English has no plain one. `unit` is "m" or
    "log-ratio". `distractor_margin` is the default of `unique_referent`'s margin, in `unit`
    (a relative margin for ratios).
    """

    name: str
    phrases: tuple[str, ...]
    view_dependent: bool
    inverse: str | None
    test: Callable[[Box, Box, ViewFrame | None], bool]
    margin_fn: Callable[[Box, Box, ViewFrame | None], float]
    unit: str = "m"
    distractor_margin: float = 0.1
    doc: str = ""

    @property
    def relation_type(self) -> str:
        """The value of `QueryTruth.relation_type`: "view-dependent" or "view-independent"."""
        return "view-dependent" if self.view_dependent else "view-independent"


def _vi(f: Callable[[Box, Box], Any]) -> Callable[[Box, Box, Any], Any]:
    def g(t: Box, a: Box, view: ViewFrame | None = None) -> Any:
        return f(t, a)

    g.__name__ = getattr(f, "__name__", "relation")
    return g


def _build() -> dict[str, Relation]:
    R = Relation
    rels = [
        R(
            "left_of",
            ("to the left of", "left of", "on the left side of"),
            True,
            "right_of",
            left_of,
            _left_of_m,
            doc="max_r(t) < min_r(a) − δ",
        ),
        R(
            "right_of",
            ("to the right of", "right of", "on the right side of"),
            True,
            "left_of",
            right_of,
            _right_of_m,
            doc="min_r(t) > max_r(a) + δ",
        ),
        R(
            "in_front_of",
            ("in front of", "on the near side of"),
            True,
            "behind",
            in_front_of,
            _in_front_of_m,
            doc="max_f(t) < min_f(a) − δ_f, r-overlap ≥ 30 % of the narrower",
        ),
        R(
            "behind",
            ("behind", "in back of", "on the far side of"),
            True,
            "in_front_of",
            behind,
            _behind_m,
            doc="min_f(t) > max_f(a) + δ_f, r-overlap ≥ 30 % of the narrower",
        ),
        R(
            "on",
            ("on", "on top of", "resting on"),
            False,
            None,
            _vi(on),
            _vi(_on_m),
            distractor_margin=0.05,
            doc="support parent, else contact ≤ 0.02 m and overlap ≥ 0.3",
        ),
        R(
            "above",
            ("above", "over"),
            False,
            "beneath",
            _vi(above),
            _vi(_above_m),
            distractor_margin=0.05,
            doc="vertical gap > 0.06 m, overlap ≥ 0.2, not on",
        ),
        R(
            "beneath",
            ("beneath", "under", "below", "underneath"),
            False,
            "above",
            _vi(beneath),
            _vi(_beneath_m),
            distractor_margin=0.05,
            doc="overlap ≥ 0.2, not support-linked, strictly below or under the anchor's top by > 0.06 m",
        ),
        R(
            "inside",
            ("inside", "in"),
            False,
            None,
            _vi(inside),
            _vi(_inside_m),
            distractor_margin=0.05,
            doc="support parent and ≥ 90 % of the volume inside",
        ),
        R(
            "next_to",
            ("next to", "beside", "near", "close to"),
            False,
            "next_to",
            _vi(next_to),
            _vi(_next_to_m),
            distractor_margin=0.15,
            doc="box distance ≤ 0.5 m, not on/above/beneath/inside either way",
        ),
        R(
            "far_from",
            ("far from", "far away from"),
            False,
            "far_from",
            _vi(far_from),
            _vi(_far_from_m),
            distractor_margin=0.3,
            doc="footprint gap ≥ 2.0 m",
        ),
        R(
            "higher_than",
            ("higher than", "higher up than"),
            False,
            "lower_than",
            _vi(higher_than),
            _vi(_higher_than_m),
            doc="centre height > anchor's + 0.1 m",
        ),
        R(
            "lower_than",
            ("lower than", "lower down than"),
            False,
            "higher_than",
            _vi(lower_than),
            _vi(_lower_than_m),
            doc="centre height < anchor's − 0.1 m",
        ),
        R(
            "bigger_than",
            ("bigger than", "larger than"),
            False,
            "smaller_than",
            _vi(bigger_than),
            _vi(_bigger_than_m),
            unit="log-ratio",
            distractor_margin=0.2,
            doc="volume ratio ≥ 1.5",
        ),
        R(
            "smaller_than",
            ("smaller than",),
            False,
            "bigger_than",
            _vi(smaller_than),
            _vi(_smaller_than_m),
            unit="log-ratio",
            distractor_margin=0.2,
            doc="inverse volume ratio ≥ 1.5",
        ),
    ]
    return {r.name: r for r in rels}


#: The relation vocabulary, by name.
RELATIONS: dict[str, Relation] = _build()
#: Other names accepted by `holds`, `margin`, `get_relation`.
ALIASES: dict[str, str] = {
    "under": "beneath",
    "below": "beneath",
    "underneath": "beneath",
    "in_front": "in_front_of",
    "beside": "next_to",
    "near": "next_to",
    "larger_than": "bigger_than",
    "in": "inside",
}
#: The names of the view-dependent relations.
VIEW_DEPENDENT: frozenset[str] = frozenset(n for n, r in RELATIONS.items() if r.view_dependent)
#: The names of the view-independent relations.
VIEW_INDEPENDENT: frozenset[str] = frozenset(n for n, r in RELATIONS.items() if not r.view_dependent)


def get_relation(name: str) -> Relation:
    """The relation of a name or alias (RelationError if unknown)."""
    key = ALIASES.get(name, name)
    try:
        return RELATIONS[key]
    except KeyError:
        raise RelationError(f"unknown relation {name!r}; known: {', '.join(RELATIONS)}") from None


def _prepare(name: str, t: Any, a: Any, view: ViewFrame | None) -> tuple[Relation, Box, Box]:
    rel = get_relation(name)
    tb, ab = as_box(t), as_box(a)
    if tb.id == ab.id:
        raise RelationError(f"{rel.name}: target and anchor are the same object (id {tb.id})")
    if rel.view_dependent and not isinstance(view, ViewFrame):
        raise RelationError(f"{rel.name} is view-dependent: pass the querying camera's ViewFrame")
    return rel, tb, ab


def holds(name: str, t: Box | Instance, a: Box | Instance, view: ViewFrame | None = None) -> bool:
    """Does "the t <name> the a" hold (view: the querying camera, for view-dependent relations)?"""
    rel, tb, ab = _prepare(name, t, a, view)
    return bool(rel.test(tb, ab, view))


def margin(name: str, t: Box | Instance, a: Box | Instance, view: ViewFrame | None = None) -> float:
    """The signed margin of `holds(name, t, a, view)`: > 0 holds with that much to spare, < 0 fails
    by that much (metres; a log ratio for bigger/smaller)."""
    rel, tb, ab = _prepare(name, t, a, view)
    return float(rel.margin_fn(tb, ab, view))


def holding(
    t: Box | Instance, a: Box | Instance, view: ViewFrame | None = None, names: Iterable[str] | None = None
) -> list[str]:
    """The names of the relations that hold for (t, a); view-dependent ones only if `view` is given."""
    out = []
    for n in RELATIONS if names is None else names:
        rel = get_relation(n)
        if rel.view_dependent and view is None:
            continue
        if holds(rel.name, t, a, view):
            out.append(rel.name)
    return out


def unique_referent(
    name: str,
    target_candidates: Sequence[Any],
    anchor: Box | Instance,
    view: ViewFrame | None = None,
    margin_m: float | None = None,
    *,
    min_target_margin: float = 0.0,
) -> Any:
    """The one candidate for which the relation holds while every other fails by ≥ `margin_m`;
    None if no candidate or several hold, or a distractor is borderline.

    `target_candidates` are the instances of the target class (the anchor itself is skipped if
    listed); the very object from the list is returned. `margin_m` is in the relation's unit and
    defaults to `Relation.distractor_margin`: metres for metric relations; for the ratio ones
    (bigger/smaller) a *relative* margin ρ, i.e. a distractor's ratio must stay below
    SIZE_RATIO_MIN / (1 + ρ) (a log-ratio margin of ln(1 + ρ)). `min_target_margin` (same unit)
    also rejects a referent that holds only barely.
    """
    rel = get_relation(name)
    if rel.view_dependent and not isinstance(view, ViewFrame):
        raise RelationError(f"{rel.name} is view-dependent: pass the querying camera's ViewFrame")
    need = rel.distractor_margin if margin_m is None else float(margin_m)
    if not math.isfinite(need) or need < 0:
        raise RelationError(f"margin_m must be a finite number ≥ 0, got {margin_m!r}")
    floor = float(min_target_margin)
    if not math.isfinite(floor) or floor < 0:
        raise RelationError(f"min_target_margin must be a finite number ≥ 0, got {min_target_margin!r}")
    if rel.unit == "log-ratio":
        need, floor = math.log1p(need), math.log1p(floor)
    ab = as_box(anchor)
    winner = None
    for c in target_candidates:
        cb = as_box(c)
        if cb.id == ab.id:
            continue
        m = float(rel.margin_fn(cb, ab, view))
        if rel.test(cb, ab, view):
            if winner is not None or m < floor:
                return None
            winner = c
        elif m > -need:
            return None
    return winner


# --------------------------------------------------------------------------- unary relations
# "the leftmost chair", "the second box from the right", "the mug closest to me", "the chair to
# my left", "the biggest box": one object picked among the same-class objects in the querying
# view, with no landmark (docs/GENERATION.md, "Query language").

#: Ranked relations: consecutive values must differ by at least this (in `UnaryRelation.unit`).
RANK_LATERAL_MARGIN_M = 0.3
RANK_DISTANCE_MARGIN_M = 0.4
RANK_SIZE_RATIO = 1.5
#: left/right of me: the box clears the camera's optical-axis line by this (metres); a distractor
#: must reach at least EGO_SIDE_MARGIN_M past the line on the other side.
EGO_SIDE_MARGIN_M = 0.05


def _centre_r(b: Box, view: ViewFrame) -> float:
    return float(np.asarray(b.center[:2]) @ view.right)


def _distance_to_viewer(b: Box, view: ViewFrame) -> float:
    if view.position is None:
        raise RelationError("a relation to the viewer needs the camera position (ViewFrame.from_pose)")
    return float(np.linalg.norm(np.asarray(b.center[:2]) - view.position[:2]))


def _viewer_r(view: ViewFrame) -> float:
    if view.position is None:
        raise RelationError("a relation to the viewer needs the camera position (ViewFrame.from_pose)")
    return float(view.position[:2] @ view.right)


def _left_of_me_m(b: Box, view: ViewFrame) -> float:
    return (_viewer_r(view) - EGO_SIDE_MARGIN_M) - view.r_interval(b)[1]


def _right_of_me_m(b: Box, view: ViewFrame) -> float:
    return view.r_interval(b)[0] - (_viewer_r(view) + EGO_SIDE_MARGIN_M)


@dataclass(frozen=True)
class UnaryRelation:
    """A relation of one object among its same-class peers in the querying view.

    `kind` "superlative" (the extreme of `value`: min if `order` is "min"), "ordinal" (the n-th
    by `value` in `order`, n ≥ 2) or "egocentric" (a predicate towards the viewer: `value` is its
    margin, > 0 holds). `margin` is the least gap between the ranked values that make the
    answer (ranked kinds) or by which every distractor must fail (egocentric), in `unit`.
    """

    name: str
    kind: str
    view_dependent: bool
    value: Callable[[Box, ViewFrame], float]
    order: str = "min"
    margin: float = 0.0
    unit: str = "m"
    doc: str = ""

    @property
    def relation_type(self) -> str:
        return "view-dependent" if self.view_dependent else "view-independent"


def _log_volume(b: Box, view: ViewFrame | None = None) -> float:
    return math.log(b.volume)


def _build_unary() -> dict[str, UnaryRelation]:
    U = UnaryRelation
    lat, dist, size = RANK_LATERAL_MARGIN_M, RANK_DISTANCE_MARGIN_M, math.log(RANK_SIZE_RATIO)
    rels = [
        U("leftmost", "superlative", True, _centre_r, "min", lat, doc="least centre coordinate along r"),
        U("rightmost", "superlative", True, _centre_r, "max", lat, doc="greatest centre coordinate along r"),
        U("nth_from_left", "ordinal", True, _centre_r, "min", lat, doc="n-th centre along r, from the left"),
        U("nth_from_right", "ordinal", True, _centre_r, "max", lat, doc="n-th centre along r, from the right"),
        U(
            "closest_to_me",
            "superlative",
            True,
            _distance_to_viewer,
            "min",
            dist,
            doc="least ground distance camera–centre",
        ),
        U("farthest_from_me", "superlative", True, _distance_to_viewer, "max", dist, doc="greatest ground distance"),
        U(
            "left_of_me",
            "egocentric",
            True,
            _left_of_me_m,
            "max",
            0.1,
            doc="box left of the optical-axis line by 0.05 m",
        ),
        U(
            "right_of_me",
            "egocentric",
            True,
            _right_of_me_m,
            "max",
            0.1,
            doc="box right of the optical-axis line by 0.05 m",
        ),
        U("biggest", "superlative", False, _log_volume, "max", size, "log-ratio", doc="greatest box volume"),
        U("smallest", "superlative", False, _log_volume, "min", size, "log-ratio", doc="least box volume"),
    ]
    return {r.name: r for r in rels}


#: The unary relations, by name.
UNARY_RELATIONS: dict[str, UnaryRelation] = _build_unary()


def unique_unary(
    name: str, candidates: Sequence[Any], view: ViewFrame, ordinal: int | None = None, margin_m: float | None = None
) -> Any:
    """The one candidate that "the <name> one" (the `ordinal`-th for ordinal relations) picks out
    of `candidates` (every same-class object in the view) with margins, or None.

    Ranked kinds: sort by `value` (ascending for order "min"); the candidate at rank k (0 for
    superlatives, `ordinal` − 1 for ordinals) is the answer when its value differs from both
    neighbours' by ≥ the margin (a log ratio for sizes), so no other reading of the ranking is
    near. Egocentric kind: exactly one candidate with value > 0, every other ≤ −margin (as
    `unique_referent` asks of pairwise relations) with its centre on the other side of the
    optical-axis line by ≥ the margin. At least two candidates are needed, and an
    ordinal n needs n of them.
    """
    rel = UNARY_RELATIONS.get(name)
    if rel is None:
        raise RelationError(f"unknown unary relation {name!r}; known: {', '.join(UNARY_RELATIONS)}")
    if not isinstance(view, ViewFrame):
        raise RelationError(f"{name}: pass the querying camera's ViewFrame")
    need = rel.margin if margin_m is None else float(margin_m)
    boxes = [as_box(c) for c in candidates]
    if len(boxes) < 2:
        return None
    vals = [float(rel.value(b, view)) for b in boxes]
    if rel.kind == "egocentric":
        holding_k = [k for k, v in enumerate(vals) if v > 0]
        if len(holding_k) != 1:
            return None
        # every other object fails by the margin and has its centre across the axis by as much
        # (so one standing on the axis, in front of the viewer, makes it ambiguous)
        sign = 1.0 if name == "left_of_me" else -1.0
        for k, b in enumerate(boxes):
            across = sign * (_centre_r(b, view) - _viewer_r(view))
            if k != holding_k[0] and (vals[k] > -need or across < need):
                return None
        return candidates[holding_k[0]]
    if rel.kind == "ordinal":
        if ordinal is None or ordinal < 2:
            raise RelationError(f"{name} needs an ordinal ≥ 2 (use the superlative for the first)")
        k = ordinal - 1
    else:
        k = 0
    if k >= len(boxes):
        return None
    order = sorted(range(len(boxes)), key=lambda i: vals[i], reverse=rel.order == "max")
    v = vals[order[k]]
    for j in (k - 1, k + 1):
        if 0 <= j < len(order) and abs(vals[order[j]] - v) < need:
            return None
    return candidates[order[k]]


def unique_negated_referent(
    name: str, target_candidates: Sequence[Any], anchor: Box | Instance, view: ViewFrame | None = None, margin_m=None
) -> Any:
    """The one candidate of which "the t *not* <name> the a" is true: it fails the relation,
    while every other candidate holds it by at least the margin (the mirror of
    `unique_referent`'s rule); None otherwise. Needs at least one other candidate."""
    rel = get_relation(name)
    if rel.view_dependent and not isinstance(view, ViewFrame):
        raise RelationError(f"{rel.name} is view-dependent: pass the querying camera's ViewFrame")
    need = rel.distractor_margin if margin_m is None else float(margin_m)
    if rel.unit == "log-ratio":
        need = math.log1p(need)
    ab = as_box(anchor)
    winner, others = None, 0
    for c in target_candidates:
        cb = as_box(c)
        if cb.id == ab.id:
            continue
        if not rel.test(cb, ab, view):
            if winner is not None:
                return None
            winner = c
        elif float(rel.margin_fn(cb, ab, view)) < need:
            return None
        else:
            others += 1
    return winner if others else None


__all__ = [
    "ABOVE_OVERLAP_MIN",
    "ALIASES",
    "Box",
    "FAR_FROM_M",
    "FRONT_OVERLAP_MIN",
    "HEIGHT_MARGIN_M",
    "INSIDE_MIN",
    "CONTAINER_CATEGORIES",
    "MIN_FORWARD_HORIZONTAL",
    "NEXT_TO_M",
    "ON_CONTACT_M",
    "ON_OVERLAP_MIN",
    "PARENT_DECISION_MARGIN_M",
    "RELATIONS",
    "Relation",
    "RelationError",
    "SEP_MARGIN_FRAC",
    "SEP_MARGIN_MIN_M",
    "SIZE_RATIO_MIN",
    "VERTICAL_GAP_M",
    "UNARY_RELATIONS",
    "UnaryRelation",
    "VIEW_DEPENDENT",
    "VIEW_INDEPENDENT",
    "ViewFrame",
    "above",
    "as_box",
    "behind",
    "beneath",
    "bigger_than",
    "box_gap",
    "clip_convex",
    "convex_gap",
    "convex_overlap_area",
    "depth_margin",
    "far_from",
    "footprint_gap",
    "footprint_overlap",
    "get_relation",
    "higher_than",
    "holding",
    "holds",
    "in_front_of",
    "inside",
    "lateral_margin",
    "left_of",
    "lower_than",
    "margin",
    "next_to",
    "on",
    "polygon_area",
    "right_of",
    "shared_volume",
    "smaller_than",
    "under",
    "unique_negated_referent",
    "unique_referent",
    "unique_unary",
    "vertical_gap",
]
