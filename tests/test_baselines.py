"""Runnable registration baselines (identity, ICP, FPFH + RANSAC) and their command."""

import json
import math

import numpy as np
import pytest

from baselines.clouds import backproject_agent, estimate_normals, voxel_downsample
from baselines.fpfh import compute_fpfh, mutual_matches, ransac_registration
from baselines.registry import BASELINES, BaselineError, get
from coquad.cli import main as coquad_main
from coquad.dataset import Dataset
from coquad.evaluate import evaluate
from coquad.geometry import Sim3, axis_angle_rotation, random_rotation
from coquad.toyscene import ToyConfig, make_toy_dataset


@pytest.fixture(scope="module")
def icp_toy(tmp_path_factory):
    """A toy scene with enough pixels and frames for depth registration (160×120, 16 frames)."""
    root = tmp_path_factory.mktemp("icp") / "data"
    make_toy_dataset(root, ("T0",), seed=0, config=ToyConfig(width=160, height=120, frames=16, query_views=2))
    return root


def _truth(root, key="sim/T0"):
    return Dataset(root).annotations(key).truth.T_to_A("B")


def _write_init(path, key, T: Sim3):
    path.mkdir()
    (path / "submission.json").write_text(
        json.dumps(
            {
                "format": "coquad-submission/1",
                "method": {"name": "init"},
                "scenes": {key: {"registration": {"T_B_to_A": T.to_json()}}},
            }
        )
    )


def test_identity_scores_what_the_truth_says(toy_root, tmp_path):
    assert coquad_main(["run", "baseline", "identity", str(toy_root), "--out", str(tmp_path / "s"), "--quiet"]) == 0
    res = evaluate(toy_root, tmp_path / "s")
    for key in Dataset(toy_root).scene_keys:
        T = _truth(toy_root, key)
        # rotation angle of R_gt itself (the estimate is I), from the trace, independently
        rot = math.degrees(math.acos(np.clip((np.trace(T.R) - 1) / 2, -1, 1)))
        reg = res["scenes"][key]["registration"]
        assert reg["rot_deg"] == pytest.approx(rot, abs=1e-6)
        assert reg["tdir_deg"] == 180.0  # a zero translation has no direction: the worst
        assert reg["scale_err"] == pytest.approx(0.0, abs=1e-12)
        assert not reg["missing"]


def test_icp_recovers_a_small_perturbation_of_the_truth(icp_toy, tmp_path):
    T_gt = _truth(icp_toy)
    rng = np.random.default_rng(7)
    P = Sim3(1.0, axis_angle_rotation(rng.normal(size=3), 3.0), rng.normal(size=3) * 0.05)
    _write_init(tmp_path / "init", "sim/T0", P @ T_gt)
    out = tmp_path / "icp"
    assert (
        coquad_main(
            ["run", "baseline", "icp", str(icp_toy), "--out", str(out), "--init", str(tmp_path / "init"), "--quiet"]
        )
        == 0
    )
    before = evaluate(icp_toy, tmp_path / "init")["scenes"]["sim/T0"]["registration"]
    after = evaluate(icp_toy, out)["scenes"]["sim/T0"]["registration"]
    T_est = Sim3.from_json(
        json.loads((out / "submission.json").read_text())["scenes"]["sim/T0"]["registration"]["T_B_to_A"]
    )
    assert before["rot_deg"] == pytest.approx(3.0, abs=1e-6)
    assert after["rot_deg"] < 0.5
    assert np.linalg.norm(T_est.t - T_gt.t) < 0.02  # metres, |t_gt| ≈ 10 m
    assert T_est.scale == 1.0  # rigid by default
    assert after["ate_rmse"] < before["ate_rmse"] / 5


def test_icp_from_identity_is_scored_not_skipped(icp_toy, tmp_path):
    b = get("icp")
    res = b.run(Dataset(icp_toy).scene("sim/T0"), b.conf(None), {})
    assert set(res.transforms) == {"B"} and res.info["B"]["init"] == "identity"


