"""CoRef-GS referring with the unary relations (leftmost, 2nd from the right, closest to me, to my
left, biggest, …) and negation ("the chair not next to the table"): the pure choice functions
against hand computations in a rotated, translated camera, and `answer_query` end to end on a
hand-made semantic map (the parse stubbed, so the test does not depend on the parser's version)."""

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import box_semantic_map
from conftest import look_at as _look_at

from methods.corefgs import referring
from methods.corefgs.referring import (
    UNARY_RELATIONS,
    Candidate,
    _candidate_geometry,
    _class_pool,
    _geometric_choice,
    _negated_choice,
    _unary_choice,
)


def _inst(centroid, size):
    c, s = np.asarray(centroid, float), np.asarray(size, float)
    return SimpleNamespace(centroid=c, box_min=c - s / 2, box_max=c + s / 2)


# A camera at (2, 1, 1.2) looking along world +y (yaw 90°): camera x (right) = world +x, z (forward)
# = world +y, so x_C = X − 2, z_C = Y − 1 by hand.
EYE = np.array([2.0, 1.0, 1.2])
T_CAM = _look_at(EYE, EYE + [0.0, 1.0, 0.0])
#        world centroid      size              x_C   z_C   hypot   volume
CANDS = [
    ((0.5, 4.0, 0.4), (0.5, 0.5, 0.5)),  # A  −1.5  3.0   3.354   0.125
    ((2.3, 2.0, 0.5), (0.2, 0.3, 0.4)),  # B   0.3  1.0   1.044   0.024
    ((3.0, 6.0, 0.3), (0.6, 0.6, 1.0)),  # C   1.0  5.0   5.099   0.36
    ((1.6, 3.0, 0.8), (1.0, 0.8, 0.9)),  # D  −0.4  2.0   2.040   0.72
]
A, B, C, D = range(4)


def _smap(objs):
    return SimpleNamespace(instances=[_inst(c, s) for c, s in objs])


def _geometry():
    smap = _smap(CANDS)
    return _candidate_geometry(smap, [Candidate([k], 1.0, 1.0) for k in range(len(CANDS))], T_CAM)


