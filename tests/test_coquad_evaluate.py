import copy
import csv
import json
import math

import numpy as np
import pytest
from conftest import run_cli
from pycocotools import mask as mask_utils
from scipy.spatial.transform import Rotation

from coquad.dataset import Dataset
from coquad.evaluate import evaluate
from coquad.geometry import Sim3, random_rotation
from coquad.io import Trajectory, write_tum
from coquad.sanity import reference_submission
from coquad.submission import MethodInfo, write_submission


def _dense(rle):
    r = dict(rle)
    if isinstance(r["counts"], str):
        r["counts"] = r["counts"].encode()
    return mask_utils.decode(r).astype(bool)


def test_oracle_scores_perfect_and_empty_scores_zero(toy_root, tmp_path):
    res = evaluate(toy_root, reference_submission(toy_root, tmp_path / "o", "oracle"), tmp_path / "ro")
    for _key, s in res["scenes"].items():
        assert s["registration"]["rot_deg"] < 1e-5 and s["registration"]["tdir_deg"] < 1e-5
        assert s["registration"]["ate_rmse"] < 1e-6
        for setting in ("fused", "A", "B"):
            assert s["referring"][setting]["amodal"]["mIoU"] == 1.0
            assert s["referring"][setting]["amodal"]["mAcc"] == 1.0
    res = evaluate(toy_root, reference_submission(toy_root, tmp_path / "e", "empty"), tmp_path / "re")
    sp = res["splits"]["sim"]
    assert sp["referring"]["fused"]["amodal"]["mIoU"] == 0.0 and sp["referring"]["fused"]["amodal"]["mAcc"] == 0.0
    n = sum(len(Dataset(toy_root).scene(k).queries()) for k in Dataset(toy_root).scene_keys)
    assert res["missing"]["predictions"]["fused"] == n
    assert res["missing"]["transforms"] == ["sim/T0:B", "sim/T1:B"]
    assert sp["registration"]["tdir_deg"]["mean"] == 180.0  # identity has no direction


