"""coquad.relations: predicates, margins, the camera's ground frame and unique referents.

Hand-made boxes only (no rendering). World: z up, metres.
"""

import math

import numpy as np
import pytest

from coquad import relations as rel
from coquad.dataset import Instance
from coquad.errors import CoquadError
from coquad.relations import (
    RELATIONS,
    VIEW_DEPENDENT,
    Box,
    RelationError,
    ViewFrame,
    box_gap,
    convex_gap,
    convex_overlap_area,
    footprint_overlap,
    holding,
    holds,
    margin,
    unique_referent,
)

_IDS = iter(range(1000, 10**6))


def box(x, y, z0, sx, sy, sz, yaw=0.0, parent=None, cat="thing", id=None):
    """A box standing with its bottom at z0, centred at (x, y)."""
    return Box(
        next(_IDS) if id is None else id, cat, np.array([x, y, z0 + sz / 2]), np.array([sx, sy, sz]), yaw, parent
    )


def cam_pose(forward, pitch_down_deg=0.0, pos=(0.0, 0.0, 0.5)):
    """OpenCV camera-to-world pose looking along a ground direction, pitched down, no roll."""
    f = np.array([forward[0], forward[1], 0.0], dtype=float)
    f /= np.linalg.norm(f)
    p = math.radians(pitch_down_deg)
    z_c = math.cos(p) * f + math.sin(p) * np.array([0, 0, -1.0])
    x_c = np.cross(f, [0, 0, 1.0])  # right on the ground
    x_c /= np.linalg.norm(x_c)
    y_c = np.cross(z_c, x_c)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x_c, y_c, z_c])
    T[:3, 3] = pos
    return T


def turn_180(T):
    Rz = np.diag([-1.0, -1.0, 1.0])
    out = T.copy()
    out[:3, :3] = Rz @ T[:3, :3]
    return out


# viewer at the origin looking along +y: right = +x
VIEW_Y = ViewFrame.from_pose(cam_pose((0, 1), 20.0))


# --------------------------------------------------------------------------- registry


def test_registry_has_documented_relations():
    assert len(RELATIONS) >= 12
    for name in (
        "left_of",
        "right_of",
        "in_front_of",
        "behind",
        "on",
        "above",
        "beneath",
        "next_to",
        "far_from",
        "higher_than",
        "lower_than",
        "bigger_than",
        "smaller_than",
        "inside",
    ):
        r = RELATIONS[name]
        assert r.name == name and r.phrases and all(isinstance(p, str) and p for p in r.phrases)
        assert r.unit in ("m", "log-ratio") and r.distractor_margin >= 0
        assert r.relation_type in ("view-dependent", "view-independent")
    assert {"left_of", "right_of", "in_front_of", "behind"} == VIEW_DEPENDENT
    expected_inv = {
        "left_of": "right_of",
        "in_front_of": "behind",
        "above": "beneath",
        "on": None,
        "higher_than": "lower_than",
        "bigger_than": "smaller_than",
        "next_to": "next_to",
        "far_from": "far_from",
    }
    for n, inv in expected_inv.items():
        assert RELATIONS[n].inverse == inv
        if inv is not None:
            assert RELATIONS[inv].inverse == n
    for r in RELATIONS.values():
        if r.inverse is not None:
            assert r.inverse in RELATIONS
            assert RELATIONS[r.inverse].view_dependent == r.view_dependent


def test_errors():
    assert issubclass(RelationError, CoquadError)
    a, b = box(0, 0, 0, 1, 1, 1), box(3, 0, 0, 1, 1, 1)
    with pytest.raises(RelationError, match="unknown relation"):
        holds("westward_of", a, b)
    with pytest.raises(RelationError, match="view-dependent"):
        holds("left_of", a, b)
    with pytest.raises(RelationError, match="view-dependent"):
        unique_referent("left_of", [a], b)
    with pytest.raises(RelationError, match="same object"):
        holds("next_to", a, a)
    with pytest.raises(RelationError, match="size"):
        Box(1, "x", np.zeros(3), np.array([1.0, 0.0, 1.0]), 0.0)
    with pytest.raises(RelationError, match="center"):
        Box(1, "x", np.zeros(2), np.ones(3), 0.0)
    with pytest.raises(RelationError):
        unique_referent("next_to", [a], b, margin_m=-1)


