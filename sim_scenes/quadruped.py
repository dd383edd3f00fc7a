"""A Go2-sized quadruped with a head camera that walks a 2D path, in MuJoCo physics or kinematically.

The robot is built in code with :class:`mujoco.MjSpec` (Go2 numbers, docs/GENERATION.md "The
robot": ≈15.2 kg, trunk box 0.376 × 0.094 × 0.114 m, thigh and calf 0.213 m, foot spheres
r 0.022, Go2 joint ranges and torque limits). The compiler is set to radians
explicitly: MJCF/MjSpec angles default to degrees.

Two motion modes return the same :class:`Walk`:

* ``"physics"`` (default): the robot alone on a flat floor plane, position (PD) actuators, an
  open-loop trot (diagonal pairs, Raibert-style foot placement, analytic 3-DoF leg IK) whose body
  velocity and yaw rate are commanded by a waypoint follower (heading feedback on the yaw rate, a
  cross-track term on the heading and on the lateral velocity, slow-down before corners and turn on
  the spot when the heading error is large). The camera trajectory is what the simulated trunk did.
* ``"kinematic"``: the base moves exactly along the path (small fillets at gentle corners, stop and
  turn on the spot at sharp ones) with a trapezoidal speed profile, plus a parametric gait motion:
  bounce at 2× the stride frequency, roll/pitch sway, lateral sway and yaw jitter at the stride
  frequency, with random phases and amplitudes drawn from the Generator passed in. The legs are
  animated with the same gait generator and IK (``Walk.qpos``) so that the robot can be rendered.

Camera: MuJoCo cameras look along −z with y up; ``Walk.T_W_C`` uses OpenCV axes (x right, y down,
z forward), i.e. ``R_cv = R_mujoco · diag(1, −1, −1)``. World z is up, metres, seconds.

Determinism: no global RNG, no threads; the same inputs give byte-identical arrays.

Measured with the defaults (one core; see tests/test_sim_scenes_quadruped.py):
* physics: 3 m + 2 m L path, max tracking error 0.04 m on the straights and 0.05 m at the 90°
  corner; 16 random paths with corners up to 150° and random start headings, max 0.09 m, no falls;
  40–60× real time (a 67 s walk in 1.3–1.7 s). Camera 0.295 m above the floor; high-passed (one
  stride) camera bounce std 5.7 mm, roll 1.8°, pitch 0.8°, yaw jitter 1.3° (30 fps).
* kinematic: tracking error < 0.01 m, thousands × real time; bounce 6.0 mm, roll 1.8°, pitch 0.8°,
  yaw 1.3° (the defaults are fitted to the physics numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from coquad.geometry import make_T, matrix_to_quat_wxyz, quats_wxyz_to_matrices
from sim_scenes.render import mujoco_module

if TYPE_CHECKING:
    import mujoco

__all__ = [
    "WalkConfig",
    "Walk",
    "walk_path",
    "build_go2_spec",
    "leg_ik",
    "camera_mount",
    "camera_motion_stats",
    "LEG_NAMES",
    "TRUNK_SIZE",
    "THIGH_LENGTH",
    "CALF_LENGTH",
    "FOOT_RADIUS",
    "TORQUE_LIMITS",
]

# ----------------------------------------------------------------------------------------------
# Go2 numbers (docs/GENERATION.md "The robot"; numbers only, no files copied)
# ----------------------------------------------------------------------------------------------
TRUNK_SIZE = (0.3762, 0.0935, 0.114)  # full box extents, m
TRUNK_MASS = 6.921  # kg, includes the head geoms
HIP_X, HIP_Y = 0.1934, 0.0465  # abduction joints at (±HIP_X, ±HIP_Y, 0)
HIP_OFFSET = 0.0955  # thigh plane offset from the abduction joint, lateral
THIGH_LENGTH = 0.213
CALF_LENGTH = 0.213
FOOT_RADIUS = 0.022
HIP_MASS, THIGH_MASS, CALF_MASS, FOOT_MASS = 0.678, 1.152, 0.211, 0.030
TORQUE_LIMITS = (23.7, 23.7, 45.43)  # Nm: abduction, hip, knee
ABD_RANGE = (-1.0472, 1.0472)  # rad
HIP_RANGE_FRONT = (-1.5708, 3.4907)
HIP_RANGE_REAR = (-0.5236, 4.5379)
KNEE_RANGE = (-2.7227, -0.83776)

LEG_NAMES = ("FR", "FL", "RR", "RL")  # actuator / qpos order, 3 joints each
_LEG_SX = np.array([1.0, 1.0, -1.0, -1.0])  # front / rear
_LEG_SY = np.array([-1.0, 1.0, -1.0, 1.0])  # right / left
_HIP_POS = np.stack([_LEG_SX * HIP_X, _LEG_SY * HIP_Y, np.zeros(4)], axis=1)  # (4,3) in trunk frame
_L1 = _LEG_SY * HIP_OFFSET  # signed lateral offset per leg
_GAIT_OFFSET = np.array([0.5, 0.0, 0.0, 0.5])  # trot: FL+RR, then FR+RL half a cycle later

# Default head-camera mount on the trunk (front of the head, a little above the trunk centre).
CAMERA_MOUNT_XYZ = (0.34, 0.0, 0.02)

_CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])
_KIN_SAG = 0.0165  # trunk sag under load in physics mode (kp 200), used for the kinematic trunk height


# ----------------------------------------------------------------------------------------------
# configuration and result
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WalkConfig:
    mode: str = "physics"  # "physics" (trot controller in MuJoCo) or "kinematic" (no physics, fast)
    speed_mps: float = 0.35  # cruise speed on straight segments
    fps: float = 10.0  # camera sampling rate of the returned trajectory
    timestep: float = 0.002  # physics step, s
    camera_pitch_deg: float = 0.0  # positive looks up
    camera_height_offset: float = 0.0  # extra mast height above the default head mount, m
    camera_forward_offset: float = 0.0  # extra forward offset of the camera, m
    # gait
    gait_freq_hz: float = 2.0  # stride frequency (one full trot cycle per 1/f)
    clearance_m: float = 0.06  # swing-foot lift
    stand_height_m: float = 0.27  # nominal foot depth below the hip joints
    ramp_s: float = 1.0  # gait amplitude ramp-in after standing
    settle_s: float = 0.5  # physics: standing time before t = 0 (not recorded)
    attitude_gain: float = 0.0  # physics: stance-leg height correction per rad of roll/pitch (m/m/rad);
    # 0 = off; 1 cuts roll sway ~20 %, 3 tips the robot over
    # actuators
    kp: float = 200.0  # position-actuator stiffness, Nm/rad
    kv: float = 5.0  # position-actuator damping, Nm·s/rad
    control_dt: float = 0.01  # physics: gait / follower update period
    # waypoint follower
    accel_mps2: float = 0.5  # forward acceleration / deceleration limit
    max_yaw_rate: float = 0.8  # rad/s
    yaw_accel: float = 3.0  # rad/s², yaw-rate command slew limit
    yaw_gain: float = 2.5  # 1/s, yaw rate per rad of heading error
    cross_track_gain: float = 1.5  # rad of heading correction per m of lateral error (atan, clipped)
    max_cross_track_angle_deg: float = 25.0
    lateral_gain: float = 1.0  # body lateral velocity per m of lateral error, 1/s
    max_lateral_speed: float = 0.08
    turn_in_place_deg: float = 50.0  # heading error (physics) / corner angle (kinematic) to turn on the spot
    switch_distance_m: float = 0.05  # physics: go to the next segment this far before its end
    goal_tolerance_m: float = 0.05
    simplify_tolerance_m: float = 0.01  # the controller follows a Douglas–Peucker copy of the path (dense
    # planner output, staircases); errors are measured on the original
    creep_speed_mps: float = 0.08  # physics: minimum approach speed to a corner / the goal (never stalls)
    speed_adapt_gain: float = 2.0  # physics: integral gain (1/m) scaling the stride so the trunk reaches speed_mps
    # kinematic mode: gait-like motion (amplitudes are means; each walk draws ×U(0.8, 1.2))
    corner_max_deviation_m: float = 0.01  # fillet size at gentle corners
    kin_height_m: float | None = None  # trunk height; None: stand height + foot radius − typical sag
    bounce_amp_m: float = 0.0055  # sine amplitude at 2× stride frequency
    roll_amp_deg: float = 2.7  # at stride frequency
    pitch_amp_deg: float = 1.1
    yaw_jitter_deg: float = 1.75
    lateral_sway_m: float = 0.004
    noise_frac: float = 0.25  # band-limited random part, relative to each amplitude


@dataclass
class Walk:
    times: np.ndarray  # (N,) seconds, starting at 0, spacing 1/fps
    T_W_C: np.ndarray  # (N,4,4) camera-to-world, OpenCV camera axes, world z up, metres
    base_xyz: np.ndarray  # (N,3) trunk position
    base_yaw: np.ndarray  # (N,) rad
    path_xy: np.ndarray  # the waypoints it was asked to follow
    fell: bool  # trunk up-axis z < 0.5 at any time, or trunk height < 0.15 m
    tracking_error_m: np.ndarray  # (N,) distance from the trunk's xy to the polyline of the path
    reached_end: bool
    qpos: np.ndarray | None = None  # (N,19) robot qpos (free joint xyz+quat wxyz, 12 joints) for rendering
    sim_time_s: float = 0.0  # simulated duration (physics) or trajectory duration (kinematic)


# ----------------------------------------------------------------------------------------------
# model
# ----------------------------------------------------------------------------------------------
def camera_mount(
    camera_pitch_deg: float = 0.0, camera_height_offset: float = 0.0, camera_forward_offset: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(position, R) of the MuJoCo head camera in the trunk frame (camera looks along its −z, y up)."""
    p = math.radians(camera_pitch_deg)
    fwd = np.array([math.cos(p), 0.0, math.sin(p)])
    up = np.array([-math.sin(p), 0.0, math.cos(p)])
    right = np.cross(fwd, up)  # = −y_trunk
    R = np.stack([right, up, -fwd], axis=1)  # columns: camera x, y, z in trunk frame
    pos = np.array(CAMERA_MOUNT_XYZ, float) + np.array([camera_forward_offset, 0.0, camera_height_offset])
    return pos, R


