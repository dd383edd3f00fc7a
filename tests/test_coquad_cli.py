import json

import numpy as np
import pytest
from conftest import run_cli

from coquad.cli import build_parser
from coquad.clikit import is_available

COMMANDS = sorted(build_parser()._subparsers._group_actions[0].choices)


def test_expected_commands_exist():
    assert {"demo", "check", "validate-submission", "evaluate"} <= set(COMMANDS)


@pytest.mark.parametrize("cmd", COMMANDS)
def test_help_everywhere(cmd):
    r = run_cli(cmd, "--help")
    assert r.returncode == 0 and "usage: coquad " + cmd in r.stdout


def test_usage_errors_are_one_line_and_exit_2(tmp_path):
    r = run_cli("evaluate", "--data", tmp_path)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "required" in r.stderr
    r = run_cli("no-such-command")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    r = run_cli()
    assert r.returncode == 2 and "usage" in r.stdout


def test_evaluate_on_a_missing_submission_writes_nothing(toy_root, tmp_path):
    r = run_cli("evaluate", "--data", toy_root, "--submission", tmp_path / "none", "--out", tmp_path / "res")
    assert r.returncode == 2 and "not found" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "res").exists()


def test_demo_runs_every_stage_end_to_end(tmp_path):
    r = run_cli("demo", "--fast", "--out", tmp_path / "demo", timeout=1200)
    assert r.returncode == 0, r.stderr
    assert "oracle" in r.stdout and "100.0" in r.stdout
    assert "TO COME" not in r.stdout  # every stage exists now
    for kind in ("oracle", "perturbed", "empty"):
        assert (tmp_path / "demo" / "results" / kind / "results.json").is_file()
    # CoRef-GS and the baselines ran and were scored; the report shows every stage
    import json

    for name in ("CoRef-GS", "identity", "icp (CoRef-GS init)"):
        res = json.loads((tmp_path / "demo" / "results" / name / "results.json").read_text())
        assert res["scenes"]["sim/S1"]["registration"]["rot_deg"] is not None
    reg = json.loads((tmp_path / "demo" / "results" / "CoRef-GS" / "results.json").read_text())["scenes"]["sim/S1"]
    assert reg["registration"]["rot_deg"] < 5.0
    # CoRef-GS answered every query in the three settings, and so did the semantic-only baseline
    for name in ("CoRef-GS", "semantic-only"):
        res = json.loads((tmp_path / "demo" / "results" / name / "results.json").read_text())
        assert res["missing"]["predictions"] == {}, (name, res["missing"])
        assert set(res["scenes"]["sim/S1"]["referring"]) == {"A", "B", "fused"}
    page = (tmp_path / "demo" / "report.html").read_text()
    assert all(f'id="{s}"' in page for s in ("scene", "trajectories", "queries", "leaderboard"))
    # the same scene under the D435i model, scored, and set beside the ideal one
    d435 = json.loads((tmp_path / "demo" / "results" / "d435i" / "CoRef-GS" / "results.json").read_text())
    assert d435["sensor_condition"] == "d435i" and reg["registration"]["rot_deg"] is not None
    assert d435["scenes"]["sim/S1"]["registration"]["rot_deg"] < 5.0
    board = (tmp_path / "demo" / "leaderboard.md").read_text()
    assert "Robustness to the sensor: ideal vs d435i" in board
    # the rgb track: SfM and CoRef-GS on it, scored, in tables of their own
    sfm = json.loads((tmp_path / "demo" / "submissions" / "SfM_rgb" / "sfm_stats.json").read_text())["sim/S1"]
    for name in ("SfM identity (rgb)", "CoRef-GS (rgb)"):
        res = json.loads((tmp_path / "demo" / "results" / name / "results.json").read_text())
        assert res["method"]["track"] == "rgb"
        assert res["scenes"]["sim/S1"]["registration"]["registered_fraction"] == pytest.approx(
            np.mean([sfm[a]["registered_fraction"] for a in "AB"])
        )
    assert "(rgb track)" in board
    assert (tmp_path / "demo" / "sensor_contact_sheet.png").stat().st_size > 10_000
    # three robots: every agent placed near the truth, answered in every map and the fused one
    three = json.loads((tmp_path / "demo" / "results" / "agents3" / "CoRef-GS" / "results.json").read_text())
    per = three["scenes"]["sim/S1"]["registration"]["per_agent"]
    assert set(per) == {"B", "C"} and all(per[x]["rot_deg"] < 5.0 for x in per)
    for name in ("CoRef-GS", "semantic-only"):
        res = json.loads((tmp_path / "demo" / "results" / "agents3" / name / "results.json").read_text())
        assert res["missing"]["predictions"] == {}, (name, res["missing"])
        assert set(res["scenes"]["sim/S1"]["referring"]) == {"A", "B", "C", "fused"}
    assert "(3 agents)" in board and (tmp_path / "demo" / "sim_S1_agents3_contact_sheet.png").is_file()
    # the scene and the evaluations as Ray tasks: the same bytes as the local runs
    if is_available("ray"):
        assert "byte-identical to data/" in r.stdout and "byte-identical to the local evaluation" in r.stdout
        assert (tmp_path / "demo" / "scale_out" / "results_ray" / "CoRef-GS" / "results.json").is_file()
    # everything it wrote is its own: a second demo may replace this one
    from pipelines.demo import earlier_demo

    assert earlier_demo(tmp_path / "demo") is None
    # it refuses to delete a folder that is not its own
    other = tmp_path / "mine"
    other.mkdir()
    (other / "precious.txt").write_text("x")
    r = run_cli("demo", "--fast", "--out", other)
    assert r.returncode == 2 and (other / "precious.txt").exists()


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--shard", "3/2"], "--shard must be i/n"),
        (["--resolution", "10x10"], "16–4096"),
        (["--resolution", "big"], "WIDTHxHEIGHT"),
        (["--scenes", "S9"], "no scene 'S9'"),
        (["--frames", "1"], "--frames must be"),
    ],
)
def test_generate_bad_input_is_one_line_and_writes_nothing(tmp_path, args, msg):
    out = tmp_path / "data"
    r = run_cli("generate", "--split", "sim", "--out", out, *args)
    assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_train_corefgs_without_a_train_split_is_one_line(toy_root, tmp_path):
    r = run_cli("train", "corefgs", "--data", toy_root, "--out", tmp_path / "w")
    assert r.returncode == 2 and "no train split" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "w").exists()


