"""The CoRef-GS pipeline over a dataset's scenes, into a submission (`main`; `coquad run corefgs`).

Per scene: a local map per agent (`mapping`) → coarse S_B_to_A (`coarse`) → rendering refinement
(`refine`, stage "full") → `T_B_to_A` in the submission → referring (`referring`: leaf semantics,
fusion, relation grounding) → a mask per query for the settings A, B and fused. Three or more
agents: every pair coarse, synchronised, refined in turn (`multi`), `T_<X>_to_A` for each agent
reached and the settings fused (all maps) and each agent. The maps are saved
beside it for reuse (`maps/<split>/<scene>/<agent>.npz` and `.ply`, in each agent's local frame)
with a stats file. Reads only the scenes' public data (never `annotations/`).
"""

from __future__ import annotations

import functools
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from coquad.confs import resolve_conf
from coquad.errors import CoquadError
from coquad.executor import GIB, failure_message
from coquad.io import write_tum

STAGES = ("coarse", "full")
TRACKS = ("rgbd-posed", "rgb")
#: What one scene's task declares to the executor's scheduler (Ray; `--task-cpus/--task-memory`).
#: Peak memory and CPU of `coquad run corefgs` on one sim/S1 scene (two agents, 2 query views),
#: measured with /usr/bin/time on 2 cores: 320×240 × 40 frames: --fast 0.61 GiB, 1.15 CPUs;
#: default 0.78 GiB, 0.94 CPUs; 640×480 × 40 frames: 0.93 GiB, 0.78 CPUs; 320×240 × 120 frames:
#: 1.04 GiB, 1.07 CPUs. Torch runs one thread per declared CPU on Ray (OMP_NUM_THREADS) and the
#: submission does not depend on it; 4 GiB leaves room for a 640×480 × 200-frame scene.
TASK_CPUS = 1.0
TASK_MEMORY_BYTES = 4 * GIB


class RunError(CoquadError):
    """Bad input to `coquad run corefgs`."""


@dataclass
class RunConfig:
    stage: str = "full"
    mapping: str = "default"
    coarse: str = "sift"
    refine: str | None = None  # a refine.confs name; None: the track's ("default"; "rgb" on the rgb track)
    save_maps: bool = True
    referring: str | None = "default"  # a referring.confs name; None: registration only
    fusion: bool = True  # False: the ablation without cross-map instance fusion
    visual_weights: str | None = None  # default: the shipped methods/corefgs/weights/visual_head.pt
    gnn_weights: str | None = None  # default: the shipped methods/corefgs/weights/relation_gnn.pt
    track: str = "rgbd-posed"  # "rgb": images only, poses and points from SfM (docs/METHOD.md §5.2)
    sfm: str | None = None  # rgb track: a `coquad run sfm` output to start from (None: run SfM here)
    sfm_conf: str = "default"  # rgb track without `sfm`: the methods.sfm.local conf
    # rgb track, stage full: the Sim(3) of the pairs' matches lifted into the SfM points
    # (`point_align`, docs/METHOD.md §5.2) before L_CAA; None: L_CAA from the coarse transform
    point_align: str | None = "default"

    @property
    def refine_conf(self) -> str:
        if self.refine is not None:
            return self.refine
        return "rgb" if self.track == "rgb" else "default"


def build_maps(scene, agents, cfg: RunConfig, progress: bool, maps_dir: Path | None, times: dict, out: dict) -> dict:
    """Each agent's local map when a later stage needs it (`mapping.agent_maps`), saved to
    `maps_dir` with `cfg.save_maps`; {} otherwise."""
    from methods.corefgs import mapping

    if not (cfg.stage == "full" or cfg.save_maps or cfg.referring is not None):
        return {}
    return mapping.agent_maps(scene, agents, cfg.mapping, progress, maps_dir if cfg.save_maps else None, times, out)


