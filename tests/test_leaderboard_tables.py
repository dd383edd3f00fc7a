"""Leaderboard: published numbers, tables from results.json, the four formats."""

import copy
import io
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pandas as pd
import pytest
from conftest import PDFLATEX, compile_latex

import leaderboard as L
from leaderboard.render import CSV_COLUMNS
from leaderboard.tables import REPRODUCED

# ------------------------------------------------------------------ fixtures


def _entry(miou, macc, bd=None):
    e = {"mIoU": miou, "mAcc": macc, "acc50": 0.0, "num_queries": 4, "num_missing": 0}
    if bd:
        e["breakdown"] = bd
    return e


def _results(name, scenes, reg, fused_mean, a_mean, b_mean, bd=None):
    """A minimal coquad-results/1 dict with known numbers (fractions)."""
    sc = {
        k: {
            "registration": {"rot_deg": r, "tdir_deg": r, "scale_err": 0.0, "ate_rmse": r / 10},
            "referring": {"fused": {"amodal": _entry(*v)}},
        }
        for k, (v, r) in scenes.items()
    }
    return {
        "format": "coquad-results/1",
        "method": {"name": name},
        "scenes": sc,
        "splits": {
            "sim": {
                "num_scenes": len(scenes),
                "registration": {m: {"mean": reg} for m in ("rot_deg", "tdir_deg")} | {"ate_rmse": {"mean": reg / 10}},
                "referring": {
                    "fused": {"amodal": _entry(*fused_mean, bd)},
                    "A": {"amodal": _entry(*a_mean)},
                    "B": {"amodal": _entry(*b_mean)},
                },
            }
        },
    }


@pytest.fixture
def two_results(tmp_path):
    bd = {
        "kind": {"local": {"mIoU": 0.4, "mAcc": 0.5}, "cooperative": {"mIoU": 0.8, "mAcc": 0.9}},
        "relation_type": {"none": {"mIoU": 0.3, "mAcc": 0.4}},
    }
    good = _results(
        "good",
        {"sim/X1": ((0.60, 0.80), 1.0), "sim/X2": ((0.40, 0.70), 3.0)},
        2.0,
        (0.50, 0.75),
        (0.30, 0.40),
        (0.35, 0.45),
        bd,
    )
    weak = _results(
        "weak",
        {"sim/X1": ((0.20, 0.90), 0.5), "sim/X2": ((0.50, 0.30), 9.0)},
        4.75,
        (0.35, 0.60),
        (0.10, 0.20),
        (0.40, 0.50),
    )
    paths = []
    for d in (weak, good):  # given weak first: ranking must put good first
        p = tmp_path / d["method"]["name"] / "results.json"
        p.parent.mkdir()
        p.write_text(json.dumps(d))
        paths.append(str(p))
    return paths


@pytest.fixture(scope="module")
def toy_results(tmp_path_factory):
    """A real results.json from the toy dataset and the perturbed reference submission."""
    from coquad.evaluate import evaluate
    from coquad.sanity import reference_submission
    from coquad.toyscene import ToyConfig, make_toy_dataset

    base = tmp_path_factory.mktemp("lb")
    make_toy_dataset(base / "data", ("T0", "T1"), seed=3, config=ToyConfig(frames=6, query_views=3))
    reference_submission(base / "data", base / "sub", kind="perturbed")
    evaluate(base / "data", base / "sub", base / "res")
    return str(base / "res" / "results.json")


def _table(tables, key):
    return next(t for t in tables if t.key == key)


# ------------------------------------------------------------------ published numbers


def test_reported_csv_is_tidy_and_shipped():
    rows = L.load_reported()
    assert set(L.reported_data.COLUMNS) <= set(rows[0])
    assert {r["table"] for r in rows} == {"1", "2", "3a", "3b", "4a", "4b"}
    assert all(r["provenance"].startswith("reported in the CoRef-GS paper, Table ") for r in rows)
    t1 = {(r["split"], r["method"], r["metric"]): r["value"] for r in rows if r["table"] == "1"}
    assert t1[("sim", "CoRef-GS", "ate_rmse")] == 0.029
    assert t1[("real", "PhotoReg", "rot_deg")] == 85.734