def test_train_corefgs_reproduces_both_learned_parts(tmp_path):
    """`coquad train corefgs` on a tiny train split writes a visual head and a relation GNN that
    load together (the GNN records the head it was trained with) and answer through
    referring.load_models."""
    pytest.importorskip("mujoco")
    pytest.importorskip("torch")
    import hashlib

    from coquad.dataset import write_manifest
    from sim_scenes.generate import GenerateConfig, generate_scene
    from sim_scenes.splits import SPLITS

    root = tmp_path / "data"
    cfg = GenerateConfig(frames=24, query_views=2, width=320, height=240, motion="kinematic", shadows=False)
    for sd in SPLITS["train"][:3]:
        generate_scene(root, sd, cfg, progress=False)
    write_manifest(root)
    out = tmp_path / "w"
    r = run_cli(
        "train", "corefgs", "--data", root, "--out", out, "--visual-conf", "fast", "--gnn-conf", "fast", "--quiet"
    )
    assert r.returncode == 0, r.stderr
    from methods.corefgs import referring
    from methods.corefgs.relation_graph import load_relation_gnn

    _, meta = load_relation_gnn(out / "relation_gnn.pt")
    assert meta["embedder_weights_sha256"] == hashlib.sha256((out / "visual_head.pt").read_bytes()).hexdigest()
    assert sorted(meta["scenes"]) == ["T01", "T02", "T03"]  # the train split only
    models = referring.load_models(out / "visual_head.pt", out / "relation_gnn.pt")
    import numpy as np

    rgb = np.zeros((48, 64, 3), np.uint8)
    m = np.zeros((1, 48, 64), bool)
    m[0, 10:30, 20:40] = True
    e = models.embed_fn(rgb, m, np.full((48, 64), 2.0), np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]))
    assert e.shape == (1, 384) and abs(np.linalg.norm(e) - 1) < 1e-5


def _without(module: str, *argv, cwd=None):
    """`coquad ARGV` in a Python where `module` cannot be imported (as without its extra)."""
    import os
    import subprocess
    import sys

    code = (
        f"import sys; sys.modules[{module!r}] = None\n"
        "from coquad.cli import main\n"
        f"sys.exit(main({[str(a) for a in argv]!r}))"
    )
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def test_a_missing_extra_is_one_line_naming_it(tmp_path):
    r = _without("mujoco", "generate", "--split", "sim", "--scenes", "S1", "--out", tmp_path / "data")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert (
        r.stderr.strip()
        == "coquad generate: error: this needs the optional dependency 'mujoco': pip install \"coquad[sim]\""
    )
    assert not (tmp_path / "data").exists()
    r = _without("torch", "run", "corefgs", tmp_path / "data", "--out", tmp_path / "sub")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and 'pip install "coquad[method]"' in r.stderr


def test_demo_without_the_sim_extra_runs_on_the_toy_scene(tmp_path):
    r = _without("mujoco", "demo", "--fast", "--out", tmp_path / "demo")
    assert r.returncode == 0, r.stderr
    assert "toy scene" in r.stdout and "not run: MuJoCo scene, CoRef-GS and the baselines" in r.stdout
    assert 'pip install "coquad[sim]"' in r.stdout
    res = json.loads((tmp_path / "demo" / "results" / "oracle" / "results.json").read_text())
    assert res["splits"]["sim"]["referring"]["fused"]["amodal"]["mIoU"] == 1.0
    assert (tmp_path / "demo" / "report.html").is_file() and (tmp_path / "demo" / "leaderboard.html").is_file()


def test_resolve_scenes_names_keys_and_defaults_to_a_split():
    from coquad.clikit import UsageError, resolve_scenes

    keys = ["sim/S1", "sim/S2", "scanned/S1", "train/T01"]
    assert resolve_scenes(keys, None) == keys
    assert resolve_scenes(keys, "", default_split="sim") == ["sim/S1", "sim/S2"]
    assert resolve_scenes(keys, "S1", default_split="sim") == ["sim/S1", "scanned/S1"]  # --scenes wins
    assert resolve_scenes(keys, "train/T01,sim/S2,train/T01") == ["train/T01", "sim/S2"]
    with pytest.raises(UsageError, match="--scenes: no scene 'S9' in data"):
        resolve_scenes(keys, "S9", "data")