def build_go2_spec(
    name: str = "go2",
    camera_name: str = "head",
    *,
    kp: float = 200.0,
    kv: float = 5.0,
    timestep: float = 0.002,
    camera_pitch_deg: float = 0.0,
    camera_height_offset: float = 0.0,
    camera_forward_offset: float = 0.0,
    floor: bool = True,
) -> mujoco.MjSpec:
    """A Go2-sized quadruped (free-floating trunk named ``name``) on a floor plane, with a head camera.

    Bodies/joints/actuators are named ``{name}_{leg}_{hip|thigh|calf}`` with legs FR, FL, RR, RL; the
    feet are geoms ``{name}_{leg}_foot``. 12 position actuators (kp, kv, Go2 torque limits) in the
    same order as the joints. Only the feet, calves and trunk collide, and only with the world.
    Angles are radians (``compiler.degree = False``)."""
    mujoco = mujoco_module(render=False)
    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.compiler.degree = False  # MjSpec / MJCF default is degrees
    spec.compiler.autolimits = True
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL

    world = spec.worldbody
    if floor:
        world.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0, 0, 0.05],
            friction=[0.9, 0.005, 0.0001],
            contype=1,
            conaffinity=1,
            rgba=[0.6, 0.6, 0.6, 1],
        )
        world.add_light(name="sun", pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)

    robot_collide = dict(contype=2, conaffinity=1)  # collide with the world, never with itself
    visual = dict(contype=0, conaffinity=0, group=1)

    trunk = world.add_body(name=name, pos=[0, 0, 0.36])
    trunk.add_freejoint(name=f"{name}_root")
    hx, hy, hz = (0.5 * s for s in TRUNK_SIZE)
    trunk.add_geom(
        name=f"{name}_trunk",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, hz],
        mass=TRUNK_MASS - 0.6,
        rgba=[0.15, 0.15, 0.17, 1],
        **robot_collide,
    )
    # head: a cylinder across the front, plus a chin sphere (visual / inertial only)
    trunk.add_geom(
        name=f"{name}_head",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.05, 0.045, 0],
        pos=[0.285, 0, 0.01],
        quat=[math.sqrt(0.5), math.sqrt(0.5), 0, 0],
        mass=0.4,
        rgba=[0.2, 0.2, 0.22, 1],
        **visual,
    )
    trunk.add_geom(
        name=f"{name}_chin",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.047, 0, 0],
        pos=[0.293, 0, -0.06],
        mass=0.2,
        rgba=[0.2, 0.2, 0.22, 1],
        **visual,
    )
    cpos, cR = camera_mount(camera_pitch_deg, camera_height_offset, camera_forward_offset)
    trunk.add_camera(name=camera_name, pos=cpos.tolist(), quat=matrix_to_quat_wxyz(cR).tolist(), fovy=70.0)
    trunk.add_site(name=f"{name}_imu", pos=[0, 0, 0])

    for i, leg in enumerate(LEG_NAMES):
        sx, sy = _LEG_SX[i], _LEG_SY[i]
        hip = trunk.add_body(name=f"{name}_{leg}_hip", pos=[sx * HIP_X, sy * HIP_Y, 0.0])
        hip.add_joint(
            name=f"{name}_{leg}_hip",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[1, 0, 0],
            range=list(ABD_RANGE),
            damping=1.0,
            armature=0.01,
        )
        hip.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.046, 0.02, 0],
            pos=[0, sy * 0.055, 0],
            quat=[math.sqrt(0.5), math.sqrt(0.5), 0, 0],
            mass=HIP_MASS,
            rgba=[0.3, 0.3, 0.32, 1],
            **visual,
        )
        thigh = hip.add_body(name=f"{name}_{leg}_thigh", pos=[0.0, sy * HIP_OFFSET, 0.0])
        thigh.add_joint(
            name=f"{name}_{leg}_thigh",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 1, 0],
            range=list(HIP_RANGE_FRONT if sx > 0 else HIP_RANGE_REAR),
            damping=1.0,
            armature=0.01,
        )
        thigh.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0, 0, -THIGH_LENGTH],
            size=[0.022, 0, 0],
            mass=THIGH_MASS,
            rgba=[0.25, 0.25, 0.27, 1],
            **visual,
        )
        calf = thigh.add_body(name=f"{name}_{leg}_calf", pos=[0.0, 0.0, -THIGH_LENGTH])
        calf.add_joint(
            name=f"{name}_{leg}_calf",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 1, 0],
            range=list(KNEE_RANGE),
            damping=1.0,
            armature=0.01,
        )
        calf.add_geom(
            name=f"{name}_{leg}_shin",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, -0.03, 0, 0, -(CALF_LENGTH - 0.035)],
            size=[0.012, 0, 0],
            mass=CALF_MASS,
            rgba=[0.35, 0.35, 0.37, 1],
            **robot_collide,
        )
        calf.add_geom(
            name=f"{name}_{leg}_foot",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[FOOT_RADIUS, 0, 0],
            pos=[0, 0, -CALF_LENGTH],
            mass=FOOT_MASS,
            friction=[0.9, 0.02, 0.01],
            condim=3,
            rgba=[0.1, 0.1, 0.1, 1],
            **robot_collide,
        )

    for leg in LEG_NAMES:
        for j, part in enumerate(("hip", "thigh", "calf")):
            act = spec.add_actuator(
                name=f"{name}_{leg}_{part}", target=f"{name}_{leg}_{part}", trntype=mujoco.mjtTrn.mjTRN_JOINT
            )
            act.set_to_position(kp=kp, kv=kv)
            act.forcelimited = True
            act.forcerange = [-TORQUE_LIMITS[j], TORQUE_LIMITS[j]]
            act.ctrllimited = False
    return spec


