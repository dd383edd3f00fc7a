"""The rgb track's first stage and CoRef-GS on it: SfM with pycolmap on rendered scenes, the
submissions it writes, scale estimation between maps of different scales."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import assert_refused, run_cli

from coquad.clikit import is_available
from coquad.geometry import SE3, Sim3, axis_angle_rotation, random_rotation, umeyama_alignment

# find_spec, not importorskip: importing pycolmap here would start its logging before
# methods.sfm.local silences it (GLOG_minloglevel must be set before the import)
if not is_available("pycolmap"):
    pytest.skip("needs pycolmap (the method extra)", allow_module_level=True)


# --------------------------------------------------------------------------- pure functions


def test_pair_list_sequential_loop_and_extra_pairs():
    from methods.sfm.local import cross_pairs, pair_list

    seq = [f"f{i:02d}" for i in range(30)]
    conf = {"sequential_overlap": 3, "loop_keyframes": 5, "extra_keyframes": 4}
    pairs = pair_list(seq, ["q0", "q1"], conf)
    assert len(pairs) == len(set(pairs)) and all(a < b for a, b in pairs)
    s = set(pairs)
    assert ("f00", "f03") in s and ("f00", "f04") not in s  # overlap 3
    assert ("f00", "f29") in s  # loop keyframes span the sequence
    assert sum(1 for a, b in pairs if "q0" in (a, b)) == 4 + 1  # 4 keyframes and the other extra
    cp = cross_pairs(seq[:10], [f"g{i}" for i in range(8)], 4)
    assert len(cp) == 16 and all(a[0] == "f" and b[0] == "g" for a, b in cp)


def test_colmap_camera_shifts_the_principal_point_and_picks_the_distortion_model():
    from methods.sfm.local import colmap_camera

    K = np.array([[400.0, 0, 319.5], [0, 410.0, 239.5], [0, 0, 1]])
    assert colmap_camera(K, 640, 480) == ("PINHOLE", [400.0, 410.0, 320.0, 240.0])
    m, p = colmap_camera(K, 640, 480, (0.1, -0.02, 0.001, 0.0, 0.0))
    assert m == "OPENCV" and p[4:] == [0.1, -0.02, 0.001, 0.0]
    assert colmap_camera(K, 640, 480, (0.1, 0, 0, 0, 0.01))[0] == "FULL_OPENCV"


# --------------------------------------------------------------------------- scale estimation


def _pairs_from_truth(rng, S_B_to_A, n=12):
    """Cross-agent pairs as two-view geometry gives them (relative rotation, unit direction) from
    cameras placed in A's frame; B's cameras are the same cameras expressed in B's frame."""
    from methods.corefgs.coarse import PairGeometry

    T_A, T_B, pairs = {}, {}, []
    S_A_to_B = S_B_to_A.inverse()
    for k in range(n):
        Ta = np.eye(4)
        Ta[:3, :3], Ta[:3, 3] = random_rotation(rng), rng.uniform(-3, 3, 3)
        Tb_A = np.eye(4)  # camera b near camera a, in A's frame
        Tb_A[:3, :3] = axis_angle_rotation(rng.normal(size=3), 20) @ Ta[:3, :3]
        Tb_A[:3, 3] = Ta[:3, 3] + rng.normal(0, 0.5, 3)
        Tb = S_A_to_B.apply_to_pose(SE3.from_matrix(Tb_A)).matrix()
        T_A[k], T_B[k] = Ta, Tb
        R_ab = Ta[:3, :3].T @ Tb_A[:3, :3]
        c = Ta[:3, :3].T @ (Tb_A[:3, 3] - Ta[:3, 3])
        pairs.append(PairGeometry(k, k, R_ab, c / np.linalg.norm(c), 200, 150 - k))
    return pairs, T_A, T_B


