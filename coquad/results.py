"""Reading `results.json` (format coquad-results/1, docs/FORMAT.md §12.1): the one results reader,
for the leaderboard, the report and the pipelines."""

from __future__ import annotations

import os
from pathlib import Path

from coquad import RESULTS_FORMAT
from coquad.errors import CoquadError

RESULTS_FILE = "results.json"
PER_QUERY_FILE = "per_query.csv"


class ResultsError(CoquadError):
    """A results file that is missing or not in the documented format."""


def results_path(path: str | os.PathLike) -> Path:
    """`DIR/results.json` for a results folder, the path itself for a file."""
    p = Path(path)
    return p / RESULTS_FILE if p.is_dir() else p


def read_results(path: str | os.PathLike) -> dict:
    """The results of one evaluation (a folder holding results.json, or the file), checked to be
    coquad-results/1 with `scenes` and `splits` objects."""
    from coquad.io import IOFormatError, read_json

    p = results_path(path)
    if not p.is_file():
        raise ResultsError(f"results file not found: {path} (run `coquad evaluate` first)")
    try:
        data = read_json(p)
    except IOFormatError as e:
        raise ResultsError(str(e)) from None
    if not isinstance(data, dict) or data.get("format") != RESULTS_FORMAT:
        raise ResultsError(f"{p}: not a coquad results file (format must be {RESULTS_FORMAT!r})")
    if not isinstance(data.get("scenes"), dict) or not isinstance(data.get("splits"), dict):
        raise ResultsError(f"{p}: results file has no 'scenes'/'splits' objects")
    return data


def method_name(data: dict, path: str | os.PathLike) -> str:
    """The method's name as recorded, else the results folder's name."""
    p = results_path(path)
    return str((data.get("method") or {}).get("name") or p.parent.name or p.stem)