def test_fpfh_descriptor_is_invariant_to_a_rigid_motion():
    rng = np.random.default_rng(0)
    # a bumpy surface: generic normals, so no pair feature sits exactly on a bin edge (on an ideal
    # plane θ = atan2(±0, −1) = ±π flips between the first and last bin under any rounding)
    xy = rng.uniform(-1, 1, (1500, 2))
    p = np.c_[xy, 0.2 * np.sin(3 * xy[:, 0]) * np.cos(2 * xy[:, 1]) + 0.1 * xy[:, 0] ** 2]
    n = estimate_normals(p, 0.15)
    R, t = random_rotation(rng), rng.normal(size=3)
    f0 = compute_fpfh(p, n, 0.2)
    f1 = compute_fpfh(p @ R.T + t, n @ R.T, 0.2)
    assert np.mean(np.abs(f0 - f1).max(axis=1) < 1e-6) > 0.99  # rounding may move a rare pair
    # each sub-histogram sums to 200: own SPFH (100) + weighted neighbours (100), as Open3D
    assert np.allclose(f0.reshape(len(p), 3, 11).sum(axis=2), 200.0)


def test_fpfh_ransac_finds_a_large_rigid_transform_of_a_scene_cloud(icp_toy):
    sc = Dataset(icp_toy).scene("sim/T0")
    cloud = backproject_agent(sc, "A", 4).points
    rng = np.random.default_rng(1)
    G = Sim3(1.0, random_rotation(rng), rng.normal(size=3) * 3)  # maps src onto the cloud
    src = G.inverse().apply(cloud) + rng.normal(size=cloud.shape) * 0.002
    v = 0.1
    p, q = voxel_downsample(src, v), voxel_downsample(cloud, v)
    fp = compute_fpfh(p, estimate_normals(p, 2.5 * v), 5 * v)
    fq = compute_fpfh(q, estimate_normals(q, 2.5 * v), 5 * v)
    rr = ransac_registration(p, q, mutual_matches(fp, fq), 1.5 * v, 20000, seed=0)
    R_err = math.degrees(math.acos(np.clip((np.trace(rr.T_dst_src.R.T @ G.R) - 1) / 2, -1, 1)))
    assert R_err < 3.0 and np.linalg.norm(rr.T_dst_src.t - G.t) < 0.15


def test_fpfh_ransac_baseline_writes_a_valid_submission(toy_root, tmp_path):
    out = tmp_path / "f"
    assert (
        coquad_main(
            [
                "run",
                "baseline",
                "fpfh-ransac",
                str(toy_root),
                "--out",
                str(out),
                "--scenes",
                "T0",
                "--set",
                "ransac_hypotheses=1000",
                "--quiet",
            ]
        )
        == 0
    )
    assert coquad_main(["validate-submission", str(out), "--data", str(toy_root), "--scenes", "sim/T0"]) == 0
    body = json.loads((out / "submission.json").read_text())
    assert set(body["scenes"]) == {"sim/T0"} and "T_B_to_A" in body["scenes"]["sim/T0"]["registration"]
    assert body["method"]["track"] == "rgbd-posed" and "depth" in body["method"]["inputs"]


def test_bad_input_is_one_line_and_exit_2(toy_root, tmp_path, capsys):
    out = str(tmp_path / "s")
    assert coquad_main(["run", "baseline", "icp", str(toy_root), "--out", out, "--set", "nope=1"]) == 2
    assert coquad_main(["run", "baseline", "icp", str(toy_root), "--out", out, "--set", "iterations=x"]) == 2
    assert coquad_main(["run", "baseline", "icp", str(toy_root), "--out", out, "--scenes", "Z9"]) == 2
    assert coquad_main(["run", "baseline", "icp", str(toy_root), "--out", out, "--conf", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(ln.startswith("coquad run") for ln in err)
    assert not (tmp_path / "s").exists()  # nothing written half-way
    assert coquad_main(["run", "baseline", "nosuch", str(toy_root), "--out", out]) == 2  # a usage error
    assert "invalid choice: 'nosuch'" in capsys.readouterr().err
    assert coquad_main(["run", "baseline", "identity", str(toy_root), "--out", out, "--quiet"]) == 0
    assert coquad_main(["run", "baseline", "identity", str(toy_root), "--out", out, "--quiet"]) == 2  # exists
    assert coquad_main(["run", "baseline", "identity", str(toy_root), "--out", out, "--quiet", "--merge"]) == 0


def test_registry_is_extensible_and_confs_override():
    b = get("icp")
    c = b.conf("fine", {"voxels_m": "0.3,0.1", "with_scale": "true", "iterations": "5"})
    assert c["voxels_m"] == (0.3, 0.1) and c["with_scale"] is True and c["iterations"] == 5
    assert {"identity", "icp", "fpfh-ransac", "semantic-only", "nearest-landmark", "random-candidate"} <= set(BASELINES)
    with pytest.raises(BaselineError):
        get("nosuch")
    with pytest.raises(BaselineError):
        get("semantic-only").conf("default", {"policy": "x"})  # not a setting of the referring baselines