def register_scene(scene, cfg: RunConfig, progress: bool = False, maps_dir: Path | None = None) -> dict:
    """Maps, coarse and (stage full) refined S_B_to_A for one scene; returns stats and transforms."""
    from methods.corefgs import coarse, refine

    agents = scene.agents
    if len(agents) < 2 or agents[0] != "A":
        raise RunError(f"{scene.key}: CoRef-GS registers agents onto A, this scene has {agents}")
    if len(agents) > 2:  # the overlap graph, synchronised (docs/METHOD.md §6)
        from methods.corefgs import multi

        return multi.register_agents(scene, cfg, progress, maps_dir)
    a, b = agents
    times, out = {}, {"scene": scene.key}
    t0 = time.time()
    co = coarse.main(scene, cfg.coarse, (a, b), progress)
    times["coarse"] = time.time() - t0
    out["S_coarse"] = co.S_B_to_A
    out["coarse"] = co.stats
    S = co.S_B_to_A
    maps = build_maps(scene, agents, cfg, progress, maps_dir, times, out)
    if cfg.stage == "full" and cfg.point_align is not None and getattr(scene, "track", None) == "rgb":
        from methods.corefgs import point_align

        t = time.time()
        pa = point_align.main(scene, co.pairs, S, cfg.point_align, (a, b))
        S = pa.S_B_to_A
        times["point_align"] = time.time() - t
        out["point_align"] = pa.stats
    if cfg.stage == "full":
        t = time.time()
        # target views: the cameras of the verified cross-agent pairs, from both agents (B's moved
        # into A by the coarse transform): the views both maps see
        TA, TB = scene.poses(a), scene.poses(b)
        views = [TA.pose(p.frame_a).matrix() for p in co.pairs]
        views += [S.apply_to_pose(TB.pose(p.frame_b)).matrix() for p in co.pairs]
        est_scale = not coarse.scene_has_metric_depth(scene, agents)
        rr = refine.main(maps[a].gmap, maps[b].gmap, S, views, scene.camera(a), cfg.refine_conf, est_scale, progress)
        S = rr.S_B_to_A
        times["refine"] = time.time() - t
        out["refine"] = rr.stats
    out["S_B_to_A"] = S
    out["S_to_A"] = {b: S}
    out["maps"] = {ag: maps[ag].gmap for ag in maps}
    out["seconds"] = {**times, "total": time.time() - t0}
    return out


def refer_scene(scene, maps: dict, S_to_A, cfg: RunConfig, models, progress: bool = False) -> tuple[dict, dict]:
    """The referring body of a scene's submission ({setting: {query_id: RLE}}) and its stats;
    `S_to_A`: agent X → S_X_to_A (or, two agents, S_B_to_A)."""
    from coquad.io import rle_encode
    from methods.corefgs import referring

    settings = (*scene.agents, "fused")
    r = referring.answer_scene(
        scene, maps, S_to_A, models, cfg.referring, settings, fusion=cfg.fusion, progress=progress
    )
    body = {s: {q: rle_encode(m) for q, m in masks.items()} for s, masks in r["masks"].items()}
    return body, r["stats"]


def rgb_scene(scene, cfg: RunConfig):
    """The scene as the rgb track sees it (`rgb_track.RgbScene`): SfM per agent, read from
    `cfg.sfm` or run now (pycolmap, in a temporary folder)."""
    import tempfile

    from methods.corefgs.rgb_track import RgbScene
    from methods.sfm.local import confs as sfm_confs
    from methods.sfm.run import agent_sfm, read_agent, reconstruct_agent

    sfm = {}
    for a in scene.agents:
        if cfg.sfm is not None:
            sfm[a] = read_agent(cfg.sfm, scene, a)
            continue
        with tempfile.TemporaryDirectory(prefix="coquad-sfm-") as work:
            m = reconstruct_agent(scene, a, Path(work), resolve_conf(sfm_confs, cfg.sfm_conf, "default", "sfm conf"))
        sfm[a] = agent_sfm(m, scene.timestamps(a))
    return RgbScene(scene, sfm)