def test_aliases():
    table = box(0, 0, 0, 1.2, 0.8, 0.75, cat="table")
    cup = box(0.1, 0, 0, 0.1, 0.1, 0.1, cat="cup")
    assert holds("under", cup, table) and holds("below", cup, table) and holds("beneath", cup, table)
    assert rel.under is rel.beneath


# --------------------------------------------------------------------------- boxes and polygons


def test_box_from_instance_and_helpers():
    inst = Instance(
        id=7, category="cup", center=(1.0, 2.0, 0.8), size=(0.2, 0.1, 0.1), yaw=math.pi / 2, support_parent=3
    )
    b = Box.from_instance(inst)
    assert (b.id, b.category, b.parent) == (7, "cup", 3)
    assert b.z_interval() == pytest.approx((0.75, 0.85))
    fp = b.footprint
    assert fp.shape == (4, 2) and rel.polygon_area(fp) == pytest.approx(0.02)  # counter-clockwise
    assert fp[:, 0].min() == pytest.approx(0.95) and fp[:, 1].max() == pytest.approx(2.1)  # turned 90°
    c = b.corners()
    assert c.shape == (8, 3) and set(np.round(c[:, 2], 6)) == {0.75, 0.85}
    assert b.interval([0, 1]) == pytest.approx((1.9, 2.1))
    assert b.interval([0, 5]) == pytest.approx((1.9, 2.1))  # normalised
    # holds() takes Instances too
    table = Instance(id=3, category="table", center=(1.0, 2.0, 0.375), size=(1.0, 1.0, 0.75))
    assert holds("on", inst, table) and not holds("on", table, inst)


def test_overlap_of_rotated_squares_is_analytic():
    sq = box(0, 0, 0, 1, 1, 1)
    diamond = box(0, 0, 0, 1, 1, 1, yaw=math.pi / 4)
    # concentric unit squares at 45°: a regular octagon of apothem 1/2, area 2(√2 − 1)
    assert footprint_overlap(sq, diamond) == pytest.approx(2 * (math.sqrt(2) - 1), abs=1e-12)
    # a diamond's vertex poking into a square's side by p: a triangle of area p²
    big = box(0, 0, 0, 2, 2, 1)
    h = math.sqrt(2) / 2  # half-diagonal of a unit square
    for p in (0.05, 0.2, 0.4):
        d = box(1 + h - p, 0.0, 0, 1, 1, 1, yaw=math.pi / 4)
        assert footprint_overlap(big, d) == pytest.approx(p * p, abs=1e-12)
        assert footprint_overlap(d, big) == pytest.approx(p * p, abs=1e-12)
    # containment and disjointness
    assert footprint_overlap(big, diamond) == pytest.approx(1.0)
    assert footprint_overlap(sq, box(5, 5, 0, 1, 1, 1, yaw=0.3)) == 0.0
    # general angle θ: each corner of the turned square pokes out of the fixed one as a right
    # triangle with hypotenuse x on the fixed side and legs x cos θ, x sin θ; by symmetry a side of
    # the turned square is x cos θ + x + x sin θ = 1, and the overlap is 1 − 4 such triangles
    t = 0.3
    q = box(0, 0, 0, 1, 1, 1, yaw=t)
    s, c = math.sin(t), math.cos(t)
    x = 1 / (c + s + 1)
    assert footprint_overlap(sq, q) == pytest.approx(1 - 4 * 0.5 * (x * c) * (x * s), abs=1e-12)


def test_gaps():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert convex_gap(sq, sq + [3, 0]) == pytest.approx(2.0)
    # a diamond whose vertex is 0.5 to the right of the square
    h = math.sqrt(2) / 2
    dia = np.array([[0, -h], [h, 0], [0, h], [-h, 0]]) + [1.5 + h, 0.5]
    assert convex_gap(sq, dia) == pytest.approx(0.5)
    # two thin bars crossing like a plus sign: no vertex of either inside the other
    bar1 = np.array([[-2, -0.1], [2, -0.1], [2, 0.1], [-2, 0.1]])
    bar2 = bar1[:, ::-1].copy()
    assert convex_gap(bar1, bar2) == 0.0
    assert convex_overlap_area(bar1, bar2) == pytest.approx(0.04)
    # 3-D: √(horizontal² + vertical²)
    a = box(0, 0, 0, 1, 1, 1)
    b = box(1.3, 0, 1.4, 1, 1, 1)
    assert box_gap(a, b) == pytest.approx(0.5)