# ----------------------------------------------------------------------------------------------
# leg kinematics
# ----------------------------------------------------------------------------------------------
def leg_ik(p_hip: np.ndarray, legs: np.ndarray | None = None) -> np.ndarray:
    """Analytic 3-DoF IK: foot-centre positions ``(..., 4, 3)`` in the hip (abduction-joint) frames,
    trunk-aligned, to joint angles ``(..., 4, 3)`` (abduction, hip, knee; knee ≤ 0, Go2 style).

    Unreachable targets are clamped to the nearest reachable configuration."""
    p = np.asarray(p_hip, float)
    l1 = _L1 if legs is None else _L1[legs]
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    dyz2 = np.maximum(y * y + z * z - l1 * l1, 1e-8)
    zp = -np.sqrt(dyz2)
    q1 = np.arctan2(z, y) - np.arctan2(zp, l1)
    q1 = (q1 + np.pi) % (2 * np.pi) - np.pi
    r2 = x * x + zp * zp
    c3 = np.clip((r2 - THIGH_LENGTH**2 - CALF_LENGTH**2) / (2 * THIGH_LENGTH * CALF_LENGTH), -1.0, 1.0)
    q3 = -np.arccos(c3)
    q2 = np.arctan2(-x, -zp) - np.arctan2(CALF_LENGTH * np.sin(q3), THIGH_LENGTH + CALF_LENGTH * np.cos(q3))
    return np.stack([q1, q2, q3], axis=-1)


def leg_fk(q: np.ndarray) -> np.ndarray:
    """Forward kinematics matching :func:`leg_ik`: joint angles (..., 4, 3) → foot centres in hip frames."""
    q = np.asarray(q, float)
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    xp = -THIGH_LENGTH * np.sin(q2) - CALF_LENGTH * np.sin(q2 + q3)
    zp = -THIGH_LENGTH * np.cos(q2) - CALF_LENGTH * np.cos(q2 + q3)
    l1 = np.broadcast_to(_L1, q1.shape)
    y = l1 * np.cos(q1) - zp * np.sin(q1)
    z = l1 * np.sin(q1) + zp * np.cos(q1)
    return np.stack([xp, y, z], axis=-1)


def _nominal_feet(stand_height: float) -> np.ndarray:
    return np.stack([np.zeros(4), _L1, np.full(4, -stand_height)], axis=1)