def _file_stamp(path: str | os.PathLike) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None  # referring.load_models says what is missing
    return st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=2)
def _load_models_once(visual_weights: str | None, gnn_weights: str | None, stamps: tuple):
    from methods.corefgs import referring

    return referring.load_models(visual_weights, gnn_weights)


def load_models(visual_weights: str | None = None, gnn_weights: str | None = None):
    """`referring.load_models`, once per process and weight files: the driver loads them before
    any task (an unusable file is an error before any work) and the tasks of this process (the
    local executor) or of one Ray worker reuse them. Keyed by the files' times and sizes too, so a
    long-lived process reloads weights retrained since."""
    from methods.corefgs.visual import DEFAULT_WEIGHTS

    gnn_default = Path(__file__).with_name("weights") / "relation_gnn.pt"
    stamps = (_file_stamp(visual_weights or DEFAULT_WEIGHTS), _file_stamp(gnn_weights or gnn_default))
    return _load_models_once(visual_weights, gnn_weights, stamps)


def _jsonable(v):
    """Stats values as JSON: Sim3s (alone or in a dict by agent) by their to_json."""
    if hasattr(v, "to_json"):
        return v.to_json()
    if isinstance(v, dict) and v and all(hasattr(x, "to_json") for x in v.values()):
        return {k: x.to_json() for k, x in v.items()}
    return v


def _sfm_stats(sc) -> dict:
    return {a: {**sc.sfm[a].stats, "scale_to_nominal": sc.scale[a]} for a in sc.agents}


def corefgs_scene_task(dataset: str, key: str, cfg: RunConfig, out: str, progress: bool = False) -> dict:
    """One scene of `main` as an executor task (`coquad.executor.Task`; paths absolute, on a file
    system every node shares): writes the scene's maps and (rgb track) trajectories into the
    submission folder `out` (the same paths again when the task is re-run) and returns
    `{"body": its submission entry, "stats": its stats, "failed": None or why it has no
    transform}`. A scene whose coarse or mapping stage finds nothing to register is a result
    (scored as missing); any other error fails the task."""
    from coquad.dataset import Dataset
    from methods.corefgs.coarse import CoarseAlignmentError
    from methods.corefgs.mapping import MappingError

    outp = Path(out)
    sc = Dataset(dataset).scene(key)
    t_sfm, trajs = 0.0, {}
    if cfg.track == "rgb":
        t = time.time()
        sc = rgb_scene(sc, cfg)
        t_sfm = time.time() - t
        for a in sc.agents:
            tr = sc.registered_trajectory(a)
            if not len(tr):  # nothing registered: no trajectory, scored as not registered
                continue
            rel = f"trajectories/{key}/{a}.txt"
            write_tum(outp / rel, tr, f"T_M_C of agent {a}: its SfM model frame, rescaled (CoRef-GS rgb track)")
            trajs[a] = rel
    try:
        r = register_scene(sc, cfg, progress, outp / "maps" / key if cfg.save_maps else None)
    except (CoarseAlignmentError, MappingError) as e:
        body, stats = {"registration": {}}, {"failed": str(e)}
        if cfg.track == "rgb":
            body["registration"]["trajectories"] = trajs
            stats["sfm"] = _sfm_stats(sc)
        return {"body": body, "stats": stats, "failed": str(e)}
    S_to_A = r.pop("S_to_A")
    body = {"registration": {f"T_{x}_to_A": S for x, S in S_to_A.items()}}
    maps = r.pop("maps")
    stats = {k: _jsonable(v) for k, v in r.items()}
    if cfg.track == "rgb":
        body["registration"]["trajectories"] = trajs
        stats["sfm"] = _sfm_stats(sc)
        # run here, SfM is part of the scene's time; read from --sfm, its time is in that run's stats
        stats["seconds"]["sfm" if cfg.sfm is None else "sfm_read"] = t_sfm
        stats["seconds"]["total"] += t_sfm
    if cfg.referring is not None:
        models = load_models(cfg.visual_weights, cfg.gnn_weights)
        t = time.time()
        body["referring"], stats["referring"] = refer_scene(sc, maps, S_to_A, cfg, models, progress)
        stats["seconds"]["referring"] = time.time() - t
        stats["seconds"]["total"] += time.time() - t
    return {"body": body, "stats": stats, "failed": None}