# --------------------------------------------------------------------------- the view frame


def test_view_frame_from_opencv_pose():
    # camera looking along +x, image-down = −z: camera x = −y world
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]])
    v = ViewFrame.from_pose(T)
    assert np.allclose(v.forward, [1, 0]) and np.allclose(v.right, [0, -1])
    # pitched down 40° and placed elsewhere: same ground frame
    v2 = ViewFrame.from_pose(cam_pose((1, 0), 40.0, pos=(3, 4, 1.2)))
    assert np.allclose(v2.forward, [1, 0]) and np.allclose(v2.right, [0, -1])
    assert np.allclose(v2.position, [3, 4, 1.2])
    # a yawed camera: r ⟂ f and r = f × z
    v3 = ViewFrame.from_pose(cam_pose((math.cos(1.0), math.sin(1.0)), 25.0))
    assert np.allclose(v3.forward, [math.cos(1.0), math.sin(1.0)])
    assert abs(v3.forward @ v3.right) < 1e-12 and np.allclose(v3.right, [math.sin(1.0), -math.cos(1.0)])
    assert np.allclose(ViewFrame.from_yaw(1.0).right, v3.right)


def test_camera_looking_straight_down_raises():
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]])  # z_c = −z world
    with pytest.raises(RelationError, match="straight down"):
        ViewFrame.from_pose(T)
    with pytest.raises(RelationError, match="straight down"):
        ViewFrame.from_pose(cam_pose((1, 0), 89.5))
    ViewFrame.from_pose(cam_pose((1, 0), 85.0))  # steep but fine
    with pytest.raises(RelationError):
        ViewFrame.from_pose(np.eye(3))
    bad = np.eye(4)
    bad[:3, :3] *= 2
    with pytest.raises(RelationError, match="rotation"):
        ViewFrame.from_pose(bad)


# --------------------------------------------------------------------------- view-dependent


def test_left_right():
    table = box(0, 3, 0, 1.0, 0.6, 0.75, cat="table")
    chair_l = box(-1.0, 3, 0, 0.5, 0.5, 0.9, cat="chair")
    chair_r = box(1.2, 3.2, 0, 0.5, 0.5, 0.9, cat="chair")
    assert holds("left_of", chair_l, table, VIEW_Y) and not holds("right_of", chair_l, table, VIEW_Y)
    assert holds("right_of", chair_r, table, VIEW_Y) and not holds("left_of", chair_r, table, VIEW_Y)
    # δ = max(0.05, 0.1 × mean r-width 0.75) = 0.075; the left chair's right edge is at −0.75
    assert rel.lateral_margin(chair_l, table, VIEW_Y) == pytest.approx(0.075)
    assert margin("left_of", chair_l, table, VIEW_Y) == pytest.approx((-0.5 - 0.075) - (-0.75))
    # within δ of the table's edge: neither
    near = box(-0.78, 3, 0, 0.5, 0.5, 0.9)
    assert not holds("left_of", near, table, VIEW_Y) and margin("left_of", near, table, VIEW_Y) < 0
    # overlapping laterally: neither left nor right
    mid = box(0.1, 3.8, 0, 0.5, 0.5, 0.9)
    assert not holds("left_of", mid, table, VIEW_Y) and not holds("right_of", mid, table, VIEW_Y)


def test_front_behind():
    table = box(0, 3, 0, 1.0, 0.6, 0.75, cat="table")
    front = box(0.2, 2.0, 0, 0.5, 0.5, 0.9)
    back = box(-0.2, 4.2, 0, 0.5, 0.5, 0.9)
    assert holds("in_front_of", front, table, VIEW_Y) and not holds("behind", front, table, VIEW_Y)
    assert holds("behind", back, table, VIEW_Y) and not holds("in_front_of", back, table, VIEW_Y)
    # closer to the viewer but off to the side (r-intervals do not overlap): not "in front of"
    aside = box(2.0, 2.0, 0, 0.5, 0.5, 0.9)
    assert not holds("in_front_of", aside, table, VIEW_Y)
    # r-overlap 0.1 of a 0.5-wide chair (< 30 %): no; 0.2 (40 %): yes
    assert not holds("in_front_of", box(0.7, 2.0, 0, 0.5, 0.5, 0.9), table, VIEW_Y)
    assert holds("in_front_of", box(0.6, 2.0, 0, 0.5, 0.5, 0.9), table, VIEW_Y)


