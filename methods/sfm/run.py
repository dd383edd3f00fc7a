"""`coquad run sfm`: local SfM of every agent of a dataset's scenes into an rgb-track submission.

Per scene and agent: `local.reconstruct` over the agent's mapping frames (plus its query views,
matched with keyframes, so that a referring method can render its map from them), from the images
and `camera.json` only (no depth, no `poses.txt`, no annotations). Written (docs/FORMAT.md §11.2):

    SUB/submission.json                       track "rgb": trajectories, no T_<X>_to_A
    SUB/trajectories/<split>/<scene>/<X>.txt  T_M_C of the registered frames (TUM, frame stamps)
    SUB/sfm/<split>/<scene>/<X>/query_views.txt  T_M_C of the registered query views
    SUB/sfm/<split>/<scene>/<X>/points.npz    sparse points in M (xyz, rgb, error_px)
    SUB/sfm/<split>/<scene>/<X>/points.ply    the same, for viewers
    SUB/sfm_stats.json                        per scene and agent: registered fraction, …

With no cross-agent estimate the transforms are missing, so this submission scores as the rgb
track's identity baseline; `coquad run corefgs --track rgb --sfm SUB` starts from it.
"""

from __future__ import annotations

import functools
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coquad.errors import CoquadError
from coquad.executor import GIB, failure_message
from coquad.geometry import SE3
from coquad.io import Trajectory, atomic_write_text, format_tum, read_text
from methods.sfm.local import DEFAULT_CONF, SfmModel, confs, reconstruct


class SfmRunError(CoquadError):
    """Bad input to `coquad run sfm`, or an SfM output folder that cannot be read."""


FRAME_DIR, QUERY_DIR = "frames", "query_views"
#: What one job's task declares to the executor's scheduler (Ray; `--task-cpus/--task-memory`):
#: pycolmap runs the confs' num_threads (2). Peak memory and CPU of `coquad run sfm` on sim/S1,
#: measured with /usr/bin/time on 2 cores: one agent, 320×240 × 40 frames + 2 query views: 0.15
#: GiB, 1.04 CPUs; 640×480 × 40: 0.27 GiB, 1.63 CPUs; 320×240 × 120: 0.19 GiB, 1.33 CPUs;
#: --joint (both agents) at 320×240 × 40: 0.18 GiB, 1.09 CPUs. 1 GiB: room for 200 frames.
TASK_CPUS = 2.0
TASK_MEMORY_BYTES = 1 * GIB


def frame_image_name(i: int) -> str:
    from coquad.dataset import frame_name

    return f"{FRAME_DIR}/{frame_name(i)}.png"


def query_view_names(scene, agent: str) -> list[str]:
    from coquad.dataset import view_name

    return [view_name(j) for j in range(scene.info.agents[agent].num_query_views)]


def image_group(scene, agent: str, with_query_views: bool = True, prefix: str = ""):
    """`local.ImageGroup` of one agent of `scene`: its frames, its query views as extras."""
    from coquad.dataset import frame_name
    from methods.sfm.local import ImageGroup

    d = scene.agent_dir(agent)
    n = scene.info.agents[agent].num_frames
    images = [(prefix + frame_image_name(i), d / "rgb" / f"{frame_name(i)}.png") for i in range(n)]
    extra = (
        [
            (f"{prefix}{QUERY_DIR}/{v}.png", d / "query_views" / "rgb" / f"{v}.png")
            for v in query_view_names(scene, agent)
        ]
        if with_query_views
        else []
    )
    cam = scene.camera(agent)
    return ImageGroup(images, cam.K, cam.width, cam.height, extra, tuple(cam.distortion))


def reconstruct_agent(scene, agent: str, work: Path, conf: dict, with_query_views: bool = True, progress=None):
    """`local.reconstruct` of one agent of `scene` (its frames, and its query views as extras)."""
    return reconstruct([image_group(scene, agent, with_query_views)], work, conf, progress)


def reconstruct_joint(scene, work: Path, conf: dict, progress=None) -> dict[str, SfmModel]:
    """Joint SfM (the rgb track's classical baseline): every agent's images in one reconstruction,
    names prefixed `<agent>/`; returns one `SfmModel` view per agent (poses renamed back), all in
    the same frame, with `stats["agents_in_model"]`: the agents with frames in the model."""
    groups = [image_group(scene, a, True, f"{a}/") for a in scene.agents]
    m = reconstruct(groups, work, conf, progress)
    out = {}
    for a, g in zip(scene.agents, groups):
        pre = f"{a}/"
        T = {n[len(pre) :]: M for n, M in m.T_M_C.items() if n.startswith(pre)}
        names = [n[len(pre) :] for n, _ in [*g.images, *g.extra]]
        nf = sum(1 for n, _ in g.images if n in m.T_M_C)
        st = {
            **m.stats,
            "num_frames": len(g.images),
            "registered_frames": nf,
            "registered_fraction": nf / max(1, len(g.images)),
            "registered_extra": sum(1 for n, _ in g.extra if n in m.T_M_C),
        }
        out[a] = SfmModel(T, m.points_xyz, m.points_rgb, m.points_error, names, st)
    present = [a for a in scene.agents if out[a].stats["registered_frames"] >= 3]
    for a in out:
        out[a].stats["agents_in_model"] = present
    return out