def test_table2_means_agree_with_per_scene_values_to_rounding():
    rows = L.load_reported()
    groups = {}
    for r in rows:
        if r["table"] == "2":
            groups.setdefault((r["split"], r["method"], r["metric"]), {})[r["scene"]] = r
    assert len(groups) == 32  # 2 splits x 8 methods x 2 metrics
    for key, cells in groups.items():
        per = [c for s, c in cells.items() if s != "mean"]
        assert len(per) == (7 if key[0] == "sim" else 8)
        mean = cells["mean"]
        calc = sum(c["value"] for c in per) / len(per)
        tol = 0.5 * 10 ** -mean["decimals"] + 0.5 * 10 ** -min(c["decimals"] for c in per) + 1e-9
        assert abs(calc - mean["value"]) <= tol, key


def test_check_reported_finds_table1_vs_4a_ate():
    bad = L.check_reported()
    assert len(bad) == 1
    assert "Table 1" in bad[0].what and "4a" in bad[0].what and "ate_rmse" in bad[0].what
    assert (bad[0].expected, bad[0].published) == (0.029, 0.050)


def test_check_reported_flags_a_wrong_mean():
    rows = copy.deepcopy(L.load_reported())
    for r in rows:
        if (r["table"], r["split"], r["method"], r["scene"], r["metric"]) == ("2", "sim", "LangSplat", "mean", "mIoU"):
            r["value"] = 26.4
    assert any("LangSplat mIoU" in d.what for d in L.check_reported(rows))


# ------------------------------------------------------------------ tables


def test_tables_cells_bold_and_order(two_results):
    res = L.load_results(two_results)
    assert [r.name for r in res] == ["good", "weak"]  # ranked by fused mIoU
    tables = L.build_tables(res, None)
    reg = _table(tables, "registration")
    assert [c.name for c in reg.columns] == ["Rot.", "T-dir", "ATE"]
    assert all(c.lower_better for c in reg.columns)
    rows = reg.sections[0].rows
    assert [r.labels for r in rows] == [["good", REPRODUCED], ["weak", REPRODUCED]]
    assert [c.text() for c in rows[0].cells] == ["2.000", "2.000", "0.200"]
    assert [c.bold for c in rows[0].cells] == [True] * 3 and not any(c.bold for c in rows[1].cells)

    ref = _table(tables, "referring_sim")
    assert [c.name for c in ref.columns] == ["X1", "X2", "Mean"]  # arbitrary scene names
    miou, macc = ref.sections
    assert [r.labels[:2] for r in miou.rows] == [["good", "mIoU"], ["weak", "mIoU"]]
    assert [c.text() for c in miou.rows[0].cells] == ["60.0", "40.0", "50.0"]  # percent
    assert [c.text() for c in miou.rows[1].cells] == ["20.0", "50.0", "35.0"]
    assert [c.bold for c in miou.rows[0].cells] == [True, False, True]
    assert [c.bold for c in miou.rows[1].cells] == [False, True, False]
    assert [c.bold for c in macc.rows[1].cells] == [True, False, False]  # mAcc bolded on its own

    coop = _table(tables, "cooperation")
    g = coop.sections[0].rows[0]
    assert [c.text() for c in g.cells] == ["30.0", "40.0", "35.0", "45.0", "50.0", "75.0", "15.0", "30.0"]
    w = coop.sections[0].rows[1]
    assert [round(c.value, 6) for c in w.cells[6:]] == [-5.0, 10.0]

    bd = _table(tables, "breakdown")
    assert [c.text() for c in bd.sections[0].rows[0].cells[:5]] == ["40.0", "80.0", "–", "–", "30.0"]


