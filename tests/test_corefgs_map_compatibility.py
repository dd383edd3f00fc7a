"""Map compatibility (paper Table 3a; methods/corefgs/permap.py, bench/map_compatibility.py): a
per-map semantic space learns from its own agent's frames only, CoRef-GS answers B's queries the
same in the three settings, the bench scores B's queries as the evaluator does, and its figures
file makes a leaderboard table."""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import PDFLATEX, compile_latex, run_cli

from coquad.clikit import is_available
from coquad.geometry import Sim3, axis_angle_rotation

pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

# lifting and embedding a 10-frame 200×150 scene: every 2nd frame, segments from 40 pixels
REFERRING = {"embed_frame_stride": 2, "min_segment_pixels": 40}
needs_sim = pytest.mark.skipif(not is_available("mujoco"), reason="needs mujoco (the sim extra)")


@pytest.fixture(scope="module")
def small(sim_root):
    """sim/S1 of the small generated scene, both agents' maps (leaves lifted), the shipped models."""
    from coquad.dataset import Dataset
    from methods.corefgs import mapping, referring

    sc = Dataset(sim_root).scene("sim/S1")
    conf = {**mapping.confs["default"], "keyframe_stride": 2, "iters": 10}
    maps = {ag: mapping.main(sc, ag, conf).gmap for ag in "AB"}
    rconf = {**referring.confs["default"], **REFERRING}
    return sc, maps, referring.load_models(), rconf


def _digest(rgb) -> str:
    return hashlib.sha256(np.ascontiguousarray(rgb).tobytes()).hexdigest()


@needs_sim
def test_per_map_space_is_trained_on_its_own_agents_frames_only(small):
    from methods.corefgs import permap, referring

    sc, maps, models, rconf = small
    frames = {ag: {_digest(sc.rgb(ag, i)): i for i in range(len(sc.timestamps(ag)))} for ag in "AB"}
    assert not set(frames["A"]) & set(frames["B"])  # the two robots' images can be told apart
    seen = []

    def spy(rgb, masks, depth, K):
        seen.append((_digest(rgb), len(masks)))
        return models.embed_fn(rgb, masks, depth, K)

    for ag, other in (("B", "A"), ("A", "B")):
        seen.clear()
        lmap = permap.latent_map(maps[ag], sc, ag, spy, "fast", rconf)
        space = lmap.space
        assert seen and all(d in frames[ag] and d not in frames[other] for d, _ in seen)
        # what it was trained on is exactly the crops embedded, all of this agent's frames
        assert space.trained_on == sorted((ag, frames[ag][d]) for d, _ in seen)
        assert space.num_segments == sum(n for _, n in seen) > 0
        assert lmap.latents.shape == (len(lmap.smap.instances), permap.confs["fast"]["latent_dim"])
        assert len(lmap.smap.instances) == len(
            referring.semantic_map(maps[ag], sc, ag, models.embed_fn, rconf).instances
        )
        assert space.stats["mean_cos"] > 0.5  # the 3-D code keeps the embeddings it was trained on
    # another agent's segments are refused
    rec_A, rec_B = [], []
    referring.leaf_embeddings(maps["A"], sc, "A", models.embed_fn, rconf, rec_A)
    referring.leaf_embeddings(maps["B"], sc, "B", models.embed_fn, rconf, rec_B)
    with pytest.raises(permap.PerMapError, match="agent"):
        permap.latent_map_from_records(maps["B"], "B", rec_B + rec_A[:1], "fast")