def test_coarse_estimates_a_known_scale_between_two_frames():
    from methods.corefgs.coarse import estimate_sim3

    rng = np.random.default_rng(7)
    gt = Sim3(0.37, random_rotation(rng), rng.normal(0, 2, 3))  # B's frame is an SfM frame of another scale
    pairs, T_A, T_B = _pairs_from_truth(rng, gt)
    S, _ = estimate_sim3(pairs, T_A, T_B, estimate_scale=True)
    assert S.scale == pytest.approx(0.37, rel=1e-6)
    assert np.allclose(S.R, gt.R, atol=1e-6) and np.allclose(S.t, gt.t, atol=1e-5)
    S1, _ = estimate_sim3(pairs, T_A, T_B, estimate_scale=False)  # held at 1: it cannot fit
    assert S1.scale == 1.0


def test_refinement_recovers_a_known_scale_between_two_maps():
    """L_CAA with log-scale (the rgb track): B's map is A's room in a frame 2.5× smaller; from the
    truth with its scale 4 % off, the refined scale error drops below 1 %."""
    from test_corefgs_pipeline import _room_map, _room_views

    from methods.corefgs import refine

    rng = np.random.default_rng(0)
    mA = _room_map(rng)
    gt = Sim3(2.5, random_rotation(rng), rng.normal(size=3))
    mB = mA.transformed(gt.inverse(), "local_B")
    cam, views = _room_views()
    S0 = Sim3(gt.scale * 1.04, gt.R, gt.t)
    conf = {**refine.confs["fast"], "iters": 150, "render_width": 80, "max_correction_deg": 3.0}
    r = refine.main(mA, mB, S0, views, cam, conf, estimate_scale=True)
    before, after = abs(math.log(S0.scale / gt.scale)), abs(math.log(r.S_B_to_A.scale / gt.scale))
    print(f"scale error {before:.4f} → {after:.4f}", r.stats)
    assert r.stats["accepted"] and after < 0.01 and after < 0.3 * before


class _PointScene:
    """What `point_align` reads of an rgb-track scene: each agent's SfM points, camera and poses."""

    def __init__(self, points, poses, camera):
        from coquad.io import Trajectory

        self._pts = points
        self._traj = {a: Trajectory.from_poses(np.arange(len(p), dtype=float), p) for a, p in poses.items()}
        self._cam = camera

    def seed_points(self, agent):
        return self._pts[agent], np.zeros_like(self._pts[agent])

    def camera(self, agent):
        return self._cam

    def poses(self, agent):
        return self._traj[agent]


def _two_sfm_frames(rng, gt: Sim3, n_pairs=4):
    """A room's wall points seen by cameras of A and of B (B's SfM frame: the world mapped by
    gt⁻¹, each model triangulating its own 70 % of the points with 1 mm noise), and cross pairs
    whose inlier matches are the points both cameras see, 25 % of them wrong."""
    from coquad.dataset.records import Camera
    from methods.corefgs.coarse import PairGeometry

    cam = Camera(np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]]), 320, 240)
    u, v = rng.uniform(-2, 2, (2, 4000))
    walls = [np.c_[np.full(1000, 2.0), u[:1000], v[:1000]], np.c_[u[1000:2000], np.full(1000, 2.0), v[1000:2000]]]
    walls += [np.c_[np.full(1000, -2.0), u[2000:3000], v[2000:3000]], np.c_[u[3000:], np.full(1000, -2.0), v[3000:]]]
    P = np.concatenate(walls)
    keep_A = rng.random(len(P)) < 0.7
    pts_A = P[keep_A] + rng.normal(0, 1e-3, (keep_A.sum(), 3))
    keep_B = rng.random(len(P)) < 0.7
    pts_B = gt.inverse().apply(P[keep_B] + rng.normal(0, 1e-3, (keep_B.sum(), 3)))
    poses_A, poses_B, pairs = [], [], []
    for k in range(n_pairs):
        R = axis_angle_rotation([0, 0, 1], 90.0 * k) @ np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]]).T
        Ta, Tb_world = SE3(R, rng.normal(0, 0.2, 3)), SE3(axis_angle_rotation([0, 0, 1], 15) @ R, rng.normal(0, 0.2, 3))
        Tb = gt.inverse().apply_to_pose(Tb_world)
        poses_A.append(Ta)
        poses_B.append(Tb)
        uv = []
        for T in (Ta, Tb_world):
            X = (P - T.t) @ T.R
            uv.append((np.where(X[:, 2:] > 0.1, X @ cam.K.T, np.nan))[:, :2] / X[:, 2:])
        ok = np.isfinite(uv[0]).all(1) & np.isfinite(uv[1]).all(1)
        ok &= (uv[0] >= 0).all(1) & (uv[0] < [320, 240]).all(1) & (uv[1] >= 0).all(1) & (uv[1] < [320, 240]).all(1)
        a, b = uv[0][ok] + rng.normal(0, 0.3, (ok.sum(), 2)), uv[1][ok] + rng.normal(0, 0.3, (ok.sum(), 2))
        wrong = np.flatnonzero(rng.random(len(b)) < 0.25)
        b[wrong] = b[rng.permutation(wrong)]  # matched to another point's keypoint
        pairs.append(PairGeometry(k, k, np.eye(3), np.array([1.0, 0, 0]), len(a), len(a), a, b))
    return _PointScene({"A": pts_A, "B": pts_B}, {"A": poses_A, "B": poses_B}, cam), pairs