@dataclass
class AgentSfm:
    """One agent's SfM as written: the frames' poses in its model frame M (a Trajectory over the
    registered frames, stamped with their timestamps), their frame indices, the query views'
    poses by view name, the sparse points and the stats."""

    trajectory: Trajectory
    frames: np.ndarray
    query_views: dict[str, np.ndarray]
    points_xyz: np.ndarray
    points_rgb: np.ndarray
    stats: dict

    def T_M_C(self, i: int) -> np.ndarray | None:
        k = np.flatnonzero(self.frames == i)
        return self.trajectory.pose(int(k[0])).matrix() if len(k) else None


def agent_sfm(model: SfmModel, stamps: np.ndarray) -> AgentSfm:
    frames, poses = [], []
    for i in range(len(stamps)):
        T = model.T_M_C.get(frame_image_name(i))
        if T is not None:
            frames.append(i)
            poses.append(SE3(T[:3, :3], T[:3, 3]))
    tr = (
        Trajectory.from_poses(stamps[frames], poses)
        if poses
        else Trajectory(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4)))
    )
    qv = {n[len(QUERY_DIR) + 1 : -4]: T for n, T in model.T_M_C.items() if n.startswith(f"{QUERY_DIR}/")}
    return AgentSfm(tr, np.array(frames, dtype=np.int64), qv, model.points_xyz, model.points_rgb, model.stats)


def write_agent(sub: Path, key: str, agent: str, a: AgentSfm, err: np.ndarray) -> str:
    """Write one agent's files into the submission folder; returns the trajectory's relative path."""
    rel = f"trajectories/{key}/{agent}.txt"
    if len(a.trajectory):
        atomic_write_text(
            sub / rel, format_tum(a.trajectory, f"T_M_C of agent {agent}, frame M of its SfM model (coquad run sfm)")
        )
    d = sub / "sfm" / key / agent
    d.mkdir(parents=True, exist_ok=True)
    lines = ["# view tx ty tz qx qy qz qw: T_M_C of the registered query views (coquad run sfm)"]
    from coquad.geometry import matrix_to_quat_xyzw

    for v, T in sorted(a.query_views.items()):
        lines.append(" ".join([v, *(repr(float(x)) for x in (*T[:3, 3], *matrix_to_quat_xyzw(T[:3, :3])))]))
    atomic_write_text(d / "query_views.txt", "\n".join(lines) + "\n")
    np.savez_compressed(d / "points.npz", xyz=a.points_xyz, rgb=a.points_rgb, error_px=err)
    ply = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(a.points_xyz)}",
        *(f"property float {c}" for c in "xyz"),
        *(f"property uchar {c}" for c in ("red", "green", "blue")),
        "end_header",
    ]
    ply += [f"{p[0]:.6g} {p[1]:.6g} {p[2]:.6g} {c[0]} {c[1]} {c[2]}" for p, c in zip(a.points_xyz, a.points_rgb)]
    atomic_write_text(d / "points.ply", "\n".join(ply) + "\n")
    return rel


def read_agent(sub: str | Path, scene, agent: str) -> AgentSfm:
    """One agent's SfM from a `coquad run sfm` folder (as `--sfm SUB` takes it)."""
    from coquad.geometry import quat_xyzw_to_matrix
    from coquad.io import IOFormatError, read_json, read_tum
    from coquad.submission import associate

    sub = Path(sub)
    if sub.name == "submission.json":
        sub = sub.parent
    key = scene.key
    try:
        tp = sub / "trajectories" / key / f"{agent}.txt"
        if tp.is_file():
            tr = read_tum(tp)
            fi, pi = associate(tr, scene.timestamps(agent), str(tp))
        elif (sub / "sfm" / key / agent).is_dir():  # SfM ran and registered nothing
            tr = Trajectory(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4)))
            fi = pi = np.zeros(0, np.int64)
        else:
            raise OSError(f"{tp} not found")
        d = sub / "sfm" / key / agent
        qv = {}
        for ln in read_text(d / "query_views.txt").splitlines():
            if ln.strip() and not ln.startswith("#"):
                f = ln.split()
                T = np.eye(4)
                T[:3, :3] = quat_xyzw_to_matrix([float(x) for x in f[4:8]])
                T[:3, 3] = [float(x) for x in f[1:4]]
                qv[f[0]] = T
        z = np.load(d / "points.npz")
        st = sub / "sfm_stats.json"
        stats = read_json(st).get(key, {}).get(agent, {}) if st.is_file() else {}
    except (OSError, IOFormatError, ValueError, IndexError, KeyError) as e:
        raise SfmRunError(f"{sub}: no usable SfM of {key} agent {agent} ({e}); write one with coquad run sfm") from None
    order = np.argsort(fi)
    tr = Trajectory(tr.stamps[pi][order], tr.positions[pi][order], tr.quats_xyzw[pi][order])
    return AgentSfm(tr, np.asarray(fi)[order], qv, z["xyz"], z["rgb"], stats)


