"""Evaluate several submissions on one dataset and write the leaderboard (Markdown) from them.

    from pipelines.benchmark import leaderboard
    leaderboard("data/coquad", ["subs/identity", "subs/icp", "subs/fpfh"], "out/board")

writes `out/board/results/<name>/results.json` (+ per_query.csv) for each submission through
`coquad.evaluate.evaluate_submissions` (one task per submission, on any executor:
docs/SCALING.md) and `out/board/leaderboard.md` through `leaderboard.render` (the same tables as
`coquad leaderboard --format md`).
"""

from __future__ import annotations

import os
from pathlib import Path

from coquad.io import atomic_write_text, check_output_folder


def evaluate_all(
    dataset_root: str | os.PathLike,
    submissions: list[str | os.PathLike],
    out_dir: str | os.PathLike,
    scene_keys: list[str] | None = None,
    executor=None,
) -> list[Path]:
    """`coquad evaluate` of the submissions into `out_dir/<name>/` (named as `coquad evaluate`
    names several: `coquad.evaluate.results_names`), on `executor` (default: this process);
    returns the results.json paths. A submission that cannot be scored is an EvaluationError
    naming it (and every other that failed)."""
    from coquad.evaluate import EvaluationError, evaluate_submissions, results_name

    # before any work: the results folder may not be, hold or lie inside the dataset or a submission
    check_output_folder(out_dir, (dataset_root, *submissions), option="out_dir")
    subs = [str(s) for s in submissions]
    out = Path(out_dir)
    if len(subs) == 1:  # a collection of one: its folder is named like the others'
        out.mkdir(parents=True, exist_ok=True)
        outcomes = evaluate_submissions(dataset_root, subs, out / results_name(subs[0]), executor, scene_keys)
    else:
        outcomes = evaluate_submissions(dataset_root, subs, out, executor, scene_keys, progress=False)
    failed = [f"{o.key}: {o.error}" for o in outcomes if not o.ok]
    if failed:
        raise EvaluationError("; ".join(failed))
    return [out / o.key / "results.json" for o in outcomes]


def leaderboard(
    dataset_root: str | os.PathLike,
    submissions: list[str | os.PathLike],
    out_dir: str | os.PathLike,
    scene_keys: list[str] | None = None,
    reported: bool = True,
    executor=None,
) -> Path:
    """Evaluate `submissions` into `out_dir/results/` and write `out_dir/leaderboard.md` (with
    the paper's published numbers beside them when `reported`); returns the Markdown path."""
    from leaderboard import render

    check_output_folder(out_dir, (dataset_root, *submissions), option="out_dir")
    results = evaluate_all(dataset_root, submissions, Path(out_dir) / "results", scene_keys, executor)
    md = render([str(p) for p in results], reported, "md")
    path = Path(out_dir) / "leaderboard.md"
    atomic_write_text(path, md)
    return path
