"""`run_baseline`: run one baseline over a dataset's scenes and write the submission (the body of
`coquad run baseline`, for pipelines to call directly). One task per scene (`baseline_scene_task`)
on an executor (`coquad.executor`: this process, or a Ray cluster)."""

from __future__ import annotations

import functools
import os
import sys
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coquad.executor import GIB, failure_message

#: What one scene's task declares to the executor's scheduler (Ray; `--task-cpus/--task-memory`).
#: Peak memory and CPU of `coquad run baseline` on one sim/S1 scene (two agents), measured with
#: /usr/bin/time on 2 cores: 320×240 × 40 frames: icp 0.22 GiB, 0.98 CPUs; fpfh-ransac 0.89
#: GiB, 0.87 CPUs; semantic-only (--conf fast, a CoRef-GS run's maps) 0.37 GiB, 0.91 CPUs; icp
#: at 640×480 × 40 frames 0.32 GiB, at 320×240 × 120 frames 0.31 GiB. 2 GiB: room for FPFH on
#: larger scenes.
TASK_CPUS = 1.0
TASK_MEMORY_BYTES = 2 * GIB


@dataclass(frozen=True)
class BaselineRun:
    """What `run_baseline` wrote: the submission folder, the method block and, per scene, the
    seconds and the baseline's diagnostics."""

    path: Path
    method: dict[str, Any]
    scenes: dict[str, dict[str, Any]] = field(default_factory=dict)


def baseline_scene_task(name: str, dataset: str, key: str, conf: dict, init: dict) -> dict:
    """One scene of `run_baseline` as an executor task (`coquad.executor.Task`; `dataset`
    absolute): baseline `name` on scene `key` from the transforms `init` ({agent: Sim3}).
    Returns `{"body": the scene's submission entry, "info": the baseline's per-agent
    diagnostics, "seconds": …}`; it writes nothing."""
    from baselines.registry import get
    from coquad.dataset import Dataset

    t0 = time.perf_counter()
    res = get(name).run(Dataset(dataset).scene(key), conf, init)
    return {"body": res.to_json(), "info": res.info, "seconds": time.perf_counter() - t0}


def _say_scene(o, progress: bool) -> None:
    """A finished scene's line, printed by the driver (so it shows whatever ran the task)."""
    from tqdm import tqdm

    if not (progress and o.ok):
        return  # a failed scene is said in the error at the end
    info = o.value["info"]
    tqdm.write(
        f"{o.key}: "
        + ", ".join(f"{a}: " + " ".join(filter(None, (_fmt(k, v) for k, v in d.items()))) for a, d in info.items())
        if info
        else f"{o.key}: done"
    )


def _fmt(k: str, v: Any) -> str | None:
    """One diagnostic of a scene's line: numbers, lists joined, a nested entry (a pair of agents
    of an N-agent registration) by its weight; other nested entries are left to the run's info."""
    if isinstance(v, float):
        return f"{k}={v:.4g}"
    if isinstance(v, list):
        return f"{k}=" + ",".join("-".join(map(str, x)) if isinstance(x, list) else str(x) for x in v)
    if isinstance(v, dict):
        return f"{k}:w={v['weight']:.3g}" if isinstance(v.get("weight"), float) else None
    return f"{k}={v}"


def run_baseline(
    name: str,
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    scenes: str | Iterable[str] | None = None,
    conf: str | Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
    init: str | os.PathLike | None = None,
    merge: bool = False,
    progress: bool = False,
    executor=None,
    task_cpus: float = TASK_CPUS,
    task_memory_bytes: int = TASK_MEMORY_BYTES,
) -> BaselineRun:
    """Run baseline `name` on `dataset`'s public data and write `out/submission.json`.

    - `scenes`: `"S1,sim/S2"` or a list (`coquad.clikit.resolve_scenes`); None: every scene;
    - `conf`: a configuration name of the baseline, or a dict of settings over its default conf;
      `overrides`: settings over that, values typed like the conf's (`"0.3,0.1"` for a tuple);
    - `init`: a submission whose `T_<X>_to_A` the baseline starts from (icp: e.g. CoRef-GS's
      coarse stage; the referring baselines: a CoRef-GS run, whose saved maps they also reuse);
    - `merge`: add to a submission already in `out` (otherwise that is an error);
    - `progress`: a progress bar and one line per scene;
    - `executor`: where the scenes' tasks run (`coquad.executor`; default this process), each
      declaring `task_cpus` and `task_memory_bytes`.

    Bad input raises a `CoquadError` (BaselineError, ConfError, SubmissionError, …) before
    anything is written; scenes whose task fails raise a BaselineError naming each, after the
    other scenes ran, and nothing is written.
    """
    from baselines.registry import BaselineError, get
    from coquad import __version__
    from coquad.clikit import resolve_scenes
    from coquad.dataset import Dataset
    from coquad.executor import LocalExecutor, Task
    from coquad.submission import check_submission_writable, read_transforms, write_submission

    b = get(name)
    c = b.conf(conf, overrides)
    check_submission_writable(out, merge)
    ds = Dataset(dataset)
    keys = resolve_scenes(ds.scene_keys, scenes, str(ds.root))
    inits = read_transforms(init, keys, option="--init") if init is not None else {k: {} for k in keys}
    if "maps_from" in c and not c["maps_from"] and init is not None:
        p = Path(init)
        c["maps_from"] = str(p if p.is_dir() else p.parent)  # the run's saved maps, if any
    if c.get("maps_from"):
        c["maps_from"] = os.path.abspath(c["maps_from"])  # the tasks' working folder is not this one (Ray)
    ex = executor if executor is not None else LocalExecutor()
    # the tasks only read (the driver writes the submission): no writable folder to check
    ex.check_shared({"the dataset": Path(dataset).absolute(), "the saved maps (--init)": c.get("maps_from") or None})
    root = str(Path(dataset).absolute())
    tasks = [
        Task(key, baseline_scene_task, (b.name, root, key, c, inits[key]), task_cpus, task_memory_bytes) for key in keys
    ]
    # the bar only on a terminal, as before the executor drew it
    outcomes = ex.map(
        tasks,
        desc=f"baseline {b.name}",
        unit="scene",
        progress=progress and sys.stderr.isatty(),
        on_outcome=functools.partial(_say_scene, progress=progress),
    )
    why = failure_message(outcomes)
    if why:
        raise BaselineError(why)
    bodies = {o.key: o.value["body"] for o in outcomes}
    info = {o.key: {"seconds": o.value["seconds"], **o.value["info"]} for o in outcomes}
    inputs = list(b.inputs) + ([f"initial transforms from {init}"] if init is not None else [])
    label = f"[{conf}]" if isinstance(conf, str) and conf else ""
    method = {
        "name": f"baseline:{b.name}{label}",
        "version": __version__,
        "url": "",
        "track": "rgbd-posed",
        "inputs": inputs,
    }
    path = write_submission(out, method, bodies, merge=merge)
    return BaselineRun(path, method, info)