@dataclass
class SfmRun:
    path: Path
    scenes: list[str]
    stats: dict

    def summary(self) -> str:
        parts = []
        for k, st in self.stats.items():
            parts.append(
                f"{k} " + " ".join(f"{a} {100 * s['registered_fraction']:.0f}%" for a, s in sorted(st.items()))
            )
        return f"wrote {self.path / 'submission.json'} (rgb track; registered frames: {'; '.join(parts)})"


def rebase_to_first_camera(a: AgentSfm):
    """The same SfM in the frame of its first registered camera C0 (poses, query views, points
    moved by T_M_C0⁻¹), and T_M_C0 as a Sim3 (scale 1): the transform from the new frame to M."""
    from coquad.geometry import SE3, Sim3, invert_T

    T0 = a.trajectory.pose(0).matrix()
    inv = invert_T(T0)
    poses = [SE3.from_matrix(inv @ a.trajectory.pose(i).matrix()) for i in range(len(a.trajectory))]
    tr = Trajectory.from_poses(a.trajectory.stamps, poses)
    qv = {v: inv @ T for v, T in a.query_views.items()}
    pts = a.points_xyz @ inv[:3, :3].T + inv[:3, 3] if len(a.points_xyz) else a.points_xyz
    moved = AgentSfm(tr, a.frames, qv, pts, a.points_rgb, a.stats)
    return moved, Sim3(1.0, T0[:3, :3], T0[:3, 3])


def _line(key: str, a: str, st: dict) -> str:
    # a model that registered nothing has no frame counts in its stats
    return (
        f"  {key} {a}: {st.get('registered_frames', 0)}/{st.get('num_frames', '?')} frames, "
        f"{st.get('registered_extra', 0)} query views, {st['sub_models']} sub-model(s) "
        f"({st['merged']} merged), {st.get('mean_reprojection_error_px', float('nan')):.2f} px, "
        f"{st['seconds_total']:.0f} s"
    )


def sfm_task(dataset: str, key: str, agent: str | None, conf: dict, out: str, progress: bool = False) -> dict:
    """One job of `main` as an executor task (`coquad.executor.Task`; paths absolute, on a file
    system every node shares): SfM of `agent` of scene `key` (None: joint SfM of all its agents),
    whose files it writes into the submission folder `out` (the same paths again when re-run).
    Returns `{"scene": key, "registration": the scene's entries it gives (trajectories,
    T_<X>_to_A), "stats": {agent: stats}, "present": the agents in the joint model}`."""
    from tqdm import tqdm

    from coquad.dataset import Dataset

    outp = Path(out)
    sc = Dataset(dataset).scene(key)
    # in this process, a line under the driver's bar says which step runs
    with tqdm(total=0, desc=f"{key} {agent or ''}", bar_format="  {desc}", leave=False, disable=not progress) as bar:

        def step(s: str) -> None:
            bar.set_description_str(f"{key} {agent or ''}: {s}")

        t = time.time()
        with tempfile.TemporaryDirectory(prefix="coquad-sfm-") as work:
            if agent is None:
                models = reconstruct_joint(sc, Path(work), conf, progress=step)
            else:
                models = {agent: reconstruct_agent(sc, agent, Path(work), conf, progress=step)}
    reg, stats = {"trajectories": {}}, {}
    present = next(iter(models.values())).stats.get("agents_in_model", []) if agent is None else []
    for a, model in models.items():
        asf = agent_sfm(model, sc.timestamps(a))
        if agent is None and a != "A" and len(asf.trajectory):
            # X's trajectory in the frame of its first registered camera, and T_X_to_A that
            # camera's pose in the joint model (A's frame): one frame for both would make
            # T the identity with no translation, whose direction error is undefined
            asf, G = rebase_to_first_camera(asf)
            if "A" in present and a in present:
                reg[f"T_{a}_to_A"] = G
        stats[a] = {**model.stats, "seconds_total": time.time() - t}
        rel = write_agent(outp, key, a, asf, model.points_error)
        if len(asf.trajectory):  # none: the evaluator scores the agent as not registered
            reg["trajectories"][a] = rel
    return {"scene": key, "registration": reg, "stats": stats, "present": present}


