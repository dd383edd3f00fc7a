"""The leaderboard in four formats, each table's DataFrame rendered by pandas: Markdown
(`DataFrame.to_markdown`), LaTeX and HTML (`Styler.to_latex`, `Styler.to_html`), tidy CSV
(`DataFrame.to_csv`); and `render` / `write`, the library functions of `coquad leaderboard`."""

from __future__ import annotations

import html
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from coquad.io import IOFormatError, atomic_write_bytes, atomic_write_text, check_output_file, check_output_folder
from coquad.results import results_path

from .reported_data import REPORTED_CSV, LeaderboardError, check_reported, load_reported
from .tables import (
    DOWN,
    REPRODUCED,
    Result,
    Table,
    _get,
    _pct,
    build_tables,
    load_map_compatibility,
    load_results,
    map_compatibility_table,
)

if TYPE_CHECKING:
    import pandas as pd
    from pandas.io.formats.style import Styler

FORMATS = {"md": "md", "markdown": "md", "latex": "latex", "tex": "latex", "csv": "csv", "html": "html"}
MISSING = "–"
BOLD = "font-weight: bold;"


def _label_columns(frame: pd.DataFrame, names: list[str]) -> pd.DataFrame:
    """`frame` with the row labels `names` as leading text columns (the index stays, so each row
    keeps its unique key; a table with groups gets them under an empty group)."""
    import pandas as pd

    grouped = frame.columns.nlevels > 1
    labels = pd.DataFrame(
        {("", n) if grouped else n: frame.index.get_level_values(n) for n in names}, index=frame.index
    )
    return pd.concat([labels, frame], axis=1)


def _styler(t: Table, frame: pd.DataFrame, n_labels: int, na_rep: str, **kw) -> Styler:
    """A Styler of `frame` (label columns first, then the table's columns): every value printed
    with its own decimals, the best of each column within its section bold."""
    import pandas as pd
    from pandas.io.formats.style import Styler

    st = Styler(frame, **kw)
    dec = t.decimals().to_numpy()  # rows in the order of `frame`, whatever its index levels
    for j in range(dec.shape[1]):
        for d in sorted(set(dec[:, j])):
            st.format(f"{{:.{d}f}}", subset=(frame.index[dec[:, j] == d], [frame.columns[n_labels + j]]), na_rep=na_rep)
    best = t.best().to_numpy()
    css = [[""] * n_labels + [BOLD if b else "" for b in row] for row in best]
    st.apply(lambda df: pd.DataFrame(css, index=df.index, columns=df.columns), axis=None)
    return st


# ------------------------------------------------------------------ Markdown


def _markdown_table(t: Table) -> str:
    """The table by DataFrame.to_markdown (tabulate's pipe table): labels left, values right,
    each group's name before its columns' names, the best bold."""
    frame, dec, best = t.frame(), t.decimals().to_numpy(), t.best().to_numpy()
    shown = frame.astype(object)
    for (i, j), v in np.ndenumerate(frame.to_numpy()):
        txt = MISSING if np.isnan(v) else f"{v:.{dec[i, j]}f}"
        shown.iat[i, j] = f"**{txt}**" if best[i, j] else txt
    shown.columns = [" ".join(x for x in c if x) if isinstance(c, tuple) else c for c in shown.columns]
    shown = shown.reset_index()
    for n in t.label_names:
        shown[n] = shown[n].str.replace("|", "\\|", regex=False)
    return shown.to_markdown(
        index=False,
        tablefmt="pipe",
        disable_numparse=True,
        colalign=["left"] * len(t.label_names) + ["right"] * len(t.columns),
    )


