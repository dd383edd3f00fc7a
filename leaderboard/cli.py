"""`coquad leaderboard [RESULTS...] [--reported] --format md|latex|csv|html [--out FILE] [--plots DIR]
[--map-compatibility FILE]`."""

from __future__ import annotations

import argparse
import sys

from coquad.clikit import Command

from .render import check_outputs, render, write


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", nargs="*", help="results.json files (or folders holding one) from coquad evaluate")
    p.add_argument("--reported", action="store_true", help="include the numbers published in the CoRef-GS paper")
    p.add_argument("--format", required=True, choices=["md", "latex", "csv", "html"])
    p.add_argument("--out", help="output file (default: standard output)")
    p.add_argument("--plots", help="also write matplotlib plots (per-scene bars, cooperative gain) into this folder")
    p.add_argument(
        "--map-compatibility",
        metavar="FILE",
        help="add the map-compatibility table (paper Table 3a) from this map_compatibility.json of "
        "bench/map_compatibility.py (md, latex, html); with --reported, beside the paper's",
    )


def _run(args: argparse.Namespace) -> int:
    # refused before anything is printed or read, even when the table goes to standard output
    check_outputs(args.results, args.reported, args.out, args.plots, args.map_compatibility)
    if args.out is None:
        sys.stdout.write(render(args.results, args.reported, args.format, args.map_compatibility))
    for p in write(args.results, args.reported, args.format, args.out, args.plots, args.map_compatibility):
        print(f"wrote {p}", file=sys.stderr)
    return 0


leaderboard = Command(
    "the paper's tables from results.json files and the published numbers",
    _arguments,
    _run,
    description="Tables like the CoRef-GS paper's (registration, referring per scene, local vs fused, breakdowns) "
    "from results.json files, beside the published numbers (--reported), in Markdown, LaTeX "
    "(booktabs), tidy CSV or a standalone HTML page.",
)
