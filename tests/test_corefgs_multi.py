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


def test_the_method_never_reads_the_truths_overlap_graph():
    from pathlib import Path

    import methods

    # scene.json's overlap_graph is the generator's truth (docs/FORMAT.md): CoRef-GS and the
    # baselines find the graph from their own matching
    roots = [Path(methods.__file__).parent, Path(methods.__file__).parent.parent / "baselines"]
    readers = [p for r in roots for p in r.rglob("*.py") if "overlap_graph" in p.read_text()]
    assert readers == []
