"""The rgb track's scoring (docs/METRICS.md §1.1, §1.5.1): each agent's trajectory in its own
similarity frame, a partially registered agent, evo's `-a -s` on the same files."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from coquad.dataset import Dataset
from coquad.evaluate import evaluate
from coquad.geometry import Sim3, random_rotation
from coquad.io import Trajectory, write_tum
from coquad.metrics import fill_unregistered
from coquad.submission import MethodInfo, write_submission
from coquad.toyscene import ToyConfig, make_toy_dataset

KEY = "sim/T0"


@pytest.fixture(scope="module")
def toy40(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy40") / "data"
    make_toy_dataset(root, ("T0",), seed=5, config=ToyConfig(frames=40, query_views=2))
    return root


def _frames_M(rng):
    """An arbitrary similarity frame M per agent, as SfM gives (S_M_L: local → M)."""
    return {a: Sim3(float(rng.uniform(0.3, 3)), random_rotation(rng), rng.normal(0, 2, 3)) for a in "AB"}


def _submission(root, out, M, keep=None, noise_m=None, T_err=Sim3.identity(), seed=0):
    """Trajectories = the dataset's local poses moved into M[a] (kept frames only, optional
    position noise in M units), T_B_to_A = T_err ∘ (the true one in the M frames)."""
    ds = Dataset(root)
    sc, ann = ds.scene(KEY), ds.annotations(KEY)
    rng = np.random.default_rng(seed)
    trajs = {}
    for a in sc.agents:
        loc = sc.poses(a)
        idx = np.arange(len(loc)) if keep is None or a not in keep else np.asarray(keep[a])
        poses = [M[a].apply_to_pose(loc.pose(int(i))) for i in idx]
        tr = Trajectory.from_poses(loc.stamps[idx], poses)
        if noise_m:
            tr = Trajectory(tr.stamps, tr.positions + rng.normal(0, noise_m, tr.positions.shape), tr.quats_xyzw)
        write_tum(out / f"{a}.txt", tr)
        trajs[a] = f"{a}.txt"
    T_true = M["A"] @ ann.truth.T_to_A("B") @ M["B"].inverse()
    write_submission(
        out,
        MethodInfo("rgb-test", track="rgb"),
        {KEY: {"registration": {"T_B_to_A": T_err @ T_true, "trajectories": trajs}}},
    )
    return out, T_true


def test_known_sim3_errors_with_known_scale(toy40, tmp_path):
    M = _frames_M(np.random.default_rng(1))
    R = Rotation.from_rotvec(np.radians(2.0) * np.array([0.0, 0.6, 0.8])).as_matrix()
    err = Sim3(1.05, R, np.zeros(3))
    sub, T_true = _submission(toy40, tmp_path / "s", M, T_err=err)
    reg = evaluate(toy40, sub, tmp_path / "r")["scenes"][KEY]["registration"]
    assert reg["rot_deg"] == pytest.approx(2.0, abs=1e-6)
    assert reg["scale_err"] == pytest.approx(math.log(1.05), abs=1e-9)
    T_est = err @ T_true
    cos = T_est.t @ T_true.t / np.linalg.norm(T_est.t) / np.linalg.norm(T_true.t)
    assert reg["tdir_deg"] == pytest.approx(math.degrees(math.acos(np.clip(cos, -1, 1))), abs=1e-6)
    assert reg["registered_fraction"] == 1.0 and reg["frames_without_pose"] == 0
    # the truth's own scale is that of the M frames: s_g = s_A / s_B, which the evaluator recovers
    assert reg["ate_rmse"] > 1e-3  # the 2° / 5 % error shows in the joint trajectory


def _hold_fill_by_hand(stamps, reg, pos):
    out = pos.copy()
    ri = [i for i in range(len(stamps)) if reg[i]]
    for i in range(len(stamps)):
        if not reg[i]:
            d = [abs(stamps[j] - stamps[i]) for j in ri]
            out[i] = pos[ri[int(np.argmin(d))]]  # argmin takes the first: the earlier on a tie
    return out


def test_fill_unregistered_holds_the_nearest_registered_frame():
    rng = np.random.default_rng(0)
    stamps = np.cumsum(rng.uniform(0.1, 0.5, 30))
    pos = rng.normal(0, 1, (30, 3))
    for keep in ([0, 1, 2], [5, 17, 29], [29], list(range(0, 30, 7)), list(range(30))):
        reg = np.zeros(30, bool)
        reg[keep] = True
        np.testing.assert_array_equal(fill_unregistered(stamps, reg, pos), _hold_fill_by_hand(stamps, reg, pos))


def _evo_ape(ref_xyz, est_xyz):
    from evo.core import metrics
    from evo.core.trajectory import PoseTrajectory3D
    from evo.main_ape import ape

    q = np.tile([1.0, 0, 0, 0], (len(ref_xyz), 1))
    st = np.arange(len(ref_xyz), dtype=float)
    ref = PoseTrajectory3D(positions_xyz=ref_xyz, orientations_quat_wxyz=q, timestamps=st)
    est = PoseTrajectory3D(positions_xyz=est_xyz, orientations_quat_wxyz=q, timestamps=st)
    return ape(ref, copy.deepcopy(est), metrics.PoseRelation.translation_part, align=True, correct_scale=True).stats[
        "rmse"
    ]


def test_partial_registration_ate_against_evo_and_a_hand_computation(toy40, tmp_path):
    from evo.tools import file_interface

    M = _frames_M(np.random.default_rng(2))
    keep_B = [i for i in range(40) if i % 3 != 1 and not 20 <= i < 28]
    R = Rotation.from_rotvec([0, 0, np.radians(1.5)]).as_matrix()
    sub, T_true = _submission(toy40, tmp_path / "s", M, keep={"B": keep_B}, T_err=Sim3(1.0, R, np.zeros(3)))
    reg = evaluate(toy40, sub, tmp_path / "r")["scenes"][KEY]["registration"]
    ds = Dataset(toy40)
    ann, sc = ds.annotations(KEY), ds.scene(KEY)
    W = {a: ann.world_poses(a).positions for a in "AB"}
    # the files as evo reads them: A's, and B's mapped into A by the submitted T
    tA = file_interface.read_tum_trajectory_file(str(sub / "A.txt"))
    tB = file_interface.read_tum_trajectory_file(str(sub / "B.txt"))
    T_est = Sim3(1.0, R, np.zeros(3)) @ T_true
    est_reg = np.concatenate([tA.positions_xyz, T_est.apply(tB.positions_xyz)])
    ref_reg = np.concatenate([W["A"], W["B"][keep_B]])
    assert reg["ate_rmse_registered"] == pytest.approx(_evo_ape(ref_reg, est_reg), rel=1e-9)
    assert reg["frames_without_pose"] == 40 - len(keep_B)
    assert reg["per_agent"]["B"]["registered_fraction"] == pytest.approx(len(keep_B) / 40)
    assert reg["registered_fraction"] == pytest.approx((1 + len(keep_B) / 40) / 2)
    # all frames: B's missing ones hold the nearest registered pose, the fit uses registered ones only
    regB = np.zeros(40, bool)
    regB[keep_B] = True
    posB = np.zeros((40, 3))
    posB[keep_B] = tB.positions_xyz
    estB = T_est.apply(_hold_fill_by_hand(sc.timestamps("B"), regB, posB))
    est_all = np.concatenate([tA.positions_xyz, estB])
    ref_all = np.concatenate([W["A"], W["B"]])
    fit = np.concatenate([np.ones(40, bool), regB])
    # Umeyama by hand (population covariance, Umeyama 1991 eq. 40–42) on the registered pairs
    p, q = est_all[fit], ref_all[fit]
    mp, mq = p.mean(0), q.mean(0)
    U, D, Vt = np.linalg.svd((q - mq).T @ (p - mp) / len(p))
    S = np.diag([1, 1, np.sign(np.linalg.det(U) * np.linalg.det(Vt))])
    Rf = U @ S @ Vt
    s = np.trace(np.diag(D) @ S) / ((p - mp) ** 2).sum(1).mean()
    e = np.linalg.norm(s * est_all @ Rf.T + (mq - s * Rf @ mp) - ref_all, axis=1)
    assert reg["ate_rmse"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-9)
    assert reg["ate_rmse"] > reg["ate_rmse_registered"]


def test_registering_few_frames_never_looks_better(toy40, tmp_path):
    """10 % registered with exact poses must score worse than 95 % with 1 cm of noise."""
    M = _frames_M(np.random.default_rng(3))
    sparse = {a: list(range(0, 40, 10)) for a in "AB"}
    dense = {a: [i for i in range(40) if i not in (7, 30)] for a in "AB"}
    few, _ = _submission(toy40, tmp_path / "few", M, keep=sparse)
    many, _ = _submission(toy40, tmp_path / "many", M, keep=dense, noise_m=0.01 * M["A"].scale)
    r_few = evaluate(toy40, few, tmp_path / "r1")["scenes"][KEY]["registration"]
    r_many = evaluate(toy40, many, tmp_path / "r2")["scenes"][KEY]["registration"]
    assert r_few["ate_rmse_registered"] < 1e-9  # exact where registered …
    assert r_few["ate_rmse"] > 5 * r_many["ate_rmse"]  # … but the held frames count
    assert r_few["registered_fraction"] == pytest.approx(0.1)


def test_an_agent_that_did_not_register_is_a_failure_not_a_gap(toy40, tmp_path):
    M = _frames_M(np.random.default_rng(4))
    sub, _ = _submission(toy40, tmp_path / "s", M, keep={"B": [3, 4]})
    res = evaluate(toy40, sub, tmp_path / "r")
    reg = res["scenes"][KEY]["registration"]
    assert reg["rot_deg"] == 180.0 and reg["tdir_deg"] == 180.0  # the worst values, not left out
    assert reg["scale_err"] is None and "scale_err" in reg["undefined"]
    assert res["splits"]["sim"]["registration"]["rot_deg"]["mean"] == 180.0
    assert reg["per_agent"]["B"]["registered_fraction"] == pytest.approx(2 / 40)