def test_point_align_recovers_a_known_scale_from_lifted_matches():
    """B's SfM frame is 0.4× A's; the coarse transform is 6 % off in scale and 1° in rotation: the
    lifted matches give the scale within 0.2 % and the rotation within 0.05°. A coarse rotation
    that disagrees beyond the bound is kept (the points are judged wrong, not it)."""
    from coquad.geometry import rotation_angle_deg
    from methods.corefgs import point_align

    rng = np.random.default_rng(3)
    gt = Sim3(0.4, random_rotation(rng), rng.normal(0, 1, 3))
    scene, pairs = _two_sfm_frames(rng, gt)
    S0 = Sim3(gt.scale * 1.06, axis_angle_rotation([1, 0, 0], 1.0) @ gt.R, gt.t)
    r = point_align.main(scene, pairs, S0)
    print(r.stats)
    assert r.accepted and r.stats["correspondences"] > 100
    assert abs(math.log(r.S_B_to_A.scale / gt.scale)) < 2e-3
    assert rotation_angle_deg(r.S_B_to_A.R, gt.R) < 0.05
    # a coarse scale twice the truth is corrected (the scale is this step's job) ...
    r2 = point_align.main(scene, pairs, Sim3(gt.scale * 2.0, gt.R, gt.t))
    assert r2.accepted and abs(math.log(r2.S_B_to_A.scale / gt.scale)) < 2e-3
    # ... a coarse rotation 10° away is not: the lifted points are then judged wrong
    far = Sim3(gt.scale, axis_angle_rotation([0, 1, 0], 10.0) @ gt.R, gt.t)
    r3 = point_align.main(scene, pairs, far)
    assert not r3.accepted and r3.S_B_to_A is far and "disagrees" in r3.stats["reason"]
    # no inlier keypoints kept (pairs from an older run): nothing to lift, the coarse transform stays
    bare = [type(p)(p.frame_a, p.frame_b, p.R_ab, p.tau_ab, p.num_matches, p.num_inliers) for p in pairs]
    assert point_align.main(scene, bare, S0).S_B_to_A is S0


# --------------------------------------------------------------------------- SfM on rendered scenes

needs_sim = pytest.mark.skipif(not is_available("mujoco"), reason="needs mujoco (the sim extra)")


@pytest.fixture(scope="module")
def dense_root(tmp_path_factory):
    """sim/S1 at 640×480 with the benchmark's 200 frames per robot (the frame rate SfM needs on a
    walking robot: at 100 frames it splits the walk), of which the tests use the first 50."""
    from coquad.dataset import write_manifest
    from sim_scenes.generate import GenerateConfig, generate_scene
    from sim_scenes.splits import SceneDef

    root = tmp_path_factory.mktemp("dense") / "data"
    cfg = GenerateConfig(frames=200, query_views=2, motion="kinematic", shadows=False)
    generate_scene(root, SceneDef("sim", "S1", "living", 1000), cfg, progress=False)
    write_manifest(root)
    return root


