"""The benchmark report page: its structure, its numbers against the evaluator's, and how it looks."""

import base64
import csv
import re
from html.parser import HTMLParser

import numpy as np
import pytest
from conftest import CHROMIUM, chromium_screenshot, run_cli

from coquad.errors import CoquadError
from pipelines.report import ReportError, pick_queries, write_report

SCENE = "sim/T0"


@pytest.fixture(scope="module")
def runs(toy_root, tmp_path_factory):
    """Two submissions made and scored through the CLI, as a user would."""
    d = tmp_path_factory.mktemp("report")
    subs, res = {}, {}
    for kind in ("oracle", "perturbed"):
        r = run_cli("reference-submission", "--data", toy_root, "--kind", kind, "--out", d / "sub" / kind)
        assert r.returncode == 0, r.stderr
        r = run_cli("evaluate", "--data", toy_root, "--submission", d / "sub" / kind, "--out", d / "res" / kind)
        assert r.returncode == 0, r.stderr
        subs[kind], res[kind] = d / "sub" / kind, d / "res" / kind / "results.json"
    return subs, res


class _Page(HTMLParser):
    """Collects what the tests look at: section ids, image sources, query blocks, figures, rows."""

    def __init__(self):
        super().__init__()
        self.h2_ids, self.imgs, self.queries, self.figures, self.tags = [], [], [], [], []
        self._fig = None
        self.rows, self._row, self._cell, self._table = [], None, None, []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        if tag == "h2":
            self.h2_ids.append(a.get("id"))
        elif tag == "img":
            self.imgs.append(a)
        elif tag == "div" and "query" in (a.get("class") or "").split():
            self.queries.append({"id": a["data-query-id"], "figures": []})
        elif tag == "figure":
            self._fig = {**a, "text": ""}
            if self.queries:
                self.queries[-1]["figures"].append(self._fig)
            self.figures.append(self._fig)
        elif tag == "table":
            self._table.append(a.get("id"))
        elif tag == "tr":
            self._row = {"table": self._table[-1] if self._table else None, "cells": []}
        elif tag in ("td", "th") and self._row is not None:
            self._cell = ""

    def handle_endtag(self, tag):
        if tag == "figure":
            self._fig = None
        elif tag in ("td", "th") and self._row is not None and self._cell is not None:
            self._row["cells"].append(self._cell.strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.rows.append(self._row)
            self._row = None
        elif tag == "table" and self._table:
            self._table.pop()

    def handle_data(self, data):
        if self._fig is not None:
            self._fig["text"] += data
        if self._cell is not None:
            self._cell += data


def _parse(path):
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


def _decode(uri):
    import cv2

    m = re.match(r"data:image/(jpeg|png);base64,(.*)$", uri, re.S)
    assert m, uri[:40]
    img = cv2.imdecode(np.frombuffer(base64.b64decode(m.group(2)), np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.size
    return img


@pytest.fixture(scope="module")
def report(toy_root, runs, tmp_path_factory):
    subs, res = runs
    d = tmp_path_factory.mktemp("page")
    lb = d / "leaderboard.html"
    from leaderboard import write as leaderboard_main

    leaderboard_main([str(p) for p in res.values()], False, "html", str(lb))
    out = write_report(d / "out" / "report.html", toy_root, SCENE, subs, res, leaderboard_html=lb, max_queries=4)
    return out


def test_report_structure_images_and_numbers(report, runs, toy_root):
    from coquad.dataset import Dataset

    subs, res = runs
    page = _parse(report)
    assert {"run", "scene", "trajectories", "queries", "leaderboard"} <= set(page.h2_ids)
    assert not any(t == "script" for t in page.tags)  # standalone, no script
    assert all(i["src"].startswith("data:image/") for i in page.imgs)  # nothing fetched from outside
    for i in page.imgs:
        _decode(i["src"])
    plot = [i for i in page.imgs if i.get("id") == "trajectory-plot"]
    assert len(plot) == 1 and plot[0]["src"].startswith("data:image/png")
    img = _decode(plot[0]["src"])
    assert img.shape[0] > 300 and img.shape[1] > 300 and img.std() > 10

    # scene: 3 rows (RGB, depth, instances) × up to 4 frames for each robot
    sc = Dataset(toy_root).scene(SCENE)
    tiles = [i for i in page.imgs if i["alt"].startswith("robot ")]
    assert len(tiles) == sum(3 * min(4, sc.info.agents[a].num_frames) for a in sc.agents)

    # queries: as many blocks as asked, kinds covered first, IoUs equal to the evaluator's
    assert len(page.queries) == 4
    ann = Dataset(toy_root).annotations(SCENE)
    kinds = {
        (
            "cooperative"
            if ann.truth.queries[q["id"]].kind == "cooperative"
            else ann.truth.queries[q["id"]].relation_type
        )
        for q in page.queries
    }
    present = {("cooperative" if t.kind == "cooperative" else t.relation_type) for t in ann.truth.queries.values()}
    assert kinds == present or len(kinds) == 4
    csv_iou = {}
    for kind, rp in res.items():
        with open(rp.parent / "per_query.csv") as f:
            for r in csv.DictReader(f):
                if r["scene"] == SCENE and r["setting"] == "fused" and r["mask"] == "amodal":
                    csv_iou[(kind, r["query_id"])] = float(r["iou"])
    for q in page.queries:
        preds = {f["data-method"]: f for f in q["figures"] if "pred" in f.get("class", "").split()}
        assert set(preds) == {"oracle", "perturbed"}
        assert "IoU 1.000" in preds["oracle"]["text"] and float(preds["oracle"]["data-iou"]) == 1.0
        for kind, f in preds.items():
            assert float(f["data-iou"]) == pytest.approx(csv_iou[(kind, q["id"])], abs=1e-6)
    assert any(float(q["figures"][-1]["data-iou"]) < 1 for q in page.queries)  # perturbed is not perfect

    # trajectory table and leaderboard tables carry the results.json numbers
    import json

    rj = {k: json.loads(p.read_text()) for k, p in res.items()}
    reg_rows = {
        r["cells"][0]: r["cells"] for r in page.rows if r["table"] == "registration-table" and r["cells"][0] in rj
    }
    for k, cells in reg_rows.items():
        b = rj[k]["scenes"][SCENE]["registration"]["per_agent"]["B"]
        assert float(cells[2]) == pytest.approx(b["rot_deg"], abs=0.006)
        assert float(cells[3]) == pytest.approx(b["tdir_deg"], abs=0.006)
        assert float(cells[5]) == pytest.approx(rj[k]["scenes"][SCENE]["registration"]["ate_rmse"], abs=6e-4)
    assert set(reg_rows) == {"oracle", "perturbed"}
    scene_rows = {r["cells"][0]: r["cells"] for r in page.rows if r["table"] == "scene-table" and r["cells"][0] in rj}
    for k, cells in scene_rows.items():
        fused = rj[k]["scenes"][SCENE]["referring"]["fused"]["amodal"]["mIoU"]
        assert float(cells[6]) == pytest.approx(100 * fused, abs=0.06)
    assert len(scene_rows) == 2
    # the embedded leaderboard page's tables are there, without their sort script
    assert any((t or "").startswith("T_") for t in {r["table"] for r in page.rows})
    assert "onclick" not in report.read_text()


def test_missing_predictions_are_named(toy_root, tmp_path):
    from coquad.evaluate import evaluate
    from coquad.sanity import reference_submission

    sub = reference_submission(toy_root, tmp_path / "sub", "empty")
    evaluate(toy_root, sub, tmp_path / "res")
    out = write_report(
        tmp_path / "r.html",
        toy_root,
        SCENE,
        {"empty": sub},
        {"empty": tmp_path / "res" / "results.json"},
        max_queries=2,
    )
    page = _parse(out)
    preds = [f for q in page.queries for f in q["figures"] if "pred" in f.get("class", "").split()]
    assert len(page.queries) == 2 and len(preds) == 2
    assert all("no prediction" in f["text"] and "missing" in f["class"] for f in preds)
    assert "T missing" in out.read_text()


def test_pick_queries_covers_the_kinds_first(toy_root):
    from coquad.dataset import Dataset

    ds = Dataset(toy_root)
    sc, ann = ds.scene(SCENE), ds.annotations(SCENE)
    cat = lambda q: (
        "cooperative"
        if ann.truth.queries[q.query_id].kind == "cooperative"
        else ann.truth.queries[q.query_id].relation_type
    )
    present = {cat(q) for q in sc.queries()}
    got = pick_queries(sc, ann, len(present))
    assert {cat(q) for q in got} == present  # one of each kind before any second one
    assert {q.agent for q in pick_queries(sc, ann, 2 * len(present))} == set(sc.agents)  # both robots asked
    assert len(pick_queries(sc, ann, 1000)) == len(sc.queries())
    assert len({q.query_id for q in pick_queries(sc, ann, 1000)}) == len(sc.queries())


@pytest.mark.parametrize("case", ["scene", "results", "leaderboard", "suffix"])
def test_bad_input_is_one_line_and_writes_nothing(toy_root, runs, tmp_path, case):
    subs, res = runs
    args = dict(
        out_html=tmp_path / "out" / "report.html",
        data_root=toy_root,
        scene_key=SCENE,
        submissions=subs,
        results=dict(res),
    )
    if case == "scene":
        args["scene_key"] = "sim/NOPE"
    elif case == "results":
        args["results"]["perturbed"] = tmp_path / "missing" / "results.json"
    elif case == "leaderboard":
        args["leaderboard_html"] = tmp_path / "no.html"
    else:
        args["out_html"] = tmp_path / "out" / "report.txt"
    with pytest.raises(CoquadError) as ei:
        write_report(**args)
    assert isinstance(ei.value, ReportError)
    msg = str(ei.value)
    assert msg and "\n" not in msg
    assert {"scene": "NOPE", "results": "not found", "leaderboard": "not found", "suffix": ".html"}[case] in msg
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (Debian: chromium)")
def test_report_renders_in_headless_chromium(report, tmp_path):
    shot = tmp_path / "shot.png"
    r = chromium_screenshot(report, shot, tmp_path / "profile", "1200,3000")
    assert shot.is_file(), r.stderr[-2000:]
    from coquad.io import read_png

    img = read_png(shot)
    f = img.astype(float)
    assert f.std() > 20  # not a blank page
    assert (f.mean(axis=2) < 128).mean() > 0.02  # text, tiles and dark image areas are drawn
    colours = np.unique((img[..., :3] // 32).reshape(-1, 3), axis=0)
    assert len(colours) > 20  # the inlined images decoded and show (depth map, instance colours, plot)
    # the first screen holds the scene tiles: a broad band of rows with strongly saturated pixels
    sat = f[..., :3].max(axis=2) - f[..., :3].min(axis=2)
    assert (sat[:1500] > 100).mean() > 0.05
