"""CoRef-GS coarse alignment: the closed form and the robust estimate on synthetic pair geometry."""

import numpy as np
import pytest

from coquad.geometry import Sim3, axis_angle_rotation, direction_angle_deg, random_rotation, rotation_angle_deg
from methods.corefgs.coarse import CoarseAlignmentError, PairGeometry, estimate_sim3


def _cameras(rng, n, centre):
    """Camera-to-local poses looking roughly horizontally, around `centre`."""
    out = {}
    for i in range(n):
        T = np.eye(4)
        T[:3, :3] = axis_angle_rotation([0, 0, 1], rng.uniform(0, 360)) @ axis_angle_rotation([1, 0, 0], -90)
        T[:3, 3] = centre + rng.uniform(-1.5, 1.5, 3) * [1, 1, 0.05]
        out[i] = T
    return out


def _scene(rng, S_B_to_A, n=8):
    # the world is A's local frame here; B's local frame is S_B_to_A⁻¹ of it
    TA = _cameras(rng, n, np.zeros(3))
    TB_world = _cameras(rng, n, np.array([1.0, 0.5, 0.0]))
    S_A_to_B = S_B_to_A.inverse()
    TB = {}
    for i, T in TB_world.items():
        Tl = np.eye(4)
        Tl[:3, :3] = S_A_to_B.R @ T[:3, :3]
        Tl[:3, 3] = S_A_to_B.apply(T[:3, 3])
        TB[i] = Tl
    pairs = []
    for i in range(n):
        a, b = i, (i * 3) % n
        T_ab = np.linalg.inv(TA[a]) @ TB_world[b]  # camera b → camera a (metric, world = A)
        t = T_ab[:3, 3]
        pairs.append(PairGeometry(a, b, T_ab[:3, :3], t / np.linalg.norm(t), 200, 100 + 10 * i))
    return pairs, TA, TB


def test_exact_pairs_give_the_transform_back():
    rng = np.random.default_rng(1)
    S = Sim3(1.7, random_rotation(rng), rng.normal(size=3) * 3)
    pairs, TA, TB = _scene(rng, S)
    est, _ = estimate_sim3(pairs, TA, TB)
    # 1e-5°: an angle from arccos((tr R − 1)/2) resolves nothing below √(2·eps) rad ≈ 1.2e-6°, so
    # a tighter bound tests the float rounding of the solver's last step (1.7e-6° with scipy 1.17)
    assert rotation_angle_deg(est.R, S.R) < 1e-5
    assert direction_angle_deg(est.t, S.t) < 1e-5
    assert abs(est.scale - S.scale) < 1e-6


def test_wrong_pairs_are_outvoted_and_noise_stays_small():
    rng = np.random.default_rng(2)
    S = Sim3(1.0, random_rotation(rng), rng.normal(size=3) * 3)
    pairs, TA, TB = _scene(rng, S, n=10)
    noisy = []
    for k, p in enumerate(pairs):
        R = axis_angle_rotation(rng.normal(size=3), 0.1) @ p.R_ab
        tau = p.tau_ab + rng.normal(size=3) * 0.002
        if k in (2, 5, 7):  # wrong matches: a wild relative pose with many inliers
            R, tau = random_rotation(rng), rng.normal(size=3)
        noisy.append(PairGeometry(p.frame_a, p.frame_b, R, tau / np.linalg.norm(tau), 200, p.num_inliers))
    est, _ = estimate_sim3(noisy, TA, TB)
    assert rotation_angle_deg(est.R, S.R) < 0.2
    assert direction_angle_deg(est.t, S.t) < 1.0
    # a plain chordal mean over every pair is far off: the consensus is what makes the difference
    from methods.corefgs.coarse import pair_constraints

    Rk, *_ = pair_constraints(noisy, TA, TB)
    from coquad.geometry import project_to_so3

    assert rotation_angle_deg(project_to_so3(Rk.sum(axis=0)), S.R) > 1.0


def test_too_few_pairs_is_a_clear_error():
    rng = np.random.default_rng(3)
    pairs, TA, TB = _scene(rng, Sim3.identity(), n=3)
    with pytest.raises(CoarseAlignmentError, match="need ≥ 2"):
        estimate_sim3(pairs[:1], TA, TB)


def test_a_repeated_texture_cannot_outweigh_more_pairs_that_agree():
    # sim/S2 under the D435i model: both robots start facing walls with the same wallpaper, and
    # four pairs of those frames agree on one wrong rotation with 250–630 inliers each, against
    # eight to eleven right pairs with 30–110. Counting agreeing pairs, not inliers, keeps the truth.
    rng = np.random.default_rng(4)
    S = Sim3(1.0, random_rotation(rng), rng.normal(size=3) * 3)
    pairs, TA, TB = _scene(rng, S, n=10)
    right = [
        PairGeometry(
            p.frame_a, p.frame_b, axis_angle_rotation(rng.normal(size=3), 0.3) @ p.R_ab, p.tau_ab, 200, 40 + 7 * k
        )
        for k, p in enumerate(pairs)
    ]
    wrong_S = Sim3(1.0, axis_angle_rotation([0, 0, 1], 140.0) @ S.R, S.t + [2.0, -1.0, 0.0])
    wrong = []  # each agrees with one wrong transform, rotation and direction alike
    for k, (a, b) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        R_ab = TA[a][:3, :3].T @ wrong_S.R @ TB[b][:3, :3]
        d = wrong_S.apply(TB[b][:3, 3]) - TA[a][:3, 3]
        wrong.append(PairGeometry(a, b, R_ab, TA[a][:3, :3].T @ d / np.linalg.norm(d), 900, 630 - 100 * k))
    est, _ = estimate_sim3(right + wrong, TA, TB)
    assert rotation_angle_deg(est.R, S.R) < 0.5
    by_inliers, _ = estimate_sim3(right + wrong, TA, TB, consensus="inliers")
    assert rotation_angle_deg(by_inliers.R, S.R) > 100.0  # what the inlier-weighted vote did