@dataclass
class RunResult:
    """What `main` wrote: the submission folder, the scenes run (keys, in order), those without a
    transform (the coarse stage failed: scored as missing), the stats written beside the
    submission, and the settings."""

    path: Path
    scenes: list[str]
    failed: list[str]
    stats: dict
    config: RunConfig

    @property
    def submission(self) -> Path:
        return self.path / "submission.json"

    def summary(self) -> str:
        """The one line `coquad run corefgs` prints."""
        cfg = self.config
        # the settings answered: every agent's map (A/B, or A/B/C/… with more agents) and fused
        agents = sorted(
            {k[4:] for st in self.stats.values() if isinstance(st, dict) for k in st if k.startswith("map_")}
        )
        settings = "/".join([*(agents if len(agents) > 2 else ["A", "B"]), "fused"])
        what = (
            f"referring {settings}" + ("" if cfg.fusion else " without instance fusion")
            if cfg.referring is not None
            else "no referring"
        )
        failed = f"; no transform for {', '.join(self.failed)}" if self.failed else ""
        return f"wrote {self.submission} ({len(self.scenes)} scene(s), stage {cfg.stage}, {what}{failed})"


def _say_scene(o, cfg: RunConfig, progress: bool) -> None:
    """The lines of a finished scene, printed by the driver (so they show whatever ran the task)."""
    from tqdm import tqdm

    if not o.ok:
        return  # said in the error at the end
    st = o.value["stats"]
    if progress and cfg.track == "rgb" and cfg.sfm is None:
        for a, s in st["sfm"].items():
            tqdm.write(
                f"  {o.key} {a}: SfM registered {s.get('registered_frames', 0)}/{s.get('num_frames', '?')} frames",
                file=sys.stderr,
            )
    if o.value["failed"] is not None:
        tqdm.write(f"  {o.key}: no transform submitted: {o.value['failed']}", file=sys.stderr)
    elif progress and "T_B_to_A" in o.value["body"]["registration"] and "coarse" in st:
        S = o.value["body"]["registration"]["T_B_to_A"]
        tqdm.write(
            f"  {o.key}: {st['coarse']['kept_pairs']} pairs, scale {S.scale:.4f}, {st['seconds']['total']:.0f} s"
        )
    elif progress:  # three or more agents: the synchronised graph
        sync = st["synchronization"]
        placed = sorted(x.split("_")[1] for x in o.value["body"]["registration"] if x.startswith("T_"))
        tqdm.write(
            f"  {o.key}: {len(sync['kept'])} pairs of agents kept, {len(sync['rejected'])} rejected, "
            f"{', '.join(placed)} placed in A"
            + (f", {', '.join(sync['unreached'])} not reached" if sync["unreached"] else "")
            + f", {st['seconds']['total']:.0f} s"
        )


