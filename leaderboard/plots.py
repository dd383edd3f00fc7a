"""Matplotlib bar charts of the leaderboard tables, drawn by one function (`bar_chart`): per-scene
bars per method (the referring tables) and the cooperative gain; PNG files for `--plots`, inline
SVG for the HTML page."""

from __future__ import annotations

import html
import io
import re
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from coquad.io import atomic_write_bytes

from .tables import REPRODUCED, Row, Table

if TYPE_CHECKING:
    from matplotlib.figure import Figure

GAIN_TITLE = "Cooperative gain: Fused - max(Local A, Local B)"


def bar_chart(
    title: str, categories: list[str], series: list[tuple[str, list]], ylabel: str, rotate: bool = False
) -> Figure:
    """Grouped bars: one group per category, one bar per series (name, a value per category; None
    draws no bar), a line at zero, the legend below. A Figure of its own (no pyplot state)."""
    import textwrap

    import numpy as np
    from matplotlib.figure import Figure

    per, low = (1.2, 5) if rotate else (0.9, 6)
    width = max(low, per * len(categories) + 2)
    ncol = min(3, max(1, len(series)))
    legend_rows = -(-len(series) // ncol)
    fig = Figure(figsize=(width, 3.2 + 0.2 * legend_rows + (0.4 if rotate else 0)), layout="constrained")
    ax = fig.add_subplot()
    w = 0.8 / max(1, len(series))
    x = np.arange(len(categories))
    for k, (name, values) in enumerate(series):
        ax.bar(x + k * w - 0.4 + w / 2, [np.nan if v is None else v for v in values], w, label=name)
    ax.axhline(0, color="k", lw=0.8)
    if rotate:
        ax.set_xticks(x, categories, rotation=20, ha="right", fontsize=8)
    else:
        ax.set_xticks(x, categories)
    ax.set_ylabel(ylabel)
    ax.set_title(textwrap.fill(title, int(width * 11)), fontsize=10)
    ax.spines[["top", "right"]].set_visible(False)
    if series:
        fig.legend(loc="outside lower center", ncol=ncol, fontsize=8, frameon=False)
    return fig


def figure_svg(fig: Figure, label: str = "", ids: str = "") -> str:
    """The figure as an `<svg>` element to inline in an HTML page: text kept as text, no XML
    prologue, no metadata (so no date, and nothing fetched from outside); `ids` prefixes its
    element ids, which matplotlib numbers alike in every figure, so that a page's ids stay unique."""
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "coquad-leaderboard"}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    text = re.sub(r"<metadata>.*?</metadata>\s*", "", text[text.index("<svg") :], flags=re.S)
    if ids:
        text = re.sub(r'(\bid="|xlink:href="#|url\(#)', lambda m: m.group(1) + ids, text)
    if label:
        text = text.replace("<svg ", f'<svg role="img" aria-label="{html.escape(label)}" ', 1)
    return text


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def _save_png(fig: Figure, out: str | Path) -> Path:
    """Write the figure atomically: a kill mid-write never leaves half a PNG under its name."""
    out = Path(out)
    atomic_write_bytes(out, _png(fig))
    return out


def _per_scene(table: Table, title: str, rows: list[tuple[str, Row]], metric: str) -> Figure:
    return bar_chart(
        title,
        [c.name for c in table.columns],
        [(name, [c.value for c in r.cells]) for name, r in rows],
        f"{metric} (%)",
    )


def gain_title(table: Table) -> str:
    """The gain plot's title: Fused - max(the table's local maps) (GAIN_TITLE with two agents)."""
    local = list(dict.fromkeys(c.group for c in table.columns if c.group.startswith("Local ")))
    return f"Cooperative gain: Fused - max({', '.join(local)})"


def _gain(table: Table) -> Figure:
    # the gain is the last two columns, whatever the number of local maps before them
    rows = [r for _, r in table.rows()]
    names = [" / ".join(x for x in r.labels[:2] if x != "–") for r in rows]
    return bar_chart(
        gain_title(table),
        names,
        [("mIoU gain", [r.cells[-2].value for r in rows]), ("mAcc gain", [r.cells[-1].value for r in rows])],
        "points",
        rotate=True,
    )


def page_charts(table: Table) -> list[str]:
    """The HTML page's charts of `table`, as inline SVG: for a referring table, the per-scene bars of
    each section (published and reproduced apart); for the cooperation table, the gain."""
    out = []
    if table.key.startswith("referring"):
        for sec in table.sections:
            if not any(c.value is not None for r in sec.rows for c in r.cells):
                continue
            metric = sec.rows[0].labels[1] if sec.rows else ""
            tag = "reproduced with coquad" if sec.source == REPRODUCED else "published"
            title = f"{table.title}: {metric} per scene ({tag})"
            fig = _per_scene(table, title, [(r.labels[0], r) for r in sec.rows], metric)
            out.append(figure_svg(fig, title, f"{table.key}-{len(out)}-"))
    elif table.key.startswith("cooperation") and any(
        c.value is not None for _, r in table.rows() for c in r.cells[-2:]
    ):
        out.append(figure_svg(_gain(table), gain_title(table), f"{table.key}-0-"))
    return out


def _per_scene_figure(table: Table, metric: str) -> Figure:
    rows = [
        (r.labels[0] + ("" if sec.source == REPRODUCED else " (paper)"), r)
        for sec in table.sections
        for r in sec.rows
        if r.labels[1] == metric
    ]
    return _per_scene(table, f"{table.title}: {metric} per scene", rows, metric)


def plot_per_scene(table: Table, out: str | Path, metric: str = "mIoU") -> Path:
    """Grouped bars: one group per scene column (and Mean), one bar per method, for `metric`
    (published rows marked "(paper)")."""
    return _save_png(_per_scene_figure(table, metric), out)


def plot_gain(table: Table, out: str | Path) -> Path:
    """Bars of the cooperative gain (Fused - max(Local A, Local B, …)) in mIoU and mAcc points."""
    return _save_png(_gain(table), out)


def _plot_makers(tables: list[Table]) -> dict[str, Callable[[], Figure]]:
    """{file name: what draws it} for every plot of `tables`: the one place the names are made."""
    out: dict[str, Callable[[], Figure]] = {}
    for t in tables:
        if t.key.startswith("referring"):
            for m in ("mIoU", "mAcc"):
                out[f"{t.key}_{m}.png"] = partial(_per_scene_figure, t, m)
        elif t.key.startswith("cooperation"):
            out[f"cooperative_gain{t.key[len('cooperation') :]}.png"] = partial(_gain, t)
    return out


def plot_names(tables: list[Table]) -> list[str]:
    """The file names `write_plots` gives the plots of `tables`, in order (known before drawing)."""
    return list(_plot_makers(tables))


def render_plots(tables: list[Table]) -> dict[str, bytes]:
    """{file name: PNG bytes} of every plot of `tables`, drawn in memory."""
    return {name: _png(draw()) for name, draw in _plot_makers(tables).items()}


def write_plots(tables: list[Table], out_dir: str | Path) -> list[Path]:
    """All plots for `tables` as PNGs in `out_dir` (created if needed), each written atomically
    after all are drawn, so a failed drawing leaves the folder as it was."""
    out_dir = Path(out_dir)
    pngs = render_plots(tables)
    paths = []
    for name, data in pngs.items():
        atomic_write_bytes(out_dir / name, data)
        paths.append(out_dir / name)
    return paths
