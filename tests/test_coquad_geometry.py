import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coquad.geometry import (
    SE3,
    GeometryError,
    Sim3,
    axis_angle_rotation,
    direction_angle_deg,
    matrix_to_quat_xyzw,
    quat_xyzw_to_matrix,
    random_rotation,
    rotation_angle_deg,
    split_scaled_rotation,
    umeyama_alignment,
)


def _rand_sim3(rng, scale=True):
    return Sim3(float(rng.uniform(0.3, 3.0)) if scale else 1.0, random_rotation(rng), rng.normal(0, 2, 3))


def test_quaternion_order_is_xyzw():
    # 90° about z: x, y, z, w = 0, 0, sin 45°, cos 45°
    q = np.array([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    R = quat_xyzw_to_matrix(q)
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(matrix_to_quat_xyzw(R), q)


def test_non_unit_quaternion_refused():
    with pytest.raises(GeometryError, match="unit quaternion"):
        quat_xyzw_to_matrix([0, 0, 0, 2.0])


def test_sim3_compose_inverse_apply_matrix_agree():
    rng = np.random.default_rng(0)
    S1, S2 = _rand_sim3(rng), _rand_sim3(rng)
    p = rng.normal(size=(10, 3))
    assert np.allclose((S1 @ S2).apply(p), S1.apply(S2.apply(p)))
    assert np.allclose((S1 @ S2).matrix(), S1.matrix() @ S2.matrix())
    assert np.allclose(S1.inverse().apply(S1.apply(p)), p)
    assert np.allclose(S1.inverse().matrix(), np.linalg.inv(S1.matrix()))
    ph = np.c_[p, np.ones(10)]
    assert np.allclose(S1.apply(p), (ph @ S1.matrix().T)[:, :3])


def test_sim3_json_and_matrix_round_trip():
    rng = np.random.default_rng(1)
    S = _rand_sim3(rng)
    S2 = Sim3.from_json(S.to_json())
    assert np.allclose(S2.matrix(), S.matrix(), atol=1e-12)
    S3 = Sim3.from_json({"matrix": S.matrix().tolist()})
    assert math.isclose(S3.scale, S.scale, rel_tol=1e-12)
    assert np.allclose(S3.R, S.R, atol=1e-12)


@pytest.mark.parametrize(
    "bad, msg",
    [
        ({"scale": -1.0, "rotation_xyzw": [0, 0, 0, 1], "translation": [0, 0, 0]}, "scale"),
        ({"scale": 0.0, "rotation_xyzw": [0, 0, 0, 1], "translation": [0, 0, 0]}, "scale"),
        ({"scale": 1.0, "rotation_xyzw": [0, 0, 0.5, 1], "translation": [0, 0, 0]}, "unit quaternion"),
        ({"scale": 1.0, "rotation_xyzw": [0, 0, 0, 1], "translation": [0, float("nan"), 0]}, "translation"),
        ({"scale": 1.0, "rotation_xyzw": [0, 0, 0, 1]}, "lacks translation"),
        ({"matrix": [[1, 0.2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "non-orthonormal"),
        ({"matrix": [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "determinant"),
    ],
)
def test_sim3_json_rejects(bad, msg):
    with pytest.raises(GeometryError, match=msg):
        Sim3.from_json(bad)


def test_se3_inverse_and_pose_mapping():
    rng = np.random.default_rng(2)
    T = SE3(random_rotation(rng), rng.normal(size=3))
    assert np.allclose((T @ T.inverse()).matrix(), np.eye(4), atol=1e-12)
    S = _rand_sim3(rng)
    # a camera pose moved by S: its centre goes through S, its axes are rotated by R only
    P = S.apply_to_pose(T)
    assert np.allclose(P.t, S.apply(T.t))
    assert np.allclose(P.R, S.R @ T.R)


@pytest.mark.parametrize("with_scale", [True, False])
def test_umeyama_recovers_known_transform(with_scale):
    rng = np.random.default_rng(3)
    S = _rand_sim3(rng, scale=with_scale)
    x = rng.normal(size=(50, 3))
    est = umeyama_alignment(x, S.apply(x), with_scale=with_scale)
    assert math.isclose(est.scale, S.scale, rel_tol=1e-10)
    assert np.allclose(est.R, S.R, atol=1e-10)
    assert np.allclose(est.t, S.t, atol=1e-10)


def test_umeyama_without_scale_keeps_unit_scale_and_handles_reflection_case():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(30, 3))
    y = 2.0 * x  # a pure scale: the rigid fit must still return a rotation, scale 1
    est = umeyama_alignment(x, y, with_scale=False)
    assert est.scale == 1.0 and np.allclose(est.R, np.eye(3), atol=1e-10)
    # mirrored target: the best proper rotation, never a reflection
    est = umeyama_alignment(x, x * [1, 1, -1], with_scale=True)
    assert np.linalg.det(est.R) > 0


def test_umeyama_degenerate_raises():
    x = np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0])  # collinear
    with pytest.raises(GeometryError, match="degenerate"):
        umeyama_alignment(x, x)


def test_one_degree_about_random_axis_reads_one_degree():
    rng = np.random.default_rng(5)
    for _ in range(20):
        R_gt = random_rotation(rng)
        dR = axis_angle_rotation(rng.normal(size=3), 1.0)
        assert rotation_angle_deg(dR @ R_gt, R_gt) == pytest.approx(1.0, abs=5e-6)


def test_scale_left_inside_rotation_would_hide_the_error():
    """The naive formula on sR with s > 1 clips to 0°; the split gives the true 10°."""
    R_gt = np.eye(3)
    R_est = axis_angle_rotation([0, 0, 1], 10.0)
    sR = 1.5 * R_est
    naive = math.degrees(math.acos(np.clip((np.trace(sR.T @ R_gt) - 1) / 2, -1, 1)))
    assert naive == 0.0  # the pitfall exists
    s, R = split_scaled_rotation(sR)
    assert s == pytest.approx(1.5)
    assert rotation_angle_deg(R, R_gt) == pytest.approx(10.0, abs=1e-9)
    assert rotation_angle_deg(
        Sim3.from_matrix(np.block([[sR, np.zeros((3, 1))], [np.zeros((1, 3)), 1]])).R, R_gt
    ) == pytest.approx(10.0, abs=1e-9)


def test_rotation_angle_matches_scipy_magnitude():
    rng = np.random.default_rng(6)
    for _ in range(50):
        A, B = random_rotation(rng), random_rotation(rng)
        ref = math.degrees(Rotation.from_matrix(A.T @ B).magnitude())
        assert rotation_angle_deg(A, B) == pytest.approx(ref, abs=1e-5)


def test_direction_angle_is_not_folded():
    assert direction_angle_deg([1, 0, 0], [-1, 0, 0]) == pytest.approx(180.0)
    assert direction_angle_deg([1, 0, 0], [0, 3, 0]) == pytest.approx(90.0)
    assert direction_angle_deg([2, 2, 0], [1, 1, 0]) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(GeometryError):
        direction_angle_deg([0, 0, 0], [1, 0, 0])