class _Trot:
    """Open-loop trot: stateful foot targets in the hip frames, driven by (vx, vy, yaw rate)."""

    def __init__(self, cfg: WalkConfig, phase0: float):
        self.cfg = cfg
        self.nom = _nominal_feet(cfg.stand_height_m)
        self.feet = self.nom.copy()
        self.lift = self.nom[:, :2].copy()
        self.phase = phase0
        self.t_stance = 0.5 / cfg.gait_freq_hz  # duty 0.5
        self.was_stance = np.ones(4, bool)

    def step(self, dt: float, vx: float, vy: float, wz: float, amp: float, dz: np.ndarray | None = None) -> np.ndarray:
        """Advance the gait by ``dt``; ``amp`` ∈ [0, 1] scales the clearance (ramp-in). Returns foot targets."""
        cfg = self.cfg
        self.phase = (self.phase + cfg.gait_freq_hz * dt) % 1.0
        u = (self.phase + _GAIT_OFFSET) % 1.0
        stance = u < 0.5
        r = _HIP_POS[:, :2] + self.feet[:, :2]  # foot xy relative to the trunk centre
        vel = np.stack([vx - wz * r[:, 1], vy + wz * r[:, 0]], axis=1)  # body motion seen at each foot
        rn = _HIP_POS[:, :2] + self.nom[:, :2]
        vel_n = np.stack([vx - wz * rn[:, 1], vy + wz * rn[:, 0]], axis=1)
        # stance: the foot stays on the ground, so it moves backwards in the body frame
        self.feet[stance, :2] -= vel[stance] * dt
        self.feet[stance, 2] = self.nom[stance, 2]
        # swing: from lift-off to the Raibert touchdown point, cosine profile, sine lift
        sw = ~stance
        new_swing = sw & self.was_stance
        self.lift[new_swing] = self.feet[new_swing, :2]
        s = (u[sw] - 0.5) / 0.5
        target = self.nom[sw, :2] + vel_n[sw] * (0.5 * self.t_stance)
        blend = (0.5 - 0.5 * np.cos(np.pi * s))[:, None]
        self.feet[sw, :2] = self.lift[sw] + (target - self.lift[sw]) * blend
        self.feet[sw, 2] = self.nom[sw, 2] + amp * cfg.clearance_m * np.sin(np.pi * s)
        self.was_stance = stance
        out = self.feet.copy()
        if dz is not None:
            out[stance, 2] += dz[stance]
        return out


def _steady_gait_feet(
    cfg: WalkConfig, phase: np.ndarray, v_body: np.ndarray, wz: np.ndarray, amp: np.ndarray
) -> np.ndarray:
    """Closed-form steady-state version of :class:`_Trot` (vectorised over time, for kinematic mode)."""
    nom = _nominal_feet(cfg.stand_height_m)
    ts = 0.5 / cfg.gait_freq_hz
    u = (phase[:, None] + _GAIT_OFFSET[None, :]) % 1.0  # (N,4)
    rn = _HIP_POS[None, :, :2] + nom[None, :, :2]
    vel = np.stack(
        [v_body[:, None, 0] - wz[:, None] * rn[..., 1], v_body[:, None, 1] + wz[:, None] * rn[..., 0]], axis=-1
    )  # (N,4,2)
    stance = u < 0.5
    s_st = u / 0.5
    s_sw = (u - 0.5) / 0.5
    k = np.where(stance, 0.5 - s_st, -0.5 + (0.5 - 0.5 * np.cos(np.pi * s_sw)))
    feet = np.broadcast_to(nom, (len(phase), 4, 3)).copy()
    feet[..., :2] += vel * (ts * k)[..., None]
    feet[..., 2] += np.where(stance, 0.0, amp[:, None] * cfg.clearance_m * np.sin(np.pi * np.clip(s_sw, 0, 1)))
    return feet


# ----------------------------------------------------------------------------------------------
# path geometry helpers
# ----------------------------------------------------------------------------------------------
def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _clean_waypoints(waypoints_xy: np.ndarray) -> np.ndarray:
    wp = np.asarray(waypoints_xy, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) < 2:
        raise ValueError("waypoints_xy must be (M>=2, 2)")
    keep = np.ones(len(wp), bool)
    keep[1:] = np.linalg.norm(np.diff(wp, axis=0), axis=1) > 1e-6
    wp = wp[keep]
    if len(wp) < 2:
        raise ValueError("waypoints_xy has zero length")
    return wp