@needs_sim
def test_sfm_recovers_camera_centres_up_to_a_similarity(dense_root, tmp_path):
    from coquad.dataset import Dataset
    from methods.sfm.local import confs, reconstruct
    from methods.sfm.run import image_group

    ds = Dataset(dense_root)
    sc, ann = ds.scene("sim/S1"), ds.annotations("sim/S1")
    g = image_group(sc, "A")
    g.images = g.images[:50]
    m = reconstruct([g], tmp_path / "work", confs["default"])
    W = ann.world_poses("A").positions
    reg = [i for i in range(50) if f"frames/{i:06d}.png" in m.T_M_C]
    assert len(reg) >= 45 and m.stats["registered_frames"] == len(reg)
    P = np.array([m.T_M_C[f"frames/{i:06d}.png"][:3, 3] for i in reg])
    S = umeyama_alignment(P, W[reg])
    e = np.linalg.norm(S.apply(P) - W[reg], axis=1)
    print(f"{len(reg)}/50 registered, centres {1000 * np.sqrt(np.mean(e**2)):.2f} mm RMS, scale {S.scale:.4f}")
    assert np.sqrt(np.mean(e**2)) < 0.006 and e.max() < 0.02
    # the orientations agree too, up to one rotation (the centres of a short, nearly straight walk
    # fix the similarity's rotation about the walking direction only loosely: fitted apart)
    from coquad.geometry import project_to_so3, rotation_angle_deg

    Wq = ann.world_poses("A")
    R_est = [m.T_M_C[f"frames/{i:06d}.png"][:3, :3] for i in reg]
    R_true = [Wq.pose(i).R for i in reg]
    R_fit = project_to_so3(sum(Rt @ Re.T for Rt, Re in zip(R_true, R_est)))
    rot = [rotation_angle_deg(R_fit @ Re, Rt) for Re, Rt in zip(R_est, R_true)]
    print(f"orientations: median {np.median(rot):.3f}°, max {np.max(rot):.3f}°")
    assert np.median(rot) < 0.25 and np.max(rot) < 1.0  # measured: 0.13° and 0.39° (a slow drift)
    assert m.points_xyz.shape[0] > 1000 and m.stats["mean_reprojection_error_px"] < 1.0


