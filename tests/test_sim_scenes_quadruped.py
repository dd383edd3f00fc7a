"""Go2-sized quadruped model and its two walking modes (sim_scenes/quadruped.py)."""

import math
import time

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from sim_scenes.quadruped import (  # noqa: E402
    CALF_LENGTH,
    FOOT_RADIUS,
    LEG_NAMES,
    THIGH_LENGTH,
    TORQUE_LIMITS,
    Walk,
    WalkConfig,
    build_go2_spec,
    camera_motion_stats,
    leg_fk,
    leg_ik,
    walk_path,
)

L_PATH = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]])  # 3 m, 90° left turn, 2 m
STRAIGHT_TOL = 0.15  # max tracking error on straight segments (m), physics mode
TURN_TOL = 0.30  # max tracking error near the 90° corner (m), physics mode
ARRAY_FIELDS = ("times", "T_W_C", "base_xyz", "base_yaw", "path_xy", "tracking_error_m", "qpos")


def _timed_walk(path, seed, cfg, **kw):
    t0 = time.perf_counter()
    w = walk_path(path, np.random.default_rng(seed), cfg, **kw)
    return w, time.perf_counter() - t0


@pytest.fixture(scope="module")
def model():
    return build_go2_spec().compile()


@pytest.fixture(scope="module")
def phys_walk():
    return _timed_walk(L_PATH, 0, WalkConfig(mode="physics"))


@pytest.fixture(scope="module")
def kin_walk():
    return _timed_walk(L_PATH, 0, WalkConfig(mode="kinematic"))


def _near_corner(w: Walk, radius: float = 0.5) -> np.ndarray:
    return np.linalg.norm(w.base_xyz[:, :2] - L_PATH[1], axis=1) < radius


def _hp_std(x: np.ndarray, win: int) -> float:
    ker = np.ones(win) / win
    pad = np.pad(x, (win // 2, win - 1 - win // 2), mode="edge")
    return float((x - np.convolve(pad, ker, mode="valid")).std())


# ---------------------------------------------------------------- model
def test_model_mass_and_dimensions(model):
    m = model
    trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "go2")
    assert 14.0 <= m.body_subtreemass[trunk] <= 16.0
    box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "go2_trunk")
    ext = 2 * m.geom_size[box]
    assert 0.37 <= ext[0] <= 0.39 and 0.085 <= ext[1] <= 0.10 and 0.105 <= ext[2] <= 0.12
    assert 0.21 <= THIGH_LENGTH <= 0.213 and 0.21 <= CALF_LENGTH <= 0.213
    for leg in LEG_NAMES:
        calf = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"go2_{leg}_calf")
        assert np.allclose(m.body_pos[calf], [0, 0, -THIGH_LENGTH])
        foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"go2_{leg}_foot")
        assert m.geom_type[foot] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert m.geom_size[foot][0] == pytest.approx(FOOT_RADIUS)
        assert np.allclose(m.geom_pos[foot], [0, 0, -CALF_LENGTH])
    assert m.njnt == 13 and m.nu == 12 and m.nq == 19
    assert np.allclose(np.abs(m.actuator_forcerange[:, 1]), np.tile(TORQUE_LIMITS, 4))
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_joint_ranges_are_radians(model):
    m = model
    spec = build_go2_spec()
    assert spec.compiler.degree is False
    hinge = np.nonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)[0]
    assert len(hinge) == 12
    r = m.jnt_range[hinge]
    assert np.all(m.jnt_limited[hinge])
    # read as degrees, the ±1.047 abduction range would become ±0.018 rad: every range must span > 1 rad
    assert np.all(r[:, 1] - r[:, 0] > 1.0)
    assert np.allclose(r[0::3], [-1.0472, 1.0472], atol=1e-3)  # abduction
    assert np.allclose(r[2::3, 1], -0.838, atol=1e-3)  # knee upper limit
    assert np.allclose(r[2::3, 0], -2.723, atol=1e-3)


def test_ik_matches_model_kinematics(model):
    m = model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(4)
    nominal = np.stack([np.zeros(4), [-0.0955, 0.0955, -0.0955, 0.0955], np.full(4, -0.27)], axis=1)
    feet = nominal + rng.uniform(-0.05, 0.05, (4, 3))
    q = leg_ik(feet)
    assert np.allclose(leg_fk(q), feet, atol=1e-9)
    d.qpos[:3] = [0, 0, 0.5]
    d.qpos[3:7] = [1, 0, 0, 0]
    d.qpos[7:] = q.ravel()
    mujoco.mj_kinematics(m, d)
    for i, leg in enumerate(LEG_NAMES):
        hip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"go2_{leg}_hip")
        foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"go2_{leg}_foot")
        assert np.allclose(d.geom_xpos[foot] - d.xpos[hip], feet[i], atol=1e-9)