def test_reported_and_reproduced_rows_are_kept_apart(two_results):
    tables = L.build_tables(L.load_results(two_results), L.load_reported())
    reg = _table(tables, "registration")
    assert [s.source for s in reg.sections] == ["reported in the CoRef-GS paper, Table 1", REPRODUCED]
    assert reg.sections[0].rows[-1].labels[0] == "CoRef-GS" and reg.sections[0].rows[-1].cells[0].bold
    assert reg.sections[1].rows[0].cells[0].bold  # best of the reproduced block, separately
    keys = [t.key for t in tables]
    assert "referring_sim_reported" in keys and "referring_sim_reproduced" in keys and "referring_real" in keys


def test_toy_results_render_all_formats(toy_results, tmp_path):
    for fmt in ("md", "latex", "csv", "html"):
        out = tmp_path / f"lb.{fmt}"
        assert L.write([toy_results], True, fmt, str(out)) == [out]
        assert out.stat().st_size > 1000
    md = (tmp_path / "lb.md").read_text()
    assert "reproduced with coquad" in md and "T0" in md and "↓" in md and "**" in md
    assert "Table 4a" in md  # the disagreement note


def test_command_stdout_and_errors(two_results, capsys, tmp_path):
    from coquad.clikit import run_command
    from leaderboard.cli import leaderboard

    assert run_command(leaderboard, [*two_results, "--format", "md"], "coquad leaderboard") == 0
    assert re.search(r"\| good +\| reproduced with coquad +\|", capsys.readouterr().out)  # tabulate pads
    with pytest.raises(L.LeaderboardError, match="unknown format"):
        L.render(two_results, False, "pdf")
    with pytest.raises(L.LeaderboardError, match="not found"):
        L.render([str(tmp_path / "nope.json")], False, "md")
    with pytest.raises(L.LeaderboardError, match="nothing to show"):
        L.write([], False, "md", None)
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "other"}')
    with pytest.raises(L.LeaderboardError, match="coquad-results/1"):
        L.render([str(bad)], False, "md")
    from coquad.errors import CoquadError

    assert issubclass(L.LeaderboardError, CoquadError)


# ------------------------------------------------------------------ formats


def _latex_tabulars(tex):
    return re.findall(r"\\begin\{tabular\}\{([^}]*)\}(.*?)\\end\{tabular\}", tex, re.S)


def test_latex_booktabs_structure(two_results, tmp_path):
    tex = L.render(two_results, True, "latex")
    tabs = _latex_tabulars(tex)
    assert len(tabs) == tex.count(r"\begin{table}") >= 5
    for spec, body in tabs:
        ncol = len(re.findall(r"[lcr]", spec))
        assert body.strip().startswith(r"\toprule") and body.strip().endswith(r"\bottomrule")
        assert body.count(r"\toprule") == 1 and body.count(r"\bottomrule") == 1
        for line in body.splitlines():
            line = line.strip()
            if not line.endswith(r"\\"):
                continue
            n = 0
            for cell in re.split(r"(?<!\\)&", line[:-2]):
                m = re.match(r"\s*\\multicolumn\{(\d+)\}", cell)
                n += int(m.group(1)) if m else 1
            assert n == ncol, line
    assert tex.count("{") - tex.count(r"\{") == tex.count("}") - tex.count(r"\}")
    if PDFLATEX is None:
        pytest.skip("pdflatex not installed: structure checked, not compiled")
    (tmp_path / "lb.tex").write_text(tex)
    r = compile_latex(tmp_path, "lb.tex", packages=("booktabs", "graphicx", "[utf8]{inputenc}"), timeout=60)
    assert r.returncode == 0, r.stdout[-2000:]


class _Checker(HTMLParser):
    VOID = {"meta", "br", "hr", "img", "input", "link"}

    def __init__(self):
        super().__init__()
        self.stack, self.tables, self.svgs, self.errors = [], 0, 0, []

    def handle_starttag(self, tag, attrs):
        self.tables += tag == "table"
        self.svgs += tag == "svg"
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        pass

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unexpected </{tag}> (open: {self.stack[-3:]})")
        else:
            self.stack.pop()