def simplify_polyline(wp: np.ndarray, tol: float) -> np.ndarray:
    """Douglas–Peucker simplification (keeps the end points); ``tol`` ≤ 0 returns a copy."""
    wp = np.asarray(wp, float)
    if tol <= 0 or len(wp) <= 2:
        return wp.copy()
    keep = np.zeros(len(wp), bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(wp) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = wp[i], wp[j]
        ab = b - a
        L2 = float(ab @ ab)
        rel = wp[i + 1 : j] - a
        if L2 < 1e-12:
            dist = np.linalg.norm(rel, axis=1)
        else:
            t = np.clip(rel @ ab / L2, 0.0, 1.0)
            dist = np.linalg.norm(rel - t[:, None] * ab, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tol:
            m = i + 1 + k
            keep[m] = True
            stack.append((i, m))
            stack.append((m, j))
    return wp[keep]


def polyline_distance(points_xy: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance from each point (N,2) to the polyline (M,2)."""
    p = np.asarray(points_xy, float).reshape(-1, 2)
    a = polyline[:-1][None]
    b = polyline[1:][None]
    ab = b - a
    t = np.clip(np.sum((p[:, None] - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0, 1)
    d = np.linalg.norm(p[:, None] - (a + t[..., None] * ab), axis=-1)
    return d.min(axis=1)


def _rpy_to_mat(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), vectorised → (N,3,3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty(np.shape(roll) + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def _camera_poses(base_xyz: np.ndarray, R_W_B: np.ndarray, cfg: WalkConfig) -> np.ndarray:
    cpos, cR = camera_mount(cfg.camera_pitch_deg, cfg.camera_height_offset, cfg.camera_forward_offset)
    return make_T(R_W_B @ (cR @ _CV_FROM_MJ), base_xyz + R_W_B @ cpos)


# ----------------------------------------------------------------------------------------------
# physics mode
# ----------------------------------------------------------------------------------------------
class _Follower:
    """Segment-by-segment polyline follower producing (vx, vy, yaw rate) body commands."""

    def __init__(self, wp: np.ndarray, cfg: WalkConfig):
        self.wp = wp
        self.cfg = cfg
        d = np.diff(wp, axis=0)
        self.L = np.linalg.norm(d, axis=1)
        self.u = d / self.L[:, None]
        self.psi = np.arctan2(d[:, 1], d[:, 0])
        turn = np.abs(_wrap(np.diff(self.psi))) if len(self.psi) > 1 else np.zeros(0)
        # speed allowed at the end of each segment (0 at the goal and at sharp corners)
        vc = cfg.speed_mps * np.clip(np.cos(turn), 0.0, 1.0) ** 2
        vc[turn > math.radians(cfg.turn_in_place_deg)] = 0.0
        self.v_end = np.append(vc, 0.0)
        self.seg = 0
        self.reached = False
        self.v = 0.0
        self.vy = 0.0
        self.w = 0.0

    def command(self, xy: np.ndarray, yaw: float, dt: float) -> tuple[float, float, float]:
        cfg = self.cfg
        n = len(self.L)
        while True:
            rel = xy - self.wp[self.seg]
            s = float(rel @ self.u[self.seg])
            if self.seg < n - 1 and s >= self.L[self.seg] - cfg.switch_distance_m:
                self.seg += 1
                continue
            break
        i = self.seg
        u = self.u[i]
        e = float(u[0] * rel[1] - u[1] * rel[0])  # signed lateral error, left positive
        remaining = self.L[i] - s
        if i == n - 1:
            dist_goal = float(np.linalg.norm(xy - self.wp[-1]))
            if dist_goal < cfg.goal_tolerance_m or remaining <= 0.0:
                self.reached = True
        ct = math.atan(cfg.cross_track_gain * e)
        ct = max(-math.radians(cfg.max_cross_track_angle_deg), min(math.radians(cfg.max_cross_track_angle_deg), ct))
        psi_d = self.psi[i] - ct
        err = float(_wrap(psi_d - yaw))
        # speed: cruise, cos² of the heading error, stop to turn on the spot, decelerate before corners / goal
        v_t = cfg.speed_mps * max(0.0, math.cos(err)) ** 2
        if abs(err) > math.radians(cfg.turn_in_place_deg):
            v_t = 0.0
        # brake towards the upcoming vertices themselves (the switch comes a little earlier)
        d_brake = max(0.0, remaining)
        v_brake = math.sqrt(self.v_end[i] ** 2 + 2.0 * cfg.accel_mps2 * d_brake)
        j = i + 1
        while j < n and d_brake < 1.5:
            d_brake += self.L[j]
            v_brake = min(v_brake, math.sqrt(self.v_end[j] ** 2 + 2.0 * cfg.accel_mps2 * d_brake))
            j += 1
        v_t = min(v_t, max(cfg.creep_speed_mps, v_brake))
        if self.reached:
            v_t = 0.0
        dv = cfg.accel_mps2 * dt
        self.v += max(-2 * dv, min(dv, v_t - self.v))
        # lateral correction: small body-lateral velocity towards the polyline
        n_left = np.array([-u[1], u[0]])
        vcorr = -cfg.lateral_gain * e
        vcorr = max(-cfg.max_lateral_speed, min(cfg.max_lateral_speed, vcorr))
        body_left = np.array([-math.sin(yaw), math.cos(yaw)])
        vy_t = vcorr * float(n_left @ body_left) if not self.reached else 0.0
        self.vy += max(-dv, min(dv, vy_t - self.vy))
        # yaw rate: heading feedback, clipped and slew-limited
        w_t = max(-cfg.max_yaw_rate, min(cfg.max_yaw_rate, cfg.yaw_gain * err))
        if self.reached:
            w_t = 0.0
        dw = cfg.yaw_accel * dt
        self.w += max(-dw, min(dw, w_t - self.w))
        return self.v, self.vy, self.w


def _walk_physics(
    wp: np.ndarray, rng: np.random.Generator, cfg: WalkConfig, start_yaw: float, max_time_s: float
) -> Walk:
    mujoco = mujoco_module(render=False)
    spec = build_go2_spec(
        "go2",
        "head",
        kp=cfg.kp,
        kv=cfg.kv,
        timestep=cfg.timestep,
        camera_pitch_deg=cfg.camera_pitch_deg,
        camera_height_offset=cfg.camera_height_offset,
        camera_forward_offset=cfg.camera_forward_offset,
    )
    m = spec.compile()
    d = mujoco.MjData(m)
    dt = m.opt.timestep
    n_ctrl = max(1, int(round(cfg.control_dt / dt)))
    dt_c = n_ctrl * dt

    trot = _Trot(cfg, phase0=float(rng.choice([0.0, 0.5])) + float(rng.uniform(0.0, 0.05)))
    q_stand = leg_ik(trot.nom).ravel()
    half = 0.5 * start_yaw
    d.qpos[:3] = [wp[0, 0], wp[0, 1], cfg.stand_height_m + FOOT_RADIUS + 0.003]
    d.qpos[3:7] = [math.cos(half), 0.0, 0.0, math.sin(half)]
    d.qpos[7:19] = q_stand
    d.ctrl[:] = q_stand
    mujoco.mj_forward(m, d)
    n_settle = int(round(cfg.settle_s / dt))
    if n_settle:
        mujoco.mj_step(m, d, nstep=n_settle)

    follower = _Follower(wp, cfg)
    frame_dt = 1.0 / cfg.fps
    n_max = int(math.floor(max_time_s * cfg.fps + 1e-9)) + 1
    qpos_rec = np.zeros((n_max, m.nq))
    fell = bool(quats_wxyz_to_matrices(d.qpos[3:7])[2, 2] < 0.5 or d.qpos[2] < 0.15)  # collapsed standing
    k_frame = 0
    k_step = 0  # physics steps since t = 0
    next_ctrl = 0
    stop_after_frame = False
    n_frames = 0
    ramp = max(cfg.ramp_s, 1e-6)
    stride_gain, v_filt = 1.0, 0.0
    while k_frame < n_max:
        frame_step = int(round(k_frame * frame_dt / dt))
        # control ticks up to (and including) this frame's step
        while next_ctrl <= frame_step:
            if next_ctrl > k_step:
                mujoco.mj_step(m, d, nstep=next_ctrl - k_step)
                k_step = next_ctrl
            q = d.qpos
            R_W_B = quats_wxyz_to_matrices(q[3:7])  # the trunk's orientation (MuJoCo keeps q unit)
            if R_W_B[2, 2] < 0.5 or q[2] < 0.15:  # trunk z axis tilted past 60°, or trunk down
                fell = True
            yaw = math.atan2(R_W_B[1, 0], R_W_B[0, 0])
            vx, vy, wz = follower.command(q[:2].copy(), yaw, dt_c)
            amp = min(1.0, k_step * dt / ramp)
            # slow stride-gain adaptation: an open-loop trot slips, so the trunk is slower than the feet
            v_fwd = math.cos(yaw) * d.qvel[0] + math.sin(yaw) * d.qvel[1]
            v_filt += (v_fwd - v_filt) * (dt_c / 0.5)
            if cfg.speed_adapt_gain and vx > 0.05 and amp >= 1.0:
                stride_gain += cfg.speed_adapt_gain * (vx - v_filt) * dt_c
                stride_gain = min(1.5, max(0.8, stride_gain))
            vx *= stride_gain
            dz = None
            if cfg.attitude_gain:
                roll = math.atan2(R_W_B[2, 1], R_W_B[2, 2])
                pitch = math.asin(max(-1.0, min(1.0, -R_W_B[2, 0])))
                r = _HIP_POS + trot.feet
                dz = cfg.attitude_gain * (roll * r[:, 1] - pitch * r[:, 0])
            feet = trot.step(dt_c, vx * amp, vy * amp, wz * amp, amp, dz)
            d.ctrl[:] = leg_ik(feet).ravel()
            next_ctrl += n_ctrl
            if fell or follower.reached:
                stop_after_frame = True
        if frame_step > k_step:
            mujoco.mj_step(m, d, nstep=frame_step - k_step)
            k_step = frame_step
        qpos_rec[k_frame] = d.qpos
        n_frames = k_frame + 1
        k_frame += 1
        if stop_after_frame:
            break
    qpos_rec = qpos_rec[:n_frames].copy()
    base = qpos_rec[:, :3].copy()
    R = quats_wxyz_to_matrices(qpos_rec[:, 3:7], normalise=True)
    fell = bool(fell or np.any(R[:, 2, 2] < 0.5) or np.any(base[:, 2] < 0.15))
    R_raw = quats_wxyz_to_matrices(qpos_rec[:, 3:7])
    yaw = np.arctan2(R_raw[:, 1, 0], R_raw[:, 0, 0])
    times = np.arange(n_frames) * frame_dt
    return Walk(
        times=times,
        T_W_C=_camera_poses(base, R, cfg),
        base_xyz=base,
        base_yaw=yaw,
        path_xy=wp.copy(),
        fell=fell,
        tracking_error_m=polyline_distance(base[:, :2], wp),
        reached_end=bool(follower.reached and not fell),
        qpos=qpos_rec,
        sim_time_s=k_step * dt,
    )


# ----------------------------------------------------------------------------------------------
# kinematic mode
# ----------------------------------------------------------------------------------------------
def _turn_profile(dyaw: float, wmax: float, alpha: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Yaw-on-the-spot profile with rate ≤ ``wmax`` and acceleration ≤ ``alpha`` (trapezoidal rate).
    Returns sample times (excluding 0) and yaw increments reaching ``dyaw`` at the end."""
    A = abs(dyaw)
    if wmax * wmax / alpha <= A:
        ta = wmax / alpha
        T = A / wmax + ta
    else:
        ta = math.sqrt(A / alpha)
        T = 2 * ta
    wp = alpha * ta
    n = max(2, int(math.ceil(T / dt)))
    t = np.arange(1, n + 1) * (T / n)
    ang = np.where(
        t < ta,
        0.5 * alpha * t * t,
        np.where(t <= T - ta, 0.5 * alpha * ta * ta + wp * (t - ta), A - 0.5 * alpha * (T - t) ** 2),
    )
    ang[-1] = A
    return t, math.copysign(1.0, dyaw) * ang


def _point_at(wp: np.ndarray, cum: np.ndarray, s: float) -> np.ndarray:
    s = min(max(s, 0.0), float(cum[-1]))
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(wp) - 2))
    f = (s - cum[i]) / max(cum[i + 1] - cum[i], 1e-12)
    return wp[i] + (wp[i + 1] - wp[i]) * f


def _kinematic_track(
    wp: np.ndarray,
    cfg: WalkConfig,
    start_yaw: float,
    ds: float = 0.005,
    dt_turn: float = 0.01,
    yaw_window_m: float = 0.1,
    corner_chord_m: float = 0.15,
):
    """Time-parameterised base track (t, x, y, yaw unwrapped) that follows the polyline exactly apart
    from small fillets (≤ ``corner_max_deviation_m``) at gentle corners; at sharp corners (the path's
    direction over ±``corner_chord_m`` turns by more than ``turn_in_place_deg``) it stops and turns
    on the spot (yaw rate ≤ ``max_yaw_rate``, yaw acceleration ≤ ``yaw_accel``). The body yaw is the path tangent
    smoothed over ±``yaw_window_m`` of arc length (so it ignores tiny zig-zags); the speed is limited
    by the acceleration and by ``max_yaw_rate`` on the smoothed yaw."""
    v_cruise, a, wmax = cfg.speed_mps, cfg.accel_mps2, cfg.max_yaw_rate
    d = np.diff(wp, axis=0)
    L = np.linalg.norm(d, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(L)])
    psi = np.arctan2(d[:, 1], d[:, 0])
    nseg = len(L)
    turn = _wrap(np.diff(psi)) if nseg > 1 else np.zeros(0)
    tip = math.radians(cfg.turn_in_place_deg)
    tl = np.zeros(nseg + 1)  # fillet tangent length at each vertex (0: none)
    radius = np.zeros(nseg + 1)
    sharp = np.zeros(nseg + 1, bool)  # stop and turn on the spot at this vertex
    for j in range(1, nseg):
        ad = abs(float(turn[j - 1]))
        if ad < 1e-6:
            continue
        before = _point_at(wp, cum, cum[j] - corner_chord_m)
        after = _point_at(wp, cum, cum[j] + corner_chord_m)
        c_in, c_out = wp[j] - before, after - wp[j]
        chord_turn = abs(float(_wrap(math.atan2(c_out[1], c_out[0]) - math.atan2(c_in[1], c_in[0]))))
        if chord_turn > tip:
            sharp[j] = True
            continue
        r = cfg.corner_max_deviation_m / (1.0 - math.cos(ad / 2)) if ad < math.pi - 1e-6 else 0.0
        r = min(r, 0.45 * min(L[j - 1], L[j]) / math.tan(ad / 2), 2.0)
        if r < 1e-3:  # a spike the fillet cannot round: stop and turn instead
            sharp[j] = True
            continue
        radius[j] = r
        tl[j] = r * math.tan(ad / 2)

    xs, ys, hs, vl = [wp[0, 0]], [wp[0, 1]], [psi[0]], [0.0]
    stop_idx = [0]  # sample indices where it may turn on the spot (start, sharp corners)
    for i in range(nseg):
        u = d[i] / L[i]
        p0 = wp[i] + u * tl[i]
        p1 = wp[i + 1] - u * tl[i + 1]
        n = max(1, int(math.ceil(float(np.linalg.norm(p1 - p0)) / ds)))
        f = np.arange(1, n + 1) / n
        xs.extend(p0[0] + (p1[0] - p0[0]) * f)
        ys.extend(p0[1] + (p1[1] - p0[1]) * f)
        hs.extend([psi[i]] * n)
        vl.extend([v_cruise] * n)
        j = i + 1
        if j >= nseg:
            break
        if radius[j] > 0:
            dj = float(turn[j - 1])
            r = radius[j]
            sgn = 1.0 if dj > 0 else -1.0
            c = p1 + np.array([-math.sin(psi[i]), math.cos(psi[i])]) * sgn * r
            na = max(2, int(math.ceil(abs(dj) * r / ds)))
            h = psi[i] + dj * np.arange(1, na + 1) / na
            ang = h - sgn * math.pi / 2
            xs.extend(c[0] + r * np.cos(ang))
            ys.extend(c[1] + r * np.sin(ang))
            hs.extend(h)
            vl.extend([v_cruise] * na)
        elif sharp[j]:
            vl[-1] = 0.0
            stop_idx.append(len(xs) - 1)
    vl[-1] = 0.0
    stop_idx.append(len(xs) - 1)
    xs, ys, vlim = np.asarray(xs), np.asarray(ys), np.asarray(vl)
    hs = np.unwrap(np.asarray(hs))
    seg_ds = np.hypot(np.diff(xs), np.diff(ys))

    # smooth the yaw within each stop-free span; limit the speed by the smoothed yaw rate
    half = max(1, int(round(yaw_window_m / ds)))
    ker = np.ones(2 * half + 1) / (2 * half + 1)
    hsm = hs.copy()
    bounds = sorted(set(stop_idx))
    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        lo = k0 + 1 if k0 in stop_idx[1:-1] else k0
        span = hs[lo : k1 + 1]
        if len(span) > 2:
            hsm[lo : k1 + 1] = np.convolve(np.pad(span, half, mode="edge"), ker, mode="valid")
    dpsi = np.abs(np.diff(hsm))
    same_span = np.ones(len(dpsi), bool)
    for k in stop_idx[1:-1]:
        same_span[k] = False
    kappa = np.where(same_span & (seg_ds > 1e-9), dpsi / np.maximum(seg_ds, 1e-9), 0.0)
    vk = np.minimum(v_cruise, 0.9 * wmax / np.maximum(kappa, 1e-9))
    vlim[:-1] = np.minimum(vlim[:-1], vk)
    vlim[1:] = np.minimum(vlim[1:], vk)
    for k in stop_idx:
        vlim[k] = 0.0
    v = vlim.copy()
    for k in range(1, len(v)):
        v[k] = min(v[k], math.sqrt(v[k - 1] ** 2 + 2 * a * seg_ds[k - 1]))
    for k in range(len(v) - 2, -1, -1):
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2 * a * seg_ds[k]))
    vm = v[:-1] + v[1:]
    dts = np.where(seg_ds > 0, 2 * seg_ds / np.maximum(vm, 1e-9), 0.0)

    # yaw changes on the spot: at the start (from start_yaw) and at sharp corners
    turns = {0: float(_wrap(hsm[0] - start_yaw))}
    for k in stop_idx[1:-1]:
        turns[k] = float(hsm[k + 1] - hsm[k])
    T, X, Y, H = [], [], [], []
    t = 0.0
    cur = hsm[0] - turns[0]
    for k in range(len(xs)):
        if k > 0:
            t += dts[k - 1]
            cur = hsm[k]
        T.append(t)
        X.append(xs[k])
        Y.append(ys[k])
        H.append(cur)
        dyaw = turns.get(k, 0.0)
        if abs(dyaw) > 1e-4:
            tq, aq = _turn_profile(dyaw, wmax, cfg.yaw_accel, dt_turn)
            T.extend(t + tq)
            X.extend([xs[k]] * len(tq))
            Y.extend([ys[k]] * len(tq))
            H.extend(cur + aq)
            t += float(tq[-1])
    return np.array(T), np.array(X), np.array(Y), np.array(H)