def to_markdown(tables: list[Table], notes: list[str] = ()) -> str:
    out = ["# CoQuad-Ref leaderboard", ""]
    for t in tables:
        out += [f"## {t.title}", "", _markdown_table(t), "", f"*{t.caption}*", ""]
    if notes:
        out += ["## Published numbers that disagree", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(out)


# ------------------------------------------------------------------ LaTeX

# for pdflatex without extra packages: what Styler's escape="latex" leaves alone (OT1 prints < > as ¡ ¿)
_TEX_UNICODE = {
    "–": "--",
    DOWN: r"$\downarrow$",
    "×": r"$\times$",
    "Δ": r"$\Delta$",
    "÷": r"$\div$",
    "→": r"$\rightarrow$",
    "−": "--",
    "<": r"$<$",
    ">": r"$>$",
}
_TEX = {
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "\\": r"\textbackslash{}",
    **_TEX_UNICODE,
}


def tex_escape(s: str) -> str:
    """Text for LaTeX outside the tables (captions, comments): Styler does not escape those."""
    return "".join(_TEX.get(ch, ch) for ch in str(s))


def _tex_unicode(s) -> str:
    return "".join(_TEX_UNICODE.get(ch, ch) for ch in str(s))


def _latex_table(t: Table) -> str:
    """The tabular: the section's labels (`t.group_labels`) as the sparse row index, italic, a rule
    under each section; the other labels and the values as columns; booktabs rules."""
    groups = list(t.group_labels)
    rest = [n for n in t.label_names if n not in groups]
    frame = t.frame()
    frame = _label_columns(frame, rest).reorder_levels(groups + rest)
    st = _styler(t, frame, len(rest), _tex_unicode(MISSING))
    st.format(escape="latex", formatter=_tex_unicode, subset=list(frame.columns[: len(rest)]))
    st.format_index(escape="latex", formatter=_tex_unicode, axis="index")
    st.format_index(escape="latex", formatter=_tex_unicode, axis="columns")
    st.map_index(lambda v: BOLD, axis="columns")
    st.map_index(lambda v: "font-style: italic;", axis="index", level=0)
    st.hide(axis="index", names=True)
    st.hide(axis="index", level=list(range(len(groups), frame.index.nlevels)))
    tex = st.to_latex(
        hrules=True,
        column_format="l" * (len(groups) + len(rest)) + "|" + "c" * len(t.columns),
        multicol_align="c",
        multirow_align="naive",
        clines="all;data",
        convert_css=True,
    )
    # pandas also rules off the last group, which would double the bottom rule
    return re.sub(r"\n\\cline[^\n]*(?=\n\\bottomrule)", "", tex)


def to_latex(tables: list[Table], notes: list[str] = ()) -> str:
    """A file to \\input into a paper: needs \\usepackage{booktabs} (and graphicx for \\resizebox)."""
    out = [
        "% CoQuad-Ref leaderboard, generated by `coquad leaderboard --format latex`.",
        "% Requires \\usepackage{booktabs} and \\usepackage{graphicx} in the preamble.",
        "% Rows under 'reproduced with coquad' were computed by coquad from results.json files;",
        "% rows under 'reported in the CoRef-GS paper' are the paper's published numbers.",
    ]
    out += [f"% disagreement in the published numbers: {n}" for n in notes]
    for t in tables:
        # the float around pandas' tabular: scaled to the text width, caption and label below
        out += [
            "",
            r"\begin{table}[t]",
            r"\centering",
            r"\scriptsize",
            r"\resizebox{\linewidth}{!}{%",
            _latex_table(t).rstrip("\n") + "%",
            "}",
            rf"\caption{{\textbf{{{tex_escape(t.title)}.}} {tex_escape(t.caption)}}}",
            r"\label{{tab:coquad-{}}}".format(t.key.replace("_", "-")),
            r"\end{table}",
        ]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ CSV (tidy)

CSV_COLUMNS = [
    "source",
    "table",
    "method",
    "sensor_condition",
    "split",
    "scene",
    "setting",
    "mask",
    "group",
    "metric",
    "value",
    "unit",
    "provenance",
]
_REG_UNITS = {"rot_deg": "deg", "tdir_deg": "deg", "scale_err": "|log scale ratio|", "ate_rmse": "m"}


def tidy_rows(results: list[Result], reported: list[dict] | None) -> list[dict]:
    """One row per method x split x scene x metric (scene 'mean' = split level); percent values."""
    rows = []
    for r in reported or []:
        rows.append(
            {
                "source": "reported",
                "table": r["table"],
                "method": r["method"],
                "sensor_condition": "",
                "split": r["split"],
                "scene": r["scene"],
                "setting": "",
                "mask": "",
                "group": "",
                "metric": r["metric"],
                "value": r["value"],
                "unit": r["unit"],
                "provenance": r["provenance"],
            }
        )
    for res in results:
        base = {
            "source": "reproduced",
            "table": "",
            "method": res.name,
            "sensor_condition": res.condition,
            "provenance": f"reproduced with coquad from {'; '.join([res.path, *res.merged_paths])}",
        }

        def add(split, scene, metric, value, unit, setting="", mask="", group=""):
            if value is not None:
                rows.append(
                    {
                        **base,
                        "split": split,
                        "scene": scene,
                        "setting": setting,
                        "mask": mask,
                        "group": group,
                        "metric": metric,
                        "value": value,
                        "unit": unit,
                    }
                )

        def add_ref(split, scene, ref, prefix=""):
            for setting, masks in (ref or {}).items():
                for mask, e in (masks or {}).items():
                    for m in ("mIoU", "mAcc"):
                        add(split, scene, m, _pct(_get(e, m)), "%", setting, mask, prefix.rstrip(";"))
                    for grp, vals in (e.get("breakdown") or {}).items():
                        for val, be in vals.items():
                            for m in ("mIoU", "mAcc"):
                                add(split, scene, m, _pct(_get(be, m)), "%", setting, mask, f"{prefix}{grp}={val}")

        def add_agents(split, scene, per_agent, prefix="", stat=()):
            # per agent X ≠ A (scenes of more than two agents only: a two-agent CSV is as it was)
            for a, pa in (per_agent or {}).items():
                for m in ("rot_deg", "tdir_deg", "scale_err"):
                    add(split, scene, m, _get(pa, m, *stat), _REG_UNITS[m], group=f"{prefix}agent={a}")

        for key, sc in res.data["scenes"].items():
            split = key.split("/", 1)[0] if "/" in key else ""
            for m, u in _REG_UNITS.items():
                add(split, key, m, _get(sc, "registration", m), u)
            if "num_agents" in sc:
                add_agents(split, key, (sc.get("registration") or {}).get("per_agent"))
            add_ref(split, key, sc.get("referring"))
        for split, sp in res.data["splits"].items():
            for m, u in _REG_UNITS.items():
                add(split, "mean", m, _get(sp, "registration", m, "mean"), u)
            add_ref(split, "mean", sp.get("referring"))
            # the split's means over its scenes of N agents (group "agents=N")
            for n, g in (sp.get("by_agents") or {}).items():
                for m, u in _REG_UNITS.items():
                    add(split, "mean", m, _get(g, "registration", m, "mean"), u, group=f"agents={n}")
                reg = g.get("registration") or {}
                add_agents(split, "mean", reg.get("per_agent"), f"agents={n};", ("mean",))
                add_ref(split, "mean", g.get("referring"), f"agents={n};")
    return rows


def to_csv(results: list[Result], reported: list[dict] | None) -> str:
    import pandas as pd

    df = pd.DataFrame(tidy_rows(results, reported), columns=CSV_COLUMNS)
    df["value"] = df["value"].astype(float)
    return df.to_csv(index=False, lineterminator="\n")


# ------------------------------------------------------------------ HTML

# Sorts the rows of one section (the cells carrying the same "secN" class) among themselves.
_SCRIPT = """
function lbSort(th){var table=th.closest('table');var idx=Array.prototype.indexOf.call(th.parentNode.children,th);
var asc=th.getAttribute('data-dir')!=='asc';
th.parentNode.querySelectorAll('th').forEach(function(h){h.removeAttribute('data-dir');});
th.setAttribute('data-dir',asc?'asc':'desc');var tb=table.tBodies[0],blocks=[],key=null;
Array.prototype.slice.call(tb.rows).forEach(function(r){
var k=(r.cells[0].className.match(/\\bsec\\d+\\b/)||[''])[0];if(k!==key){blocks.push([]);key=k;}
blocks[blocks.length-1].push(r);});
blocks.forEach(function(rows){rows.sort(function(a,b){var x=a.cells[idx].textContent,y=b.cells[idx].textContent;
var fx=parseFloat(x),fy=parseFloat(y);
var c=(!isNaN(fx)&&!isNaN(fy))?fx-fy:(isNaN(fx)&&!isNaN(fy)?1:(!isNaN(fx)&&isNaN(fy)?-1:x.localeCompare(y)));
return asc?c:-c;});rows.forEach(function(r){tb.appendChild(r);});});}
document.addEventListener('DOMContentLoaded',function(){
document.querySelectorAll('table.sortable thead tr:last-child th').forEach(function(th){
th.addEventListener('click',function(){lbSort(th);});});});
"""

_STYLE = """body{font-family:system-ui,sans-serif;margin:2em;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:13px}
th,td{padding:3px 8px;border-bottom:1px solid #ddd;text-align:right}
thead tr:last-child th{cursor:pointer;background:#f4f4f4;border-top:2px solid #333}td.lab{text-align:left}
caption{caption-side:bottom;text-align:left;font-size:12px;color:#555;padding-top:4px}
th[data-dir=asc]::after{content:' \\25B2'}th[data-dir=desc]::after{content:' \\25BC'}"""

_REPRODUCED_CSS = "background-color: #eef6ee;"


def _html_table(t: Table) -> str:
    """The table by Styler.to_html: the labels as the first columns, each row's cells classed by
    its section (`secN`, for the sort script), reproduced rows green, the best of each column bold."""
    import pandas as pd

    frame = _label_columns(t.frame(), t.label_names)
    nl = len(t.label_names)
    # the table's id is T_<key>, and its cell styles name it: they apply to this table only
    st = _styler(t, frame, nl, MISSING, uuid=t.key, cell_ids=False)
    st.format(escape="html", subset=list(frame.columns[:nl]))
    st.format_index(escape="html", axis="columns")
    st.map_index(
        lambda v: "text-align: left;" if v in t.label_names else "", axis="columns", level=frame.columns.nlevels - 1
    )
    secs = [(i, sec.source) for i, sec in enumerate(t.sections) for _ in sec.rows]
    st.set_td_classes(
        pd.DataFrame(
            [[f"sec{i}" + (" lab" if j < nl else "") for j in range(frame.shape[1])] for i, _ in secs],
            index=frame.index,
            columns=frame.columns,
        )
    )
    green = [[_REPRODUCED_CSS if src == REPRODUCED else ""] * frame.shape[1] for _, src in secs]
    st.apply(lambda df: pd.DataFrame(green, index=df.index, columns=df.columns), axis=None)
    st.hide(axis="index")
    st.set_table_attributes('class="sortable"')
    st.set_caption(html.escape(t.caption))
    return st.to_html()


def to_html(tables: list[Table], notes: list[str] = ()) -> str:
    from .plots import page_charts

    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        "<title>CoQuad-Ref leaderboard</title>",
        f"<style>{_STYLE}</style>",
        f"<script>{_SCRIPT}</script>",
        "</head>",
        "<body>",
        "<h1>CoQuad-Ref leaderboard</h1>",
        (
            "<p>Rows marked <em>reproduced with coquad</em> (green) were computed by coquad from "
            "results.json files; rows marked <em>reported in the CoRef-GS paper</em> are the published "
            "numbers. Click a column header to sort (each block sorts on its own). Bold: best of the "
            f"column within its block; {DOWN}: lower is better.</p>"
        ),
    ]
    for t in tables:
        out.append(f'<h2 id="{e(t.key)}">{e(t.title)}</h2>')
        out.append(_html_table(t).strip())
        charts = page_charts(t)
        if charts:
            out.append(f'<div class="charts">{"".join(charts)}</div>')
    if notes:
        out.append(
            "<h2>Published numbers that disagree</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>"
        )
    out += ["</body>", "</html>"]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------ the library functions


