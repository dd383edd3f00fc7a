"""Global registration of two depth clouds: FPFH features + RANSAC (numpy + scipy cKDTree).

The pipeline of Open3D's `registration_ransac_based_on_feature_matching` (Zhou, Park, Koltun,
"Open3D", 2018; Rusu, Blodow, Beetz, "Fast Point Feature Histograms (FPFH) for 3D registration",
ICRA 2009), written out because Open3D cannot be imported without a system library here (see
`baselines/clouds.py`): voxel downsampling, normals, 33-bin FPFH, mutual nearest neighbours in
feature space, 3-point RANSAC with the edge-length pre-check, rigid Kabsch fit, inlier count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coquad.geometry import Sim3, umeyama_batched

N_BINS = 11  # per angular feature, 3 features → 33 bins (PCL/Open3D FPFH)


def _pair_features(p1, n1, p2, n2):
    """PCL `computePairFeatures` (Rusu 2009 eqs. 1–3): the Darboux frame at the point whose normal
    is closer to the connecting line, and (θ, α, φ) = (f1, f2, f3) of each pair (arrays M×3)."""
    d = p2 - p1
    dist = np.linalg.norm(d, axis=1)
    dist = np.where(dist > 0, dist, 1.0)
    a1 = np.einsum("ij,ij->i", n1, d) / dist
    a2 = np.einsum("ij,ij->i", n2, d) / dist
    swap = np.arccos(np.clip(np.abs(a1), 0, 1)) > np.arccos(np.clip(np.abs(a2), 0, 1))
    u = np.where(swap[:, None], n2, n1)
    nt = np.where(swap[:, None], n1, n2)
    d = np.where(swap[:, None], -d, d)
    f3 = np.where(swap, -a2, a1)
    v = np.cross(d, u)
    vn = np.linalg.norm(v, axis=1)
    good = vn > 1e-12
    v = v / np.where(good, vn, 1.0)[:, None]
    w = np.cross(u, v)
    f2 = np.einsum("ij,ij->i", v, nt)
    f1 = np.arctan2(np.einsum("ij,ij->i", w, nt), np.einsum("ij,ij->i", u, nt))
    return f1, f2, f3, good


def _bin(x, lo, hi):
    return np.clip(np.floor(N_BINS * (x - lo) / (hi - lo)).astype(np.int64), 0, N_BINS - 1)


def compute_fpfh(points: np.ndarray, normals: np.ndarray, radius_m: float, max_nn: int = 100) -> np.ndarray:
    """FPFH (N×33): SPFH(p) = histograms of (θ, α, φ) over p's neighbours within `radius_m`, each
    11-bin sub-histogram scaled to sum 100 (PCL); FPFH(p) = SPFH(p) + Σ_k SPFH(q_k)/ω_k (Rusu 2009
    eq. 4) as Open3D computes it: ω_k = ‖p − q_k‖² (Open3D weights by the squared distance its
    search returns), and the weighted neighbour sum's sub-histograms scaled to sum 100 each instead
    of the paper's 1/k, so each sub-histogram of FPFH sums to 200."""
    from scipy.spatial import cKDTree

    n = len(points)
    tree = cKDTree(points)
    k = min(max_nn, n)  # the query point itself is one of the max_nn, as in Open3D's hybrid search
    dist, idx = tree.query(points, k=k, distance_upper_bound=radius_m)
    rows = np.repeat(np.arange(n), k)
    cols = idx.ravel()
    dd = dist.ravel()
    keep = np.isfinite(dd) & (cols != rows) & (cols < n)
    i, j, dd = rows[keep], cols[keep], dd[keep]
    f1, f2, f3, good = _pair_features(points[i], normals[i], points[j], normals[j])
    i, j, dd = i[good], j[good], dd[good]
    f1, f2, f3 = f1[good], f2[good], f3[good]
    spfh = np.zeros((n, 3 * N_BINS))
    for off, (f, lo, hi) in enumerate(((f1, -np.pi, np.pi), (f2, -1.0, 1.0), (f3, -1.0, 1.0))):
        np.add.at(spfh, (i, off * N_BINS + _bin(f, lo, hi)), 1.0)
    cnt = np.bincount(i, minlength=n).astype(np.float64)
    spfh *= (100.0 / np.maximum(cnt, 1.0))[:, None]
    nb = np.zeros((n, 3 * N_BINS))
    np.add.at(nb, i, spfh[j] / np.maximum(dd * dd, 1e-12)[:, None])
    for b in range(3):
        s = nb[:, b * N_BINS : (b + 1) * N_BINS].sum(axis=1, keepdims=True)
        nb[:, b * N_BINS : (b + 1) * N_BINS] *= 100.0 / np.where(s > 0, s, 1.0)
    fp = spfh + nb
    return fp