def test_html_well_formed_with_tables_and_charts(two_results):
    text = L.render(two_results, True, "html")
    p = _Checker()
    p.feed(text)
    p.close()
    assert not p.errors and not p.stack
    tables = L.build_tables(L.load_results(two_results), L.load_reported())
    assert p.tables == len(tables) and p.svgs >= 3
    # matplotlib's SVG declares the XLink namespace too: a name, nothing fetched
    for ns in ('xmlns="http://www.w3.org/2000/svg"', 'xmlns:xlink="http://www.w3.org/1999/xlink"'):
        text = text.replace(ns, "")
    assert "lbSort" in text and "http://" not in text
    assert "reproduced with coquad" in text and "font-weight: bold" in text  # Styler's CSS for the best


def test_csv_round_trips_via_pandas(two_results):
    text = L.render(two_results, True, "csv")
    df = pd.read_csv(io.StringIO(text), keep_default_na=False)
    assert list(df.columns) == CSV_COLUMNS
    rows = L.tidy_rows(L.load_results(two_results), L.load_reported())
    assert len(df) == len(rows)
    assert df["value"].tolist() == pytest.approx([float(r["value"]) for r in rows])
    g = df[
        (df.method == "good")
        & (df.scene == "sim/X1")
        & (df.setting == "fused")
        & (df.metric == "mIoU")
        & (df.group == "")
    ]
    assert g["value"].tolist() == [60.0] and g["unit"].tolist() == ["%"]
    m = df[
        (df.source == "reported")
        & (df.table == "2")
        & (df.split == "real")
        & (df.method == "CoRef-GS")
        & (df.scene == "mean")
        & (df.metric == "mAcc")
    ]
    assert m["value"].tolist() == [89.0]


def test_plots(two_results, tmp_path):
    paths = L.write_plots(L.build_tables(L.load_results(two_results), L.load_reported()), tmp_path)
    assert any(p.name == "cooperative_gain.png" for p in paths)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


# ------------------------------------------------------------------ sensor conditions


def test_conditions_never_share_a_table_and_the_robustness_table_pairs_them(two_results, tmp_path):
    """Results of another sensor condition get their own tables; the robustness table sets each
    method's numbers side by side with the ratio (registration) and the change (referring)."""
    d435 = []
    for p in two_results:
        with open(p) as f:
            d = json.load(f)
        d["sensor_condition"] = "d435i"
        d["splits"]["sim"]["registration"]["rot_deg"]["mean"] *= 3.0
        d["splits"]["sim"]["referring"]["fused"]["amodal"]["mIoU"] -= 0.1
        q = tmp_path / "d435i" / d["method"]["name"] / "results.json"
        q.parent.mkdir(parents=True)
        q.write_text(json.dumps(d))
        d435.append(str(q))
    res = L.load_results(two_results + d435)
    assert sorted(r.name for r in res) == ["good", "good", "weak", "weak"]  # unique within a condition
    tables = L.build_tables(res, L.load_reported())
    for t in tables:
        if t.key == "robustness":
            continue
        names = {r.labels[0] for sec in t.sections if sec.source == REPRODUCED for r in sec.rows}
        if not names:
            continue
        cond = "d435i" if t.key.endswith("-d435i") else "ideal"
        assert t.key.endswith("-" + cond) and cond in t.title
    for cond, rot in (("ideal", 2.0), ("d435i", 6.0)):  # each table holds its own condition's numbers
        reg = _table(tables, f"registration-{cond}")
        good = next(r for sec in reg.sections if sec.source == REPRODUCED for r in sec.rows if r.labels[0] == "good")
        assert good.cells[0].value == pytest.approx(rot)
    # the published numbers stay with the ideal tables
    assert not any(sec.source != REPRODUCED for t in tables if t.key.endswith("-d435i") for sec in t.sections)
    rob = _table(tables, "robustness")
    heads = [(c.group, c.name) for c in rob.columns]
    row = next(r for r in rob.sections[0].rows if r.labels[0] == "good")
    cell = dict(zip(heads, row.cells))
    assert cell[("Rot.", "ideal")].value == pytest.approx(2.0)
    assert cell[("Rot.", "d435i")].value == pytest.approx(6.0)
    assert cell[("Rot.", "×")].value == pytest.approx(3.0)
    assert cell[("mIoU", "Δ")].value == pytest.approx(-10.0)
    md = L.render(two_results + d435, False, "md")
    assert "Robustness to the sensor: ideal vs d435i" in md
    tex = L.render(two_results + d435, False, "latex")
    assert r"\label{tab:coquad-robustness}" in tex
    html = L.render(two_results + d435, False, "html")
    assert 'id="robustness"' in html
    csv = pd.read_csv(io.StringIO(L.render(two_results + d435, False, "csv")))
    assert set(csv["sensor_condition"].dropna()) == {"ideal", "d435i"}


