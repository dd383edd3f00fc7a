"""The benchmark report: one standalone HTML page for one scene and a few evaluated submissions.

Sections: a header (what was run, when, with which coquad, where the outputs are), the scene seen
by each robot (RGB, colour-mapped depth, colour-coded instance maps), the trajectories in A's
local frame before and after each method's `T_<X>_to_A` next to the truth, a few queries with the
truth and every method's predicted mask (fused setting, amodal IoU), and the results tables.

Images are inlined (JPEG thumbnails, PNG plot), the CSS is inline and there is no script, so the
page opens in any browser without a network. Like the evaluator, it reads the annotations.
"""

from __future__ import annotations

import base64
import html
import io
import os
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from itertools import zip_longest
from pathlib import Path
from typing import Any

import numpy as np

from coquad import __version__
from coquad.dataset import Dataset, DatasetError, Scene, SceneAnnotations
from coquad.errors import CoquadError
from coquad.io import IOFormatError, atomic_write_text, rle_decode
from coquad.metrics import mask_iou
from coquad.results import ResultsError, read_results
from coquad.show import TARGET_RGB, ShowError, draw_outline, jpeg_data_uri, render_query
from coquad.submission import FUSED, Submission, SubmissionError, decode_mask, load_submission, transform

PRED_RGB = (255, 0, 200)  # predicted mask fill (magenta: apart from the yellow truth outline)
#: Query categories in the order the report picks them (one of each first).
CATEGORIES = ("cooperative", "view-dependent", "view-independent", "none")
METHOD_COLOURS = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


class ReportError(CoquadError):
    """Inputs the report cannot be made from (unknown scene, missing or foreign results, …)."""


@dataclass
class _Method:
    name: str
    submission_path: Path | None
    results_path: Path | None
    results: dict | None
    submission: Submission | None


# --------------------------------------------------------------------------- small helpers


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _img(uri: str, alt: str, **attrs: str) -> str:
    extra = "".join(f' {k.rstrip("_").replace("_", "-")}="{_e(v)}"' for k, v in attrs.items())
    return f'<img src="{uri}" alt="{_e(alt)}"{extra}>'


def _fmt(x: Any, nd: int = 2, pct: bool = False) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    return f"{100 * x:.1f}" if pct else f"{x:.{nd}f}"


def _link(path: Path | None, base: Path) -> str:
    """A relative link from the report's folder (absolute if on another drive), named by the path
    as given, or, for a file under the report's folder, as the link reaches it (so a report built
    in a folder that is then moved into place whole, as the demo's, names no temporary folder)."""
    if path is None:
        return "—"
    try:
        rel = os.path.relpath(Path(path).resolve(), base.resolve())
    except ValueError:
        rel = Path(path).resolve().as_uri()
    return f'<a href="{_e(Path(rel).as_posix())}"><code>{_e(_shown(path, base))}</code></a>'


def _shown(path: Path, base: Path) -> str:
    p, b = Path(path).resolve(), base.resolve()
    return Path(os.path.relpath(p, b)).as_posix() if p == b or b in p.parents else str(path)


def colour_ids(ids: np.ndarray) -> np.ndarray:
    """RGB of an id map; the colour depends on the id only, so an object keeps its colour in
    every frame and for both robots (ids are global instance ids). 0 (background) is black."""
    ids = np.asarray(ids, dtype=np.int64)
    # a fixed hash of the id (Knuth's multiplicative constant) instead of a random table
    h = (ids * 2654435761) & 0xFFFFFF
    rgb = np.stack([(h >> 16) & 255, (h >> 8) & 255, h & 255], axis=-1)
    rgb = (60 + rgb * (195 / 255)).astype(np.uint8)  # never too dark to tell from background
    rgb[ids == 0] = 0
    return rgb