@needs_sim
def test_corefgs_answers_the_same_in_the_three_settings_and_per_map_differs_only_by_decoder(small):
    from methods.corefgs import permap, referring

    sc, maps, models, rconf = small
    # a rigid transform far from the identity: coordinates really move
    S = Sim3(1.0, axis_angle_rotation([0.3, -0.2, 1.0], np.radians(110)), np.array([3.0, -2.0, 0.4]))
    frame_A = maps["A"].frame
    shared_B = referring.semantic_map(maps["B"], sc, "B", models.embed_fn, rconf)
    core = permap.answer_settings(sc, permap.setting_maps(shared_B, S, frame_A), S, models, rconf)
    n_B = sum(q.agent == "B" for q in sc.queries())
    assert set(core) == set(permap.SETTINGS) and n_B >= 5 and all(len(v) == n_B for v in core.values())
    answered = 0
    for q, own in core["own"].items():
        for s in permap.SETTINGS[1:]:
            a = core[s][q]
            assert a.target == own.target and a.how == own.how, (q, s)
            assert (a.mask ^ own.mask).sum() <= 0.01 * max(own.mask.sum(), 1), (q, s)
        answered += own.mask.sum() > 0
    assert answered >= n_B // 2  # not a vacuous agreement of empty masks

    lat = {ag: permap.latent_map(maps[ag], sc, ag, models.embed_fn, "fast", rconf) for ag in "AB"}
    pm = permap.setting_maps(lat["B"], S, frame_A, lat["A"].space)
    emb = {s: np.stack([m.embedding for m in smap.instances]) for s, (smap, _) in pm.items()}
    assert np.allclose(emb["own"], emb["coordinates_only"]) and not np.allclose(emb["own"], emb["other_decoder"])
    assert pm["own"][1] == "B" and pm["other_decoder"][1] == pm["coordinates_only"][1] == "A"
    ans = permap.answer_settings(sc, {s: pm[s] for s in ("own", "coordinates_only")}, S, models, rconf)
    for q, own in ans["own"].items():
        a = ans["coordinates_only"][q]
        assert a.target == own.target and (a.mask ^ own.mask).sum() <= 0.01 * max(own.mask.sum(), 1), q
    with pytest.raises(permap.PerMapError, match="decoder"):
        permap.setting_maps(lat["B"], S, frame_A)


@needs_sim
def test_bench_scores_only_b_queries_with_the_evaluators_truth(sim_root, tmp_path):
    import map_compatibility as bench

    from coquad.dataset import Dataset
    from coquad.submission import MethodInfo, write_submission

    ds = Dataset(sim_root)
    sc, ann = ds.scene("sim/S1"), ds.annotations("sim/S1")
    qs = sc.queries()
    info = MethodInfo("truth", "0", "", "rgbd-posed", ["rgb"])

    def score(agent):  # the truth's masks for `agent`'s queries, in the setting slot B
        body = {q.query_id: ann.query_masks_rle(q.query_id)["amodal"] for q in qs if q.agent == agent}
        d = tmp_path / agent
        write_submission(d, info, {"sim/S1": {"registration": {"T_B_to_A": Sim3.identity()}, "referring": {"B": body}}})
        return bench.score_b_queries(str(sim_root), d, ["sim/S1"])["sim/S1"]

    n_B = sum(q.agent == "B" for q in qs)
    assert score("B") == {"mIoU": 1.0, "mAcc": 1.0, "num_queries": n_B}
    assert score("A") == {"mIoU": 0.0, "mAcc": 0.0, "num_queries": n_B}  # A's right masks do not count


def _figures(tmp_path):
    """A figures file as bench/map_compatibility.py writes it, from known per-scene scores."""
    import map_compatibility as bench

    def one(own, other, coords):
        return {"own": own, "other_decoder": other, "coordinates_only": coords}

    def sc(miou, macc):
        return {"mIoU": miou, "mAcc": macc, "num_queries": 10}

    scores = {
        "per_map": {
            "sim/X1": one(sc(0.40, 0.60), sc(0.10, 0.20), sc(0.40, 0.60)),
            "sim/X2": one(sc(0.20, 0.40), sc(0.10, 0.10), sc(0.18, 0.40)),
        },
        "corefgs": {k: one(sc(0.5, 0.7), sc(0.5, 0.7), sc(0.5, 0.7)) for k in ("sim/X1", "sim/X2")},
    }
    figs = bench.summarise(scores, ["sim/X1", "sim/X2"])
    assert figs["per_map"]["relative_percent"]["other_decoder"] == pytest.approx(-100 * 0.2 / 0.3)
    p = tmp_path / "map_compatibility.json"
    from coquad.io import atomic_write_json

    atomic_write_json(p, bench.document(figs, ["sim/X1", "sim/X2"], bench.paper_figures()))
    return p


