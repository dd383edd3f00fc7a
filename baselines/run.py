"""`run_baseline`: run one baseline over a dataset's scenes and write the submission (the body of
`coquad run baseline`, for pipelines to call directly)."""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class BaselineRun:
    """What `run_baseline` wrote: the submission folder, the method block and, per scene, the
    seconds and the baseline's diagnostics."""

    path: Path
    method: dict[str, Any]
    scenes: dict[str, dict[str, Any]] = field(default_factory=dict)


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
) -> BaselineRun:
    """Run baseline `name` on `dataset`'s public data and write `out/submission.json`.

    - `scenes`: `"S1,sim/S2"` or a list (`coquad.clikit.resolve_scenes`); None: every scene;
    - `conf`: a configuration name of the baseline, or a dict of settings over its default conf;
      `overrides`: settings over that, values typed like the conf's (`"0.3,0.1"` for a tuple);
    - `init`: a submission whose `T_<X>_to_A` the baseline starts from (icp: e.g. CoRef-GS's
      coarse stage; the referring baselines: a CoRef-GS run, whose saved maps they also reuse);
    - `merge`: add to a submission already in `out` (otherwise that is an error);
    - `progress`: a progress bar and one line per scene.

    Bad input raises a `CoquadError` (BaselineError, ConfError, SubmissionError, …) before
    anything is written.
    """
    from tqdm import tqdm

    from baselines.registry import get
    from coquad import __version__
    from coquad.clikit import resolve_scenes
    from coquad.dataset import Dataset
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
    bodies, info = {}, {}
    for key in tqdm(keys, desc=f"baseline {b.name}", unit="scene", disable=None if progress else True):
        t0 = time.perf_counter()
        res = b.run(ds.scene(key), c, inits[key])
        bodies[key] = res.to_json()
        info[key] = {"seconds": time.perf_counter() - t0, **res.info}
        if progress:
            tqdm.write(
                f"{key}: "
                + ", ".join(
                    f"{a}: " + " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in d.items())
                    for a, d in res.info.items()
                )
                if res.info
                else f"{key}: done"
            )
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
