"""`coquad generate`: the simulated split, scene by scene, into dataset format 1.

Per scene (one `SeedSequence`, a named child stream per stage):
world (a procedural layout built into MuJoCo, or a scanned scene loaded with trimesh and rendered
with pyrender: `make_world`) → paired paths → each robot walks its path (physics trot by default) →
mapping frames and held-out query views sampled from the walk → RGB, z-depth, instance ids,
class-agnostic masks2d → poses in each robot's own local frame → queries (when the query
generator exists) → an atomic scene folder. One task per scene, run by an executor (this
process, `--workers N` processes, or a Ray cluster: coquad.executor, docs/SCALING.md); `--shard
i/n` and `--resume` let a split be made in pieces; the manifest is rewritten over every finished
scene at the end, by the driver.
"""

from __future__ import annotations

import fcntl
import math
import platform
import shutil
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from coquad import __version__
from coquad.dataset import (
    MANIFEST,
    AgentInfo,
    Camera,
    Instance,
    SceneInfo,
    SceneTruth,
    SceneWriter,
    is_finished_scene,
    random_local_frame,
    shuffled_segments,
    write_manifest,
)
from coquad.errors import CoquadError
from coquad.geometry import SE3, axis_angle_rotation, invert_T, project_points, transform_points
from coquad.io import Trajectory, check_output_folder
from sim_scenes.splits import SceneDef, scenes_of

#: named random streams of a scene; a stream added at the end leaves the others unchanged
STAGES = ("layout", "materials", "paths", "gait", "frames", "queries", "sensor")
#: An object is in a robot's map (decides local vs cooperative queries) when it is visible with at
#: least this many pixels (at 640×480; scaled with the image area) ...
SEEN_MIN_PX = 400
#: ... in at least this fraction of its mapping frames (5 %: 10 of 200).
SEEN_MIN_FRAME_FRACTION = 0.05
GENERATOR_NAME = "coquad.sim_scenes"
#: The view-angle rule (docs/GENERATION.md, "Known limits"): at least this many shared objects must be seen by
#: the two robots from view directions ≥ WIDE_VIEW_DEG apart: these are where left and right flip
#: between the robots, which view-conditioned cooperative queries are about. Not every shared object:
#: one against a side wall is seen by both robots from the same side whatever the paths do.
MIN_WIDE_SHARED = 3
WIDE_VIEW_DEG = 90.0
#: A scene whose paths miss the rule is re-planned (a new paths stream, everything after it redrawn)
#: up to this many times; attempt 0 is the plain seed, so scenes that pass at once are unchanged.
MAX_PATH_ATTEMPTS = 4
#: With more than two robots every pair of the overlap graph must meet the rule, and a miss is
#: found before any image is rendered (a pass of instance maps alone): up to this many attempts
#: (the four-robot sim/S5 at 40 frames a robot first passes on attempt 23; 12 until issue 24's
#: second landing, so a scene that passed then is unchanged).
MAX_PATH_ATTEMPTS_MANY = 40
#: Robots per scene (`--agents`): named A, B, C, … (A is the reference frame).
MIN_AGENTS, MAX_AGENTS = 2, 8
AGENT_LETTERS = "ABCDEFGH"


def agent_names(n: int) -> tuple[str, ...]:
    """The names of `n` agents: A, B, C, …"""
    return tuple(AGENT_LETTERS[:n])


def max_path_attempts(n_agents: int) -> int:
    """How many path plans a scene of `n_agents` robots may try for the view-angle rule."""
    return MAX_PATH_ATTEMPTS if n_agents == 2 else MAX_PATH_ATTEMPTS_MANY


class GenerateError(CoquadError):
    """A scene that could not be generated."""


def max_query_views(frames: int) -> int:
    """The most held-out query views `frames` mapping frames leave room for: query views sit
    strictly between two consecutive mapping frames, at most one per gap (`query_view_samples`)."""
    return max(0, frames - 1)


@dataclass(frozen=True)
class GenerateConfig:
    frames: int = 200  # mapping frames per agent
    query_views: int = 10  # held-out query views per agent
    width: int = 640
    height: int = 480
    fovy_deg: float = 58.0  # vertical field of view (a D435i colour camera is ~42°–58°)
    motion: str = "physics"  # physics | kinematic
    seed: int = 0
    shadows: bool = True
    camera_pitch_deg: float = 5.0
    sensor: str = "ideal"  # the camera model (sim_scenes.sensors): ideal | d435i
    sensor_set: tuple = ()  # (name, value) parameter overrides of the model
    agents: int = 2  # robots per scene, A, B, C, … (MIN_AGENTS–MAX_AGENTS)

    def __post_init__(self) -> None:
        from sim_scenes.sensors import make_sensor

        if isinstance(self.agents, bool) or not isinstance(self.agents, int):
            raise GenerateError(f"agents must be an integer {MIN_AGENTS}–{MAX_AGENTS}, got {self.agents!r}")
        if not MIN_AGENTS <= self.agents <= MAX_AGENTS:
            raise GenerateError(f"agents must be {MIN_AGENTS}–{MAX_AGENTS}, got {self.agents}")
        make_sensor(self.sensor, dict(self.sensor_set))  # a SensorError (one line) before any scene
        # refused here, before any scene is started: the frame sampler cannot meet these
        if self.frames < 2:
            raise GenerateError(f"frames must be ≥ 2, got {self.frames}")
        if not 1 <= self.query_views <= max_query_views(self.frames):
            raise GenerateError(
                f"query_views must be 1–{max_query_views(self.frames)} with {self.frames} frames "
                f"(one between each two mapping frames), got {self.query_views}"
            )

    def to_json(self) -> dict:
        out = asdict(self)
        if self.agents == 2:
            del out["agents"]  # two robots: the config as it was before --agents existed
        return out

    def sensor_model(self):
        from sim_scenes.sensors import make_sensor

        return make_sensor(self.sensor, dict(self.sensor_set))


