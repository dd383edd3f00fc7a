"""CoRef-GS registration end to end on a tiny generated scene: coarse, refinement, submission."""

import json
import math

import numpy as np
import pytest
from conftest import run_cli

from coquad.clikit import is_available
from coquad.geometry import Sim3, axis_angle_rotation, direction_angle_deg, rotation_angle_deg

# find_spec, not importorskip: importing mujoco here would bind it to no GL backend before
# sim_scenes.render chooses one (it must come first)
if not is_available("mujoco"):
    pytest.skip("needs mujoco (the sim extra)", allow_module_level=True)
pytest.importorskip("torch")


def _errors(S, gt):
    return rotation_angle_deg(S.R, gt.R), direction_angle_deg(S.t, gt.t)


def test_coarse_alignment_recovers_the_transform_far_better_than_identity(tiny_root):
    from coquad.dataset import Dataset
    from methods.corefgs import coarse

    ds = Dataset(tiny_root)
    sc, gt = ds.scene("sim/S1"), ds.annotations("sim/S1").truth.T_to_A("B")
    res = coarse.main(sc)
    rot, tdir = _errors(res.S_B_to_A, gt)
    rot_id = rotation_angle_deg(np.eye(3), gt.R)  # identity's translation has no direction
    print(f"identity: {rot_id:.2f}°; coarse: {rot:.3f}° / {tdir:.3f}° from {len(res.pairs)} pairs")
    assert len(res.pairs) >= 2
    assert all(p.num_inliers >= 30 and p.inlier_ratio >= 0.25 for p in res.pairs)
    assert rot < 3.0 and tdir < 5.0
    assert rot_id > 20 * rot
    # rgbd-posed: metric depth on both sides, so the scale is held at 1
    assert res.S_B_to_A.scale == 1.0


def _room_map(rng, n=6000):
    """Gaussians on the walls, floor and ceiling of a 6×5×3 m box, in random colour patches."""
    from methods.corefgs.gaussians import GaussianMap

    face = rng.integers(6, size=n)
    p = rng.uniform([-3, -2.5, 0], [3, 2.5, 3], size=(n, 3))
    lo, hi = np.array([-3, -2.5, 0]), np.array([3, 2.5, 3])
    ax = face % 3
    p[np.arange(n), ax] = np.where(face < 3, lo[ax], hi[ax])
    patch = np.floor(p / 0.4).astype(int) @ np.array([7, 13, 29])
    colors = np.random.default_rng(1).uniform(0, 1, size=(int(patch.max() - patch.min()) + 1, 3))[patch - patch.min()]
    return GaussianMap.from_arrays(
        p, log_scales=np.full((n, 3), np.log(0.06)), opacity_logits=np.full(n, 3.0), colors=colors
    )


def _room_views():
    """A 160×120 camera and 8 views from the middle of `_room_map`'s room, 45° apart in yaw."""
    from coquad.dataset import Camera

    cam = Camera(np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]]), 160, 120)
    views = []
    for k in range(8):
        yaw = np.radians(45 * k)
        T = np.eye(4)
        f = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        r = np.cross(f, [0, 0, 1.0])
        T[:3, :3] = np.stack([r, np.cross(f, r), f], axis=1)
        T[:3, 3] = [0.3 * np.cos(k), 0.3 * np.sin(k), 1.2]
        views.append(T)
    return cam, views