def _smooth_noise(rng: np.random.Generator, n: int, dt: float, tau: float) -> np.ndarray:
    """Unit-variance band-limited noise (AR(1) filtered twice)."""
    a = math.exp(-dt / tau)
    x = rng.standard_normal(n + 200)
    out = np.empty_like(x)
    for _ in range(2):
        acc = 0.0
        for i in range(len(x)):
            acc = a * acc + math.sqrt(1 - a * a) * x[i]
            out[i] = acc
        x = out.copy()
    x = x[200:]
    s = x.std()
    return x / s if s > 0 else x


def _walk_kinematic(
    wp: np.ndarray, rng: np.random.Generator, cfg: WalkConfig, start_yaw: float, max_time_s: float
) -> Walk:
    tt, tx, ty, th = _kinematic_track(wp, cfg, start_yaw)
    t_end = float(tt[-1])
    reached = t_end <= max_time_s + 1e-9
    t_stop = min(t_end, max_time_s)
    n = int(math.ceil(t_stop * cfg.fps - 1e-9)) + 1
    if not reached:
        n = int(math.floor(max_time_s * cfg.fps + 1e-9)) + 1
    times = np.arange(n) / cfg.fps
    tc = np.minimum(times, t_end)
    x = np.interp(tc, tt, tx)
    y = np.interp(tc, tt, ty)
    yaw_path = np.interp(tc, tt, th)

    # body velocity (for the leg animation) from a fine resampling of the track
    h = 1e-2
    xp, yp, hp = (np.interp(np.minimum(tc + h, t_end), tt, arr) for arr in (tx, ty, th))
    xm, ym, hm = (np.interp(np.maximum(tc - h, 0.0), tt, arr) for arr in (tx, ty, th))
    span = np.minimum(tc + h, t_end) - np.maximum(tc - h, 0.0)
    span = np.where(span > 0, span, 1.0)
    vw = np.stack([(xp - xm) / span, (yp - ym) / span], axis=1)
    wz = (hp - hm) / span
    cy, sy = np.cos(yaw_path), np.sin(yaw_path)
    v_body = np.stack([cy * vw[:, 0] + sy * vw[:, 1], -sy * vw[:, 0] + cy * vw[:, 1]], axis=1)

    # gait-like motion: random phases and amplitude factors from rng
    f = cfg.gait_freq_hz
    phase0 = float(rng.uniform(0, 1))
    ph = rng.uniform(0, 2 * np.pi, size=5)
    gain = rng.uniform(0.8, 1.2, size=5)
    amp = np.clip(times / max(cfg.ramp_s, 1e-6), 0.0, 1.0)
    moving = (times <= t_end + 0.5 / cfg.fps).astype(float)
    amp = amp * moving
    w = 2 * np.pi * f * times
    dt_f = 1.0 / cfg.fps
    noise = np.stack([_smooth_noise(rng, n, dt_f, 0.3) for _ in range(5)]) * cfg.noise_frac
    bounce = cfg.bounce_amp_m * gain[0] * (np.sin(2 * w + ph[0]) + noise[0])
    roll = math.radians(cfg.roll_amp_deg) * gain[1] * (np.sin(w + ph[1]) + noise[1])
    pitch = math.radians(cfg.pitch_amp_deg) * gain[2] * (np.sin(w + ph[2]) + noise[2])
    yaw_j = math.radians(cfg.yaw_jitter_deg) * gain[3] * (np.sin(w + ph[3]) + noise[3])
    lat = cfg.lateral_sway_m * gain[4] * (np.sin(w + ph[4]) + noise[4])
    z0 = cfg.kin_height_m if cfg.kin_height_m is not None else cfg.stand_height_m + FOOT_RADIUS - _KIN_SAG
    base = np.stack([x - sy * lat * amp, y + cy * lat * amp, z0 + bounce * amp], axis=1)
    yaw = yaw_path + yaw_j * amp
    R = _rpy_to_mat(roll * amp, pitch * amp, yaw)

    # legs: steady-state gait with the track's body velocity, same IK as physics mode
    phase = (phase0 + f * times) % 1.0
    feet = _steady_gait_feet(cfg, phase, v_body, wz, amp)
    qj = leg_ik(feet).reshape(n, 12)
    qpos = np.concatenate([base, matrix_to_quat_wxyz(R), qj], axis=1)
    return Walk(
        times=times,
        T_W_C=_camera_poses(base, R, cfg),
        base_xyz=base,
        base_yaw=_wrap(yaw),
        path_xy=wp.copy(),
        fell=False,
        tracking_error_m=polyline_distance(base[:, :2], wp),
        reached_end=bool(reached),
        qpos=qpos,
        sim_time_s=float(times[-1]),
    )


