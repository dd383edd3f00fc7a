import copy
import math

import numpy as np
import pytest
from pycocotools import mask as mask_utils
from scipy.spatial.transform import Rotation

from coquad.geometry import Sim3, axis_angle_rotation, random_rotation
from coquad.io import rle_encode, rle_to_coco
from coquad.metrics import (
    MetricsError,
    aligned_ate,
    joint_ate,
    macc,
    mask_iou,
    miou,
    registration_errors,
    rle_iou,
)


def _random_walk(rng, n):
    return np.cumsum(rng.normal(0, 0.2, (n, 3)), axis=0) + rng.normal(0, 1, 3)


def _evo_ape_rmse(ref_xyz, est_xyz, stamps_ref, stamps_est):
    """evo_ape tum ref est -a -s, through evo's own Python API (a test-only dependency)."""
    from evo.core import metrics, sync
    from evo.core.trajectory import PoseTrajectory3D
    from evo.main_ape import ape

    q = np.tile([1.0, 0, 0, 0], (len(ref_xyz), 1))  # wxyz; orientations do not enter the ATE
    ref = PoseTrajectory3D(positions_xyz=ref_xyz, orientations_quat_wxyz=q, timestamps=stamps_ref)
    est = PoseTrajectory3D(positions_xyz=est_xyz, orientations_quat_wxyz=q, timestamps=stamps_est)
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    res = ape(
        ref, copy.deepcopy(est), pose_relation=metrics.PoseRelation.translation_part, align=True, correct_scale=True
    )
    return res.stats["rmse"]


@pytest.mark.parametrize("seed", range(5))
def test_aligned_ate_equals_evo_ape_sim3(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, 200))
    ref = _random_walk(rng, n)
    S = Sim3(float(rng.uniform(0.2, 5)), random_rotation(rng), rng.normal(0, 3, 3))
    est = S.inverse().apply(ref) + rng.normal(0, 0.05, (n, 3))
    stamps = np.arange(n, dtype=float)
    ours = aligned_ate(est, ref).rmse
    theirs = _evo_ape_rmse(ref, est, stamps, stamps)
    assert ours == pytest.approx(theirs, rel=1e-9)


def test_joint_ate_equals_evo_on_concatenated_trajectories_with_distinct_stamps():
    rng = np.random.default_rng(7)
    nA, nB = 60, 80
    wA, wB = _random_walk(rng, nA), _random_walk(rng, nB)
    S_W_LA = Sim3(1.0, random_rotation(rng), rng.normal(0, 3, 3))
    S_W_LB = Sim3(1.0, random_rotation(rng), rng.normal(0, 3, 3))
    lA, lB = S_W_LA.inverse().apply(wA), S_W_LB.inverse().apply(wB)
    T_gt = S_W_LA.inverse() @ S_W_LB
    T_est = Sim3(T_gt.scale, axis_angle_rotation([1, 2, 3], 2.0) @ T_gt.R, T_gt.t + [0.1, -0.2, 0.05])
    ours = joint_ate({"A": lA, "B": lB}, {"A": wA, "B": wB}, {"B": T_est}).rmse
    est = np.concatenate([lA, T_est.apply(lB)])
    ref = np.concatenate([wA, wB])
    stamps = np.concatenate([np.arange(nA), 1000.0 + np.arange(nB)])  # B offset: no cross-robot matches
    assert ours == pytest.approx(_evo_ape_rmse(ref, est, stamps, stamps), rel=1e-9)
    # the exact transform gives zero, and the error grows with the registration error
    assert joint_ate({"A": lA, "B": lB}, {"A": wA, "B": wB}, {"B": T_gt}).rmse < 1e-9
    assert ours > 0.01


def test_aligning_b_alone_would_hide_the_error():
    """The pitfall the joint ATE avoids: B's own Sim(3) fit absorbs any T_est."""
    rng = np.random.default_rng(8)
    wB = _random_walk(rng, 50)
    T_wrong = Sim3(2.0, random_rotation(rng), rng.normal(0, 5, 3))
    assert aligned_ate(T_wrong.apply(wB), wB).rmse < 1e-9