def main(
    dataset: str,
    out: str,
    scenes: Sequence[str] | str | None = None,
    cfg: RunConfig = RunConfig(),
    progress: bool = True,
    executor=None,
    task_cpus: float = TASK_CPUS,
    task_memory_bytes: int = TASK_MEMORY_BYTES,
) -> RunResult:
    """CoRef-GS over the `scenes` of `dataset` (keys or names, as `--scenes` takes them: `S1` or
    `sim/S1`; None: all), written to the new submission folder `out` with its stats and maps.

    One task per scene (`corefgs_scene_task`) on `executor` (`coquad.executor`; default: this
    process, one scene after the other), declaring `task_cpus` and `task_memory_bytes`. Every
    check of the inputs comes before any task; when a task fails, RunError names every failed
    scene after the others ran, and no submission is written (the CLI then discards `out`)."""
    import dataclasses

    from coquad.clikit import resolve_scenes
    from coquad.dataset import Dataset
    from coquad.executor import LocalExecutor, Task
    from coquad.io import atomic_write_json
    from coquad.submission import MethodInfo, write_submission
    from methods.corefgs import coarse, mapping, refine

    if cfg.stage not in STAGES:
        raise RunError(f"--stage must be one of {', '.join(STAGES)}, got {cfg.stage!r}")
    if cfg.track not in TRACKS:
        raise RunError(f"--track must be one of {', '.join(TRACKS)}, got {cfg.track!r}")
    if cfg.sfm is not None and cfg.track != "rgb":
        raise RunError("--sfm is for the rgb track (--track rgb)")
    ds = Dataset(dataset)
    keys = resolve_scenes(ds.scene_keys, scenes, dataset)
    if (Path(out) / "submission.json").exists():
        raise RunError(f"{out}/submission.json exists; choose a new folder")
    outp = Path(out).absolute()  # the tasks' working folder is not this one (Ray)
    # every conf name checked before any work
    resolve_conf(mapping.confs, cfg.mapping, mapping.DEFAULT_CONF, "mapping conf")
    resolve_conf(coarse.confs, cfg.coarse, coarse.DEFAULT_CONF, "coarse conf")
    resolve_conf(refine.confs, cfg.refine_conf, refine.DEFAULT_CONF, "refine conf")
    if cfg.point_align is not None:
        from methods.corefgs import point_align

        resolve_conf(point_align.confs, cfg.point_align, point_align.DEFAULT_CONF, "point-align conf")
    # the tasks get absolute paths: a Ray worker's working folder is not this one
    cfg_task = dataclasses.replace(
        cfg,
        **{f: os.path.abspath(getattr(cfg, f)) for f in ("visual_weights", "gnn_weights", "sfm") if getattr(cfg, f)},
    )
    if cfg.referring is not None:
        from methods.corefgs import referring

        resolve_conf(referring.confs, cfg.referring, referring.DEFAULT_CONF, "referring conf")
        load_models(cfg_task.visual_weights, cfg_task.gnn_weights)  # cached: this process's tasks reuse them
    if cfg.track == "rgb" and cfg.sfm is not None:
        from methods.sfm.run import read_agent

        for key in keys:  # every scene's SfM readable before any work
            for a in ds.scene(key).agents:
                read_agent(cfg.sfm, ds.scene(key), a)
    ex = executor if executor is not None else LocalExecutor()
    outp.mkdir(parents=True, exist_ok=True)
    ex.check_shared(
        {
            "the dataset": Path(dataset).absolute(),
            "the --sfm output": cfg_task.sfm,
            "the visual head weights": cfg_task.visual_weights,
            "the relation GNN weights": cfg_task.gnn_weights,
        },
        writable=outp,
    )
    tasks = [
        Task(
            key,
            corefgs_scene_task,
            (str(Path(dataset).absolute()), key, cfg_task, str(outp), progress and ex.in_process),
            num_cpus=task_cpus,
            memory_bytes=task_memory_bytes,
        )
        for key in keys
    ]
    say = functools.partial(_say_scene, cfg=cfg, progress=progress)
    outcomes = ex.map(tasks, desc="corefgs: scenes", unit="scene", progress=progress, on_outcome=say)
    why = failure_message(outcomes)
    if why:
        raise RunError(why)
    body = {o.key: o.value["body"] for o in outcomes}
    stats = {o.key: o.value["stats"] for o in outcomes}
    failed = [o.key for o in outcomes if o.value["failed"] is not None]
    inputs = ["rgb", "camera", "masks2d"] if cfg.track == "rgb" else ["rgb", "depth", "poses", "masks2d"]
    write_submission(outp, MethodInfo("CoRef-GS (coquad)", "0.1", "", cfg.track, inputs), body)
    atomic_write_json(outp / "corefgs_stats.json", stats)
    return RunResult(Path(out), list(body), failed, stats, cfg)