def test_view_dependent_flip_when_the_camera_turns_round():
    T = cam_pose((0, 1), 20.0, pos=(0, 0, 0.5))
    v, w = ViewFrame.from_pose(T), ViewFrame.from_pose(turn_180(T))
    assert np.allclose(w.forward, -v.forward) and np.allclose(w.right, -v.right)
    table = box(0, 3, 0, 1.0, 0.6, 0.75)
    others = [
        box(-1.0, 3, 0, 0.5, 0.5, 0.9),
        box(1.2, 3.2, 0, 0.5, 0.5, 0.9),
        box(0.2, 2.0, 0, 0.5, 0.5, 0.9),
        box(-0.2, 4.2, 0, 0.5, 0.5, 0.9, yaw=0.7),
    ]
    flips = {"left_of": "right_of", "right_of": "left_of", "in_front_of": "behind", "behind": "in_front_of"}
    seen = set()
    for o in others:
        for n, m in flips.items():
            assert holds(n, o, table, v) == holds(m, o, table, w)
            assert margin(n, o, table, v) == pytest.approx(margin(m, o, table, w))
            if holds(n, o, table, v):
                seen.add(n)
    assert seen == set(flips)
    # view-independent relations do not move with the camera
    t2 = box(0, 3, 0, 1.2, 0.8, 0.75, id=50)
    cup = box(0.1, 3, 0.75, 0.1, 0.1, 0.1, parent=50)
    pic = box(0.0, 3.2, 1.2, 0.5, 0.05, 0.4)
    rug = box(0, 3, 0, 0.8, 0.5, 0.01)
    stool = box(1.1, 3.0, 0, 0.3, 0.3, 0.45)
    for t, a in [(cup, t2), (pic, t2), (rug, t2), (stool, t2), (t2, stool), (cup, pic)]:
        for n in RELATIONS:
            if n in VIEW_DEPENDENT:
                continue
            assert holds(n, t, a, v) == holds(n, t, a, w) == holds(n, t, a)
            assert margin(n, t, a, v) == margin(n, t, a, w)
    assert holding(cup, t2, v) == holding(cup, t2, w) and "on" in holding(cup, t2)


def test_yawed_box_intervals():
    # a 2 m × 0.2 m bench in front of the viewer; a stool at x = −0.8
    stool = box(-0.8, 3, 0, 0.2, 0.2, 0.45)
    bench0 = box(0, 3, 0, 2.0, 0.2, 0.45)
    bench90 = box(0, 3, 0, 2.0, 0.2, 0.45, yaw=math.pi / 2)
    assert not holds("left_of", stool, bench0, VIEW_Y)  # the bench spans x ∈ [−1, 1]
    assert holds("left_of", stool, bench90, VIEW_Y)  # turned: x ∈ [−0.1, 0.1]
    bench45 = box(0, 3, 0, 2.0, 0.2, 0.45, yaw=math.pi / 4)
    half = (2.0 * math.cos(math.pi / 4) + 0.2 * math.sin(math.pi / 4)) / 2
    assert VIEW_Y.r_interval(bench45) == pytest.approx((-half, half))
    assert margin("left_of", stool, bench45, VIEW_Y) == pytest.approx(
        (-half - rel.lateral_margin(stool, bench45, VIEW_Y)) - (-0.7)
    )


# --------------------------------------------------------------------------- view-independent


def test_on():
    table = box(0, 0, 0, 1.2, 0.8, 0.75, cat="table", id=1)
    cup = box(0.3, 0.1, 0.75, 0.1, 0.1, 0.12, parent=1)
    assert holds("on", cup, table) and margin("on", cup, table) == rel.PARENT_DECISION_MARGIN_M
    # a cup with a different parent is not on the table even if it touches it
    assert not holds("on", box(0.3, 0.1, 0.75, 0.1, 0.1, 0.12, parent=99), table)
    # a shelf level inside the shelf's box: the parent decides
    shelf = box(3, 0, 0, 0.8, 0.35, 1.8, cat="shelf", id=2)
    book = box(3, 0, 0.4, 0.2, 0.15, 0.25, parent=2)
    assert holds("on", book, shelf) and holds("inside", book, shelf)
    # unknown parent: geometry (contact within 2 cm, ≥ 30 % of the footprint)
    free = box(0.3, 0.1, 0.76, 0.1, 0.1, 0.12)
    assert holds("on", free, table)
    assert margin("on", free, table) == pytest.approx(min(0.01, 0.7 * 0.1))
    assert not holds("on", box(0.3, 0.1, 0.80, 0.1, 0.1, 0.12), table)  # floating 5 cm up
    assert not holds("on", box(0.64, 0.1, 0.75, 0.1, 0.1, 0.12), table)  # 1 cm² of 100 over the edge
    assert holds("on", box(0.6, 0.1, 0.75, 0.1, 0.1, 0.12), table)  # half over the edge
    # a chair standing on a rug (no parent)
    rug = box(0, 0, 0, 2, 1.5, 0.01, cat="rug")
    chair = box(0.5, 0.5, 0, 0.5, 0.5, 0.9, cat="chair")
    assert holds("on", chair, rug) and not holds("on", rug, chair)