def test_registration_known_answers():
    rng = np.random.default_rng(9)
    for _ in range(10):
        T_gt = Sim3(float(rng.uniform(0.5, 2)), random_rotation(rng), rng.normal(0, 2, 3))
        dR = axis_angle_rotation(rng.normal(size=3), 1.0)
        e = registration_errors(Sim3(T_gt.scale, dR @ T_gt.R, T_gt.t), T_gt)
        assert e.rot_deg == pytest.approx(1.0, abs=1e-5)
        assert e.tdir_deg == pytest.approx(0.0, abs=1e-9)
        # right up to scale: 0° and 0°, the scale error alone shows it
        s = float(rng.uniform(0.2, 5))
        e = registration_errors(Sim3(s * T_gt.scale, T_gt.R, s * T_gt.t), T_gt)
        assert e.rot_deg == pytest.approx(0.0, abs=1e-5)
        assert e.tdir_deg == pytest.approx(0.0, abs=1e-6)
        assert e.scale_err == pytest.approx(abs(math.log(s)))
    # the opposite translation is 180°, not folded to 0°
    T = Sim3(1.0, np.eye(3), [1.0, 0, 0])
    assert registration_errors(Sim3(1.0, np.eye(3), [-1.0, 0, 0]), T).tdir_deg == pytest.approx(180.0)


def test_registration_rotation_error_against_scipy_with_scale_in_matrix():
    rng = np.random.default_rng(10)
    for _ in range(20):
        T_gt = Sim3(float(rng.uniform(0.5, 2)), random_rotation(rng), rng.normal(0, 2, 3))
        R_e = random_rotation(rng)
        s_e = float(rng.uniform(1.5, 4))  # > 1: a naive formula on sR would clip to 0°
        T_e = Sim3.from_matrix(np.block([[s_e * R_e, rng.normal(size=(3, 1))], [np.zeros((1, 3)), 1]]))
        ref = math.degrees((Rotation.from_matrix(R_e).inv() * Rotation.from_matrix(T_gt.R)).magnitude())
        assert registration_errors(T_e, T_gt).rot_deg == pytest.approx(ref, abs=1e-5)


def _rand_mask(rng, h, w):
    m = np.zeros((h, w), bool)
    for _ in range(int(rng.integers(1, 4))):
        y0, x0 = rng.integers(0, h), rng.integers(0, w)
        m[y0 : y0 + rng.integers(1, h), x0 : x0 + rng.integers(1, w)] = True
    if rng.random() < 0.3:
        m ^= rng.random((h, w)) < 0.05
    return m


def test_rle_iou_equals_pycocotools_and_numpy():
    rng = np.random.default_rng(11)
    for _ in range(200):
        h, w = int(rng.integers(5, 80)), int(rng.integers(5, 80))
        g = _rand_mask(rng, h, w)
        if not g.any():
            continue
        p = _rand_mask(rng, h, w) if rng.random() > 0.1 else np.zeros((h, w), bool)
        rp, rg = rle_to_coco(rle_encode(p)), rle_to_coco(rle_encode(g))
        ours = rle_iou(rp, rg)
        dense = np.count_nonzero(p & g) / np.count_nonzero(p | g)
        coco = float(mask_utils.iou([rp], [rg], [0])[0, 0])
        assert ours.iou == pytest.approx(dense, abs=1e-15)
        assert ours.iou == pytest.approx(coco, abs=1e-12)
        assert mask_iou(p, g).iou == pytest.approx(dense, abs=1e-15)
        assert ours.intersection == np.count_nonzero(p & g) and ours.union == np.count_nonzero(p | g)


def test_missing_prediction_scores_zero_and_empty_truth_refused():
    g = np.zeros((4, 4), bool)
    g[1, 1] = True
    assert rle_iou(None, rle_to_coco(rle_encode(g))).iou == 0.0
    assert mask_iou(None, g).iou == 0.0
    with pytest.raises(MetricsError):
        rle_iou(None, rle_to_coco(rle_encode(np.zeros((4, 4), bool))))
    with pytest.raises(MetricsError):
        rle_iou(rle_to_coco(rle_encode(np.zeros((5, 4), bool))), rle_to_coco(rle_encode(g)))


def test_macc_is_strictly_greater_than_quarter():
    ious = np.array([0.25, 0.2500001, 0.0, 1.0])
    assert macc(ious) == 0.5
    assert miou(ious) == pytest.approx(np.mean(ious))