def test_candidate_geometry_in_the_camera_frame():
    cen_C, vol = _geometry()
    np.testing.assert_allclose(cen_C[:, 0], [-1.5, 0.3, 1.0, -0.4], atol=1e-12)
    np.testing.assert_allclose(cen_C[:, 2], [3.0, 1.0, 5.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(cen_C[:, 1], [0.8, 0.7, 0.9, 0.4], atol=1e-12)  # y down
    np.testing.assert_allclose(vol, [0.125, 0.024, 0.36, 0.72], rtol=1e-12)
    # a candidate of two instances: the mean of their centroids, the union of their boxes
    smap = SimpleNamespace(instances=[_inst((2.5, 3.0, 1.2), (1, 1, 1)), _inst((4.5, 3.0, 1.2), (1, 2, 1))])
    cen_C, vol = _candidate_geometry(smap, [Candidate([0, 1], 1.0, 1.0)], T_CAM)
    np.testing.assert_allclose(cen_C[0], [1.5, 0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(vol, [3.0 * 2.0 * 1.0])


def test_camera_coordinates_are_the_ground_truths_view_frame_projections():
    """For a level camera at any heading, x_C and z_C are the centre's coordinates along the
    ViewFrame's r and f (coquad.relations' definitions), relative to the camera."""
    from coquad.relations import ViewFrame

    eye = np.array([-1.0, 2.5, 0.9])
    yaw = np.radians(37.0)
    T = _look_at(eye, eye + [np.cos(yaw), np.sin(yaw), 0.0])
    vf = ViewFrame.from_pose(T)
    pts = np.array([[1.0, 4.0, 0.3], [0.2, 5.0, 1.1], [2.5, 2.0, 0.5]])
    smap = SimpleNamespace(instances=[_inst(p, (0.2, 0.2, 0.2)) for p in pts])
    cen_C, _ = _candidate_geometry(smap, [Candidate([k], 1.0, 1.0) for k in range(3)], T)
    np.testing.assert_allclose(cen_C[:, 0], (pts[:, :2] - eye[:2]) @ vf.right, atol=1e-9)
    np.testing.assert_allclose(cen_C[:, 2], (pts[:, :2] - eye[:2]) @ vf.forward, atol=1e-9)


@pytest.mark.parametrize(
    ("relation", "ordinal", "want"),
    [
        ("leftmost", None, A),
        ("rightmost", None, C),
        ("nth_from_left", None, A),  # "first from the left"
        ("nth_from_left", 2, D),  # x ascending: A D B C
        ("nth_from_left", 3, B),
        ("nth_from_left", 9, C),  # past the end: the last
        ("nth_from_right", 2, B),  # x descending: C B D A
        ("nth_from_right", 3, D),
        ("closest_to_me", None, B),
        ("farthest_from_me", None, C),
        ("left_of_me", None, A),
        ("right_of_me", None, C),
        ("biggest", None, D),
        ("smallest", None, B),
    ],
)
def test_unary_choice_by_hand(relation, ordinal, want):
    cen_C, vol = _geometry()
    assert _unary_choice(cen_C, vol, relation, ordinal) == want


def test_unary_choice_edge_cases():
    cen_C, vol = _geometry()
    # only B and C, both right of the optical axis: "to my left" is still the one furthest left
    assert _unary_choice(cen_C[[B, C]], vol[[B, C]], "left_of_me") == 0
    assert _unary_choice(cen_C[[B, C]], vol[[B, C]], "right_of_me") == 1
    # a single candidate is the answer of every relation
    for rel in UNARY_RELATIONS:
        assert _unary_choice(cen_C[[D]], vol[[D]], rel, 2) == 0
    # ties go to the earlier (more relevant) candidate
    assert _unary_choice(np.array([[0.5, 0, 2.0], [0.5, 0, 3.0]]), [1.0, 1.0], "rightmost") == 0
    assert _unary_choice(np.array([[0.5, 0, 2.0], [0.5, 0, 3.0]]), [1.0, 1.0], "biggest") == 0
    with pytest.raises(referring.ReferringError):
        _unary_choice(cen_C, vol, "left_of")
    with pytest.raises(referring.ReferringError):
        _unary_choice(np.zeros((0, 3)), [], "leftmost")


def test_negated_choice_takes_the_least_satisfying_target():
    # edges target → landmark with GNN scores; landmark 5 is the one asked about
    tk = np.array([0, 0, 1, 2, 2, 3])
    lk = np.array([5, 6, 5, 5, 6, 6])
    s = np.array([0.9, 0.1, 0.2, 0.7, 0.05, -1.0])
    assert _negated_choice(tk, lk, s, 5) == (1, pytest.approx(0.2))  # best to 5: 0 → 0.9, 1 → 0.2, 2 → 0.7
    assert _negated_choice(tk, lk, s, 5, exclude=[1]) == (2, pytest.approx(0.7))
    assert _negated_choice(tk, lk, s, 6)[0] == 3
    assert _negated_choice(tk, lk, s, 7) is None
    # a target with several edges to the landmark (a landmark made of several nodes): its best one counts
    assert _negated_choice([0, 0, 1], [5, 5, 5], [0.1, 0.8, 0.5], 5)[0] == 1
    # ties: the earlier (more relevant) target
    assert _negated_choice([2, 1], [5, 5], [0.3, 0.3], 5)[0] == 1


def test_class_pool_keeps_the_named_class():
    """A "chair" query retrieves a table too (relevancy ≥ τ_rel); rankings are over the chairs:
    the in-view candidates within the margin of the best in-view cosine."""
    cands = [Candidate([k], 0.9, c) for k, c in enumerate([0.81, 0.9, 0.36, 0.77, 0.74])]
    assert _class_pool(cands, [0, 2, 3, 4], 0.2) == [0, 3, 4]  # 1 is out of view: best is 0.81
    assert _class_pool(cands, [0, 1, 2, 3, 4], 0.1) == [0, 1]
    assert _class_pool(cands, [2], 0.2) == [2]
    assert _class_pool(cands, [], 0.2) == []


def test_negated_geometric_choice_takes_the_other_end():
    objs = [((0, 1.0, 0), (0.2,) * 3), ((0, 2.0, 0), (0.2,) * 3), ((0, 4.0, 0), (0.2,) * 3), ((0, 0, 0), (0.3,) * 3)]
    smap = _smap(objs)
    targets = [Candidate([k], 1.0, 1.0) for k in range(3)]
    landmarks = [Candidate([3], 1.0, 1.0)]
    for rel, plain, negated in [("closest_to", 0, 2), ("farthest_from", 2, 0)]:
        assert _geometric_choice(smap, targets, [0, 1, 2], landmarks, [0], rel) == plain
        assert _geometric_choice(smap, targets, [0, 1, 2], landmarks, [0], rel, negated=True) == negated
    # a target that is itself the landmark stays out
    targets_l = [*targets, Candidate([3], 1.0, 1.0)]
    assert _geometric_choice(smap, targets_l, [0, 1, 2, 3], landmarks, [0], "farthest_from", True) == 0


# --------------------------------------------------------------------------- end to end

W, H = 160, 120
K = np.array([[120.0, 0, 79.5], [0, 120.0, 59.5], [0, 0, 1]])
# the camera at the origin looks along world +x: its right is world −y
SCENE = [
    ("red chair", [2.5, -0.8, 0.4], [0.5, 0.5, 0.8], [0.9, 0.1, 0.1]),  # right, nearest
    ("blue chair", [3.0, 0.8, 0.4], [0.5, 0.5, 0.8], [0.1, 0.1, 0.9]),  # left, next to the table
    ("green chair", [4.5, 0.0, 0.5], [0.7, 0.7, 1.0], [0.1, 0.8, 0.1]),  # middle, farthest, biggest
    ("brown table", [3.0, 1.6, 0.35], [0.6, 0.6, 0.7], [0.5, 0.3, 0.1]),
]
RED, BLUE, GREEN, TABLE = range(4)
CAM = _look_at([0.0, 0.0, 0.6], [3.0, 0.0, 0.4])


@pytest.fixture(scope="module")
def scene():
    pytest.importorskip("torch")
    from methods.corefgs.rasterizer import Camera, render_map
    from methods.corefgs.referring import Models
    from methods.corefgs.text_encoder import default_encoder

    encoder = default_encoder()
    smap = box_semantic_map(SCENE, encoder, np.random.default_rng(0), "A", 500)
    gm = smap.gmap

    def embed(rgb, masks, depth, K_):  # node embeddings from mean colour (no learned part)
        return np.stack([np.r_[rgb[m].mean(0) / 255.0 if m.any() else np.zeros(3), np.zeros(381)] for m in masks])

    out = render_map(gm, Camera.from_opencv(K, W, H, np.linalg.inv(CAM)))
    rgb = (np.clip(out.features.numpy(), 0, 1) * 255).astype(np.uint8)
    return SimpleNamespace(smap=smap, rgb=rgb, encoder=encoder, models=lambda gnn=None: Models(encoder, embed, gnn))


def _parsed(monkeypatch, target, relation=None, landmark=None, ordinal=None, negated=False):
    """Stub the parser with this parse (ordinal / negated set whether or not ParsedQuery has them)."""
    from methods.corefgs import parse

    q = parse.ParsedQuery(target=target, relation=relation, landmark=landmark)
    q.ordinal, q.negated = ordinal, negated
    monkeypatch.setattr(parse, "parse_query", lambda text: q)


def _ask(scene, conf=None, gnn=None):
    conf = {**referring.confs["default"], "select_scale": 0.5, "mask_scale": 0.25, **(conf or {})}
    return referring.answer_query(scene.smap, "query", scene.rgb, K, CAM, scene.models(gnn), conf)


@pytest.mark.parametrize(
    ("relation", "ordinal", "want"),
    [
        ("leftmost", None, BLUE),
        ("rightmost", None, RED),
        ("nth_from_left", 2, GREEN),
        ("nth_from_right", 3, BLUE),
        ("closest_to_me", None, RED),
        ("farthest_from_me", None, GREEN),
        ("left_of_me", None, BLUE),
        ("right_of_me", None, RED),
        ("biggest", None, GREEN),
    ],
)
def test_answer_query_unary(scene, monkeypatch, relation, ordinal, want):
    _parsed(monkeypatch, "chair", relation, ordinal=ordinal)
    a = _ask(scene)
    assert a.how == "geometric" and a.target == [want]
    assert a.mask.shape == (H, W) and a.mask.any()


def test_answer_query_policies_ignore_the_new_reasoning(scene, monkeypatch):
    _parsed(monkeypatch, "chair", "rightmost")
    best = _ask(scene, {"policy": "semantic-only"})
    assert best.how == "relevancy"
    assert _ask(scene, {"policy": "nearest-landmark"}).how == "relevancy"
    assert _ask(scene, {"policy": "random-candidate"}).how == "random"
    _parsed(monkeypatch, "chair", None)
    assert _ask(scene).how == "relevancy" and _ask(scene).target == best.target  # attribute-only: unchanged
    _parsed(monkeypatch, "chair", "closest_to", "table", negated=True)
    assert _ask(scene, {"policy": "nearest-landmark"}).target == [BLUE]  # negation is CoRef-GS's


def test_answer_query_negated_geometric(scene, monkeypatch):
    _parsed(monkeypatch, "chair", "closest_to", "table")
    assert _ask(scene).target == [BLUE]
    _parsed(monkeypatch, "chair", "closest_to", "table", negated=True)
    a = _ask(scene)
    assert a.how == "geometric" and a.target == [RED]  # farthest from the table (2.45 m; green 2.2 m)


def test_answer_query_negated_on_the_relation_graph(scene, monkeypatch):
    """With a GNN whose edge score is image-space proximity (a stand-in for "next to"), the chair
    not next to the table is the one farthest from it in the image; the plain query the nearest."""
    from methods.corefgs import relation_graph as rg

    def fake_ground(model, graph, phi_R, tau_R):
        e = graph.edges[graph.query_edges]
        s = 1.0 - np.abs(graph.geometry[e[:, 0], 0] - graph.geometry[e[:, 1], 0])
        return rg.Grounding(None, None, None, None, float(s.max()), s, False)

    monkeypatch.setattr(rg, "ground_relation", fake_ground)
    _parsed(monkeypatch, "chair", "next_to", "table")
    plain = _ask(scene, gnn=object())
    assert plain.how == "relation" and plain.target == [BLUE]
    _parsed(monkeypatch, "chair", "next_to", "table", negated=True)
    a = _ask(scene, gnn=object())
    assert a.how == "negated" and a.target == [RED]