def test_above():
    table = box(0, 0, 0, 1.2, 0.6, 0.75, cat="table", id=1)
    lamp = box(0.2, 0, 1.6, 0.4, 0.4, 0.3, cat="lamp")  # hanging over it
    assert holds("above", lamp, table) and not holds("above", table, lamp)
    cup = box(0.2, 0, 0.75, 0.1, 0.1, 0.1, parent=1)
    assert not holds("above", cup, table)  # on, not above
    assert holds("on", cup, table)
    # a picture on the wall, 0.2 m over a sideboard whose footprint it overlaps
    board = box(0, 0, 0, 1.5, 0.45, 0.8)
    pic = box(0.3, 0.2, 1.0, 0.6, 0.04, 0.5)
    assert holds("above", pic, board)
    # too little footprint overlap (0.05 × 0.4 of a 0.4 × 0.4 lamp: 12.5 % < 20 %)
    assert not holds("above", box(0.75, 0, 1.6, 0.4, 0.4, 0.3), table)
    # gap only 5 cm
    assert not holds("above", box(0.2, 0, 0.80, 0.4, 0.4, 0.3), table)


def test_beneath():
    table = box(0, 0, 0, 1.2, 0.8, 0.75, cat="table", id=1)
    cup_floor = box(0.2, 0.1, 0, 0.1, 0.1, 0.12)
    assert holds("beneath", cup_floor, table)  # under the top (the box spans floor to top)
    assert not holds("beneath", table, cup_floor)
    rug = box(0, 0, 0, 1.0, 0.7, 0.01)
    sofa = box(0, 0.3, 0, 2.0, 0.9, 0.8)
    assert holds("beneath", rug, sofa)
    # the table is not "beneath" the cup that stands on it, nor the book on a shelf's lower level
    cup_on = box(0.2, 0.1, 0.75, 0.1, 0.1, 0.12, parent=1)
    assert not holds("beneath", table, cup_on)
    shelf = box(3, 0, 0, 0.8, 0.35, 1.8, id=2)
    book_low = box(3, 0, 0.3, 0.2, 0.15, 0.25, parent=2)
    assert not holds("beneath", book_low, shelf)
    # strictly below a hanging lamp; above ⇒ beneath with the roles swapped
    lamp = box(0.2, 0, 1.6, 0.4, 0.4, 0.3)
    assert holds("above", lamp, table) and holds("beneath", table, lamp)
    # no footprint overlap: not beneath
    assert not holds("beneath", box(2, 2, 0, 0.1, 0.1, 0.12), table)
    # a stool as tall as the table's top is not under it
    assert not holds("beneath", box(0.2, 0.1, 0, 0.3, 0.3, 0.72), table)


def test_inside():
    shelf = box(3, 0, 0, 0.8, 0.35, 1.8, id=2, cat="shelf")
    book = box(3, 0, 0.4, 0.2, 0.15, 0.25, parent=2)
    assert holds("inside", book, shelf)
    on_top = box(3, 0, 1.8, 0.2, 0.15, 0.25, parent=2)
    assert holds("on", on_top, shelf) and not holds("inside", on_top, shelf)
    cup_under_table = box(0.2, 0.1, 0, 0.1, 0.1, 0.12)
    table = box(0, 0, 0, 1.2, 0.8, 0.75)
    assert not holds("inside", cup_under_table, table)  # no parent: never inside
    # a pillow on a sofa's seat lies inside the sofa's box, but a sofa is no container
    sofa = box(0, 3, 0, 2.0, 0.9, 0.85, id=3, cat="sofa")
    pillow = box(0.5, 3.1, 0.45, 0.4, 0.15, 0.35, parent=3)
    assert holds("on", pillow, sofa) and not holds("inside", pillow, sofa)


