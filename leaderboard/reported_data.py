"""The CoRef-GS paper's published numbers as a tidy project data file, and their checks.

``leaderboard/reported/paper_reported.csv`` ships with the package and is all that is read at run
time. `build_reported(src_dir, out)` writes it from the paper's tables transcribed by hand into
three CSV files (``registration.csv``: split, method, rot_deg, tdir_deg, ate; ``referring_per_scene.csv``:
split, method, metric, S1…, mean; ``ablations.csv``: table, setting, metric, value; lines starting
with ``#`` are comments). Run it again with::

    python -m leaderboard.reported_data SRC_DIR [OUT_CSV]

Columns: table, split, method, scene, metric, value, unit, provenance. ``value`` keeps the
published digits (read it as text to know how many decimals the paper printed). ``scene`` is
``S1``… for per-scene values and ``mean`` for split-level numbers; ``split`` is empty where the
paper does not say.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from coquad.errors import CoquadError
from coquad.io import atomic_write_text

REPORTED_CSV = Path(__file__).with_name("reported") / "paper_reported.csv"
COLUMNS = ["table", "split", "method", "scene", "metric", "value", "unit", "provenance"]
_UNIT = {
    "mIoU": "%",
    "mAcc": "%",
    "rot_deg": "deg",
    "tdir_deg": "deg",
    "ate_rmse": "scene units",
    "relative_percent": "%",
}
_TABLE_NO = {"1": "1", "2": "2", "3a": "3", "3b": "3", "4a": "4", "4b": "4"}
_ABL_SPLIT = {"4a": "sim"}  # Table 4a: "on the simulation split"; 3a/3b/4b do not say


class LeaderboardError(CoquadError):
    """Bad input to the leaderboard: a missing or malformed file, an unknown format, nothing to show."""


def _read(path: Path) -> list[dict]:
    lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")]
    return list(csv.DictReader(io.StringIO("\n".join(lines))))


def _row(table, split, method, scene, metric, value):
    return {
        "table": table,
        "split": split,
        "method": method,
        "scene": scene,
        "metric": metric,
        "value": value.strip(),
        "unit": _UNIT[metric],
        "provenance": f"reported in the CoRef-GS paper, Table {_TABLE_NO[table]}",
    }


def build_reported(src_dir: str | Path, out: str | Path = REPORTED_CSV) -> Path:
    """Write the tidy CSV of the published numbers from the transcribed tables in `src_dir`."""
    src = Path(src_dir)
    rows = []
    for r in _read(src / "registration.csv"):
        for m, col in (("rot_deg", "rot_deg"), ("tdir_deg", "tdir_deg"), ("ate_rmse", "ate")):
            rows.append(_row("1", r["split"], r["method"], "mean", m, r[col]))
    for r in _read(src / "referring_per_scene.csv"):
        for k, v in r.items():
            if k.startswith("S") and v not in (None, ""):
                rows.append(_row("2", r["split"], r["method"], k, r["metric"], v))
        rows.append(_row("2", r["split"], r["method"], "mean", r["metric"], r["mean"]))
    for r in _read(src / "ablations.csv"):
        t = r["table"].split("_", 1)[0]
        metric = "ate_rmse" if r["metric"] == "ate" else r["metric"]
        rows.append(_row(t, _ABL_SPLIT.get(t, ""), r["setting"], "mean", metric, r["value"]))
    out = Path(out)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(out, buf.getvalue())  # the shipped file is never left half-written
    return out


def load_reported(path: str | Path = REPORTED_CSV) -> list[dict]:
    """The published numbers: dict rows with ``value`` a float and ``decimals`` as printed."""
    path = Path(path)
    if not path.is_file():
        raise LeaderboardError(f"published numbers not found: {path}")
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise LeaderboardError(f"{path}: cannot read ({e})") from None
    if not rows or set(COLUMNS) - set(rows[0]):
        raise LeaderboardError(f"{path}: not a reported-numbers CSV (columns {', '.join(COLUMNS)})")
    for line, r in enumerate(rows, start=2):  # line 1 is the header
        txt = (r["value"] or "").strip()
        try:
            value = float(txt)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise LeaderboardError(f"{path}:{line}: value: expected a finite number, got {txt!r}")
        r["decimals"] = len(txt.split(".", 1)[1]) if "." in txt else 0
        r["value"] = value
    return rows


@dataclass
class Disagreement:
    """Published numbers that do not agree beyond rounding."""

    what: str
    published: float
    expected: float
    tolerance: float

    def __str__(self) -> str:
        return (
            f"{self.what}: published {self.published:g}, expected {self.expected:.4g} "
            f"(|diff| {abs(self.published - self.expected):.4g} > rounding {self.tolerance:.3g})"
        )


def _half_ulp(decimals: int) -> float:
    return 0.5 * 10.0 ** (-decimals)


def check_reported(rows: list[dict] | None = None) -> list[Disagreement]:
    """Check the published per-scene values against the published means (Table 2), and the numbers
    that the paper prints twice (Table 1 "Ours" vs Table 4a "w/ PO"; Table 3b cooperative vs 4b
    full). Returns the disagreements beyond rounding; empty if everything agrees."""
    rows = load_reported() if rows is None else rows
    out: list[Disagreement] = []
    t2: dict[tuple, dict] = {}
    for r in rows:
        if r["table"] == "2":
            t2.setdefault((r["split"], r["method"], r["metric"]), {})[r["scene"]] = r
    for (split, method, metric), cells in t2.items():
        scenes = [c for s, c in cells.items() if s != "mean"]
        if "mean" not in cells or not scenes:
            continue
        mean = cells["mean"]
        calc = sum(c["value"] for c in scenes) / len(scenes)
        tol = _half_ulp(mean["decimals"]) + _half_ulp(min(c["decimals"] for c in scenes)) + 1e-9
        if abs(calc - mean["value"]) > tol:
            out.append(
                Disagreement(
                    f"Table 2 {split} {method} {metric} Mean vs mean of S1..S{len(scenes)}", mean["value"], calc, tol
                )
            )

    def get(table, method, metric):
        for r in rows:
            if r["table"] == table and r["method"] == method and r["metric"] == metric:
                return r
        return None

    pairs = [
        (("1", "CoRef-GS", m), ("4a", "w/ PO", m), f"Table 1 CoRef-GS sim {m} vs Table 4a w/ PO {m}")
        for m in ("rot_deg", "tdir_deg", "ate_rmse")
    ]
    pairs += [
        (("3b", "Cooperative aligned map", m), ("4b", "full", m), f"Table 3b cooperative {m} vs Table 4b full {m}")
        for m in ("mIoU", "mAcc")
    ]
    for a, b, what in pairs:
        ra = (
            get(*a)
            if a[0] != "1"
            else next(
                (
                    r
                    for r in rows
                    if r["table"] == "1" and r["split"] == "sim" and r["method"] == a[1] and r["metric"] == a[2]
                ),
                None,
            )
        )
        rb = get(*b)
        if ra is None or rb is None:
            continue
        tol = _half_ulp(ra["decimals"]) + _half_ulp(rb["decimals"]) + 1e-9
        if abs(ra["value"] - rb["value"]) > tol:
            out.append(Disagreement(what, rb["value"], ra["value"], tol))
    return out


if __name__ == "__main__":  # pragma: no cover
    if len(sys.argv) < 2:
        sys.exit("usage: python -m leaderboard.reported_data SRC_DIR [OUT_CSV]")
    p = build_reported(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else REPORTED_CSV)
    print(f"wrote {p}")
    for d in check_reported(load_reported(p)):
        print("disagreement:", d)