def test_standing_camera_height(model):
    m = model
    d = mujoco.MjData(m)
    nominal = np.stack([np.zeros(4), [-0.0955, 0.0955, -0.0955, 0.0955], np.full(4, -0.27)], axis=1)
    q = leg_ik(nominal).ravel()
    d.qpos[:3] = [0, 0, 0.30]
    d.qpos[3:7] = [1, 0, 0, 0]
    d.qpos[7:] = q
    d.ctrl[:] = q
    mujoco.mj_step(m, d, nstep=int(1.5 / m.opt.timestep))
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "head")
    mujoco.mj_forward(m, d)
    assert 0.27 <= d.cam_xpos[cam][2] <= 0.33
    assert 0.25 <= d.qpos[2] <= 0.31
    # the camera looks forward (−z of the MuJoCo camera along the trunk's +x)
    fwd = -d.cam_xmat[cam].reshape(3, 3)[:, 2]
    assert fwd[0] > 0.99


# ---------------------------------------------------------------- physics mode
def test_physics_walk_follows_L_path(phys_walk):
    w, _ = phys_walk
    assert not w.fell
    assert w.reached_end
    assert np.linalg.norm(w.base_xyz[-1, :2] - L_PATH[-1]) < 0.1
    corner = _near_corner(w)
    assert corner.any() and (~corner).any()
    assert w.tracking_error_m[~corner].max() <= STRAIGHT_TOL
    assert w.tracking_error_m.max() <= TURN_TOL
    assert w.tracking_error_m.shape == w.times.shape
    # it turned by ~90°
    assert abs(math.degrees(w.base_yaw[-1]) - 90.0) < 15.0


def test_physics_camera_motion(phys_walk):
    w, _ = phys_walk
    cz = w.T_W_C[:, 2, 3]
    assert 0.27 <= cz.mean() <= 0.33
    walking = w.times > 1.5
    st = camera_motion_stats(w)
    assert st["bounce_std_m"] > 0.002  # bounce
    assert _hp_std(cz[walking], 5) > 0.002
    assert st["roll_std_deg"] > 0.3 and st["pitch_std_deg"] > 0.2  # sway
    assert st["roll_std_deg"] < 6 and st["pitch_std_deg"] < 4  # but no tumbling
    # camera forward (OpenCV +z) roughly along the direction of travel
    v = np.diff(w.base_xyz[:, :2], axis=0) * 10.0
    fast = np.linalg.norm(v, axis=1) > 0.2
    assert fast.sum() > 20
    fwd = w.T_W_C[1:, :2, 2][fast]
    cosang = np.sum(fwd * v[fast], axis=1) / (np.linalg.norm(fwd, axis=1) * np.linalg.norm(v[fast], axis=1))
    assert np.median(cosang) > math.cos(math.radians(15))
    assert cosang.min() > math.cos(math.radians(60))
    # forward axis nearly horizontal with pitch 0
    assert np.abs(w.T_W_C[:, 2, 2]).max() < math.sin(math.radians(10))


def test_physics_is_fast_enough(phys_walk):
    w, wall = phys_walk
    assert w.times[-1] > 10
    assert w.sim_time_s / wall >= 10.0, f"only {w.sim_time_s / wall:.1f}x real time"


def test_physics_fall_is_detected():
    w = walk_path(np.array([[0, 0], [2, 0]]), np.random.default_rng(0), WalkConfig(kp=5.0, kv=0.2), max_time_s=3)
    assert w.fell and not w.reached_end


def test_physics_sharp_corner_and_start_yaw():
    # a 135° corner and a start facing away from the path: it turns on the spot and keeps on the path
    path = np.array([[0.0, 0.0], [1.5, 0.0], [0.6, 0.9]])
    w = walk_path(path, np.random.default_rng(1), WalkConfig(), start_yaw=math.pi / 2)
    assert not w.fell and w.reached_end
    assert w.tracking_error_m.max() <= TURN_TOL


# ---------------------------------------------------------------- kinematic mode
def test_kinematic_walk_exact(kin_walk, phys_walk):
    w, wall = kin_walk
    _, wall_phys = phys_walk
    assert not w.fell and w.reached_end
    assert w.tracking_error_m.max() < 0.02
    assert np.linalg.norm(w.base_xyz[-1, :2] - L_PATH[-1]) < 0.02
    assert np.linalg.norm(w.base_xyz[0, :2] - L_PATH[0]) < 0.02
    # speed on the straights is speed_mps
    v = np.linalg.norm(np.diff(w.base_xyz[:, :2], axis=0), axis=1) * 10.0
    assert np.median(v) == pytest.approx(0.35, abs=0.03)
    assert v.max() < 0.45
    assert wall * 10 < wall_phys, (wall, wall_phys)


def test_kinematic_bounce_and_sway(kin_walk):
    w, _ = kin_walk
    st = camera_motion_stats(w)
    assert 0.27 <= st["height_mean_m"] <= 0.33
    assert 0.002 < st["bounce_std_m"] < 0.02
    assert 0.5 < st["roll_std_deg"] < 3.0
    assert 0.2 < st["pitch_std_deg"] < 1.5
    assert st["yaw_jitter_std_deg"] > 0.1