def test_next_to_and_far_from():
    table = box(0, 0, 0, 1.2, 0.8, 0.75, id=1)
    chair = box(0.0, 0.75, 0, 0.5, 0.5, 0.9)  # 0.1 m from the table's edge
    assert holds("next_to", chair, table) and holds("next_to", table, chair)
    # 0.5 − 0.1 = 0.4 to spare on distance, but only 0.2 before "the table beneath the chair" (its top
    # is lower) would start to hold: 20 % of the chair's 0.5 m width of overlap plus the 0.1 m gap
    assert margin("next_to", chair, table) == pytest.approx(0.2)
    assert not holds("next_to", box(0, 1.6, 0, 0.5, 0.5, 0.9), table)  # 0.95 m away
    cup = box(0.2, 0.1, 0.75, 0.1, 0.1, 0.1, parent=1)
    assert not holds("next_to", cup, table) and not holds("next_to", table, cup)
    # beside it horizontally but 1 m up the wall: not next to
    stool = box(0, 0, 0, 0.4, 0.4, 0.45)
    pic = box(0.5, 0.0, 1.5, 0.4, 0.04, 0.4)
    assert not holds("next_to", pic, stool)
    assert holds("far_from", box(4, 0, 0, 0.5, 0.5, 0.9), table)
    assert margin("far_from", box(4, 0, 0, 0.5, 0.5, 0.9), table) == pytest.approx(4 - 0.25 - 0.6 - 2.0)
    assert not holds("far_from", chair, table)


def test_higher_lower_bigger_smaller():
    clock = box(0, 0, 1.8, 0.3, 0.05, 0.3)
    pic = box(1, 0, 1.2, 0.5, 0.04, 0.4)
    assert holds("higher_than", clock, pic) and holds("lower_than", pic, clock)
    assert not holds("higher_than", pic, clock) and not holds("lower_than", clock, pic)
    assert not holds("higher_than", clock, box(2, 0, 1.75, 0.3, 0.05, 0.3))  # 5 cm: within the margin
    big = box(0, 0, 0, 1, 1, 1)
    small = box(3, 0, 0, 1, 1, 0.5)
    assert holds("bigger_than", big, small) and holds("smaller_than", small, big)
    assert margin("bigger_than", big, small) == pytest.approx(math.log(2 / 1.5))
    assert not holds("bigger_than", big, box(3, 0, 0, 1, 1, 0.8))  # ratio 1.25
    assert not holds("smaller_than", big, small)


# --------------------------------------------------------------------------- margins vs holds


def _random_box(rng, i, parent_ids):
    sx, sy, sz = rng.uniform(0.05, 2.0, 3)
    z0 = rng.choice([0.0, rng.uniform(0, 2.0)])
    r = rng.random()
    parent = None if r < 0.6 else int(rng.choice(parent_ids))
    return Box(
        i,
        "c",
        np.array([*rng.uniform(-3, 3, 2), z0 + sz / 2]),
        np.array([sx, sy, sz]),
        float(rng.uniform(-math.pi, math.pi)),
        parent,
    )


