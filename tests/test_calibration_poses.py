"""Reference poses: SLERP + linear interpolation, gaps, occlusion, no extrapolation, δ sign."""

import math

import numpy as np

from calibration.poses import GAP, OCCLUDED, OUTSIDE, PoseInterpolator, reference_poses
from calibration.readers import clean_series
from calibration.transforms import pose_errors
from coquad.geometry import make_T, matrix_to_quat_xyzw


def _analytic(t):
    from scipy.spatial.transform import Rotation

    rv = np.c_[0.4 * np.sin(2.1 * t), 0.3 * np.cos(1.3 * t), 0.5 * np.sin(0.7 * t + 1)]
    p = np.c_[np.sin(t), 0.5 * np.cos(2 * t), 0.2 * t]
    return make_T(Rotation.from_rotvec(rv).as_matrix(), p)


def _series(t, valid=None):
    T = _analytic(t)
    v = np.ones(len(t), bool) if valid is None else valid
    return clean_series("body", t, T[:, :3, 3], matrix_to_quat_xyzw(T[:, :3, :3]), v, "body")


def test_interpolation_accuracy_at_100hz():
    t = np.arange(0, 10, 0.01)
    ip = PoseInterpolator(_series(t))
    q = np.sort(np.random.default_rng(0).uniform(0.1, 9.9, 300))
    T, ok = ip(q)
    assert ok.all()
    dt, dr = pose_errors(T, _analytic(q))
    assert dt.max() < 1e-4 and math.degrees(dr.max()) < 0.01


def test_gaps_occlusion_and_no_extrapolation():
    t = np.arange(0, 2, 0.01)
    t = np.delete(t, [50, 51, 52])  # a 40 ms hole: > 25 ms
    v = np.ones(len(t), bool)
    v[120] = False  # one occluded sample
    ip = PoseInterpolator(_series(t, v))
    q = np.array([-0.001, 0.0, 0.485, 0.505, t[119] + 0.004, t[121] + 0.004, t[-1], t[-1] + 1e-6, 1.0])
    ok, why = ip.validity(q)
    assert why == [OUTSIDE, "ok", "ok", GAP, OCCLUDED, "ok", "ok", OUTSIDE, "ok"]
    T, ok2 = ip(q)
    assert np.array_equal(ok, ok2) and np.allclose(T[~ok], np.eye(4))


def test_reference_poses_compose_X_and_delta_sign():
    """A frame taken at camera time t shows the world at MoCap time t + δ."""
    t = np.arange(0, 5, 0.01)
    body = _series(t)
    X = make_T(np.eye(3), [0.05, -0.02, 0.03])
    delta = 0.0373
    stamps = np.arange(0.2, 4.5, 1 / 30)
    ref = reference_poses(body, stamps, X, delta)
    assert ref.valid.all()
    dt, dr = pose_errors(ref.T_M_O, _analytic(stamps + delta) @ X)
    assert dt.max() < 1e-4 and math.degrees(dr.max()) < 0.01
    wrong = reference_poses(body, stamps, X, -delta)
    assert pose_errors(wrong.T_M_O, _analytic(stamps + delta) @ X)[0].max() > 1e-2
