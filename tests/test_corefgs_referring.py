"""CoRef-GS referring on hand-made semantic maps: the answer mask is the named object's silhouette,
relations pick the right one of two twins, and (paper Table 3a) a map queried in its own frame and
after moving it into another frame gives the same predictions."""

import numpy as np
import pytest
from conftest import box_semantic_map
from conftest import look_at as _look_at

from coquad.geometry import Sim3, axis_angle_rotation

pytest.importorskip("torch")

W, H = 160, 120
K = np.array([[120.0, 0, 79.5], [0, 120.0, 59.5], [0, 0, 1]])


@pytest.fixture(scope="module")
def encoder():
    from methods.corefgs.text_encoder import default_encoder

    return default_encoder()


def _map(objects, encoder, rng):
    return box_semantic_map(objects, encoder, rng, "B", 600)


def _box_silhouette(center, size, T_F_C):
    """Independent truth: the filled convex hull of the box's 8 projected corners."""
    import cv2

    c, s = np.asarray(center, float), np.asarray(size, float)
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]) * s + c
    T = np.linalg.inv(T_F_C)
    X = corners @ T[:3, :3].T + T[:3, 3]
    uv = (X[:, :2] / X[:, 2:]) * [K[0, 0], K[1, 1]] + K[:2, 2]
    m = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(m, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    return m.astype(bool)


OBJECTS = [
    ("red chair", [3.0, -0.8, 0.4], [0.5, 0.5, 0.8], [0.9, 0.1, 0.1]),
    ("blue chair", [3.0, 0.8, 0.4], [0.5, 0.5, 0.8], [0.1, 0.1, 0.9]),
    ("green plant", [4.0, 0.0, 0.5], [0.4, 0.4, 1.0], [0.1, 0.8, 0.1]),
    ("brown table", [3.2, 0.0, 0.35], [0.6, 0.6, 0.7], [0.5, 0.3, 0.1]),
]
EYE = np.array([0.0, 0.0, 0.6])


def _models(encoder, gnn=None):
    from methods.corefgs.referring import Models

    def embed(rgb, masks, depth, K_):  # node embeddings from mean colour, fixed width (no learned part)
        return np.stack([np.r_[rgb[m].mean(0) / 255.0 if m.any() else np.zeros(3), np.zeros(381)] for m in masks])

    return Models(encoder, embed, gnn)


def _rgb(smap, T_F_C):
    from methods.corefgs.rasterizer import Camera, render_map

    out = render_map(smap.gmap, Camera.from_opencv(K, W, H, np.linalg.inv(T_F_C)))
    return (np.clip(out.features.numpy(), 0, 1) * 255).astype(np.uint8)


def test_attribute_query_returns_the_named_objects_silhouette(encoder):
    from methods.corefgs import referring

    rng = np.random.default_rng(0)
    smap = _map(OBJECTS, encoder, rng)
    T = _look_at(EYE, [3.0, 0.0, 0.4])
    conf = {**referring.confs["default"], "select_scale": 1.0, "mask_scale": 1.0}
    models = _models(encoder)
    for text, k in [("the red chair", 0), ("find the chair that is blue", 1), ("the green plant", 2)]:
        a = referring.answer_query(smap, text, _rgb(smap, T), K, T, models, conf)
        truth = _box_silhouette(OBJECTS[k][1], OBJECTS[k][2], T)
        iou = (a.mask & truth).sum() / (a.mask | truth).sum()
        assert a.target == [k], (text, a.target)
        assert iou > 0.8, (text, iou)


def test_map_compatibility_across_frames(encoder):
    """Paper Table 3a: B's map in its own frame, and moved into another frame by a Sim(3) with the
    query poses moved alike, answers every query with the same mask."""
    from methods.corefgs import referring

    rng = np.random.default_rng(1)
    smap_B = _map(OBJECTS, encoder, rng)
    S = Sim3(1.0, axis_angle_rotation([0.2, -0.5, 1.0], np.radians(70)), np.array([2.0, -1.0, 0.3]))
    smap_A = smap_B.transformed(S, "local_A")
    conf = {**referring.confs["default"], "select_scale": 1.0, "mask_scale": 1.0}
    models = _models(encoder)
    texts = [
        "the red chair",
        "the blue chair",
        "the plant",
        "the chair to the left of the table",
        "the chair on the right side of the brown table",
        "the brown table",
    ]
    for eye, target in [(EYE, [3.0, 0.0, 0.4]), (np.array([5.5, 1.5, 0.7]), [3.2, 0.0, 0.4])]:
        T_B = _look_at(eye, target)
        T_A = referring.query_pose_in("A", "B", T_B, S)
        rgb = _rgb(smap_B, T_B)
        for text in texts:
            aB = referring.answer_query(smap_B, text, rgb, K, T_B, models, conf)
            aA = referring.answer_query(smap_A, text, rgb, K, T_A, models, conf)
            assert aB.target == aA.target, text
            assert aB.mask.sum() > 0 and (aB.mask ^ aA.mask).sum() <= 0.01 * aB.mask.sum(), text


def test_fusion_merges_the_shared_object_and_the_ablation_keeps_both(encoder):
    from methods.corefgs import referring

    rng = np.random.default_rng(2)
    mB = _map(OBJECTS, encoder, rng)
    S = Sim3(1.0, axis_angle_rotation([0, 0, 1.0], np.radians(30)), np.array([1.0, 0.5, 0.0]))
    mA = _map(OBJECTS[:2], encoder, rng).transformed(S, "local_A")  # A saw only the two chairs
    mA.gmap.frame = "local_A"
    fused = referring.fuse_maps(mA, mB, S)
    assert fused.stats["matched"] == 2 and len(fused.fused.instances) == 4
    assert len(fused.fused.gmap) == len(mA.gmap) + len(mB.gmap)
    alone = referring.fuse_maps(mA, mB, S, associate=False)
    assert alone.stats["matched"] == 0 and len(alone.fused.instances) == 6


def test_three_maps_fuse_into_one_instance_per_object_and_a_map_without_transform_is_left_out(encoder):
    from methods.corefgs import referring

    rng = np.random.default_rng(5)
    S_B = Sim3(1.0, axis_angle_rotation([0, 0, 1.0], np.radians(30)), np.array([1.0, 0.5, 0.0]))
    S_C = Sim3(1.0, axis_angle_rotation([0, 0, 1.0], np.radians(-70)), np.array([-2.0, 0.3, 0.0]))
    # A saw the chairs, B the chairs and the plant, C the plant and the table: 4 objects in all
    mA = _map(OBJECTS[:2], encoder, rng)
    mA.gmap.frame = "local"
    mB = _map(OBJECTS[:3], encoder, rng).transformed(S_B.inverse(), "local_B")
    mC = _map(OBJECTS[2:], encoder, rng).transformed(S_C.inverse(), "local_C")
    sem = {"A": mA, "B": mB, "C": mC}
    fus = referring.fuse_all(sem, {"B": S_B, "C": S_C})
    assert len(fus.fused.instances) == 4 and fus.stats["fused_agents"] == ["A", "B", "C"]
    assert len(fus.fused.gmap) == len(mA.gmap) + len(mB.gmap) + len(mC.gmap)
    # the fused centroids are the objects' centres in A's frame, wherever each map lives
    got = np.sort(np.array([m.centroid[0] for m in fus.fused.instances]))
    assert np.allclose(got, np.sort([o[1][0] for o in OBJECTS]), atol=0.1)
    # with two agents the N-map fusion is the two-map fusion
    two = referring.fuse_all({"A": mA, "B": mB}, {"B": S_B})
    assert len(two.fused.instances) == len(referring.fuse_maps(mA, mB, S_B).fused.instances) == 3
    left = referring.fuse_all(sem, {"B": S_B})  # C has no transform: not in the fused map
    assert left.stats["left_out"] == ["C"] and len(left.fused.gmap) == len(mA.gmap) + len(mB.gmap)


def test_a_query_pose_moves_between_any_two_agents_frames_through_A():
    from methods.corefgs.referring import query_pose_in

    rng = np.random.default_rng(0)

    def rand_sim3():
        return Sim3(1.0, axis_angle_rotation(rng.normal(size=3), rng.uniform(0, 3.0)), rng.normal(size=3))

    S = {"B": rand_sim3(), "C": rand_sim3()}
    T_Q_C = np.eye(4)
    T_Q_C[:3, :3] = axis_angle_rotation([1.0, 2.0, 0.5], 0.7)
    T_Q_C[:3, 3] = [0.3, -1.0, 2.0]
    # C's view in B's frame: x_B = S_B⁻¹ S_C x_C, so T_B_cam = M_B⁻¹ M_C T_C_cam in matrices
    want = np.linalg.inv(S["B"].matrix()) @ S["C"].matrix() @ T_Q_C
    assert np.allclose(query_pose_in("B", "C", T_Q_C, S), want)
    assert np.allclose(query_pose_in("A", "C", T_Q_C, S), S["C"].matrix() @ T_Q_C)
    assert np.allclose(query_pose_in("C", "A", T_Q_C, S), np.linalg.inv(S["C"].matrix()) @ T_Q_C)
    # two agents: the dict form and the single transform agree exactly
    assert np.array_equal(query_pose_in("A", "B", T_Q_C, {"B": S["B"]}), query_pose_in("A", "B", T_Q_C, S["B"]))
    assert np.array_equal(query_pose_in("B", "A", T_Q_C, {"B": S["B"]}), query_pose_in("B", "A", T_Q_C, S["B"]))