def colour_depth(depth_m: np.ndarray, far_m: float) -> np.ndarray:
    """Turbo colour map, near = red, far = blue; invalid depth (NaN) black."""
    import matplotlib

    x = np.clip(np.nan_to_num(depth_m, nan=far_m) / far_m, 0, 1)
    rgb = (matplotlib.colormaps["turbo"](1 - x)[..., :3] * 255).astype(np.uint8)
    rgb[~np.isfinite(depth_m)] = 0
    return rgb


# --------------------------------------------------------------------------- loading


def _load_results(name: str, path: Path, scene_key: str) -> dict:
    try:
        res = read_results(path)
    except ResultsError as e:
        raise ReportError(f"results of {name!r}: {e}") from None
    if scene_key not in res["scenes"]:
        raise ReportError(f"{path}: results of {name!r} do not cover scene {scene_key!r}")
    return res


def _load_methods(submissions: dict, results: dict, scene_key: str) -> list[_Method]:
    names = list(dict.fromkeys([*submissions, *results]))
    if not names:
        raise ReportError("no methods: give at least one submission or results file")
    out: list[_Method] = []
    try:
        for n in names:
            rp = Path(results[n]) if n in results else None
            res = _load_results(n, rp, scene_key) if rp is not None else None
            sp = Path(submissions[n]) if n in submissions else None
            sub = None
            if sp is not None:
                try:
                    sub = load_submission(sp)
                except SubmissionError as e:
                    raise ReportError(f"submission of {n!r}: {e}") from None
            out.append(_Method(n, sp, rp, res, sub))
    except BaseException:
        for m in out:
            if m.submission is not None:
                m.submission.close()
        raise
    return out


# --------------------------------------------------------------------------- sections


def scene_section(sc: Scene, ann: SceneAnnotations, per_agent: int = 4, width: int = 200) -> str:
    """Each robot's frames (evenly spread over its run): RGB, depth and instance rows."""
    depths = {}
    for a in sc.agents:
        n = sc.info.agents[a].num_frames
        for i in np.unique(np.linspace(0, n - 1, min(per_agent, n)).round().astype(int)) if n else []:
            depths[(a, int(i))] = sc.depth_m(a, int(i))
    finite = [d[np.isfinite(d)] for d in depths.values()]
    finite = np.concatenate(finite) if finite else np.zeros(0)
    # one depth scale for the whole scene, so both robots' maps compare
    far_m = float(np.percentile(finite, 99)) if finite.size else 1.0
    far_m = max(far_m, 1e-3)
    parts = [
        f"<p>{len(sc.agents)} robots, {sc.info.width}×{sc.info.height} px. Rows: RGB; depth "
        f"(turbo colour map, red = near, blue ≥ {far_m:.1f} m, black = no depth); instance ids from the "
        "annotations (one colour per object, shared by both robots; black = background).</p>"
    ]
    for a in sc.agents:
        frames = sorted(i for (b, i) in depths if b == a)
        rows = []
        for label, get in (
            ("RGB", lambda i: sc.rgb(a, i)),
            ("depth", lambda i: colour_depth(depths[(a, i)], far_m)),
            ("instances", lambda i: colour_ids(ann.instance_map(a, i))),
        ):
            cells = "".join(
                f"<td>{_img(jpeg_data_uri(get(i), width, 90), f'robot {a} frame {i} {label}', width=str(width))}</td>"
                for i in frames
            )
            rows.append(f'<tr><th class="lab">{label}</th>{cells}</tr>')
        head = "".join(f"<th>frame {i}</th>" for i in frames)
        parts.append(
            f"<h3>Robot {_e(a)} ({sc.info.agents[a].num_frames} frames)</h3>"
            f'<table class="tiles"><tr><th></th>{head}</tr>{"".join(rows)}</table>'
        )
    return "\n".join(parts)


