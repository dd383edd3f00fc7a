"""`coquad run sfm DATASET --out SUB` (a `coquad.clikit.Command`; pycolmap imported on run)."""

from __future__ import annotations

import argparse
from pathlib import Path

from coquad.clikit import Command, UsageError, add_quiet_argument, add_scenes_argument, split_list
from coquad.executor import GIB, add_executor_arguments


def _arguments(p: argparse.ArgumentParser) -> None:
    from methods.sfm.local import DEFAULT_CONF, confs
    from methods.sfm.run import TASK_CPUS, TASK_MEMORY_BYTES

    p.add_argument("dataset", help="dataset root (only images and camera.json are read)")
    p.add_argument(
        "--out", required=True, help="submission folder to write (new or empty; put in place whole at the end)"
    )
    add_scenes_argument(p)
    p.add_argument("--agents", help="comma-separated agents, e.g. A,B (default: all)")
    p.add_argument(
        "--conf", choices=sorted(confs), default=DEFAULT_CONF, help="SfM settings (fast: fewer features and pairs)"
    )
    p.add_argument(
        "--joint",
        action="store_true",
        help="the joint-SfM baseline: all agents of a scene in one reconstruction; when the model holds "
        "both, T_<X>_to_A is read off it (docs/BASELINES.md)",
    )
    add_executor_arguments(p, TASK_CPUS, f"{TASK_MEMORY_BYTES / GIB:g} GiB")
    add_quiet_argument(p)


def _run(a: argparse.Namespace) -> int:
    import dataclasses

    from coquad.executor import executor_from_args, task_resources
    from coquad.io import atomic_directory, check_output_folder
    from methods.sfm.run import TASK_CPUS, TASK_MEMORY_BYTES, main

    out = Path(a.out)
    check_output_folder(out, (a.dataset,), option="--out")
    if out.is_dir() and any(out.iterdir()):
        raise UsageError(f"--out {out}: it is not empty; choose a new or empty folder")
    cpus, memory = task_resources(a, TASK_CPUS, TASK_MEMORY_BYTES)
    # a failed job raises inside: the hidden folder is discarded, nothing is written
    with executor_from_args(a) as ex, atomic_directory(out, overwrite=True) as tmp:
        res = main(a.dataset, str(tmp), a.scenes, split_list(a.agents), a.conf, not a.quiet, a.joint, ex, cpus, memory)
    print(dataclasses.replace(res, path=out).summary())
    return 0


run = Command(
    "local SfM per agent (pycolmap): an rgb-track submission with each agent's trajectory",
    _arguments,
    _run,
    description="Structure from motion of each agent's images with pycolmap (SIFT, intrinsics from "
    "camera.json fixed, sequential + keyframe loop matching, incremental mapping, merging of "
    "sub-models). Writes an rgb-track submission: each agent's registered frames' poses in its "
    "own model frame (arbitrary similarity of the world), the query views' poses and the sparse "
    "points; no cross-agent transform (it scores as the identity baseline). Reads no depth, "
    "poses or annotations.",
    needs=("pycolmap",),
)