def test_one_condition_keeps_the_plain_tables(two_results):
    tables = L.build_tables(L.load_results(two_results), None)
    assert not any(t.key == "robustness" or t.key.endswith("-ideal") for t in tables)


def test_tracks_never_share_a_table_and_the_rgb_track_shows_scale_and_registration(two_results, tmp_path):
    """An rgb-track result gets its own tables (keys and titles say the track), with the scale
    error and the registered fraction; the rgbd-posed rows keep theirs, with the published rows."""
    rgb = []
    for p in two_results:
        with open(p) as f:
            d = json.load(f)
        d["method"]["track"] = "rgb"
        d["splits"]["sim"]["registration"]["scale_err"] = {"mean": 0.02, "median": 0.02, "num_undefined": 0}
        d["splits"]["sim"]["registration"]["registered_fraction"] = {"mean": 0.9, "median": 0.9, "num_undefined": 0}
        q = tmp_path / "rgb" / d["method"]["name"] / "results.json"
        q.parent.mkdir(parents=True)
        q.write_text(json.dumps(d))
        rgb.append(str(q))
    tables = L.build_tables(L.load_results(two_results + rgb), L.load_reported())
    reg = _table(tables, "registration")
    reg_rgb = _table(tables, "registration-rgb-track")
    assert "rgb track" in reg_rgb.title and "rgb track" not in reg.title
    assert [c.name for c in reg_rgb.columns] == ["Rot.", "T-dir", "ATE", "Scale", "Reg."]
    assert not reg_rgb.columns[-1].lower_better and reg_rgb.columns[0].lower_better
    good = next(r for sec in reg_rgb.sections for r in sec.rows if r.labels[0] == "good")
    assert good.cells[3].value == pytest.approx(0.02) and good.cells[4].value == pytest.approx(0.9)
    # the published rows go with rgbd-posed only; each table holds one track's rows
    assert not any(sec.source != REPRODUCED for t in tables if t.key.endswith("-rgb-track") for sec in t.sections)
    assert sum(len(sec.rows) for sec in reg.sections if sec.source == REPRODUCED) == 2


def test_one_method_on_two_splits_scored_apart_is_one_row(tmp_path, toy_results):
    """A method scored on sim and, separately, on scanned scenes (two datasets): one row with both
    splits' columns, each value the one of its own results.json."""
    from coquad.evaluate import evaluate
    from coquad.sanity import reference_submission
    from coquad.toyscene import ToyConfig, make_toy_dataset

    make_toy_dataset(tmp_path / "data", ("G1",), split="scanned", seed=5, config=ToyConfig(frames=6, query_views=3))
    reference_submission(tmp_path / "data", tmp_path / "sub", kind="perturbed")
    evaluate(tmp_path / "data", tmp_path / "sub", tmp_path / "res")
    results = L.load_results([toy_results, str(tmp_path / "res" / "results.json")])
    assert len(results) == 1 and sorted(results[0].splits()) == ["scanned", "sim"]
    t = _table(L.build_tables(results, None), "registration")
    f = t.frame()
    assert len(f) == 1
    own = json.loads((tmp_path / "res" / "results.json").read_text())["splits"]["scanned"]["registration"]
    sim = json.loads(Path(toy_results).read_text())["splits"]["sim"]["registration"]
    row = f.iloc[0]
    assert row[("Scanned", "Rot. ↓")] == pytest.approx(own["rot_deg"]["mean"], abs=1e-3)
    assert row[("Simulation", "Rot. ↓")] == pytest.approx(sim["rot_deg"]["mean"], abs=1e-3)
