"""Matplotlib (Agg) plots: per-scene bars per method, and the cooperative gain."""
from __future__ import annotations

from pathlib import Path

from .tables import REPRODUCED, Table


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_per_scene(table: Table, out: str | Path, metric: str = "mIoU") -> Path:
    """Grouped bars: one group per scene column (and Mean), one bar per method, for `metric`."""
    import numpy as np
    plt = _plt()
    rows = [(r.labels[0] + ("" if sec.source == REPRODUCED else " (paper)"), r)
            for sec in table.sections for r in sec.rows if r.labels[1] == metric]
    cats = [c.name for c in table.columns]
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(cats) + 2), 3.6))
    w = 0.8 / max(1, len(rows))
    x = np.arange(len(cats))
    for k, (name, r) in enumerate(rows):
        ax.bar(x + k * w - 0.4 + w / 2, [c.value if c.value is not None else np.nan for c in r.cells], w, label=name)
    ax.set_xticks(x, cats)
    ax.set_ylabel(f"{metric} (%)")
    ax.set_title(f"{table.title}: {metric} per scene")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_gain(table: Table, out: str | Path) -> Path:
    """Bars of the cooperative gain (Fused - max(Local A, Local B)) in mIoU and mAcc points."""
    import numpy as np
    plt = _plt()
    rows = [r for sec in table.sections for r in sec.rows]
    names = [" / ".join(x for x in r.labels[:2] if x != "–") for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(rows) + 2), 3.4))
    for k, (lab, j) in enumerate((("mIoU gain", 6), ("mAcc gain", 7))):
        ax.bar(x + (k - 0.5) * 0.38, [r.cells[j].value if r.cells[j].value is not None else np.nan for r in rows],
               0.38, label=lab)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(x, names, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("points")
    ax.set_title("Cooperative gain: Fused - max(Local A, Local B)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def write_plots(tables: list[Table], out_dir: str | Path) -> list[Path]:
    """All plots for `tables` as PNGs in `out_dir`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for t in tables:
        if t.key.startswith("referring"):
            for m in ("mIoU", "mAcc"):
                paths.append(plot_per_scene(t, out_dir / f"{t.key}_{m}.png", m))
        elif t.key == "cooperation":
            paths.append(plot_gain(t, out_dir / "cooperative_gain.png"))
    return paths