def test_margin_sign_agrees_with_holds_on_random_boxes():
    rng = np.random.default_rng(0)
    counts = {n: [0, 0] for n in RELATIONS}
    for k in range(400):
        ids = [2 * k + 10_000, 2 * k + 10_001]
        t = _random_box(rng, ids[0], ids + [5])
        a = _random_box(rng, ids[1], ids + [5])
        if t.parent == t.id:
            t = Box(t.id, t.category, t.center, t.size, t.yaw, None)
        if a.parent == a.id:
            a = Box(a.id, a.category, a.center, a.size, a.yaw, None)
        if k % 3 == 0:  # sometimes stack t on a to exercise on / above / inside
            t = Box(
                t.id,
                "c",
                np.array([*(a.center[:2] + rng.normal(0, 0.2, 2)), a.zmax + rng.uniform(-0.05, 0.2) + t.size[2] / 2]),
                t.size * 0.3,
                t.yaw,
                None if rng.random() < 0.5 else a.id,
            )
        elif k % 3 == 1 and rng.random() < 0.5:  # t in a's box, supported by a (a shelf level)
            s = a.size * rng.uniform(0.1, 0.5)
            t = Box(
                t.id,
                "c",
                a.center + np.array([*rng.normal(0, 0.1, 2), 0.0]),
                s,
                a.yaw + float(rng.uniform(-0.3, 0.3)),
                a.id,
            )
            a = Box(a.id, "shelf", a.center, a.size, a.yaw, a.parent)
        view = ViewFrame.from_yaw(float(rng.uniform(-math.pi, math.pi)))
        for n in RELATIONS:
            h, m = holds(n, t, a, view), margin(n, t, a, view)
            assert math.isfinite(m)
            if abs(m) > 1e-9:
                assert h == (m > 0), (n, t, a, m)
            counts[n][h] += 1
        # exact inverses
        for n, inv in [
            ("left_of", "right_of"),
            ("in_front_of", "behind"),
            ("higher_than", "lower_than"),
            ("bigger_than", "smaller_than"),
            ("next_to", "next_to"),
            ("far_from", "far_from"),
        ]:
            assert holds(n, t, a, view) == holds(inv, a, t, view), n
        if t.parent is None and a.parent is None and holds("above", t, a):
            assert holds("beneath", a, t)
    for n, (no, yes) in counts.items():  # every relation seen both true and false
        assert yes > 0 and no > 0, (n, counts[n])


# --------------------------------------------------------------------------- unique referents


def test_unique_referent_rejects_borderline_distractors():
    table = box(0, 3, 0, 1.0, 0.6, 0.75, cat="table")
    target = box(-1.2, 3, 0, 0.5, 0.5, 0.9, cat="chair")
    far_right = box(1.5, 3, 0, 0.5, 0.5, 0.9, cat="chair")
    assert unique_referent("left_of", [target, far_right], table, VIEW_Y) is target
    # a distractor just short of the threshold (fails by 0.02 m < the default 0.1 m)
    d = rel.lateral_margin(target, table, VIEW_Y)  # the same δ for equal-sized chairs
    border = box(-0.5 - d + 0.02 - 0.25, 3.5, 0, 0.5, 0.5, 0.9, cat="chair")
    assert not holds("left_of", border, table, VIEW_Y)
    assert margin("left_of", border, table, VIEW_Y) == pytest.approx(-0.02)
    assert unique_referent("left_of", [target, border, far_right], table, VIEW_Y) is None
    assert unique_referent("left_of", [target, border], table, VIEW_Y, margin_m=0.01) is target
    # two that hold: not unique; none: None
    twin = box(-2.0, 3.5, 0, 0.5, 0.5, 0.9, cat="chair")
    assert unique_referent("left_of", [target, twin], table, VIEW_Y) is None
    assert unique_referent("left_of", [far_right], table, VIEW_Y) is None
    # a target that holds only barely can be refused too
    assert unique_referent("left_of", [target], table, VIEW_Y, min_target_margin=1.0) is None
    # the anchor in the candidate list is skipped; Instances come back as given
    assert unique_referent("left_of", [target, table], table, VIEW_Y) is target


def test_unique_referent_ratio_margin_is_relative():
    anchor = box(0, 0, 0, 1, 1, 1)
    target = box(3, 0, 0, 1, 1, 2.0)  # ratio 2
    near = box(6, 0, 0, 1, 1, 1.4)  # ratio 1.4: fails, by 1.5/1.4 − 1 ≈ 7 % relative
    assert unique_referent("bigger_than", [target, near], anchor, margin_m=0.2) is None
    assert unique_referent("bigger_than", [target, near], anchor, margin_m=0.05) is target
    small = box(6, 0, 0, 1, 1, 1.0)  # ratio 1 = 1.5 / 1.5: fails by 50 %
    assert unique_referent("bigger_than", [target, small], anchor) is target


def test_unique_referent_view_independent():
    table = box(0, 0, 0, 1.2, 0.8, 0.75, cat="table", id=1)
    cups = [
        box(0.2, 0.1, 0.75, 0.1, 0.1, 0.1, parent=1, cat="cup"),
        box(3, 0, 0.5, 0.1, 0.1, 0.1, parent=77, cat="cup"),
        box(2, 2, 0, 0.1, 0.1, 0.1, cat="cup"),
    ]
    assert unique_referent("on", cups, table) is cups[0]
    assert unique_referent("on", cups + [box(-0.3, 0, 0.75, 0.1, 0.1, 0.1, parent=1)], table) is None