def _inputs(results: list[str], reported: bool) -> tuple[list[Result], list[dict] | None]:
    res = load_results(list(results or []))
    rep = load_reported() if reported else None
    if not res and not rep:
        raise LeaderboardError("nothing to show: give results.json files and/or --reported")
    return res, rep


def _compat_inputs(
    results: list[str], reported: bool, map_compatibility: str | Path | None
) -> tuple[list[Result], list[dict] | None, dict | None]:
    """`_inputs`, and the map-compatibility figures if given (then they alone are enough to show)."""
    if map_compatibility is None:
        return (*_inputs(results, reported), None)
    compat = load_map_compatibility(map_compatibility)
    return load_results(list(results or [])), (load_reported() if reported else None), compat


def _format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise LeaderboardError(f"unknown format {fmt!r}: use one of md, latex, csv, html")
    return FORMATS[fmt]


def _check_compat_format(fmt: str, map_compatibility) -> None:
    if map_compatibility is not None and fmt == "csv":
        raise LeaderboardError(
            "--map-compatibility: the csv format holds results.json rows only; use md, latex or html"
        )


def _render(res: list[Result], rep: list[dict] | None, fmt: str, compat: dict | None = None) -> str:
    notes = [str(d) for d in check_reported(rep)] if rep else []
    if fmt == "csv":
        return to_csv(res, rep)
    tables = build_tables(res, rep)
    if compat is not None:
        tables.append(map_compatibility_table(compat, rep))
    if not tables:
        raise LeaderboardError("nothing to show: the inputs have no registration or referring numbers")
    return {"md": to_markdown, "latex": to_latex, "html": to_html}[fmt](tables, notes)


