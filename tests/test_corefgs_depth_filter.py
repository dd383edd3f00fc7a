"""CoRef-GS map seeding under stereo depth noise: the multi-view depth agreement (depth_filter.py),
the noise-band redundancy rule and the per-leaf outlier removal, on synthetic planes with a known
noise law."""

import numpy as np

from coquad.geometry import pixel_grid, unproject
from methods.corefgs import depth_filter
from methods.corefgs.lifting import prune_leaf_outliers
from methods.corefgs.mapping import drop_redundant

W, H, F = 160, 120, 200.0
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
C = 0.004  # σ(z) = C·z²: 36 mm at 3 m, the D435i's order


def _wall_views(n=7, z=3.0, step_m=0.02):
    """Cameras stepping sideways in front of a wall at depth z (camera frame = local frame, shifted)."""
    T = []
    for i in range(n):
        Ti = np.eye(4)
        Ti[0, 3] = step_m * i
        T.append(Ti)
    return T, np.full((H, W), z)


def _noisy(depth, rng):
    return depth + rng.normal(size=depth.shape) * C * depth**2


def test_the_noise_law_is_recovered_from_the_views_alone():
    rng = np.random.default_rng(0)
    T, wall = _wall_views()
    # a wall with a step, half at 2.25 m and half at 3.75 m, so the fit sees two depth bins
    wall = wall.copy()
    wall[:, : W // 2] = 2.25  # bin centres (the fit bins by 0.5 m)
    wall[:, W // 2 :] = 3.75
    depths = [_noisy(wall, rng) for _ in T]
    _, noise, stats = depth_filter.filter_keyframes(depths, T, K, 4, 8.0, depth_filter.confs["default"])
    assert stats["applied"]
    for z in (2.25, 3.75):
        assert abs(noise.sigma(z) - C * z**2) < 0.2 * C * z**2


def test_averaging_over_neighbours_shrinks_the_noise_and_exact_depth_is_left_alone():
    rng = np.random.default_rng(1)
    T, wall = _wall_views()
    depths = [_noisy(wall, rng) for _ in T]
    out, _, stats = depth_filter.filter_keyframes(depths, T, K, 4, 8.0, depth_filter.confs["default"])
    v, u = pixel_grid(H, W, 4, 2)
    mid = 3  # i ± 1, i ± 2 all exist: five measurements of each point, σ/√5 at best
    before = np.sqrt(np.mean((depths[mid][v, u] - 3.0) ** 2))
    kept = out[mid][v, u] > 0
    after = np.sqrt(np.mean((out[mid][v, u][kept] - 3.0) ** 2))
    assert before / after > 1.8
    assert stats["kept_fraction"] > 0.97
    exact, noise, st = depth_filter.filter_keyframes([wall] * 7, T, K, 4, 8.0, depth_filter.confs["default"])
    assert not st["applied"] and noise.sigma(1.0) < 1e-3
    assert all(np.array_equal(a, wall) for a in exact)


def test_a_pixel_in_the_free_space_of_its_neighbours_is_dropped():
    rng = np.random.default_rng(2)
    T, wall = _wall_views()
    depths = [_noisy(wall, rng) for _ in T]
    v, u = pixel_grid(H, W, 4, 2)
    specks = (v.ravel()[::7], u.ravel()[::7])  # mixed pixels floating 0.8 m in front of the wall, in one frame only
    depths[3][specks] = 2.2
    out, _, _ = depth_filter.filter_keyframes(depths, T, K, 4, 8.0, depth_filter.confs["default"])
    inside = (specks[1] > 20) & (specks[1] < W - 20)  # the neighbours see the spot
    assert np.all(out[3][specks][inside] == 0)
    # the wall's own pixels around them stay
    wall_px = np.ones(v.size, bool)
    wall_px[::7] = False
    assert (out[3][v.ravel()[wall_px], u.ravel()[wall_px]] > 0).mean() > 0.97


def test_far_observations_give_way_to_near_ones_within_their_noise():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-1, 1, size=(4000, 2))
    near = np.c_[xy, rng.normal(size=4000) * 0.002]  # a plane seen from 0.7 m: σ = 2 mm
    far = np.c_[xy[:2000], rng.normal(size=2000) * 0.05]  # the same plane from 3.5 m: σ = 50 mm
    P = np.r_[near, far]
    sigma = np.r_[np.full(4000, 0.002), np.full(2000, 0.05)]
    keep = drop_redundant(P, sigma, 2.0, 0.02)
    assert keep[:4000].all()  # the best observations are never dropped
    assert keep[4000:].mean() < 0.05
    lone = np.r_[P[4000:], [[5.0, 5.0, 0.0]]]  # a far observation of a place nothing else saw stays
    keep2 = drop_redundant(np.r_[near, lone], np.r_[np.full(4000, 0.002), np.full(len(lone), 0.05)], 2.0, 0.02)
    assert keep2[-1]
    # exact depth (σ far below the voxel) keeps everything
    assert drop_redundant(P, np.full(len(P), 2e-4), 2.0, 0.02).all()


def test_a_leaf_loses_its_stray_splats_and_keeps_its_body():
    rng = np.random.default_rng(4)
    body = rng.normal(size=(500, 3)) * 0.05
    strays = rng.uniform(-1, 1, size=(6, 3)) + [0.8, 0, 0]
    other = rng.normal(size=(300, 3)) * 0.05 + [3, 0, 0]
    means = np.r_[body, strays, other]
    leaf = np.r_[np.zeros(506, int), np.ones(300, int)]
    out = prune_leaf_outliers(means, leaf, 8, 2.0)
    assert np.all(out[500:506] == -1)
    assert (out[:500] == 0).mean() > 0.9  # SOR trims a Gaussian blob's far tail too
    assert (out[506:] == 1).mean() > 0.9


def test_backprojected_wall_points_match_unproject():
    # the filter's points are the kernel's back-projection (one implementation of it)
    d = np.full((H, W), 2.5)
    v, u, z, p = depth_filter._grid_points(d, K, 4, 8.0)
    assert np.allclose(p, unproject(u, v, z, K))