def test_refinement_reduces_a_perturbed_transform_error():
    """L_CAA on one room mapped twice (B's copy in its own frame): from the truth moved by 1.5° and
    8 cm, the refined S_B_to_A is markedly closer, and the loss over all views went down."""
    from coquad.geometry import random_rotation
    from methods.corefgs import refine

    rng = np.random.default_rng(0)
    mA = _room_map(rng)
    gt = Sim3(1.0, random_rotation(rng), rng.normal(size=3))
    mB = mA.transformed(gt.inverse(), "local_B")
    cam, views = _room_views()
    dR = axis_angle_rotation(rng.normal(size=3), 1.5)
    S0 = Sim3(1.0, dR @ gt.R, gt.t + np.array([0.06, -0.04, 0.03]))
    # pair_refresh_px 0.5, below the default 3 px: at 80 px wide this 1.5° correction moves B's
    # camera by only a few pixels, and the assertion on re-enumeration below needs some
    conf = {**refine.confs["fast"], "iters": 150, "render_width": 80, "max_correction_deg": 3.0, "pair_refresh_px": 0.5}
    r = refine.main(mA, mB, S0, views, cam, conf, estimate_scale=False)
    before, after = _errors(S0, gt)[0], _errors(r.S_B_to_A, gt)[0]
    t_before, t_after = np.linalg.norm(S0.t - gt.t), np.linalg.norm(r.S_B_to_A.t - gt.t)
    print(f"rotation {before:.3f}° → {after:.3f}°, translation {t_before:.3f} → {t_after:.3f} m", r.stats)
    assert r.stats["accepted"] and r.stats["loss_all_views_after"] < r.stats["loss_all_views_before"]
    assert after < 0.3 * before
    assert t_after < 0.5 * t_before
    # pairs were reused between iterations, and enumerated afresh as the 1.5° correction moved B's
    # camera by more than pair_refresh_px
    assert len(views) < r.stats["pair_enumerations"] < r.stats["iters"]
    # a correction beyond max_correction_deg is not a local fix: the coarse transform is kept
    r2 = refine.main(mA, mB, S0, views, cam, {**conf, "max_correction_deg": 1.0}, estimate_scale=False)
    assert not r2.stats["accepted"] and np.allclose(r2.S_B_to_A.matrix(), S0.matrix())


def test_local_map_renders_the_depth_it_was_built_from(tiny_root):
    """A map in the agent's local frame: rendered from a keyframe's local pose it gives that frame's
    depth back (frames, intrinsics and seeding agree), and its lifted leaves are pure objects."""
    import cv2

    from coquad.dataset import Dataset
    from methods.corefgs import mapping
    from methods.corefgs.rasterizer import Camera, render_map

    sc = Dataset(tiny_root).scene("sim/S1")
    lm = mapping.main(sc, "B", {**mapping.confs["fast"], "iters": 10})
    assert lm.gmap.frame == "local_B" and len(lm.gmap) > 1000
    _assert_leaves_are_objects(lm, sc, Dataset(tiny_root).annotations("sim/S1"))
    k = lm.keyframes[2]
    cam = sc.camera("B")
    c = Camera.from_opencv(cam.K, cam.width, cam.height, np.linalg.inv(sc.poses("B").pose(k).matrix())).scaled(0.25)
    # the median depth (where transmittance crosses 0.5) is the surface; the expected depth blends
    # the splats across depth edges, by centimetres at this map's 8-pixel footprint
    out = render_map(lm.gmap, c, with_median_depth=True)
    d = cv2.resize(sc.depth_m("B", k), (c.width, c.height), interpolation=cv2.INTER_NEAREST)
    ok = (out.alpha.numpy() > 0.5) & np.isfinite(d) & (d > 0)
    err = np.abs(out.median_depth.numpy()[ok] - d[ok])
    assert ok.mean() > 0.5 and np.median(err) < 0.01, (ok.mean(), np.median(err))


def _assert_leaves_are_objects(lm, sc, ann):
    """Checked against the evaluator's instance images (never seen by the method): in every lifted
    frame, the Gaussians of a leaf that land on an object land on one object (purity ≥ 0.9 for
    leaves with ≥ 20 such Gaussians), and most leaves are distinct objects."""
    from methods.corefgs import lifting

    assert lm.stats["leaves"] >= 5
    conf = lifting.confs["default"]
    K = np.asarray(sc.camera("B").K, float)
    purities, owner = [], {}
    for i in range(0, len(sc.timestamps("B")), 5):
        p = lifting.project_visible(
            lm.gmap.means,
            sc.poses("B").pose(i).matrix(),
            K,
            sc.depth_m("B", i),
            sc.masks2d("B", i),
            conf["depth_tol_m"],
            conf["depth_tol_rel"],
            i,
        )
        inst = ann.instance_map("B", i)
        T_C_L = np.linalg.inv(sc.poses("B").pose(i).matrix())
        X = lm.gmap.means[p.index] @ T_C_L[:3, :3].T + T_C_L[:3, 3]
        u = np.rint(K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2]).astype(int)
        v = np.rint(K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]).astype(int)
        gt = inst[v, u]
        leaf = lm.gmap.leaf_ids[p.index]
        for L in np.unique(leaf[leaf >= 0]):
            ids = gt[(leaf == L) & (gt > 0)]
            if len(ids) >= 20:
                vals, counts = np.unique(ids, return_counts=True)
                purities.append(counts.max() / len(ids))
                owner.setdefault(int(L), set()).add(int(vals[counts.argmax()]))
    assert purities and np.median(purities) > 0.97 and np.mean(np.asarray(purities) >= 0.9) > 0.9, purities
    objects = {min(s) for s in owner.values()}
    assert len(objects) >= 0.8 * len(owner), owner