def render(results: list[str], reported: bool, fmt: str, map_compatibility: str | Path | None = None) -> str:
    """The leaderboard of the results.json files `results` (and the paper's published numbers if
    `reported`) as text in format `fmt` (md, latex, csv, html). `map_compatibility`: the figures
    file of bench/map_compatibility.py, whose table (Table 3a) comes last (md, latex, html).
    Raises LeaderboardError."""
    fmt = _format(fmt)
    _check_compat_format(fmt, map_compatibility)
    res, rep, compat = _compat_inputs(results, reported, map_compatibility)
    return _render(res, rep, fmt, compat)


def _input_paths(results: list[str], reported: bool, map_compatibility: str | Path | None = None) -> list[Path]:
    """Every file or folder the leaderboard reads: each argument as given, the results.json it
    names, the shipped published numbers and the map-compatibility figures."""
    paths: list[Path] = []
    for r in results or []:
        paths += [Path(r), results_path(r)]
    if reported:
        paths.append(REPORTED_CSV)
    if map_compatibility is not None:
        paths.append(Path(map_compatibility))
    return paths


def _beside(a: Path, b: Path) -> bool:
    """`a` is `b` or lies under it (by the resolved paths, so `x/../x` and links count)."""
    a, b = a.resolve(), b.resolve()
    return a == b or b in a.parents


