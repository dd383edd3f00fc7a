"""Tables and plots from results.json files and the CoRef-GS paper's published numbers.

API: `render(results, reported, fmt)` (the leaderboard as text) and `write(results, reported, fmt,
out, plots)` (the `coquad leaderboard` command's files); `load_results`, `load_reported`,
`check_reported`, `build_tables` (each table's DataFrame: `Table.frame()`), `to_markdown`,
`to_latex`, `to_csv`, `to_html`, `write_plots`; errors are `LeaderboardError` (a `CoquadError`).
"""

from .plots import write_plots
from .render import render, tidy_rows, to_csv, to_html, to_latex, to_markdown, write
from .reported_data import REPORTED_CSV, LeaderboardError, build_reported, check_reported, load_reported
from .tables import build_tables, load_results

__all__ = [
    "render",
    "write",
    "LeaderboardError",
    "REPORTED_CSV",
    "build_reported",
    "check_reported",
    "load_reported",
    "load_results",
    "build_tables",
    "to_markdown",
    "to_latex",
    "to_csv",
    "to_html",
    "tidy_rows",
    "write_plots",
]
