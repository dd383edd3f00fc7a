"""`coquad leaderboard [RESULTS...] [--reported] --format md|latex|csv|html [--out FILE]`."""
from __future__ import annotations

import sys
from pathlib import Path

from coquad.io import atomic_write_text

from .render import to_csv, to_html, to_latex, to_markdown
from .reported_data import LeaderboardError, check_reported, load_reported
from .tables import build_tables, load_results

FORMATS = {"md": "md", "markdown": "md", "latex": "latex", "tex": "latex", "csv": "csv", "html": "html"}


def render(results: list[str], reported: bool, fmt: str) -> str:
    """The leaderboard as text in format `fmt` (md, latex, csv, html)."""
    if fmt not in FORMATS:
        raise LeaderboardError(f"unknown format {fmt!r}: use one of md, latex, csv, html")
    fmt = FORMATS[fmt]
    res = load_results(list(results or []))
    rep = load_reported() if reported else None
    if not res and not rep:
        raise LeaderboardError("nothing to show: give results.json files and/or --reported")
    notes = [str(d) for d in check_reported(rep)] if rep else []
    if fmt == "csv":
        return to_csv(res, rep)
    tables = build_tables(res, rep)
    if not tables:
        raise LeaderboardError("nothing to show: the inputs have no registration or referring numbers")
    return {"md": to_markdown, "latex": to_latex, "html": to_html}[fmt](tables, notes)


def main(results: list[str], reported: bool, fmt: str, out: str | None = None, plots: str | None = None) -> int:
    """Write the leaderboard to `out` (atomically) or stdout, and the matplotlib plots (per-scene
    bars per method, the cooperative gain) into the folder `plots` if given. Returns 0; raises
    LeaderboardError."""
    text = render(results, reported, fmt)
    if out is None:
        sys.stdout.write(text)
    else:
        path = Path(out)
        if path.parent and not path.parent.is_dir():
            raise LeaderboardError(f"output folder does not exist: {path.parent}")
        atomic_write_text(path, text)
    if plots is not None:
        from .plots import write_plots

        tables = build_tables(load_results(list(results or [])), load_reported() if reported else None)
        Path(plots).mkdir(parents=True, exist_ok=True)
        for p in write_plots(tables, plots):
            print(f"wrote {p}", file=sys.stderr)
    return 0