def check_outputs(
    results: list[str],
    reported: bool,
    out: str | Path | None = None,
    plots: str | Path | None = None,
    map_compatibility: str | Path | None = None,
) -> None:
    """Refuse, before anything is read or written, an `out` file or `plots` folder that cannot be
    written or would overwrite an input (the same file by inode), a `plots` folder on, inside or
    around an input folder, and an `out` and `plots` that take each other's place. One
    LeaderboardError line naming the option (docs/FORMAT.md §1.1)."""
    inputs = _input_paths(results, reported, map_compatibility)
    try:
        if out is not None:
            check_output_file(out, inputs, option="--out")
        if plots is not None:
            check_output_folder(plots, inputs, option="--plots")
    except IOFormatError as e:
        raise LeaderboardError(str(e)) from None
    if out is not None and plots is not None and _beside(Path(plots), Path(out)):
        raise LeaderboardError(f"--plots {plots}: is the --out file {out} or lies under it")


def write(
    results: list[str],
    reported: bool,
    fmt: str,
    out: str | Path | None = None,
    plots: str | Path | None = None,
    map_compatibility: str | Path | None = None,
) -> list[Path]:
    """Write the leaderboard in format `fmt` to the file `out` (atomically) if given, and the
    matplotlib plots (per-scene bars per method, the cooperative gain, PNG) into the folder `plots`
    if given. `map_compatibility`: as in `render`. Returns the files written, the leaderboard
    first. Raises LeaderboardError.

    Every output is checked (`check_outputs`) before any input is read, and everything is
    rendered in memory before the first file is written: bad input writes nothing."""
    fmt = _format(fmt)
    _check_compat_format(fmt, map_compatibility)
    check_outputs(results, reported, out, plots, map_compatibility)
    res, rep, compat = _compat_inputs(results, reported, map_compatibility)
    text = _render(res, rep, fmt, compat) if out is not None else None
    pngs: dict[str, bytes] = {}
    if plots is not None:
        from .plots import render_plots

        pngs = render_plots(build_tables(res, rep))
        if out is not None and any(_beside(Path(out), Path(plots) / n) for n in pngs):
            raise LeaderboardError(f"--out {out}: a plot of --plots {plots} has that name; choose another")
    written: list[Path] = []
    if out is not None:
        atomic_write_text(out, text)
        written.append(Path(out))
    for name, data in pngs.items():
        atomic_write_bytes(Path(plots) / name, data)
        written.append(Path(plots) / name)
    return written