def mutual_matches(f_src: np.ndarray, f_dst: np.ndarray) -> np.ndarray:
    """(M×2) index pairs that are each other's nearest neighbour in feature space."""
    from scipy.spatial import cKDTree

    _, a = cKDTree(f_dst).query(f_src, k=1)
    _, b = cKDTree(f_src).query(f_dst, k=1)
    s = np.arange(len(f_src))
    ok = b[a] == s
    return np.stack([s[ok], a[ok]], axis=1)


@dataclass
class RansacResult:
    T_dst_src: Sim3
    num_inliers: int
    num_matches: int
    hypotheses: int


def ransac_registration(
    src: np.ndarray,
    dst: np.ndarray,
    matches: np.ndarray,
    max_corr_m: float,
    max_hypotheses: int = 20000,
    edge_ratio: float = 0.9,
    batch: int = 500,
    seed: int = 0,
) -> RansacResult:
    """3-point RANSAC over feature matches (Fischler & Bolles 1981). A sample passes Open3D's
    `CorrespondenceCheckerBasedOnEdgeLength(0.9)` (every edge of the source triangle within a
    factor 0.9 of the target's) before fitting; the score is the number of matches within
    `max_corr_m` after the rigid fit; the winner is refitted on its inliers."""
    rng = np.random.default_rng(seed)
    M = len(matches)
    if M < 3:
        return RansacResult(Sim3.identity(), 0, M, 0)
    ps, pd = src[matches[:, 0]], dst[matches[:, 1]]
    best, best_n, tried = None, -1, 0
    while tried < max_hypotheses:
        pick = np.stack([rng.choice(M, 3, replace=False) for _ in range(batch)])
        P, Q = ps[pick], pd[pick]
        e = lambda X: np.linalg.norm(X[:, [0, 1, 2]] - X[:, [1, 2, 0]], axis=2)  # noqa: E731
        eP, eQ = e(P), e(Q)
        ok = np.all((eP > edge_ratio * eQ) & (eQ > edge_ratio * eP) & (eP > 1e-6), axis=1)
        tried += batch
        if not ok.any():
            continue
        R, t = umeyama_batched(P[ok], Q[ok])[1:]
        res = np.einsum("bij,mj->bmi", R, ps) + t[:, None] - pd[None]
        n_in = (np.einsum("bmi,bmi->bm", res, res) < max_corr_m**2).sum(axis=1)
        k = int(np.argmax(n_in))
        if n_in[k] > best_n:
            best_n, best = int(n_in[k]), (R[k], t[k])
    if best is None:
        return RansacResult(Sim3.identity(), 0, M, tried)
    R, t = best
    inl = np.linalg.norm(ps @ R.T + t - pd, axis=1) < max_corr_m
    if inl.sum() >= 3:
        Rr, tr = umeyama_batched(ps[inl][None], pd[inl][None])[1:]
        R, t = Rr[0], tr[0]
    return RansacResult(Sim3(1.0, R, t), int(inl.sum()), M, tried)