@needs_sim
def test_run_sfm_and_corefgs_rgb_track_write_valid_submissions(tiny_root, tmp_path):
    """`coquad run sfm` then `coquad run corefgs --track rgb --sfm`: both valid rgb-track
    submissions the evaluator scores; the registered fractions it reports are SfM's."""
    sub = tmp_path / "sfm"
    p = run_cli("run", "sfm", tiny_root, "--out", sub, "--quiet", timeout=600)
    assert p.returncode == 0, p.stderr
    stats = json.loads((sub / "sfm_stats.json").read_text())["sim/S1"]
    for a in "AB":
        assert (sub / "trajectories" / "sim" / "S1" / f"{a}.txt").is_file()
        assert (sub / "sfm" / "sim" / "S1" / a / "points.npz").is_file()
    v = run_cli("validate-submission", sub, "--data", tiny_root)
    assert v.returncode == 0 and "track rgb" in v.stdout, v.stdout + v.stderr
    assert (
        run_cli("evaluate", "--data", tiny_root, "--submission", sub, "--out", tmp_path / "r0", "--quiet").returncode
        == 0
    )
    reg = json.loads((tmp_path / "r0" / "results.json").read_text())["scenes"]["sim/S1"]["registration"]
    assert reg["per_agent"]["B"]["registered_fraction"] == pytest.approx(stats["B"]["registered_fraction"])
    assert reg["missing"] is True  # no cross-agent estimate: scored as the identity
    # read back as CoRef-GS reads it
    from coquad.dataset import Dataset
    from methods.sfm.run import read_agent

    asf = read_agent(sub, Dataset(tiny_root).scene("sim/S1"), "A")
    assert len(asf.frames) == stats["A"]["registered_frames"] and asf.points_xyz.shape[1] == 3
    # CoRef-GS on the rgb track from that SfM
    cg = tmp_path / "cg"
    p = run_cli(
        "run", "corefgs", tiny_root, "--track", "rgb", "--sfm", sub, "--stage", "coarse", "--fast", "--quiet",
        "--out", cg, timeout=900,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    body = json.loads((cg / "submission.json").read_text())
    assert body["method"]["track"] == "rgb" and set(body["scenes"]["sim/S1"]["registration"]["trajectories"]) == {
        "A",
        "B",
    }
    assert run_cli("validate-submission", cg, "--data", tiny_root).returncode == 0
    ev = run_cli("evaluate", "--data", tiny_root, "--submission", cg, "--out", tmp_path / "r1", "--quiet")
    assert ev.returncode == 0, ev.stderr
    r1 = json.loads((tmp_path / "r1" / "results.json").read_text())
    assert r1["scenes"]["sim/S1"]["registration"]["registered_fraction"] == pytest.approx(
        (stats["A"]["registered_fraction"] + stats["B"]["registered_fraction"]) / 2
    )
    # without --sfm it runs the same SfM itself: the same trajectories (pycolmap is seeded, and
    # at most as many frames differ as its multithreaded mapper lets)
    cg2 = tmp_path / "cg2"
    p = run_cli(
        "run", "corefgs", tiny_root, "--track", "rgb", "--stage", "coarse", "--no-referring", "--no-maps",
        "--quiet", "--out", cg2, timeout=900,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    st2 = json.loads((cg2 / "corefgs_stats.json").read_text())["sim/S1"]
    for a in "AB":
        assert abs(st2["sfm"][a]["registered_frames"] - stats[a]["registered_frames"]) <= 3


@needs_sim
def test_run_sfm_bad_input_is_one_line_and_writes_nothing(tiny_root, tmp_path):
    assert_refused(["run", "sfm", tiny_root, "--out", tmp_path / "o", "--agents", "Z"], tmp_path, names=["Z"])
    assert_refused(
        ["run", "sfm", tiny_root, "--out", tmp_path / "o", "--joint", "--agents", "A"], tmp_path, names=["--joint"]
    )
    assert_refused(
        ["run", "corefgs", tiny_root, "--out", tmp_path / "o", "--sfm", tmp_path / "none"],
        tmp_path,
        names=["--track rgb"],
    )
    assert_refused(
        ["run", "corefgs", tiny_root, "--out", tmp_path / "o", "--track", "rgb", "--sfm", tmp_path / "none"],
        tmp_path,
        names=["coquad run sfm"],
    )
    assert_refused(
        ["run", "corefgs", tiny_root, "--out", tmp_path / "o", "--no-point-align"], tmp_path, names=["--track rgb"]
    )


@needs_sim
def test_joint_sfm_reads_the_transform_off_one_model(tiny_root, tmp_path):
    """`--joint`: both robots in one reconstruction; T_B_to_A is there exactly when the model
    holds frames of both (B's trajectory then in its first camera's frame, T that camera's pose)."""
    from coquad.io import read_tum

    sub = tmp_path / "joint"
    p = run_cli("run", "sfm", tiny_root, "--joint", "--out", sub, "--quiet", timeout=900)
    assert p.returncode == 0, p.stderr
    stats = json.loads((sub / "sfm_stats.json").read_text())["sim/S1"]
    body = json.loads((sub / "submission.json").read_text())["scenes"]["sim/S1"]["registration"]
    holds = stats["A"]["agents_in_model"]
    assert ("T_B_to_A" in body) == ({"A", "B"} <= set(holds))
    assert run_cli("validate-submission", sub, "--data", tiny_root).returncode == 0
    if "B" in body["trajectories"]:
        tb = read_tum(sub / body["trajectories"]["B"])
        assert np.allclose(tb.positions[0], 0, atol=1e-9)  # B's first camera is its frame's origin