# ----------------------------------------------------------------------------------------------
# public entry point
# ----------------------------------------------------------------------------------------------
def walk_path(
    waypoints_xy: np.ndarray,
    rng: np.random.Generator,
    config: WalkConfig = WalkConfig(),
    start_yaw: float | None = None,
    max_time_s: float | None = None,
) -> Walk:
    """Walk the robot along the polyline ``waypoints_xy`` (M,2) starting at its first point.

    ``start_yaw`` defaults to the direction of the first segment. ``max_time_s`` defaults to
    3 × (path length / speed) + 10 s per waypoint + 10 s. The returned camera trajectory is
    sampled at ``config.fps`` from t = 0 (the start of the walk, after standing still)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator")
    cfg = config
    if cfg.fps <= 0 or cfg.speed_mps <= 0 or cfg.timestep <= 0:
        raise ValueError("fps, speed_mps and timestep must be positive")
    wp_in = _clean_waypoints(waypoints_xy)
    wp = simplify_polyline(wp_in, cfg.simplify_tolerance_m)
    d = np.diff(wp, axis=0)
    psi0 = math.atan2(d[0, 1], d[0, 0])
    yaw0 = psi0 if start_yaw is None else float(start_yaw)
    if max_time_s is None:
        length = float(np.linalg.norm(d, axis=1).sum())
        max_time_s = 3.0 * length / cfg.speed_mps + 10.0 * len(wp) + 10.0
    if cfg.mode == "physics":
        walk = _walk_physics(wp, rng, cfg, yaw0, float(max_time_s))
    elif cfg.mode == "kinematic":
        walk = _walk_kinematic(wp, rng, cfg, yaw0, float(max_time_s))
    else:
        raise ValueError(f"unknown mode {cfg.mode!r} (expected 'physics' or 'kinematic')")
    walk.path_xy = np.array(waypoints_xy, dtype=np.float64)
    walk.tracking_error_m = polyline_distance(walk.base_xyz[:, :2], wp_in)
    return walk


def camera_motion_stats(walk: Walk, gait_freq_hz: float = 2.0, skip_s: float = 1.5) -> dict:
    """Camera bounce / sway statistics over the walk (after ``skip_s``): high-passed by removing a
    moving average over one stride period. Returns metres and degrees."""
    T = walk.T_W_C
    fps = 1.0 / (walk.times[1] - walk.times[0]) if len(walk.times) > 1 else 1.0
    k0 = int(round(skip_s * fps))
    # camera orientation as yaw/pitch/roll of the camera's forward (z) and right (x) axes
    fwd = T[:, :3, 2]
    right = T[:, :3, 0]
    pitch = np.degrees(np.arcsin(np.clip(fwd[:, 2], -1, 1)))
    roll = np.degrees(np.arcsin(np.clip(-right[:, 2], -1, 1)))
    yaw = np.degrees(np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0])))
    z = T[:, 2, 3]
    win = max(1, int(round(fps / gait_freq_hz)))

    def hp(x):
        x = x[k0:]
        if len(x) < win + 2:
            return x - x.mean()
        ker = np.ones(win) / win
        pad = np.pad(x, (win // 2, win - 1 - win // 2), mode="edge")
        return x - np.convolve(pad, ker, mode="valid")

    zs, rs, ps, ys = hp(z), hp(roll), hp(pitch), hp(yaw)
    return {
        "height_mean_m": float(z[k0:].mean()) if len(z) > k0 else float("nan"),
        "bounce_std_m": float(zs.std()),
        "roll_std_deg": float(rs.std()),
        "pitch_std_deg": float(ps.std()),
        "yaw_jitter_std_deg": float(ys.std()),
        "roll_mean_deg": float(roll[k0:].mean()),
        "pitch_mean_deg": float(pitch[k0:].mean()),
    }