def _say_job(o, joint: bool, progress: bool) -> None:
    """A finished job's lines, printed by the driver (so they show whatever ran the task)."""
    from tqdm import tqdm

    if not o.ok:
        return  # said in the error at the end
    key = o.value["scene"]
    for a, st in o.value["stats"].items():
        if a not in o.value["registration"]["trajectories"]:
            tqdm.write(f"  {key} {a}: nothing registered", file=sys.stderr)
        if progress:
            tqdm.write(_line(key, a, st))
    if joint and progress:
        tqdm.write(f"  {key}: joint model holds {', '.join(o.value['present']) or 'no agent'}")


def main(
    dataset: str,
    out: str,
    scenes: Sequence[str] | str | None = None,
    agents: Sequence[str] | None = None,
    conf: str | dict = DEFAULT_CONF,
    progress: bool = True,
    joint: bool = False,
    executor=None,
    task_cpus: float = TASK_CPUS,
    task_memory_bytes: int = TASK_MEMORY_BYTES,
) -> SfmRun:
    """Local SfM of `agents` (default: all) of the `scenes` of `dataset` into the new submission
    folder `out` (the caller makes it atomic: `coquad.io.atomic_directory`).

    `joint`: the joint-SfM baseline instead: all agents of a scene in one reconstruction
    (`reconstruct_joint`): A's trajectory in the model frame, every other agent's in the frame of
    its first registered camera (`rebase_to_first_camera`), and when the model holds frames of A
    and of X, `T_<X>_to_A` is that camera's pose in the model (otherwise missing).

    One task (`sfm_task`) per scene and agent (`joint`: per scene) on `executor`
    (`coquad.executor`; default this process), each declaring `task_cpus` and
    `task_memory_bytes`. When a task fails, SfmRunError names every failed job after the others
    ran, and no submission is written."""
    from coquad.clikit import resolve_scenes
    from coquad.confs import resolve_conf
    from coquad.dataset import Dataset
    from coquad.executor import LocalExecutor, Task
    from coquad.io import atomic_write_json
    from coquad.submission import MethodInfo, write_submission

    c = resolve_conf(confs, conf, DEFAULT_CONF, "sfm conf")
    ds = Dataset(dataset)
    keys = resolve_scenes(ds.scene_keys, scenes, dataset)
    outp = Path(out).absolute()
    if joint and agents:
        raise SfmRunError("--joint reconstructs every agent of a scene together: leave out --agents")
    for key in keys:
        sc = ds.scene(key)
        for a in agents or ():
            if a not in sc.agents:
                raise SfmRunError(f"--agents: {key} has no agent {a!r} (agents: {', '.join(sc.agents)})")
    ex = executor if executor is not None else LocalExecutor()
    outp.mkdir(parents=True, exist_ok=True)
    root = Path(dataset).absolute()
    ex.check_shared({"the dataset": root}, writable=outp)
    jobs = [(k, None) for k in keys] if joint else [(k, a) for k in keys for a in (agents or ds.scene(k).agents)]
    tasks = [
        Task(
            key if joint else f"{key} {agent}",
            sfm_task,
            (str(root), key, agent, c, str(outp), progress and ex.in_process),
            num_cpus=task_cpus,
            memory_bytes=task_memory_bytes,
        )
        for key, agent in jobs
    ]
    unit = "scene" if joint else "agent"
    say = functools.partial(_say_job, joint=joint, progress=progress)
    outcomes = ex.map(tasks, desc="joint sfm" if joint else "sfm", unit=unit, progress=progress, on_outcome=say)
    why = failure_message(outcomes, "scene(s)" if joint else "scene agent(s)")
    if why:
        raise SfmRunError(why)
    body, stats = {}, {}
    for (key, _), o in zip(jobs, outcomes):  # in job order: the same files whatever ran the jobs
        reg = body.setdefault(key, {"registration": {"trajectories": {}}})["registration"]
        reg["trajectories"].update(o.value["registration"]["trajectories"])
        reg.update({k: v for k, v in o.value["registration"].items() if k != "trajectories"})
        stats.setdefault(key, {}).update(o.value["stats"])
    name = "joint SfM (pycolmap)" if joint else "SfM (pycolmap, per agent)"
    write_submission(outp, MethodInfo(name, "0.1", "", "rgb", ["rgb", "camera"]), body)
    atomic_write_json(outp / "sfm_stats.json", stats)
    return SfmRun(Path(out), keys, stats)