def test_perturbed_submission_against_an_independent_computation(toy_root, tmp_path):
    """Every number of results.json recomputed here from the raw files with numpy, scipy and evo."""
    from evo.core import metrics, sync
    from evo.main_ape import ape
    from evo.tools import file_interface

    sub = reference_submission(toy_root, tmp_path / "p", "perturbed", seed=4)
    out = tmp_path / "res"
    r = run_cli("evaluate", "--data", toy_root, "--submission", sub, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "sim mean" in r.stdout  # the printed table
    res = json.loads((out / "results.json").read_text())
    subj = json.loads((sub / "submission.json").read_text())
    ds = Dataset(toy_root)
    per_scene_miou = []
    for key in ds.scene_keys:
        ann_dir = toy_root / "annotations" / key
        gt = json.loads((ann_dir / "gt.json").read_text())
        qids = [q["query_id"] for q in json.loads((toy_root / key / "queries.json").read_text())]
        # --- referring, fused, amodal
        ious = []
        for q in qids:
            g = _dense(json.loads((ann_dir / "masks" / f"{q}.json").read_text())["amodal"])
            praw = subj["scenes"][key]["referring"]["fused"].get(q)
            p = _dense(praw) if praw else np.zeros_like(g)
            ious.append((p & g).sum() / (p | g).sum())
        ious = np.array(ious)
        got = res["scenes"][key]["referring"]["fused"]["amodal"]
        assert got["mIoU"] == pytest.approx(ious.mean(), abs=1e-12)
        assert got["mAcc"] == pytest.approx(np.mean(ious > 0.25), abs=1e-12)
        assert got["num_queries"] == len(qids)
        per_scene_miou.append(ious.mean())

        # --- registration: independent rotation / direction errors
        def sim3(d):
            return (d["scale"], Rotation.from_quat(d["rotation_xyzw"]), np.array(d["translation"]))

        s_e, R_e, t_e = sim3(subj["scenes"][key]["registration"]["T_B_to_A"])
        s_g, R_g, t_g = sim3(gt["T_B_to_A"])
        rot = math.degrees((R_e.inv() * R_g).magnitude())
        tdir = math.degrees(math.acos(np.dot(t_e, t_g) / np.linalg.norm(t_e) / np.linalg.norm(t_g)))
        reg = res["scenes"][key]["registration"]
        assert reg["rot_deg"] == pytest.approx(rot, abs=1e-5)
        assert reg["tdir_deg"] == pytest.approx(tdir, abs=1e-5)
        assert reg["scale_err"] == pytest.approx(abs(math.log(s_e / s_g)), abs=1e-12)
        # --- ATE: evo on TUM files, B's stamps offset so the robots never associate
        est_rows, ref_rows = [], []
        for a, off in (("A", 0.0), ("B", 1e4)):
            loc = np.loadtxt(toy_root / key / f"agent_{a}/poses.txt")
            wor = np.loadtxt(ann_dir / f"agent_{a}/poses_world.txt")
            p = loc[:, 1:4] if a == "A" else s_e * R_e.apply(loc[:, 1:4]) + t_e
            est_rows.append(np.c_[loc[:, 0] + off, p, loc[:, 4:]])
            ref_rows.append(np.c_[wor[:, 0] + off, wor[:, 1:]])
        np.savetxt(tmp_path / "est.txt", np.concatenate(est_rows), delimiter=" ")
        np.savetxt(tmp_path / "ref.txt", np.concatenate(ref_rows), delimiter=" ")
        tr_ref = file_interface.read_tum_trajectory_file(str(tmp_path / "ref.txt"))
        tr_est = file_interface.read_tum_trajectory_file(str(tmp_path / "est.txt"))
        tr_ref, tr_est = sync.associate_trajectories(tr_ref, tr_est)
        evo_rmse = ape(
            tr_ref, copy.deepcopy(tr_est), metrics.PoseRelation.translation_part, align=True, correct_scale=True
        ).stats["rmse"]
        assert reg["ate_rmse"] == pytest.approx(evo_rmse, rel=1e-9)
    # --- split mean = plain mean of per-scene values
    assert res["splits"]["sim"]["referring"]["fused"]["amodal"]["mIoU"] == pytest.approx(np.mean(per_scene_miou))
    # --- per-query CSV carries one row per (query, setting, mask) and agrees with the JSON
    rows = list(csv.DictReader((out / "per_query.csv").open()))
    fused = [r for r in rows if r["setting"] == "fused" and r["mask"] == "amodal" and r["scene"] == "sim/T0"]
    assert np.mean([float(r["iou"]) for r in fused]) == pytest.approx(per_scene_miou[0], abs=1e-6)
    # --- breakdowns: local and cooperative are both present and add up
    bd = res["scenes"]["sim/T0"]["referring"]["fused"]["amodal"]["breakdown"]["kind"]
    assert set(bd) == {"local", "cooperative"}
    assert bd["local"]["num_queries"] + bd["cooperative"]["num_queries"] == len(fused)
    # the perturbed local maps withhold cooperative answers: counted as missing, scored 0
    bdA = res["scenes"]["sim/T0"]["referring"]["A"]["amodal"]["breakdown"]["kind"]["cooperative"]
    assert bdA["mIoU"] == 0.0 and bdA["num_missing"] == bdA["num_queries"]


def _rgb_track_submission(toy_root, out, drop_last=0, T_noise=None):
    """rgb track: trajectories in arbitrary similarity frames (as SfM gives), and a consistent T."""
    ds = Dataset(toy_root)
    rng = np.random.default_rng(0)
    scenes = {}
    for key in ds.scene_keys:
        sc, ann = ds.scene(key), ds.annotations(key)
        M = {a: Sim3(float(rng.uniform(0.2, 4)), random_rotation(rng), rng.normal(0, 2, 3)) for a in sc.agents}
        trajs = {}
        for a in sc.agents:
            loc = sc.poses(a)
            n = len(loc) - drop_last
            poses = [M[a].apply_to_pose(loc.pose(i)) for i in range(n)]
            write_tum(out / key / f"{a}.txt", Trajectory.from_poses(loc.stamps[:n], poses))
            trajs[a] = f"{key}/{a}.txt"
        T = M["A"] @ ann.truth.T_to_A("B") @ M["B"].inverse()
        if T_noise is not None:
            T = T_noise @ T
        scenes[key] = {"registration": {"T_B_to_A": T, "trajectories": trajs}}
    write_submission(out, MethodInfo("rgb-test", track="rgb"), scenes)
    return out


def test_rgb_track_uses_submitted_trajectories(toy_root, tmp_path):
    res = evaluate(toy_root, _rgb_track_submission(toy_root, tmp_path / "s"), tmp_path / "r")
    for s in res["scenes"].values():
        assert s["registration"]["rot_deg"] < 1e-4 and s["registration"]["tdir_deg"] < 1e-4
        assert s["registration"]["ate_rmse"] < 1e-6 and s["registration"]["frames_without_pose"] == 0
    noise = Sim3(1.0, Rotation.from_rotvec([0, 0, np.radians(3)]).as_matrix(), np.zeros(3))
    res = evaluate(
        toy_root, _rgb_track_submission(toy_root, tmp_path / "s2", drop_last=1, T_noise=noise), tmp_path / "r2"
    )
    for s in res["scenes"].values():
        assert s["registration"]["rot_deg"] == pytest.approx(3.0, abs=1e-4)
        assert s["registration"]["frames_without_pose"] == 2  # one per agent, dropped and counted
        assert s["registration"]["ate_rmse"] > 1e-3


def test_rgb_track_missing_trajectory_is_a_failed_registration(toy_root, tmp_path):
    sub = _rgb_track_submission(toy_root, tmp_path / "s")
    obj = json.loads((sub / "submission.json").read_text())
    del obj["scenes"]["sim/T0"]["registration"]["trajectories"]["B"]
    (sub / "submission.json").write_text(json.dumps(obj))
    r = run_cli("validate-submission", "--data", toy_root, sub)
    assert r.returncode == 0 and "sim/T0:B (no trajectory" in r.stdout
    res = evaluate(toy_root, sub, tmp_path / "r")
    reg = res["scenes"]["sim/T0"]["registration"]
    assert reg["rot_deg"] == 180.0 and reg["per_agent"]["B"]["registered_fraction"] == 0.0
    assert res["scenes"]["sim/T1"]["registration"]["rot_deg"] < 1e-4


def test_scenes_filter_and_unknown_scene(toy_root, tmp_path):
    sub = reference_submission(toy_root, tmp_path / "o", "oracle")
    r = run_cli("evaluate", "--data", toy_root, "--submission", sub, "--out", tmp_path / "r", "--scenes", "T1")
    assert r.returncode == 0
    res = json.loads((tmp_path / "r" / "results.json").read_text())
    assert list(res["scenes"]) == ["sim/T1"]
    r = run_cli("evaluate", "--data", toy_root, "--submission", sub, "--out", tmp_path / "r3", "--scenes", "S7")
    assert r.returncode == 2 and "no scene 'S7'" in r.stderr and not (tmp_path / "r3").exists()


def test_rgb_track_scene_left_out_is_scored_missing(toy_root, tmp_path):
    sub = _rgb_track_submission(toy_root, tmp_path / "s")
    obj = json.loads((sub / "submission.json").read_text())
    del obj["scenes"]["sim/T1"]
    (sub / "submission.json").write_text(json.dumps(obj))
    res = evaluate(toy_root, sub, tmp_path / "r")
    assert res["missing"]["transforms"] == ["sim/T1:B"]
    assert res["scenes"]["sim/T1"]["registration"]["missing"] is True
    assert res["scenes"]["sim/T0"]["registration"]["rot_deg"] < 1e-4