def test_leaderboard_renders_the_map_compatibility_table_from_the_bench_figures(tmp_path):
    import leaderboard as L

    p = _figures(tmp_path)
    md = L.render([], True, "md", map_compatibility=str(p))
    row = next(ln for ln in md.splitlines() if ln.startswith("| Per-map space"))
    cells = [c.strip().strip("*") for c in row.strip("|").split("|")]
    # mIoU 30.0 / 10.0 / 29.0, relative −66.7 % and −3.3 %, mAcc 50.0 / 15.0 / 50.0
    assert cells[2:] == ["30.0", "10.0", "29.0", "-66.7", "-3.3", "50.0", "15.0", "50.0"], cells
    paper = next(ln for ln in md.splitlines() if ln.startswith("| ReferSplat") and "Table 3a" in ln)
    assert "38.99" in paper and "18.88" in paper and "-51.58" in paper
    alone = L.render([], False, "md", map_compatibility=str(p))
    assert "| ReferSplat" not in alone and "reported in the CoRef-GS paper" not in alone and "| Per-map space" in alone
    assert "Map compatibility" not in L.render([], True, "md")  # only with the option
    tex = L.render([], False, "latex", map_compatibility=str(p))
    assert r"\label{tab:coquad-map-compatibility}" in tex and "→" not in tex and r"$\rightarrow$" in tex
    page = L.render([], False, "html", map_compatibility=str(p))
    assert 'id="T_map_compatibility"' in page and "-66.7" in page


def test_leaderboard_map_compatibility_option_and_its_errors(tmp_path, capsys):
    import leaderboard as L
    from coquad.clikit import run_command
    from leaderboard.cli import leaderboard

    p = _figures(tmp_path)
    out = tmp_path / "lb.md"
    assert run_command(leaderboard, ["--format", "md", "--map-compatibility", str(p), "--out", str(out)], "lb") == 0
    assert "| Per-map space" in out.read_text()
    with pytest.raises(L.LeaderboardError, match="csv"):
        L.render([], True, "csv", map_compatibility=str(p))
    with pytest.raises(L.LeaderboardError, match="not found"):
        L.render([], True, "md", map_compatibility=str(tmp_path / "nope.json"))
    bad = json.loads(p.read_text())
    bad["methods"]["per_map"]["mean"]["own"]["mIoU"] = 30.0  # percent where a fraction belongs
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(L.LeaderboardError, match=r"methods\.per_map\.mean\.own\.mIoU"):
        L.render([], False, "md", map_compatibility=str(tmp_path / "bad.json"))
    (tmp_path / "other.json").write_text('{"format": "coquad-results/1"}')
    with pytest.raises(L.LeaderboardError, match="coquad-map-compatibility/1"):
        L.render([], False, "md", map_compatibility=str(tmp_path / "other.json"))
    with pytest.raises(L.LeaderboardError, match="input"):  # the figures file is an input
        L.write([], False, "md", str(p), map_compatibility=str(p))
    r = run_cli("leaderboard", "--format", "csv", "--map-compatibility", p)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--map-compatibility" in r.stderr, r.stderr
    assert "--map-compatibility FILE" in run_cli("leaderboard", "--help").stdout


@pytest.mark.skipif(PDFLATEX is None, reason="pdflatex not installed (Debian: texlive-latex-recommended)")
def test_leaderboard_map_compatibility_latex_compiles(tmp_path):
    import leaderboard as L

    L.write([], True, "latex", str(tmp_path / "tables.tex"), map_compatibility=str(_figures(tmp_path)))
    r = compile_latex(tmp_path, "tables.tex")
    assert r.returncode == 0, r.stdout[-2000:]