def test_kinematic_sharp_corner_turns_on_the_spot():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    cfg = WalkConfig(mode="kinematic", fps=30.0)
    w = walk_path(path, np.random.default_rng(2), cfg)
    at_corner = np.linalg.norm(w.base_xyz[:, :2] - path[1], axis=1) < 0.01
    assert at_corner.sum() > 30  # it stands at the vertex for > 1 s
    yaw_at_corner = np.degrees(np.unwrap(w.base_yaw[at_corner]))
    assert np.ptp(yaw_at_corner) > 70  # ...while it turns
    assert w.tracking_error_m.max() < 0.02
    yaw_rate = np.abs(np.diff(np.unwrap(w.base_yaw))) * cfg.fps
    assert yaw_rate.max() < 2.0


def test_kinematic_legs_touch_the_floor(model, kin_walk):
    w, _ = kin_walk
    m = model
    d = mujoco.MjData(m)
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"go2_{leg}_foot") for leg in LEG_NAMES]
    lowest = []
    for q in w.qpos[20::7]:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        lowest.append(min(d.geom_xpos[f][2] for f in feet) - FOOT_RADIUS)
    assert np.abs(lowest).max() < 0.04


def test_camera_mount_config():
    base = walk_path(L_PATH, np.random.default_rng(0), WalkConfig(mode="kinematic"))
    up = walk_path(
        L_PATH, np.random.default_rng(0), WalkConfig(mode="kinematic", camera_pitch_deg=10.0, camera_height_offset=0.1)
    )
    dz = up.T_W_C[:, 2, 3] - base.T_W_C[:, 2, 3]
    assert np.mean(dz) == pytest.approx(0.1, abs=0.01)
    pitch = np.degrees(np.arcsin(up.T_W_C[:, 2, 2]))
    assert np.mean(pitch) == pytest.approx(10.0, abs=1.0)


# ---------------------------------------------------------------- both modes
@pytest.mark.parametrize("mode", ["physics", "kinematic"])
def test_deterministic(mode, phys_walk, kin_walk):
    w1 = (phys_walk if mode == "physics" else kin_walk)[0]
    w2 = walk_path(L_PATH, np.random.default_rng(0), WalkConfig(mode=mode))
    for f in ARRAY_FIELDS:
        a, b = getattr(w1, f), getattr(w2, f)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), f
    assert (w1.fell, w1.reached_end) == (w2.fell, w2.reached_end)


def test_kinematic_depends_on_rng():
    a = walk_path(L_PATH, np.random.default_rng(0), WalkConfig(mode="kinematic"))
    b = walk_path(L_PATH, np.random.default_rng(1), WalkConfig(mode="kinematic"))
    assert not np.array_equal(a.T_W_C, b.T_W_C)
    assert np.allclose(a.base_xyz[:, :2], b.base_xyz[:, :2], atol=0.02)  # the same path, other gait phases


@pytest.mark.parametrize("mode", ["physics", "kinematic"])
def test_output_format(mode, phys_walk, kin_walk, model):
    w = (phys_walk if mode == "physics" else kin_walk)[0]
    n = len(w.times)
    assert w.times[0] == 0.0
    assert np.allclose(np.diff(w.times), 0.1)
    assert w.T_W_C.shape == (n, 4, 4) and w.base_xyz.shape == (n, 3) and w.base_yaw.shape == (n,)
    assert w.qpos.shape == (n, 19)
    assert np.array_equal(w.path_xy, L_PATH)
    R = w.T_W_C[:, :3, :3]
    assert np.allclose(R @ np.transpose(R, (0, 2, 1)), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-9)
    assert np.allclose(w.T_W_C[:, 3], [0, 0, 0, 1])
    assert np.all(np.abs(w.base_yaw) <= math.pi + 1e-12)
    # the pose equals the model's head camera at the recorded qpos (OpenCV = MuJoCo · diag(1,-1,-1))
    d = mujoco.MjData(model)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "head")
    for k in range(0, n, max(1, n // 7)):
        d.qpos[:] = w.qpos[k]
        mujoco.mj_forward(model, d)
        assert np.allclose(d.cam_xpos[cam], w.T_W_C[k, :3, 3], atol=1e-9)
        assert np.allclose(d.cam_xmat[cam].reshape(3, 3) @ np.diag([1, -1, -1]), w.T_W_C[k, :3, :3], atol=1e-9)
        assert np.allclose(d.xpos[1], w.base_xyz[k], atol=1e-12)


def test_bad_arguments():
    with pytest.raises(ValueError):
        walk_path(L_PATH, np.random.default_rng(0), WalkConfig(mode="teleport"))
    with pytest.raises(TypeError):
        walk_path(L_PATH, 0, WalkConfig(mode="kinematic"))
    with pytest.raises(ValueError):
        walk_path(np.zeros((1, 2)), np.random.default_rng(0), WalkConfig(mode="kinematic"))


def test_max_time_truncates():
    w = walk_path(L_PATH, np.random.default_rng(0), WalkConfig(mode="kinematic"), max_time_s=4.0)
    assert not w.reached_end and w.times[-1] == pytest.approx(4.0)
    p = walk_path(L_PATH, np.random.default_rng(0), WalkConfig(), max_time_s=3.0)
    assert not p.reached_end and not p.fell and p.times[-1] == pytest.approx(3.0)