def trajectory_plot(sc: Scene, ann: SceneAnnotations, methods: list[_Method]) -> bytes:
    """PNG, top view (x–y) in A's local frame: A's camera centres, each other robot's centres as
    given (its own frame, as if T = identity), mapped by each method's `T_<X>_to_A`, and mapped by
    the true `T_<X>_to_A = S_W_LA⁻¹ ∘ S_W_LX`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    truth = ann.truth
    fig, ax = plt.subplots(figsize=(8.0, 6.5))
    outline = (sc.info.extra.get("summary", {}).get("room", {}) or {}).get("outline")
    if outline and "A" in truth.S_W_L:
        # the room's floor outline (world) drawn in A's frame, only as a guide for the eye
        P = np.c_[np.asarray(outline, float), np.zeros(len(outline))]
        P = truth.S_W_L["A"].inverse().apply(np.r_[P, P[:1]])
        ax.plot(P[:, 0], P[:, 1], "-", color="0.75", lw=1, label="room outline (truth)")
    pa = sc.poses("A").positions
    ax.plot(pa[:, 0], pa[:, 1], "-o", color="k", ms=3, lw=2, label="A (reference frame)")
    styles = ("-", "--", "-.", ":")
    for k, a in enumerate(x for x in sc.agents if x != "A"):
        ls = styles[k % len(styles)]
        pb = sc.poses(a).positions
        ax.plot(
            pb[:, 0], pb[:, 1], ls, color="0.55", marker="x", ms=3, lw=1, label=f"{a} before alignment (T = identity)"
        )
        pt = truth.T_to_A(a).apply(pb)
        ax.plot(pt[:, 0], pt[:, 1], ls, color="tab:green", lw=5, alpha=0.45, label=f"{a} truth (gt T_{a}_to_A)")
        for j, m in enumerate(methods):
            ss = m.submission.scenes.get(sc.key) if m.submission is not None else None
            T = transform(ss, a, f"{m.name}: scenes.{sc.key}") if ss is not None else None
            if T is None:
                continue
            p = T.apply(pb)
            ax.plot(
                p[:, 0],
                p[:, 1],
                ls,
                color=METHOD_COLOURS[j % len(METHOD_COLOURS)],
                marker=".",
                ms=4,
                lw=1.3,
                label=f"{a} aligned by {m.name}",
            )
        ax.plot(*pt[0, :2], "o", color="tab:green", ms=7)
    ax.plot(*pa[0, :2], "o", color="k", ms=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x in A's local frame [m]")
    ax.set_ylabel("y in A's local frame [m]")
    ax.set_title(f"{sc.key}: camera centres, top view (dots: start)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best", framealpha=0.85)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def _registration_table(methods: list[_Method], scene_key: str, agents: list[str]) -> str:
    others = [a for a in agents if a != "A"]
    head = (
        "<tr><th class='lab'>method</th><th class='lab'>agent</th><th>Rot ° ↓</th><th>T-dir ° ↓</th>"
        "<th>scale err ↓</th><th>ATE m ↓</th><th>reg.-induced RMSE m ↓</th><th class='lab'>note</th></tr>"
    )
    rows = []
    for m in methods:
        reg = (m.results or {}).get("scenes", {}).get(scene_key, {}).get("registration") if m.results else None
        if reg is None:
            rows.append(
                f"<tr><td class='lab'>{_e(m.name)}</td><td class='lab'></td>"
                + "<td>—</td>" * 5
                + "<td class='lab'>no results.json</td></tr>"
            )
            continue
        for a in others:
            pa = reg.get("per_agent", {}).get(a, {})
            note = "T missing: scored as identity" if pa.get("missing") else reg.get("note", "")
            rows.append(
                f"<tr data-method='{_e(m.name)}'><td class='lab'>{_e(m.name)}</td><td class='lab'>{_e(a)}</td>"
                f"<td>{_fmt(pa.get('rot_deg'))}</td><td>{_fmt(pa.get('tdir_deg'))}</td>"
                f"<td>{_fmt(pa.get('scale_err'), 4)}</td><td>{_fmt(reg.get('ate_rmse'), 3)}</td>"
                f"<td>{_fmt(pa.get('registration_induced_rmse'), 3)}</td><td class='lab'>{_e(note)}</td></tr>"
            )
    return (
        f"<table id='registration-table'><caption>Registration errors of {_e(scene_key)} from each results.json: "
        "rotation and translation-direction errors of T_X_to_A (degrees), |log scale ratio|, the joint aligned ATE "
        "RMSE (metres, world) and the RMSE of X's centres mapped by the estimate vs the truth.</caption>"
        f"{head}{''.join(rows)}</table>"
    )


def trajectories_section(sc: Scene, ann: SceneAnnotations, methods: list[_Method]) -> str:
    png = trajectory_plot(sc, ann, methods)
    uri = "data:image/png;base64," + base64.b64encode(png).decode()
    return f"<p>{_img(uri, 'trajectory plot', id='trajectory-plot', class_='plot')}</p>" + _registration_table(
        methods, sc.key, sc.agents
    )


def pick_queries(sc: Scene, ann: SceneAnnotations, n: int) -> list:
    """Up to `n` queries, one of each category in turn (cooperative, view-dependent,
    view-independent, attribute-only), then a second of each, …; within a category the asking robots
    alternate, each in `queries.json` order."""
    buckets: dict[str, list] = {c: [] for c in CATEGORIES}
    for q in sc.queries():
        t = ann.truth.queries.get(q.query_id)
        if t is None:
            raise ReportError(f"{ann.dir / 'gt.json'}: no truth for query {q.query_id}")
        buckets["cooperative" if t.kind == "cooperative" else t.relation_type].append(q)
    for c, qs in buckets.items():
        # alternate the asking robots inside a category, so both robots' views are shown
        by_agent = [[q for q in qs if q.agent == a] for a in sc.agents]
        buckets[c] = [q for tier in zip_longest(*by_agent) for q in tier if q is not None]
    out: list = []
    while len(out) < n and any(buckets.values()):
        for c in CATEGORIES:
            if buckets[c] and len(out) < n:
                out.append(buckets[c].pop(0))
    return out


def _prediction_overlay(view: np.ndarray, pred: np.ndarray, amodal: np.ndarray) -> np.ndarray:
    img = view.copy()
    img[pred] = (0.45 * img[pred] + 0.55 * np.array(PRED_RGB)).astype(np.uint8)
    draw_outline(img, amodal, TARGET_RGB, 1)
    return img


def queries_section(
    ds: Dataset, sc: Scene, ann: SceneAnnotations, methods: list[_Method], max_queries: int, width: int = 230
) -> str:
    from pycocotools import mask as mask_utils

    setting = FUSED
    size = (sc.info.height, sc.info.width)
    fw = f" style='width:{width}px'"
    blocks = []
    for q in pick_queries(sc, ann, max_queries):
        try:
            truth_img, rec = render_query(ds, sc.key, q.query_id)
        except (ShowError, DatasetError) as e:
            raise ReportError(str(e)) from None
        view = sc.query_view_rgb(q.agent, q.view)
        truth_img = truth_img[truth_img.shape[0] - view.shape[0] :]  # drop show's text bar: the caption has it
        amodal = rle_decode(ann.query_masks_rle(q.query_id)["amodal"])
        figs = [
            f"<figure{fw}>{_img(jpeg_data_uri(view, width, 85), 'query view', width=str(width))}"
            f"<figcaption>query view {_e(q.agent)}/{_e(q.view)}</figcaption></figure>",
            f"<figure class='truth'{fw}>{_img(jpeg_data_uri(truth_img, width, 85), 'ground truth', width=str(width))}"
            "<figcaption>truth: amodal outline, visible part filled"
            + (", landmark cyan" if rec["landmark_id"] is not None else "")
            + "</figcaption></figure>",
        ]
        for m in methods:
            ss = m.submission.scenes.get(sc.key) if m.submission is not None else None
            raw = ss.referring.get(setting, {}).get(q.query_id) if ss is not None else None
            if raw is None:
                why = "no submission given" if m.submission is None else "no prediction"
                figs.append(
                    f"<figure class='pred missing' data-method='{_e(m.name)}'{fw}>"
                    f"<div class='none' style='width:{width}px'>{why}</div>"
                    f"<figcaption><b>{_e(m.name)}</b>: {why} (IoU 0 when scored)</figcaption></figure>"
                )
                continue
            try:
                coco = decode_mask(m.submission, raw, f"{m.name}: {setting}.{q.query_id}", size)
                pred = mask_utils.decode(coco).astype(bool)
            except (SubmissionError, IOFormatError) as e:
                raise ReportError(f"submission of {m.name!r}: {e}") from None
            iou = mask_iou(pred, amodal).iou
            uri = jpeg_data_uri(_prediction_overlay(view, pred, amodal), width, 85)
            figs.append(
                f"<figure class='pred' data-method='{_e(m.name)}' data-iou='{iou:.6f}'{fw}>"
                f"{_img(uri, m.name + ' prediction', width=str(width))}"
                f"<figcaption><b>{_e(m.name)}</b>: IoU {iou:.3f}</figcaption></figure>"
            )
        tags = f"{rec['kind']} · {rec['relation_type']}" + (f" · {rec['relation']}" if rec["relation"] else "")
        blocks.append(
            f"<div class='query' data-query-id='{_e(q.query_id)}'><h3>“{_e(q.text)}”</h3>"
            f"<p class='tags'>{_e(q.query_id)} · asked by {_e(q.agent)} · {_e(tags)} · "
            f"{rec['num_distractors']} distractor(s) · target visible {rec['visible_fraction']:.0%}</p>"
            + "".join(figs)
            + "</div>"
        )
    n_all = len(sc.queries())
    intro = (
        f"<p>{len(blocks)} of {n_all} queries, chosen to cover the kinds (cooperative, view-dependent, "
        f"view-independent, attribute-only). Predictions are each method's <b>{setting}</b> masks (magenta); the "
        "yellow outline is the amodal truth, against which the IoU is computed (the official mask).</p>"
    )
    return intro + "\n".join(blocks)


def _summary_rows(methods: list[_Method], get, agents: list[str]) -> str:
    rows = []
    for m in methods:
        d = get(m.results) if m.results else None
        if d is None:
            continue
        reg, ref = d["registration"], d["referring"]

        def cell(setting: str, key: str, pct: bool = True) -> str:
            v = ref.get(setting, {}).get("amodal", {}).get(key)
            return f"<td>{_fmt(v, pct=pct)}</td>"

        def r(key: str, nd: int) -> str:
            v = reg.get(key)
            v = v.get("mean") if isinstance(v, dict) else v
            return f"<td>{_fmt(v, nd)}</td>"

        fused = ref.get(FUSED, {}).get("amodal", {})
        rows.append(
            f"<tr data-method='{_e(m.name)}'><td class='lab'>{_e(m.name)}</td>"
            f"<td class='lab'>{_e(m.results.get('method', {}).get('track', ''))}</td>"
            + r("rot_deg", 2)
            + r("tdir_deg", 2)
            + r("scale_err", 4)
            + r("ate_rmse", 3)
            + cell(FUSED, "mIoU")
            + cell(FUSED, "mAcc")
            + cell(FUSED, "acc50")
            + "".join(cell(a, "mIoU") for a in agents)
            + f"<td>{fused.get('num_missing', '—')}/{fused.get('num_queries', '—')}</td></tr>"
        )
    return "".join(rows)


def _summary_table(methods: list[_Method], get, agents: list[str], caption: str, tid: str) -> str:
    head = (
        "<tr><th class='lab'>method</th><th class='lab'>track</th><th>Rot ° ↓</th><th>T-dir ° ↓</th>"
        "<th>scale err ↓</th><th>ATE m ↓</th><th>fused mIoU %</th><th>fused mAcc %</th><th>fused Acc@0.5 %</th>"
        + "".join(f"<th>{_e(a)} only mIoU %</th>" for a in agents)
        + "<th>fused missing</th></tr>"
    )
    rows = _summary_rows(methods, get, agents)
    if not rows:
        return ""
    return f"<table id='{tid}'><caption>{_e(caption)}</caption>{head}<tbody class='reproduced'>{rows}</tbody></table>"


def _breakdown_table(methods: list[_Method], scene_key: str) -> str:
    groups: list[tuple[str, str]] = []
    for m in methods:
        bd = (
            (m.results or {})
            .get("scenes", {})
            .get(scene_key, {})
            .get("referring", {})
            .get(FUSED, {})
            .get("amodal", {})
            .get("breakdown", {})
        )
        for name in ("kind", "relation_type", "phrasing"):
            for v in bd.get(name, {}):
                if (name, v) not in groups:
                    groups.append((name, v))
    if not groups:
        return ""
    head = "<tr><th class='lab'>method</th>" + "".join(f"<th>{_e(v)}</th>" for _, v in groups) + "</tr>"
    rows = []
    for m in methods:
        if not m.results:
            continue
        bd = m.results["scenes"][scene_key].get("referring", {}).get(FUSED, {}).get("amodal", {}).get("breakdown", {})
        cells = "".join(
            f"<td>{_fmt(bd.get(n, {}).get(v, {}).get('mIoU'), pct=True)} "
            f"<small>({bd.get(n, {}).get(v, {}).get('num_queries', 0)})</small></td>"
            for n, v in groups
        )
        rows.append(f"<tr><td class='lab'>{_e(m.name)}</td>{cells}</tr>")
    return (
        f"<table id='breakdown-table'><caption>Fused amodal mIoU (%) of {_e(scene_key)} by query kind and relation "
        f"type (number of queries in brackets).</caption>{head}"
        f"<tbody class='reproduced'>{''.join(rows)}</tbody></table>"
    )


def _leaderboard_fragment(path: Path) -> str:
    """The tables (and inline SVG charts) of a `coquad leaderboard --format html` page, without its
    script and title; its section headings become h3 so they sit inside this page's section."""
    if not path.is_file():
        raise ReportError(f"{path}: leaderboard page not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ReportError(f"{path}: cannot read the leaderboard page ({e})") from None
    m = re.search(r"<body[^>]*>(.*)</body>", text, re.S | re.I)
    body = m.group(1) if m else text
    if "<table" not in body.lower():
        raise ReportError(f"{path}: no <table> in the leaderboard page")
    body = re.sub(r"<script.*?</script>", "", body, flags=re.S | re.I)
    body = re.sub(r"<h1.*?</h1>", "", body, flags=re.S | re.I)
    body = re.sub(r"\son\w+=\"[^\"]*\"", "", body)  # no script in this page: drop the sort handlers
    body = re.sub(r"\son\w+='[^']*'", "", body)
    body = re.sub(
        r"<h2(\s[^>]*)?>", lambda mm: "<h3" + (mm.group(1) or "").replace('id="', 'id="lb-') + ">", body, flags=re.I
    )
    body = re.sub(r"</h2>", "</h3>", body, flags=re.I)
    body = body.replace("Click a column header to sort (each block sorts on its own). ", "")
    return f"<div class='leaderboard'>{body}</div>"


def leaderboard_section(
    methods: list[_Method], sc: Scene, leaderboard_html: Path | None, base: Path | None = None
) -> str:
    split = sc.split
    parts = [
        _summary_table(
            methods,
            lambda r: r["scenes"][sc.key],
            sc.agents,
            f"{sc.key}: registration and referring (amodal masks) from each results.json. "
            "mIoU: mean IoU; mAcc: fraction of queries with IoU > 0.25; Acc@0.5: IoU > 0.5.",
            "scene-table",
        ),
        _breakdown_table(methods, sc.key),
        _summary_table(
            methods,
            lambda r: r.get("splits", {}).get(split),
            sc.agents,
            f"split {split!r}: registration means and referring macro means over the evaluated "
            "scenes of the split (the number of scenes may differ per results.json).",
            "split-table",
        ),
    ]
    if leaderboard_html is not None:
        parts.append(
            f"<h3>Leaderboard page</h3><p>From {_e(_shown(leaderboard_html, base or Path.cwd()))}.</p>"
            + _leaderboard_fragment(leaderboard_html)
        )
    return "\n".join(p for p in parts if p)


def header_section(
    out_html: Path,
    data_root: Path,
    ds: Dataset,
    sc: Scene,
    methods: list[_Method],
    leaderboard_html: Path | None,
    now: str,
) -> str:
    base = out_html.parent
    rows = []
    sha = ds.manifest_sha256
    for m in methods:
        res = m.results or {}
        meth = res.get("method") or (m.submission.method.to_json() if m.submission else {})
        per_query = m.results_path.parent / "per_query.csv" if m.results_path else None
        warn = ""
        if res and res.get("dataset", {}).get("manifest_sha256") not in (None, sha):
            warn = " <span class='warn'>evaluated on a different dataset (manifest differs)</span>"
        rows.append(
            f"<tr><td class='lab'><b>{_e(m.name)}</b></td><td class='lab'>{_e(meth.get('name', ''))} "
            f"{_e(meth.get('version', ''))}</td><td class='lab'>{_e(meth.get('track', ''))}</td>"
            f"<td class='lab'>{_link(m.submission_path, base)}</td>"
            f"<td class='lab'>{_link(m.results_path, base)}"
            + (f"<br>{_link(per_query, base)}" if per_query is not None and per_query.is_file() else "")
            + f"{warn}</td><td class='lab'>{_e(res.get('evaluated_at', '—'))}</td></tr>"
        )
    stats = ", ".join(
        f"{k.replace('_', ' ')} {v}"
        for k, v in sc.info.query_stats.items()
        if isinstance(v, int) and not isinstance(v, bool)
    )
    gen = (ds.manifest.get("generator") or {}).get("name")
    lb = f"<li>leaderboard page: {_link(leaderboard_html, base)}</li>" if leaderboard_html is not None else ""
    return (
        f"<ul><li>scene <b>{_e(sc.key)}</b> ({_e(sc.info.source)}; robots {', '.join(sc.agents)}; "
        f"{len(sc.queries())} queries{'; ' + _e(stats) if stats else ''})</li>"
        f"<li>dataset {_link(data_root, base)} (manifest sha256 <code>{sha[:12]}…</code>"
        f"{', generator ' + _e(gen) if gen else ''})</li>"
        f"<li>report written {now} by coquad {__version__}</li>{lb}</ul>"
        "<table id='runs'><caption>What was run: each method's submission and its evaluation.</caption>"
        "<tr><th class='lab'>label</th><th class='lab'>method</th><th class='lab'>track</th>"
        "<th class='lab'>submission</th><th class='lab'>results</th><th class='lab'>evaluated (UTC)</th></tr>"
        + "".join(rows)
        + "</table>"
    )


_STYLE = """body{font-family:system-ui,sans-serif;margin:1.5em;color:#222;background:#fafafa;max-width:1500px}
h2{border-bottom:2px solid #333;padding-bottom:2px;margin-top:1.6em}
table{border-collapse:collapse;margin:0.8em 0;font-size:13px;background:#fff}
th,td{padding:3px 8px;white-space:nowrap;border-bottom:1px solid #ddd;text-align:right;vertical-align:top}
th{background:#f0f0f0}th.lab,td.lab{text-align:left}
caption{caption-side:bottom;text-align:left;font-size:12px;color:#555;padding-top:4px}
tbody.reproduced td{background:#eef6ee}td.best{font-weight:bold}
table.tiles td,table.tiles th{padding:2px;border:none}img{display:block}
figure{display:inline-block;margin:4px;vertical-align:top;background:#fff;padding:4px;box-shadow:0 1px 3px #aaa}
figcaption{font-size:12px;white-space:normal}.none{height:120px;display:flex;align-items:center;justify-content:center;
background:#eee;color:#777;font-style:italic}.query{margin-bottom:1em}.query h3{margin:0.6em 0 0.1em}
.tags{font-size:12px;color:#555;margin:0 0 4px}.warn{color:#b00;font-weight:bold}img.plot{max-width:100%;height:auto}
code{font-size:12px}.leaderboard svg{margin:4px}"""


# --------------------------------------------------------------------------- the page


def write_report(
    out_html: str | Path,
    data_root: str | Path,
    scene_key: str,
    submissions: dict[str, str | Path],
    results: dict[str, str | Path],
    leaderboard_html: str | Path | None = None,
    max_queries: int = 6,
    title: str = "coquad demo report",
) -> Path:
    """Write the report page of `scene_key` atomically to `out_html` and return its path.

    `submissions` and `results` map a method label to its submission (folder, .zip or
    submission.json) and to its `results.json` (from `coquad evaluate`). A label may have only
    one of the two. Every input is read and checked before anything is written; bad input raises
    ReportError (or another CoquadError) with one line.
    """
    out_html = Path(out_html)
    if out_html.suffix.lower() not in (".html", ".htm"):
        raise ReportError(f"{out_html}: the report is an HTML file; give a path ending in .html")
    if max_queries < 0:
        raise ReportError(f"max_queries must be ≥ 0, got {max_queries}")
    data_root = Path(data_root)
    lb = Path(leaderboard_html) if leaderboard_html is not None else None
    try:
        ds = Dataset(data_root)
        if scene_key not in ds.scene_keys:
            raise ReportError(f"{data_root}: no scene {scene_key!r} (scenes: {', '.join(ds.scene_keys) or 'none'})")
        sc, ann = ds.scene(scene_key), ds.annotations(scene_key)
    except DatasetError as e:
        raise ReportError(str(e)) from None
    if lb is not None and not lb.is_file():
        raise ReportError(f"{lb}: leaderboard page not found")
    methods = _load_methods(dict(submissions or {}), dict(results or {}), scene_key)
    try:
        for m in methods:
            if m.submission is not None and scene_key not in m.submission.scenes:
                raise ReportError(f"submission of {m.name!r} ({m.submission_path}) has no scene {scene_key!r}")
        now = datetime.now(timezone.utc).isoformat(timespec="seconds")
        try:
            sections = [
                ("run", "What was run", header_section(out_html, data_root, ds, sc, methods, lb, now)),
                ("scene", "Scene", scene_section(sc, ann)),
                ("trajectories", "Trajectories", trajectories_section(sc, ann, methods)),
                ("queries", "Queries", queries_section(ds, sc, ann, methods, max_queries)),
                ("leaderboard", "Leaderboard", leaderboard_section(methods, sc, lb, out_html.parent)),
            ]
        except (DatasetError, SubmissionError, IOFormatError) as e:
            raise ReportError(str(e)) from None
    finally:
        for m in methods:
            if m.submission is not None:
                m.submission.close()
    toc = " · ".join(f'<a href="#{sid}">{_e(name)}</a>' for sid, name, _ in sections)
    body = "\n".join(f'<h2 id="{sid}">{_e(name)}</h2>\n{content}' for sid, name, content in sections)
    page = (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{_e(title)}: {_e(scene_key)}</title><style>{_STYLE}</style></head><body>"
        f"<h1>{_e(title)}</h1><p>{_e(scene_key)} · {len(methods)} method(s) · {toc}</p>\n"
        f"{body}\n</body></html>\n"
    )
    atomic_write_text(out_html, page)
    return out_html
