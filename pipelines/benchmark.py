"""Evaluate several submissions on one dataset and write the leaderboard (Markdown) from them.

    from pipelines.benchmark import leaderboard
    leaderboard("data/coquad", ["subs/identity", "subs/icp", "subs/fpfh"], "out/board")

writes `out/board/<name>/results.json` (+ per_query.csv) for each submission through
`coquad.evaluate` and `out/board/leaderboard.md` through `leaderboard.render` (the same tables
as `coquad leaderboard --format md`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from coquad.io import atomic_write_text, check_output_folder


def _slug(path: Path, used: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_.-]+", "_", path.stem if path.suffix == ".zip" else path.name) or "submission"
    name, k = base, 2
    while name in used:
        name, k = f"{base}_{k}", k + 1
    used.add(name)
    return name


def evaluate_all(
    dataset_root: str | os.PathLike,
    submissions: list[str | os.PathLike],
    out_dir: str | os.PathLike,
    scene_keys: list[str] | None = None,
) -> list[Path]:
    """`coquad evaluate` of each submission into `out_dir/<name>/`; returns the results.json paths."""
    from coquad.evaluate import evaluate

    # before any work: the results folder may not be, hold or lie inside the dataset or a submission
    check_output_folder(out_dir, (dataset_root, *submissions), option="out_dir")
    out = Path(out_dir)
    used: set[str] = set()
    paths = []
    for s in submissions:
        d = out / _slug(Path(s), used)
        evaluate(dataset_root, s, d, scene_keys)
        paths.append(d / "results.json")
    return paths


def leaderboard(
    dataset_root: str | os.PathLike,
    submissions: list[str | os.PathLike],
    out_dir: str | os.PathLike,
    scene_keys: list[str] | None = None,
    reported: bool = True,
) -> Path:
    """Evaluate `submissions` and write `out_dir/leaderboard.md` (with the paper's published
    numbers beside them when `reported`); returns the Markdown path."""
    from leaderboard import render

    results = evaluate_all(dataset_root, submissions, out_dir, scene_keys)
    md = render([str(p) for p in results], reported, "md")
    path = Path(out_dir) / "leaderboard.md"
    atomic_write_text(path, md)
    return path