def test_run_corefgs_writes_a_submission_the_evaluator_scores(tiny_root, tmp_path):
    """Registration and referring through the CLI; the referring baselines then reuse its maps.
    CoRef-GS's fused answers must beat a random in-view candidate on the same maps."""
    out = tmp_path / "sub"
    p = run_cli(
        "run", "corefgs", tiny_root, "--scenes", "sim/S1", "--stage", "coarse", "--fast", "--quiet", "--out", out
    )
    assert p.returncode == 0, p.stderr
    assert (out / "maps" / "sim" / "S1" / "A.npz").is_file()
    assert run_cli("validate-submission", out, "--data", tiny_root, "--scenes", "sim/S1").returncode == 0
    ev = run_cli(
        "evaluate", "--data", tiny_root, "--submission", out, "--out", tmp_path / "res", "--scenes", "sim/S1", "--quiet"
    )
    assert ev.returncode == 0, ev.stderr
    res = json.loads((tmp_path / "res" / "results.json").read_text())
    reg = res["scenes"]["sim/S1"]["registration"]
    stats = json.loads((out / "corefgs_stats.json").read_text())["sim/S1"]
    gt = __import__("coquad.dataset", fromlist=["Dataset"]).Dataset(tiny_root).annotations("sim/S1").truth.T_to_A("B")
    rot, _ = _errors(Sim3.from_json(stats["S_B_to_A"]), gt)
    assert math.isclose(reg["rot_deg"], rot, rel_tol=1e-6, abs_tol=1e-9) and rot < 3.0
    # every query answered in the three settings
    assert res["missing"]["predictions"] == {}
    assert set(res["scenes"]["sim/S1"]["referring"]) == {"A", "B", "fused"}
    fused = res["scenes"]["sim/S1"]["referring"]["fused"]["amodal"]["mIoU"]
    for name in ("random-candidate", "semantic-only"):
        bs = tmp_path / name
        p = run_cli("run", "baseline", name, tiny_root, "--init", out, "--conf", "fast", "--quiet", "--out", bs)
        assert p.returncode == 0, p.stderr
        ev = run_cli("evaluate", "--data", tiny_root, "--submission", bs, "--out", tmp_path / f"res_{name}", "--quiet")
        assert ev.returncode == 0, ev.stderr
        r = json.loads((tmp_path / f"res_{name}" / "results.json").read_text())
        assert r["missing"]["predictions"] == {}
        if name == "random-candidate":
            rand = r["scenes"]["sim/S1"]["referring"]["fused"]["amodal"]["mIoU"]
    print(f"fused mIoU: CoRef-GS {fused:.3f}, random candidate {rand:.3f}")
    assert fused > rand + 0.05
    # without --init the referring baselines say what they need, in one line
    p = run_cli("run", "baseline", "semantic-only", tiny_root, "--quiet", "--out", tmp_path / "x")
    assert p.returncode == 2 and "--init" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_run_corefgs_bad_input_is_one_line_and_writes_nothing(tiny_root, tmp_path):
    out = tmp_path / "sub"
    p = run_cli("run", "corefgs", tiny_root, "--scenes", "sim/S9", "--out", out)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "sim/S9" in p.stderr
    assert not out.exists()
    p = run_cli("run", "corefgs", tiny_root, "--stage", "everything", "--out", out)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