def stage_rngs(scene: SceneDef, seed: int, attempt: int = 0) -> dict[str, np.random.Generator]:
    """One generator per named stage, from `SeedSequence([seed, scene seed])` (docs/GENERATION.md,
    "Pipeline": a stage changed does not shift the others).

    A re-planning `attempt` > 0 keeps the layout and materials streams and redraws the stages from
    the paths on, from `SeedSequence([seed, scene seed, attempt])`."""
    ss = np.random.SeedSequence([int(seed), int(scene.seed)])
    rngs = {name: np.random.default_rng(child) for name, child in zip(STAGES, ss.spawn(len(STAGES)))}
    if attempt:
        later = STAGES[STAGES.index("paths") :]
        ss2 = np.random.SeedSequence([int(seed), int(scene.seed), int(attempt)])
        rngs.update({name: np.random.default_rng(child) for name, child in zip(later, ss2.spawn(len(later)))})
    return rngs


class _ViewRuleMissed(GenerateError):
    """The paths of one attempt gave too few shared objects seen from directions ≥ 90° apart."""


@dataclass
class World:
    """What a scene's generation walks through and renders, whichever kind of scene it is.

    `layout`: the objects (id, category, attributes, `obb()`, parent, `to_json()`), the room
    (`to_json()`, `split_axis`) and `occupancy()` for the planner (a `sim_scenes.layout.Layout`, or
    a `sim_scenes.scanned.floor.ScannedLayout`); `renderer(width, height, fovy_deg, shadows)`
    gives a `SceneRenderer` or a `MeshRenderer` (one interface); `floor_z` is the height of the
    floor the robots walk on (0 in a procedural room)."""

    kind: str  # procedural | scanned
    layout: object
    renderer: object  # Callable[[int, int, float, bool], renderer]
    floor_z: float = 0.0
    info: dict = field(default_factory=dict)


def make_world(scene: SceneDef, rngs: dict, buffer_size: tuple[int, int]) -> World:
    """The scene's world: a procedural layout (from the layout and materials streams) built into
    MuJoCo, or the scanned scene `scene.source` loaded (sim_scenes.scanned)."""
    if scene.format is not None:
        from sim_scenes.render_pyrender import MeshRenderer

        layout = _scanned_layout(scene.source, scene.format, scene.up, scene.name)
        faces = layout.instance_of_face()
        return World(
            "scanned",
            layout,
            lambda W, H, fovy, shadows: MeshRenderer(layout.scene, W, H, fovy, faces, shadows=shadows),
            layout.room.floor_z,
            {"scanned": layout.scene.summary()},
        )
    from sim_scenes.build import build_scene
    from sim_scenes.layout import make_layout
    from sim_scenes.render import SceneRenderer

    layout = make_layout(rngs["layout"], scene.room_type)
    built = build_scene(layout, rngs["materials"], *buffer_size)
    return World(
        "procedural",
        layout,
        lambda W, H, fovy, shadows: SceneRenderer(built.model, W, H, fovy, built.instance_of_geom, shadows=shadows),
    )


_SCANNED_CACHE: dict = {}


def _scanned_layout(source: str, fmt: str, up: str | None, name: str):
    """A scanned scene loaded once per process (re-planned attempts and the scenes of one worker
    reuse it: a Replica mesh takes seconds to read)."""
    from sim_scenes.scanned import load_scanned
    from sim_scenes.scanned.floor import ScannedLayout

    key = (str(source), fmt, up, name)
    if key not in _SCANNED_CACHE:
        _SCANNED_CACHE.clear()  # one scene at a time: meshes are large
        _SCANNED_CACHE[key] = ScannedLayout.from_scene(load_scanned(source, fmt, name, up))
    return _SCANNED_CACHE[key]


def _attributes(o) -> dict:
    """An object's attributes (colour, material, size) from a procedural or a scanned object."""
    return dict(o.attributes) if hasattr(o, "attributes") else dict(o.asset.attributes)


def widest_view_angle_deg(cam_xy_A: np.ndarray, cam_xy_B: np.ndarray, centre_xy: np.ndarray) -> float:
    """The widest angle (deg, 0–180) between a view direction of A and one of B onto an object.

    A view direction is the unit vector, on the floor plane, from a camera centre (one row of
    `cam_xy_X`, from the frames where X sees the object) to the object's centre."""
    d = [_view_dirs_xy(np.asarray(c, float), np.asarray(centre_xy, float)) for c in (cam_xy_A, cam_xy_B)]
    return math.degrees(math.acos(float(np.clip((d[0] @ d[1].T).min(), -1, 1))))


def _view_dirs_xy(cam_xy: np.ndarray, centre_xy: np.ndarray) -> np.ndarray:
    v = centre_xy[None, :2] - cam_xy[:, :2]
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def _turn_about_z(T_W_C: np.ndarray, angle_rad: float) -> np.ndarray:
    T = T_W_C.copy()
    T[:3, :3] = axis_angle_rotation([0, 0, 1], math.degrees(angle_rad)) @ T[:3, :3]
    return T


def _turn_towards(T_W_C: np.ndarray, layout, targets: list[int], rng: np.random.Generator) -> np.ndarray:
    """Turn a camera on the spot (about world z) to face one of `targets`, or by 60–150° at random."""
    if targets:
        c = layout.by_id(int(rng.choice(targets))).obb()[0]
        f = T_W_C[:3, 2]
        want = math.atan2(c[1] - T_W_C[1, 3], c[0] - T_W_C[0, 3])
        have = math.atan2(f[1], f[0])
        return _turn_about_z(T_W_C, want - have + float(rng.normal(0, 0.1)))
    return _turn_about_z(T_W_C, float(rng.choice([-1, 1]) * rng.uniform(1.05, 2.6)))


def query_view_samples(idx: np.ndarray, n_views: int, rng: np.random.Generator) -> np.ndarray:
    """Walk samples for `n_views` held-out query views, sorted: each at the middle of a different
    gap between consecutive mapping frames `idx` (never a mapping frame itself).

    A gap of one sample has no middle, so a walk barely longer than the frames can leave fewer
    gaps than views: a GenerateError, not numpy's ValueError from half-way through a scene."""
    mids = (idx[:-1] + idx[1:]) // 2
    mids = mids[(mids != idx[:-1]) & (mids != idx[1:])]
    if len(mids) < n_views:
        raise GenerateError(
            f"{len(idx)} mapping frames over {int(idx[-1]) + 1} walk samples leave {len(mids)} gaps "
            f"for {n_views} query views; use fewer --frames or --query-views"
        )
    return np.sort(rng.choice(mids, size=n_views, replace=False))


