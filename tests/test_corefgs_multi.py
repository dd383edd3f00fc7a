"""CoRef-GS on three robots (docs/METHOD.md §6): every pair of agents aligned coarse, the pairs
synchronised, each agent placed in A's frame near its true transform, and a submission for all
agents that the evaluator scores; the overlap graph found from images, not read from the truth."""

import json

import numpy as np
import pytest
from conftest import run_cli

from coquad.clikit import is_available
from coquad.geometry import rotation_angle_deg

pytestmark = pytest.mark.skipif(
    not (is_available("mujoco") and is_available("torch") and is_available("cv2")),
    reason="needs the sim and method extras",
)


@pytest.fixture(scope="module")
def three_root(tmp_path_factory):
    """sim/S1 with three robots at 320×240, 40 frames each (kinematic walk)."""
    from coquad.dataset import write_manifest
    from sim_scenes.generate import GenerateConfig, generate_scene
    from sim_scenes.splits import SceneDef

    root = tmp_path_factory.mktemp("three") / "data"
    cfg = GenerateConfig(frames=40, query_views=2, width=320, height=240, motion="kinematic", shadows=False, agents=3)
    generate_scene(root, SceneDef("sim", "S1", "living", 1000), cfg, progress=False)
    write_manifest(root)
    return root


def test_three_agents_are_synchronised_near_the_truth(three_root):
    from coquad.dataset import Dataset
    from methods.corefgs.run import RunConfig, register_scene

    ds = Dataset(three_root)
    sc = ds.scene("sim/S1")
    assert sc.agents == ["A", "B", "C"]
    truth = ds.annotations("sim/S1").truth
    r = register_scene(sc, RunConfig(stage="coarse", referring=None, save_maps=False))
    assert set(r["S_to_A"]) == {"B", "C"}
    sync = r["synchronization"]
    assert sync["unreached"] == [] and len(sync["kept"]) >= 2  # a connected graph over the three
    for x, S in r["S_to_A"].items():
        gt = truth.T_to_A(x)
        assert rotation_angle_deg(S.R, gt.R) < 5.0, x
        assert np.linalg.norm(S.t - gt.t) < 0.5, x
    # every pair was tried, each either an edge or a stated failure
    assert set(r["pairwise"]) == {"A-B", "A-C", "B-C"}


def test_run_corefgs_on_three_agents_writes_every_transform_and_setting(three_root, tmp_path):
    out = tmp_path / "sub"
    p = run_cli(
        "run", "corefgs", three_root, "--scenes", "sim/S1", "--stage", "coarse", "--fast", "--quiet", "--out", out
    )
    assert p.returncode == 0, p.stderr
    body = json.loads((out / "submission.json").read_text())["scenes"]["sim/S1"]
    assert set(body["registration"]) == {"T_B_to_A", "T_C_to_A"}
    assert set(body["referring"]) == {"A", "B", "C", "fused"}
    v = run_cli("validate-submission", out, "--data", three_root)
    assert v.returncode == 0 and "missing" not in v.stdout, v.stdout + v.stderr
    res = tmp_path / "res"
    e = run_cli("evaluate", "--data", three_root, "--submission", out, "--out", res, "--quiet")
    assert e.returncode == 0, e.stderr
    scored = json.loads((res / "results.json").read_text())["scenes"]["sim/S1"]
    assert set(scored["registration"]["per_agent"]) == {"B", "C"}
    assert all(scored["registration"]["per_agent"][x]["rot_deg"] < 5.0 for x in "BC")

    # a referring baseline on the same maps and transforms: every setting, the transforms kept
    base = tmp_path / "semantic-only"
    p = run_cli(
        "run", "baseline", "semantic-only", three_root, "--init", out, "--conf", "fast", "--quiet", "--out", base
    )
    assert p.returncode == 0, p.stderr
    bbody = json.loads((base / "submission.json").read_text())["scenes"]["sim/S1"]
    assert set(bbody["registration"]) == set(body["registration"])
    for k, T in body["registration"].items():  # the same transform (through a matrix and back)
        got = bbody["registration"][k]
        assert np.allclose(got["rotation_xyzw"], T["rotation_xyzw"], atol=1e-12), k
        assert np.allclose(got["translation"], T["translation"], atol=1e-12) and got["scale"] == T["scale"], k
    assert set(bbody["referring"]) == {"A", "B", "C", "fused"}
    for s in ("A", "B", "C", "fused"):  # every query answered in every setting, as CoRef-GS did
        assert set(bbody["referring"][s]) == set(body["referring"][s]), s
    v = run_cli("validate-submission", base, "--data", three_root)
    assert v.returncode == 0 and "missing" not in v.stdout, v.stdout + v.stderr


def test_the_method_never_reads_the_truths_overlap_graph():
    from pathlib import Path

    import methods

    # scene.json's overlap_graph is the generator's truth (docs/FORMAT.md): CoRef-GS and the
    # baselines find the graph from their own matching
    roots = [Path(methods.__file__).parent, Path(methods.__file__).parent.parent / "baselines"]
    readers = [p for r in roots for p in r.rglob("*.py") if "overlap_graph" in p.read_text()]
    assert readers == []


def test_the_rgb_track_point_aligns_each_pair_before_the_synchronisation(monkeypatch):
    from types import SimpleNamespace

    from coquad.geometry import Sim3, axis_angle_rotation
    from coquad.synchronization import PairwiseSim3
    from methods.corefgs import multi, point_align

    coarse = {("A", "B"): Sim3(1.0, axis_angle_rotation([0, 0, 1], 10.0), np.zeros(3)), ("B", "C"): Sim3.identity()}
    lifted = {("A", "B"): Sim3(2.0, np.eye(3), np.ones(3)), ("B", "C"): Sim3(0.5, np.eye(3), np.zeros(3))}
    calls = []

    def fake(scene, pairs, S_coarse, conf, agents):
        calls.append((agents, pairs, S_coarse))
        return point_align.PointAlignResult(lifted[agents], True, {"accepted": True})

    monkeypatch.setattr(point_align, "main", fake)
    edges = [PairwiseSim3(y, x, S, 7.0 + k) for k, ((x, y), S) in enumerate(coarse.items())]
    results = {xy: SimpleNamespace(pairs=[f"pairs of {xy}"]) for xy in coarse}
    out, stats = multi._point_align_edges(None, SimpleNamespace(point_align="default"), edges, results)
    # each pair (X, Y) aligned as two agents are, X in A's role: its pairs, its coarse S_Y_to_X
    assert [(c[0], c[1], c[2]) for c in calls] == [(xy, results[xy].pairs, coarse[xy]) for xy in coarse]
    assert [(e.src, e.dst, e.weight) for e in out] == [(e.src, e.dst, e.weight) for e in edges]
    assert [e.S_src_to_dst for e in out] == [lifted[xy] for xy in coarse] and set(stats) == {"A-B", "B-C"}
