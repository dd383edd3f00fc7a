"""Point-to-plane ICP between two agents' depth clouds (numpy + scipy cKDTree).

What it estimates: by default a **rigid** transform (SE(3), scale fixed at 1). In the rgbd-posed
track both clouds are back-projected from metric depth with the agents' metric local poses, and
each local frame is a rigid transform of the world (`coquad.dataset.random_local_frame` draws
scale 1; docs/FORMAT.md §1), so the true `T_B_to_A` has scale 1 and a free scale would only add a degree
of freedom that partial overlap constrains badly (a shrinking cloud fits planes better).
`with_scale=True` adds the scale to the linear system (for an initial transform from a method that
works in its own, arbitrarily scaled, frame, or for data whose frames do differ in scale).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coquad.geometry import Sim3, rotvec_to_matrix


@dataclass
class IcpResult:
    T_dst_src: Sim3
    fitness: float  # fraction of source points with a correspondence within the gate
    inlier_rmse: float  # metres, point-to-point over those correspondences
    iterations: int
    history: list[float] = field(default_factory=list)  # point-to-plane RMSE per iteration


def point_to_plane_icp(
    src: np.ndarray,
    dst: np.ndarray,
    dst_normals: np.ndarray,
    init: Sim3,
    max_corr_m: float,
    max_iterations: int = 30,
    with_scale: bool = False,
    tol: float = 1e-6,
    dst_tree=None,
    tukey_k_m: float | None = None,
) -> IcpResult:
    """Align `src` onto the surface of `dst` (normals `dst_normals`), starting from `init`.

    Each iteration: nearest neighbour of every transformed source point in `dst` (cKDTree),
    correspondences farther than `max_corr_m` dropped, then one Gauss–Newton step of the
    point-to-plane error Σ (n_i · (T p_i − q_i))², linearised with a small rotation ω, translation
    t (and log-scale σ if `with_scale`) around the current estimate (Low 2004, "Linear
    least-squares optimization for point-to-plane ICP", eqs. 6–10: row [p × n, n(, n·p)]).
    The increment is applied on the left: `T ← (e^σ, exp([ω]×), t) ∘ T`. With `tukey_k_m` each
    residual is weighted by Tukey's biweight w = (1 − (r/k)²)² for |r| < k, else 0 (IRLS, as
    Open3D's `TukeyLoss`): the two agents see only partly the same surfaces, and a point on a face
    the other agent never saw would otherwise pull towards the nearest unrelated surface.
    """
    from scipy.spatial import cKDTree

    tree = dst_tree if dst_tree is not None else cKDTree(dst)
    T = init
    hist: list[float] = []
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 (`it` is reported after the loop)
        p = T.apply(src)
        d, j = tree.query(p, distance_upper_bound=max_corr_m)
        ok = np.isfinite(d)
        if ok.sum() < 6:
            break
        p, q, n = p[ok], dst[j[ok]], dst_normals[j[ok]]
        r = np.einsum("ij,ij->i", p - q, n)
        cols = [np.cross(p, n), n]
        if with_scale:
            cols.append(np.einsum("ij,ij->i", n, p)[:, None])
        A = np.hstack(cols)
        hist.append(float(np.sqrt(np.mean(r * r))))
        if tukey_k_m is not None:
            w = np.where(np.abs(r) < tukey_k_m, (1.0 - (r / tukey_k_m) ** 2) ** 2, 0.0)
            if np.count_nonzero(w) < 6:
                break
            sw = np.sqrt(w)
            A, r = A * sw[:, None], r * sw
        x, *_ = np.linalg.lstsq(A, -r, rcond=None)
        dT = Sim3(float(np.exp(x[6])) if with_scale else 1.0, rotvec_to_matrix(x[:3]), x[3:6])
        T = dT @ T
        if np.linalg.norm(x[:3]) < tol and np.linalg.norm(x[3:6]) < tol:
            break
    p = T.apply(src)
    d, _ = tree.query(p, distance_upper_bound=max_corr_m)
    ok = np.isfinite(d)
    rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("nan")
    return IcpResult(T, float(ok.mean()) if len(src) else 0.0, rmse, it, hist)


def multiscale_icp(
    src_points: np.ndarray,
    dst_points: np.ndarray,
    init: Sim3,
    schedule: list[tuple[float, float, int]],
    with_scale: bool = False,
    tukey_factor: float | None = 1.0,
) -> IcpResult:
    """Coarse-to-fine ICP: for each (voxel_m, max_corr_m, iterations) both clouds are voxel
    downsampled, the target's normals estimated, and ICP run from the previous stage's result
    (Tukey's k = `tukey_factor` × voxel size; None = plain least squares)."""
    from baselines.clouds import estimate_normals, voxel_downsample

    T = init
    res = None
    for voxel, corr, iters in schedule:
        s = voxel_downsample(src_points, voxel)
        d = voxel_downsample(dst_points, voxel)
        if len(s) < 6 or len(d) < 6:
            continue
        n = estimate_normals(d, 2.5 * voxel)
        k = None if tukey_factor is None else tukey_factor * voxel
        res = point_to_plane_icp(s, d, n, T, corr, iters, with_scale, tukey_k_m=k)
        T = res.T_dst_src
    if res is None:
        return IcpResult(init, 0.0, float("nan"), 0)
    return res