class _AgentSensorState:
    """One agent's sensor state across its frames: auto exposure / white balance and what they chose."""

    def __init__(self) -> None:
        from sim_scenes.sensors import ColourState

        self.colour = ColourState()
        self.exposure_ms: list[float] = []
        self.gain: list[float] = []

    def summary(self) -> dict:
        e, g = np.array(self.exposure_ms), np.array(self.gain)
        return {
            "exposure_ms": {"min": float(e.min()), "median": float(np.median(e)), "max": float(e.max())},
            "analog_gain": {"median": float(np.median(g)), "max": float(g.max())},
        }


class _Sensing:
    """The camera model's part of one scene's generation (sim_scenes.sensors). For `ideal` every
    method passes the renders through untouched, so an ideal scene is what it was before models
    existed; a d435i draws only from the scene's `sensor` stream, so the scene's layout, walks,
    frames and queries are those of the ideal scene of the same seed."""

    def __init__(self, model, width: int, height: int, fovy_deg: float) -> None:
        from sim_scenes.render import intrinsics

        self.model = model
        self.K = intrinsics(width, height, fovy_deg)
        self.ir = None
        self.buffer_size = (width, height)
        if not model.ideal and "depth_registration" in model.effects:
            from sim_scenes.sensors import T_C_IR, ir_camera

            K_ir, w_ir, h_ir = ir_camera(model.params, height)
            fovy_ir = math.degrees(2 * math.atan(0.5 * h_ir / K_ir[1, 1]))  # MuJoCo: square pixels, centred
            self.ir = (K_ir, w_ir, h_ir, fovy_ir, T_C_IR(model.params))
            self.buffer_size = (max(width, w_ir), max(height, h_ir))

    def stamps(self, stamps: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.model.ideal:
            return stamps
        from sim_scenes.sensors import jitter_stamps

        return jitter_stamps(stamps, self.model.params, np.random.default_rng(rng.integers(2**63)))

    def new_state(self) -> _AgentSensorState | None:
        return None if self.model.ideal else _AgentSensorState()

    def ir_depth(self, rend, T_W_C: np.ndarray) -> np.ndarray | None:
        """The true z-depth of the left IR imager (rendered: registration holes need its viewpoint)."""
        if self.ir is None:
            return None
        K_ir, w_ir, h_ir, fovy_ir, T_C_IR = self.ir
        return rend.depth_m_of_camera(T_W_C @ T_C_IR, w_ir, h_ir, fovy_ir)

    def frame_inputs(self, rng, walk, idx: np.ndarray, k: int, state) -> dict | None:
        if self.model.ideal:
            return None
        t = float(walk.times[idx[k]])
        dt = None if k == 0 else t - float(walk.times[idx[k - 1]])
        return {"seed": int(rng.integers(2**63)), "motion": (walk.times, walk.T_W_C, t), "dt": dt, "state": state}

    def write_frame(self, wr, agent, k, rgb, depth_m, ir, frame, masks2d, ids) -> None:
        if frame is not None:
            from sim_scenes.sensors import colour_frame, depth_frame

            rng = np.random.default_rng(frame["seed"])
            st = frame["state"]
            rgb_out, exposure, gain = colour_frame(
                self.model, rgb, depth_m, self.K, st.colour, frame["dt"], rng, frame["motion"]
            )
            depth_m = depth_frame(self.model, depth_m, self.K, rgb, rng, None if ir is None else (ir, self.ir[0]))
            st.exposure_ms.append(exposure)
            st.gain.append(gain)
            rgb = rgb_out
        wr.write_frame(agent, k, rgb, depth_m, masks2d, ids)

    def query_view(self, rend, rng, walk, sample: int) -> np.ndarray:
        """A held-out view's colour image: a fresh capture (auto exposure converged), blurred by
        the walk's motion at that moment (for a view turned on the spot: the walk's relative
        motion, an approximation)."""
        rgb = rend.rgb()
        if self.model.ideal:
            return rgb
        from sim_scenes.sensors import ColourState, colour_frame

        depth = rend.depth_m()
        r = np.random.default_rng(rng.integers(2**63))
        motion = (walk.times, walk.T_W_C, float(walk.times[sample]))
        return colour_frame(self.model, rgb, depth, self.K, ColourState(), None, r, motion)[0]


def generate_scene(root: Path, scene: SceneDef, cfg: GenerateConfig, progress: bool = True) -> dict:
    """Generate one scene into `root` (atomically, replacing the scene if it is there: whether a
    finished scene may be replaced is `plan`'s decision); returns its summary.

    Re-plans the paths (up to `max_path_attempts(cfg.agents)`) when the view-angle rule is missed
    (with more than two robots: by any pair of the overlap graph); raises GenerateError if no
    attempt meets it."""
    missed = []
    for attempt in range(max_path_attempts(cfg.agents)):
        try:
            summary = _generate_attempt(root, scene, cfg, progress, attempt)
        except _ViewRuleMissed as e:
            missed.append(str(e))
            continue
        return summary
    if cfg.agents > 2 and len(missed) > 4:  # one line: the first and the last misses
        missed = [*missed[:2], f"… {len(missed) - 3} more", missed[-1]]
    raise GenerateError(f"{scene.key}: the view-angle rule failed on every path plan ({'; '.join(missed)})")


def _generate_attempt(root: Path, scene: SceneDef, cfg: GenerateConfig, progress: bool, attempt: int) -> dict:
    from sim_scenes.paths import path_length, plan_paired_paths
    from sim_scenes.quadruped import WalkConfig, walk_path
    from sim_scenes.render import select_gl_backend

    t0 = time.time()
    backend = select_gl_backend()
    rngs = stage_rngs(scene, cfg.seed, attempt)
    sensor = cfg.sensor_model()
    sensing = _Sensing(sensor, cfg.width, cfg.height, cfg.fovy_deg)
    world = make_world(scene, rngs, sensing.buffer_size)
    layout = world.layout
    plan = plan_paired_paths(layout, rngs["paths"], agents=agent_names(cfg.agents))
    agents = sorted(plan.waypoints)
    many = len(agents) > 2
    walks = {}
    for a in agents:
        wc = WalkConfig(mode=cfg.motion, fps=30.0, camera_pitch_deg=cfg.camera_pitch_deg)
        w = walk_path(plan.waypoints[a], rngs["gait"], wc)
        if w.fell:
            raise GenerateError(f"{scene.key}: robot {a} fell while walking its path")
        if world.floor_z:
            w.T_W_C[:, 2, 3] += world.floor_z  # walked on the plane z = 0: onto the scene's floor
        walks[a] = w
    S_W_L = {a: random_local_frame(rngs["frames"]) for a in agents}
    W, H = cfg.width, cfg.height
    cam = Camera(np.eye(3), W, H)  # K filled from the renderer below
    summary: dict = {"scene": scene.key, "agents": {}, "path_attempts": attempt + 1}
    px_scale = (W * H) / (640 * 480)
    with world.renderer(W, H, cfg.fovy_deg, cfg.shadows) as rend:
        cam = Camera(rend.K, W, H, sensor=sensor.record())
        if many:
            # the rule over every pair, from instance maps alone, before anything is rendered or written
            pre_px: dict[str, dict[int, list]] = {}
            for a in agents:
                w = walks[a]
                n = len(w.times)
                if n < cfg.frames + cfg.query_views + 2:
                    raise GenerateError(f"{scene.key}: walk of {a} too short ({n} samples)")
                pre_px[a] = {}
                for i in np.round(np.linspace(0, n - 1, cfg.frames)).astype(int):
                    rend.set_pose(w.T_W_C[i])
                    ids = rend.instances()
                    for j, c in zip(*np.unique(ids[ids > 0], return_counts=True)):
                        pre_px[a].setdefault(int(j), []).append((int(i), int(c)))
            _view_rule(plan, _seen_sets(pre_px, agents, cfg, px_scale), pre_px, walks, layout, attempt, many)
        with (
            SceneWriter(root, scene.split, scene.name, overwrite=True) as wr,
            ThreadPoolExecutor(max_workers=1) as writer,
        ):
            seen_px: dict[str, dict[int, list]] = {}
            mapping_idx: dict[str, np.ndarray] = {}
            for a in agents:
                w = walks[a]
                n = len(w.times)
                if n < cfg.frames + cfg.query_views + 2:
                    raise GenerateError(f"{scene.key}: walk of {a} too short ({n} samples)")
                idx = np.round(np.linspace(0, n - 1, cfg.frames)).astype(int)
                wr.write_camera(a, cam)
                L_from_W = S_W_L[a].inverse()
                T_W = [SE3.from_matrix(w.T_W_C[i]) for i in idx]
                stamps = w.times[idx]
                # the public stamps are the sensor's (jittered for a d435i); the reference stays exact
                wr.write_poses(
                    a,
                    Trajectory.from_poses(
                        sensing.stamps(stamps, rngs["sensor"]), [L_from_W.apply_to_pose(p) for p in T_W]
                    ),
                    Trajectory.from_poses(stamps, T_W),
                )
                state = sensing.new_state()
                seen_px[a] = {}
                it = range(len(idx))
                if progress:
                    from tqdm import tqdm

                    it = tqdm(it, desc=f"{scene.key} {a} frames", unit="frame", leave=False)
                pending: list = []
                for k in it:
                    rend.set_pose(w.T_W_C[idx[k]])
                    rgb, depth, ids = rend.rgb(), rend.depth_m(), rend.instances()
                    ir = sensing.ir_depth(rend, w.T_W_C[idx[k]])
                    frame = sensing.frame_inputs(rngs["sensor"], w, idx, k, state)
                    # the sensor model and PNG encoding release the GIL: they overlap with the
                    # next frame's rendering (one writer thread: frames in order, the AE state too)
                    pending.append(
                        writer.submit(
                            sensing.write_frame,
                            wr,
                            a,
                            k,
                            rgb,
                            depth,
                            ir,
                            frame,
                            shuffled_segments(ids, rngs["frames"]),
                            ids,
                        )
                    )
                    for i, c in zip(*np.unique(ids[ids > 0], return_counts=True)):
                        seen_px[a].setdefault(int(i), []).append((int(idx[k]), int(c)))
                    if len(pending) > 8:
                        pending.pop(0).result()
                for f in pending:
                    f.result()
                mapping_idx[a] = idx
                if not sensor.ideal:
                    summary.setdefault("sensor", {})[a] = state.summary()
                summary["agents"][a] = {
                    "path_length_m": path_length(plan.waypoints[a]),
                    "walk_time_s": float(w.times[-1]),
                    "tracking_error_max_m": float(np.max(w.tracking_error_m)),
                    "tracking_error_mean_m": float(np.mean(w.tracking_error_m)),
                    "camera_height_mean_m": float(np.mean(w.T_W_C[:, 2, 3])),
                    "fell": bool(w.fell),
                }
            seen = _seen_sets(seen_px, agents, cfg, px_scale)
            # held-out query views, between mapping frames: half as walked, half turned on the spot
            # towards an object only the other robot mapped (what cooperative queries are about)
            query_views: dict[str, list[np.ndarray]] = {}
            query_instance_maps: dict[tuple, np.ndarray] = {}
            for a in agents:
                w, idx = walks[a], mapping_idx[a]
                others = sorted(set().union(*(seen[b] for b in agents if b != a)) - seen[a])
                try:
                    pick = query_view_samples(idx, cfg.query_views, rngs["frames"])
                except GenerateError as e:
                    raise GenerateError(f"{scene.key}: walk of {a}: {e}") from None
                qT = []
                for j, i in enumerate(pick):
                    T = w.T_W_C[i]
                    if j % 2 == 1:
                        T = _turn_towards(T, layout, others, rngs["frames"])
                    qT.append(T)
                query_views[a] = qT
                L_from_W = S_W_L[a].inverse()
                qstamps = w.times[pick] + 1e-3  # distinct from every mapping frame's stamp
                q_W = [SE3.from_matrix(T) for T in qT]
                wr.write_query_view_poses(
                    a,
                    Trajectory.from_poses(qstamps, [L_from_W.apply_to_pose(p) for p in q_W]),
                    Trajectory.from_poses(qstamps, q_W),
                )
                for v, T in enumerate(qT):
                    rend.set_pose(T)
                    wr.write_query_view(a, v, sensing.query_view(rend, rngs["sensor"], w, int(pick[v])))
                    ids = rend.instances()
                    query_instance_maps[(a, v)] = ids
                    wr.write_query_view_instance(a, v, ids)
            # shared objects and the view-angle rule, for each pair of the overlap graph (two
            # robots: the one pair A–B)
            pairs = _view_rule(plan, seen, seen_px, walks, layout, attempt, many)
            if many:
                # over the pairs: each object shared by a pair, at its widest over the pairs
                widest: dict[int, float] = {}
                angles = []
                for _f, sh, an, mx in pairs.values():
                    angles += an
                    for i, m in zip(sh, mx):
                        widest[i] = max(widest.get(i, 0.0), m)
                shared = sorted(widest)
                max_angles = [widest[i] for i in shared]
            else:
                _f, shared, angles, max_angles = pairs[tuple(agents)]
            instances = []
            for o in layout.objects:
                c, s, yaw = o.obb()
                instances.append(
                    Instance(
                        o.id,
                        o.category,
                        _attributes(o),
                        tuple(map(float, c)),
                        tuple(map(float, s)),
                        float(yaw),
                        o.parent,
                    )
                )
            qstats = _write_queries(
                wr,
                layout,
                agents,
                query_views,
                query_instance_maps,
                seen,
                rend,
                rngs["queries"],
                W * H,
                scene.split,
                seen_by=many,
            )
            wr.write_truth(SceneTruth(S_W_L, instances, qstats.pop("_truths")))
            summary["queries"] = qstats
            summary.update(
                {
                    "room_type": scene.room_type,
                    "room": layout.room.to_json(),
                    "num_objects": len(layout.objects),
                    "category_counts": layout.category_counts(),
                    "overlap_fraction": plan.overlap_fraction,
                    "seen_objects": {a: len(seen[a]) for a in agents},
                    "shared_objects": len(shared),
                    "shared_view_angle_deg": _view_angle_summary(shared, angles, max_angles),
                    **(
                        {
                            "pairs": {
                                f"{x}-{y}": {
                                    "overlap_fraction": f,
                                    "shared_objects": len(sh),
                                    "shared_view_angle_deg": _view_angle_summary(sh, an, mx),
                                }
                                for (x, y), (f, sh, an, mx) in pairs.items()
                            }
                        }
                        if many
                        else {}
                    ),
                    "gl_backend": backend,
                    "world": world.kind,
                    "floor_z_m": world.floor_z,
                    **world.info,
                }
            )
            info = SceneInfo(
                scene.split,
                scene.name,
                "sim",
                W,
                H,
                {a: AgentInfo(cfg.frames, cfg.query_views) for a in agents},
                fps=float(30.0 * cfg.frames / max(1, len(walks[agents[0]].times))),
                query_stats=summary["queries"],
                extra={
                    "generator": GENERATOR_NAME,
                    "coquad_version": __version__,
                    "config": cfg.to_json(),
                    "scene_seed": scene.seed,
                    **({"scanned_source": {"path": scene.source, "format": scene.format}} if scene.format else {}),
                    "summary": summary,
                    "layout": [o.to_json() for o in layout.objects],
                    "paths": plan.to_json(),
                },
                sensor=sensor.record(),
                overlap_graph=plan.overlap_graph() if many else None,
            )
            wr.close(info)
        summary["render_calls"] = dict(rend.calls)
    summary["seconds"] = time.time() - t0
    return summary


def _seen_sets(seen_px: dict, agents, cfg: GenerateConfig, px_scale: float) -> dict[str, set[int]]:
    """Each robot's map: the objects it saw clearly in several of its frames (SEEN_MIN_PX pixels,
    scaled with the image area, in SEEN_MIN_FRAME_FRACTION of them), not glimpsed through a doorway."""
    min_frames = max(1, math.ceil(SEEN_MIN_FRAME_FRACTION * cfg.frames))
    return {
        a: {i for i, v in seen_px[a].items() if sum(c >= SEEN_MIN_PX * px_scale for _, c in v) >= min_frames}
        for a in agents
    }


def _view_rule(plan, seen, seen_px, walks, layout, attempt: int, many: bool) -> dict:
    """The view-angle rule for each pair (X, Y) of the overlap graph: {(X, Y): (overlap fraction,
    shared objects, mean-direction angles, widest angles)}; _ViewRuleMissed at the first pair with
    fewer than MIN_WIDE_SHARED shared objects seen ≥ WIDE_VIEW_DEG apart."""
    pairs = {}
    for x, y, frac in plan.overlap_edges():
        pairs[(x, y)] = (frac, *_pair_view_angles(x, y, seen, seen_px, walks, layout))
    # a scanned room with fewer objects than the rule asks for needs all of them
    need = min(MIN_WIDE_SHARED, len(layout.objects))
    for (x, y), (_f, shared, _angles, max_angles) in pairs.items():
        n_wide = int(np.sum(np.array(max_angles) >= WIDE_VIEW_DEG))
        if n_wide < need:
            raise _ViewRuleMissed(
                f"attempt {attempt}: "
                + (f"robots {x} and {y}: " if many else "")
                + f"{n_wide} of {len(shared)} shared objects seen "
                f"≥ {WIDE_VIEW_DEG:.0f}° apart, {need} needed"
            )
    return pairs


def _pair_view_angles(x: str, y: str, seen, seen_px, walks, layout) -> tuple[list[int], list[float], list[float]]:
    """The objects robots x and y both mapped, with, per object, the angle between their mean view
    directions and the widest angle between a view of x and one of y (degrees)."""
    shared = sorted(seen[x] & seen[y])
    angles, max_angles = [], []
    for i in shared:
        c = np.asarray(layout.by_id(i).obb()[0], float)
        xy = [walks[a].T_W_C[[f for f, _ in seen_px[a][i]]][:, :2, 3] for a in (x, y)]
        mean = [np.mean(_view_dirs_xy(p, c), axis=0) for p in xy]
        cosang = float(np.dot(mean[0], mean[1]) / (np.linalg.norm(mean[0]) * np.linalg.norm(mean[1]) + 1e-12))
        angles.append(math.degrees(math.acos(max(-1.0, min(1.0, cosang)))))
        # the widest pair of views of the object, one from each robot
        max_angles.append(widest_view_angle_deg(xy[0], xy[1], c))
    return shared, angles, max_angles


def _view_angle_summary(shared: list[int], angles: list[float], max_angles: list[float]) -> dict:
    """scene.json `extra.summary.shared_view_angle_deg` of some shared objects."""
    return {
        "mean_directions_median": float(np.median(angles)) if angles else None,
        "widest_pair_median": float(np.median(max_angles)) if max_angles else None,
        "fraction_widest_pair_ge_90": float(np.mean(np.array(max_angles) >= 90)) if max_angles else None,
        "count_widest_pair_ge_90": int(np.sum(np.array(max_angles) >= WIDE_VIEW_DEG)),
        "widest_pair_by_instance": {int(i): float(x) for i, x in zip(shared, max_angles)},
    }


def _write_queries(
    wr, layout, agents, query_views, instance_maps, seen, rend, rng, image_px, split, seen_by: bool = False
) -> dict:
    """Generate, balance and write the scene's queries (sim_scenes.queries); returns the counts.
    `seen_by`: record in each query's truth which agents mapped its target and its landmark (scenes
    of more than two agents)."""
    from coquad.dataset import Query, QueryTruth, view_name
    from coquad.relations import Box
    from sim_scenes.queries import QueryView, balance_report, generate_candidates, select, write_texts

    boxes = []
    for o in layout.objects:
        c, s, yaw = o.obb()
        boxes.append(Box(o.id, o.category, c, s, yaw, o.parent))
    attrs = {o.id: _attributes(o) for o in layout.objects}
    views = []
    for a in agents:
        for v, T in enumerate(query_views[a]):
            views.append(QueryView(a, v, T, instance_maps[(a, v)]))
    cache: dict = {}

    def amodal(qv, iid):
        k = (qv.agent, qv.view)
        if k not in cache:
            cache[k] = {}
            rend.set_pose(qv.T_W_C)
            visible_ids = set(np.unique(qv.instance_map).tolist())
            for b in boxes:
                if b.id in visible_ids or _box_in_frustum(b, qv.T_W_C, rend.K, rend.width, rend.height):
                    cache[k][b.id] = rend.amodal(b.id)
        m = cache[k].get(iid)
        return m if m is not None else np.zeros((rend.height, rend.width), bool)

    cands = generate_candidates(boxes, attrs, views, seen, amodal, rng, image_px)
    chosen = select(cands, rng)
    write_texts(chosen, split, rng)
    queries, truths = [], {}
    counter: dict = {}
    for c in sorted(chosen, key=lambda c: (c.agent, c.view, c.target, c.relation or "")):
        n = counter.get((c.agent, c.view), 0)
        counter[(c.agent, c.view)] = n + 1
        qid = f"{c.agent}-{view_name(c.view)}-q{n:02d}"
        c.qid = qid  # type: ignore[attr-defined]
    by_key = {c.key: c for c in chosen}
    for c in chosen:
        qv = next(v for v in views if v.agent == c.agent and v.view == c.view)
        am = amodal(qv, c.target)
        vis = qv.instance_map == c.target
        wr.write_query_masks(c.qid, am, vis)
        queries.append(Query(c.qid, c.agent, view_name(c.view), c.text))
        parse = dict(c.parse)
        if c.paired_with is not None and c.paired_with in by_key:
            parse["paired_with"] = by_key[c.paired_with].qid
        truths[c.qid] = QueryTruth(
            c.qid,
            c.target,
            c.kind,
            c.relation_type,
            c.relation,
            c.landmark,
            c.num_distractors,
            float(vis.sum() / max(1, am.sum())),
            parse,
            **(
                {
                    "target_seen_by": tuple(a for a in agents if c.target in seen[a]),
                    "landmark_seen_by": None
                    if c.landmark is None
                    else tuple(a for a in agents if c.landmark in seen[a]),
                }
                if seen_by
                else {}
            ),
        )
    queries.sort(key=lambda q: q.query_id)
    wr.write_queries(queries)
    rep = balance_report(chosen)
    rep["candidates"] = len(cands)
    # public: which phrasing family wrote each query (docs/GENERATION.md, "Query language")
    from sim_scenes.language import phrasing_split

    rep["phrasing"] = {
        "split": phrasing_split(split),
        "families": {c.qid: c.family for c in sorted(chosen, key=lambda c: c.qid)},
    }
    rep["_truths"] = truths
    return rep


def _box_in_frustum(b, T_W_C: np.ndarray, K: np.ndarray, W: int, H: int) -> bool:
    """Whether any part of an oriented box can project into the image (a cheap pre-filter)."""
    p = transform_points(invert_T(T_W_C), b.corners())
    front = p[:, 2] > 0.05
    if not front.any():
        return False
    if not front.all():
        return True  # straddles the image plane: let the renderer decide
    uv = project_points(K, p)
    return bool(uv[:, 0].max() >= 0 and uv[:, 0].min() < W and uv[:, 1].max() >= 0 and uv[:, 1].min() < H)


def _versions(scanned: bool = False) -> dict:
    import mujoco

    out = {
        "coquad": __version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    if scanned:
        from importlib.metadata import version

        out.update({"trimesh": version("trimesh"), "pyrender2": version("pyrender2")})
    return out


#: What a scene's task declares to a scheduler (docs/SCALING.md, measured here at 640×480 with 200
#: frames and physics: 58 s wall, 95 s CPU (llvmpipe renders on 2 threads), 0.53 GB peak RSS;
#: 0.44 GB at 200×150 with 10 frames; a Replica-layout office of 10.3 MB on disk, 225 k faces:
#: 0.55 GB). Memory is about twice the measured peak; a scanned scene adds
#: SCANNED_MEMORY_PER_FILE_BYTE times the size of its files (trimesh's arrays, pyrender's and
#: llvmpipe's copies of the mesh: a few times its file here; 12 leaves room for textured meshes).
TASK_CPUS = 2.0
TASK_MEMORY_BYTES = 1 << 30
SCANNED_MEMORY_PER_FILE_BYTE = 12


def scene_task_memory(scene: SceneDef) -> int:
    """The memory a scene's task declares: TASK_MEMORY_BYTES, plus a scanned scene's share."""
    if not scene.format:
        return TASK_MEMORY_BYTES
    src = Path(scene.source)
    size = sum(f.stat().st_size for f in src.rglob("*") if f.is_file()) if src.is_dir() else src.stat().st_size
    return TASK_MEMORY_BYTES + SCANNED_MEMORY_PER_FILE_BYTE * size


def generate_task(
    root: str, scene: SceneDef, cfg: GenerateConfig, progress: bool = False, gl: tuple[str, str] | None = None
) -> dict:
    """One scene's task (`coquad.executor.Task`): `generate_scene` into the shared root. `gl`:
    the driver's (host, GL backend); a worker on the same host takes it instead of probing."""
    from sim_scenes.render import adopt_gl_backend

    adopt_gl_backend(gl)
    return generate_scene(Path(root), scene, cfg, progress=progress)


def parse_shard(s: str | tuple[int, int] | None) -> tuple[int, int]:
    """`"i/n"` (or `(i, n)`) → (i, n) with 0 ≤ i < n; None or empty → (0, 1), the whole split."""
    if not s:
        return 0, 1
    try:
        i, n = (int(x) for x in (s.split("/") if isinstance(s, str) else s))
    except (TypeError, ValueError):
        raise GenerateError(f"--shard must be i/n with 0 ≤ i < n, got {s!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise GenerateError(f"--shard must be i/n with 0 ≤ i < n, got {s!r}")
    return i, n


@dataclass
class GeneratePlan:
    """What `main` will do: the scenes to make, those already finished (`resume`), the GL backend,
    and which of the scenes to make replace finished ones (`overwrite`)."""

    split: str
    root: Path
    todo: list[SceneDef]
    skipped: list[SceneDef]
    gl_backend: str
    replaced: list[SceneDef] = field(default_factory=list)
    #: every scene of the split (for the manifest's seeds; the scanned split's are the user's)
    split_defs: list[SceneDef] = field(default_factory=list)

    def describe(self, cfg: GenerateConfig) -> str:
        """The one line said before the work starts."""
        n_skip, n_repl = len(self.skipped), len(self.replaced)
        return (
            f"generating {len(self.todo)} scene(s) of split {self.split} into {self.root} "
            f"({cfg.width}×{cfg.height}, {cfg.frames} frames + {cfg.query_views} query views per agent, "
            f"{cfg.motion} motion, sensor {cfg.sensor_model().condition}, GL {self.gl_backend}"
            + (f", {cfg.agents} agents" if cfg.agents != 2 else "")
            + ")"
            + (f"; {n_skip} already done (--resume)" if n_skip else "")
            + (f"; {n_repl} finished scene(s) replaced (--overwrite)" if n_repl else "")
        )


@dataclass
class GenerateResult:
    """What `main` made: the scenes written now (keys, in the split's order) with their summaries
    (as stored in each scene.json's `extra.summary`), those skipped as already finished, and the
    manifest rewritten over every finished scene of the root."""

    root: Path
    written: list[str]
    skipped: list[str]
    summaries: dict[str, dict]
    manifest: Path
    gl_backend: str
    seconds: float
    #: scenes that failed (key → one-line error); their folders were not written
    failed: dict[str, str] = field(default_factory=dict)

    @property
    def _keys(self) -> list[str]:
        return sorted({*self.written, *self.failed})

    def raise_failures(self) -> None:
        """A GenerateError naming every failed scene, if any."""
        if self.failed:
            raise GenerateError(self.failure_message())

    def failure_message(self) -> str:
        from coquad.executor import Outcome, failure_message

        outcomes = [Outcome(k, error=self.failed[k]) if k in self.failed else Outcome(k) for k in self._keys]
        return failure_message(outcomes, then="the others are finished (--resume makes the rest)") or ""

    def summary_lines(self) -> list[str]:
        """Two lines per scene written (layout, overlap, walks; queries), in key order."""
        lines = []
        for key in sorted(self.summaries):
            r = self.summaries[key]
            wide = r["shared_view_angle_deg"]["fraction_widest_pair_ge_90"] or 0
            lines.append(
                f"  {r['scene']}: {r['room_type']}, {r['num_objects']} objects, overlap {r['overlap_fraction']:.2f}, "
                f"shared {r['shared_objects']} ({wide:.0%} seen ≥ 90° apart), "
                + ", ".join(
                    f"{k} walked {v['path_length_m']:.1f} m (max tracking err {v['tracking_error_max_m']:.2f} m)"
                    for k, v in r["agents"].items()
                )
                + f", {r['seconds']:.0f} s"
            )
            q = r.get("queries", {})
            if q.get("num_queries"):
                lines.append(
                    f"      queries: {q['num_queries']} ({q['fraction_cooperative']:.0%} cooperative, "
                    f"{q['fraction_view_dependent']:.0%} view-dependent, "
                    f"{q['fraction_attribute_only']:.0%} attribute-only, {q['paired']} in "
                    + ("A/B pairs)" if len(r["agents"]) == 2 else "left/right pairs)")
                )
            else:
                lines.append("      queries: none")
        return lines


def plan(
    split: str,
    out: str | Path,
    scenes: list[str] | None = None,
    shard: str | tuple[int, int] | None = None,
    resume: bool = False,
    overwrite: bool = False,
    sensor_condition: str | None = None,
    defs: list[SceneDef] | None = None,
) -> GeneratePlan:
    """Resolve the scenes (names `S1` or keys `sim/S1`; None: the whole split), take every n-th
    from the i-th (`shard`), choose the GL backend and decide the finished scenes
    (`coquad.dataset.is_finished_scene`): `resume` skips them, `overwrite` regenerates them, and
    with neither they are a GenerateError. With `sensor_condition` (the config's), a root whose
    finished scenes were made under another sensor condition is a GenerateError too: one dataset,
    one condition. Every refusal comes before any work or write.

    `defs`: the scenes themselves instead of a fixed split's (the scanned split:
    `sim_scenes.splits.scanned_scene`); `scenes` then picks among them by name."""
    from sim_scenes.render import select_gl_backend

    if resume and overwrite:
        raise GenerateError("--resume and --overwrite exclude each other: skip finished scenes or regenerate them")
    root = check_output_folder(out, option="--out")
    names = None if scenes is None else [s.split("/", 1)[1] if s.startswith(f"{split}/") else s for s in scenes]
    if defs is None:
        split_defs = scenes_of(split, None)
        defs = scenes_of(split, names)
    else:
        split_defs = list(defs)
        _check_scanned_defs(defs)
        if names:
            defs = [d for d in defs if d.name in names]
    i, n = parse_shard(shard)
    defs = defs[i::n]
    finished = [d for d in defs if is_finished_scene(root, d.key)]
    if sensor_condition is not None:
        _check_one_condition(root, sensor_condition)
    # a finished scene may hold work done since (imported annotations, edits): never replaced unasked
    if finished and not (resume or overwrite):
        raise GenerateError(
            f"{root}: {', '.join(d.key for d in finished)} already finished; "
            "--resume to skip finished scenes, --overwrite to regenerate them"
        )
    backend = select_gl_backend()
    done = finished if resume else []
    return GeneratePlan(
        split, root, [d for d in defs if d not in done], done, backend, finished if overwrite else [], split_defs
    )


def _check_scanned_defs(defs: list[SceneDef]) -> None:
    """Refuse, before any work, scanned scenes whose names repeat or whose files are missing."""
    from sim_scenes.scanned import FORMATS, ScannedSceneError, check_files

    seen: set[str] = set()
    for d in defs:
        if d.key in seen:
            raise GenerateError(f"scene {d.key} is listed twice")
        seen.add(d.key)
        if d.format is not None:
            if d.format not in FORMATS:
                raise GenerateError(f"{d.key}: unknown format {d.format!r} (formats: {', '.join(FORMATS)})")
            try:
                check_files(d.source, d.format)
            except ScannedSceneError as e:
                raise GenerateError(f"{d.key}: {e}") from None


def _check_one_condition(root: Path, condition: str) -> None:
    """Refuse adding scenes of one sensor condition to a root holding another's."""
    from coquad.dataset import SCENE_FILE, SceneInfo, finished_scene_keys, scene_dir
    from coquad.io import IOFormatError, read_json

    for key in finished_scene_keys(root) if root.is_dir() else []:
        try:
            have = SceneInfo.from_json(read_json(scene_dir(root, key) / SCENE_FILE)).sensor.condition
        except (CoquadError, IOFormatError):
            continue  # an unreadable scene is `coquad check`'s to report
        if have != condition:
            raise GenerateError(
                f"{root}: {key} was made under sensor {have!r}, these would be {condition!r}: "
                "one dataset holds one sensor condition; choose another --out"
            )


def run(
    p: GeneratePlan,
    cfg: GenerateConfig = GenerateConfig(),
    workers: int = 1,
    progress: bool = True,
    executor=None,
    task_cpus: float = TASK_CPUS,
    task_memory_bytes: int | None = None,
) -> GenerateResult:
    """Generate the scenes of a plan, one task per scene on `executor` (default: this process,
    or `workers` processes), then rewrite the manifest over every finished scene in the root
    (other shards' too), under a lock. A scene that fails is in `GenerateResult.failed` with its
    error and the others are finished; a worker that dies mid-scene leaves only its scene's
    dot-named `.partial` folders, which the task's retry (or the next run) replaces.

    `task_cpus` / `task_memory_bytes` (None: `scene_task_memory(scene)`): what each task declares
    to the executor's scheduler (Ray)."""
    from coquad.dataset import ANNOTATIONS
    from coquad.executor import LocalExecutor, Task

    root = p.root.resolve()
    t0 = time.time()
    ex = executor if executor is not None else LocalExecutor(workers)
    scanned = {f"the scanned scene {d.key}": d.source for d in p.todo if d.format}
    created = [a for a in (root, *root.parents) if not a.exists()]  # made here: removed if nothing runs
    root.mkdir(parents=True, exist_ok=True)
    try:
        ex.check_shared(scanned, writable=root)
    except BaseException:
        for folder in created:  # the deepest first; a folder something else wrote into stays
            try:
                folder.rmdir()
            except OSError:
                break
        raise
    gl = (socket.gethostname(), p.gl_backend)
    tasks = [
        Task(
            d.key,
            generate_task,
            (str(root), d, cfg, progress and ex.in_process, gl),
            num_cpus=task_cpus,
            memory_bytes=scene_task_memory(d) if task_memory_bytes is None else task_memory_bytes,
        )
        for d in p.todo
    ]
    outcomes = ex.map(tasks, desc="scenes", unit="scene", progress=progress)
    failed = {o.key: o.error for o in outcomes if not o.ok}
    for d in p.todo:
        if d.key in failed:  # what a failed scene's last attempt left; no task of it runs now
            for part in (root / d.split / f".{d.name}.partial", root / ANNOTATIONS / d.split / f".{d.name}.partial"):
                shutil.rmtree(part, ignore_errors=True)
    with open(root / ".manifest.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        write_manifest(
            root,
            generator={
                "name": GENERATOR_NAME,
                "versions": _versions(any(d.format for d in p.split_defs)),
                "config": cfg.to_json(),
                "split_seeds": {d.key: d.seed for d in (p.split_defs or scenes_of(p.split))},
            },
        )
    summaries = {o.key: o.value for o in outcomes if o.ok}
    return GenerateResult(
        p.root,
        [d.key for d in p.todo if d.key in summaries],
        [d.key for d in p.skipped],
        summaries,
        p.root / MANIFEST,
        p.gl_backend,
        time.time() - t0,
        failed,
    )


def main(
    split: str,
    out: str | Path,
    scenes: list[str] | None = None,
    cfg: GenerateConfig = GenerateConfig(),
    workers: int = 1,
    shard: str | tuple[int, int] | None = None,
    resume: bool = False,
    progress: bool = True,
    overwrite: bool = False,
    defs: list[SceneDef] | None = None,
    executor=None,
) -> GenerateResult:
    """Generate scenes of a split into the dataset root `out` (the library entry of `coquad generate`).

    `scenes`: names (`S1`) or keys (`sim/S1`), None for the whole split; `shard` `"i/n"` or (i, n):
    every n-th scene from the i-th; `resume`: skip finished scenes, `overwrite`: regenerate them
    (with neither, a finished scene is a GenerateError, before any work); `defs`: scenes of the
    user's (scanned scenes, `sim_scenes.splits.scanned_scene`). With `progress`, a line
    saying what will be made, then progress bars; `executor`: where the scenes' tasks run
    (`coquad.executor`; default this process, or `workers` processes). Raises GenerateError /
    SplitError / IOFormatError (an unusable `out`) on bad input, and GenerateError naming the
    scenes that failed after the others are finished."""
    p = plan(split, out, scenes, shard, resume, overwrite, cfg.sensor_model().condition, defs)
    if progress:
        print(p.describe(cfg), flush=True)
    result = run(p, cfg, workers=workers, progress=progress, executor=executor)
    result.raise_failures()
    return result
