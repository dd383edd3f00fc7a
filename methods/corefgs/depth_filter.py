"""Multi-view depth agreement for an agent's keyframes (docs/METHOD.md §4.11).

A real stereo depth map (docs/GENERATION.md "Sensor models") has noise that grows as z², flying
pixels between a near and a far surface, and holes; seeding one Gaussian per pixel copies all of
it into the map, and the off-surface splats fatten every silhouette rendered from another view.
Neighbouring keyframes see the same surfaces within a few centimetres of camera motion, so each
strided pixel of keyframe i is checked against the depth of keyframes i ± 1 … i ± n:

- the depth noise is **estimated from the data**, not read from a sensor record: the robust spread
  (MAD) of the residuals d_j − z_j(P) per depth bin, fitted by σ(z) = σ₀ + c·z² (the stereo law,
  Intel's z²·subpixel/(f·b)); exact depth gives σ(1 m) ≈ 0.2 mm, and below 1 mm the depths are
  left as they are (nothing to filter: ideal maps stay exactly what they were);
- a pixel is **consistent** with j when |d_j − z_j| ≤ τ(z) = τ_min + k·√2·σ(z) (the difference of
  two measurements), and **violates** j when it lies in j's observed free space (z_j < d_j − τ): a
  flying pixel or an outlier. It is dropped when it violates more often than it is consistent, or
  violates and is never consistent; a pixel no neighbour saw (outside their images, no depth
  there, occluded) is kept: there is no evidence against it;
- a kept pixel's depth becomes the mean over itself and its consistent neighbours (their residual
  along the nearly parallel rays of nearby keyframes), the temporal averaging RealSense's own
  temporal filter does, which divides the noise of independent frames by up to √(1 + 2n).

Written here because no installed library does multi-view depth filtering on posed RGB-D frames
(Open3D's TSDF fusion would, but Open3D is not in our stack).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coquad.geometry import pixel_grid, project_points, transform_points, unproject

confs = {
    "default": {
        "neighbours": 2,  # keyframes i ± 1 … i ± 2
        "k_sigma": 3.0,
        "tol_min_m": 0.01,
        "tol_rel": 0.01,  # + 1 % of z: a grazing surface's depth changes fast from pixel to pixel
        "gross_m": 0.3,  # residuals beyond this never enter the noise fit
        "bin_m": 0.5,
        "min_bin_samples": 200,
        "average": True,
        # exact depth (σ at 1 m below this) has nothing to filter: the maps stay as they were
        "min_sigma_1m": 0.001,
    },
}


@dataclass(frozen=True)
class DepthNoise:
    """σ(z) = sigma0_m + c_per_m·z² (metres), fitted from keyframe agreement."""

    sigma0_m: float
    c_per_m: float

    def sigma(self, z: np.ndarray) -> np.ndarray:
        return self.sigma0_m + self.c_per_m * np.asarray(z, float) ** 2

    def tol(self, z: np.ndarray, k: float, tol_min_m: float, tol_rel: float = 0.0) -> np.ndarray:
        z = np.asarray(z, float)
        return tol_min_m + tol_rel * z + k * np.sqrt(2.0) * self.sigma(z)

    def to_json(self) -> dict:
        return {"sigma0_m": self.sigma0_m, "c_per_m": self.c_per_m}


def fit_noise(z: np.ndarray, residual: np.ndarray, conf: dict) -> DepthNoise:
    """Robust σ(z) = σ₀ + c·z² from residuals between two measurements (σ_r = √2·σ)."""
    keep = np.isfinite(residual) & (np.abs(residual) < conf["gross_m"])
    z, r = z[keep], residual[keep]
    if len(z) < conf["min_bin_samples"]:
        return DepthNoise(0.0, 0.0)
    b = np.floor(z / conf["bin_m"]).astype(np.int64)
    zs, ss, ws = [], [], []
    for k in np.unique(b):
        rk = r[b == k]
        if len(rk) < conf["min_bin_samples"]:
            continue
        mad = np.median(np.abs(rk - np.median(rk)))
        zs.append(float(np.median(z[b == k])))
        ss.append(1.4826 * mad / np.sqrt(2.0))
        ws.append(np.sqrt(len(rk)))
    if not zs:
        return DepthNoise(0.0, 0.0)
    zs, ss, ws = np.array(zs), np.array(ss), np.array(ws)
    A = np.stack([np.ones_like(zs), zs**2], axis=1) * ws[:, None]
    (s0, c), *_ = np.linalg.lstsq(A, ss * ws, rcond=None)
    if c < 0:  # no growth with range in the data: a constant spread
        s0, c = float(np.average(ss, weights=ws)), 0.0
    return DepthNoise(max(float(s0), 0.0), max(float(c), 0.0))


def _grid_points(depth_m: np.ndarray, K: np.ndarray, stride: int, max_depth: float):
    H, W = depth_m.shape
    v, u = pixel_grid(H, W, stride, stride // 2)
    z = depth_m[v, u]
    ok = np.isfinite(z) & (z > 0.05) & (z < max_depth)
    return v[ok], u[ok], z[ok], unproject(u[ok], v[ok], z[ok], K)


def _residuals(p_L: np.ndarray, T_Cj_L: np.ndarray, K: np.ndarray, depth_j: np.ndarray):
    """d_j − z_j at each point's pixel in keyframe j (NaN: outside j's image, behind it, no depth).
    d_j is read both at the nearest pixel and bilinearly, and the reading closer to z_j is used: on
    a slanted surface the nearest pixel alone is off by the depth change across half a pixel, while
    across an edge or a hole the bilinear reading is a mix of two surfaces."""
    H, W = depth_j.shape
    X = transform_points(T_Cj_L, p_L)
    zj = X[:, 2]
    r = np.full(len(p_L), np.nan)
    front = np.nonzero(zj > 0.05)[0]
    uv = project_points(K, X[front])
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)
    idx, uv = front[inside], uv[inside]
    D = np.where(np.isfinite(depth_j) & (depth_j > 0.05), depth_j, np.nan)
    u0 = np.minimum(np.floor(uv[:, 0]).astype(np.int64), W - 2)
    v0 = np.minimum(np.floor(uv[:, 1]).astype(np.int64), H - 2)
    fu, fv = uv[:, 0] - u0, uv[:, 1] - v0
    bil = (
        D[v0, u0] * (1 - fu) * (1 - fv)
        + D[v0, u0 + 1] * fu * (1 - fv)
        + D[v0 + 1, u0] * (1 - fu) * fv
        + D[v0 + 1, u0 + 1] * fu * fv
    )
    near = D[np.rint(uv[:, 1]).astype(np.int64), np.rint(uv[:, 0]).astype(np.int64)]
    rb, rn = bil - zj[idx], near - zj[idx]
    rr = np.where(np.isnan(rb) | (np.abs(rn) < np.abs(rb)), rn, rb)
    r[idx] = rr
    return r


def filter_keyframes(
    depths: list[np.ndarray], T_L_C: list[np.ndarray], K: np.ndarray, stride: int, max_depth: float, conf: dict
) -> tuple[list[np.ndarray], DepthNoise, dict]:
    """The keyframe depth maps with their strided pixels filtered and averaged (other pixels as
    given; a dropped pixel becomes 0), the fitted noise model and counts."""
    n = len(depths)
    T_C_L = [np.linalg.inv(T) for T in T_L_C]
    grids, res = [], []
    for i in range(n):
        v, u, z, p_C = _grid_points(depths[i], K, stride, max_depth)
        p_L = transform_points(T_L_C[i], p_C)
        nb = [j for d in range(1, conf["neighbours"] + 1) for j in (i - d, i + d) if 0 <= j < n]
        resid = np.stack([_residuals(p_L, T_C_L[j], K, depths[j]) for j in nb], axis=1) if nb else np.zeros((len(z), 0))
        grids.append((v, u, z))
        res.append(resid)
    zall = np.concatenate([np.repeat(g[2], r.shape[1]) for g, r in zip(grids, res, strict=True)])
    rall = np.concatenate([r.ravel() for r in res])
    noise = fit_noise(zall, rall, conf)
    if float(noise.sigma(1.0)) < conf["min_sigma_1m"]:
        return list(depths), noise, {"noise": noise.to_json(), "applied": False, "kept_fraction": 1.0}
    out, kept, total = [], 0, 0
    for (v, u, z), resid, d in zip(grids, res, depths, strict=True):
        tau = noise.tol(z, conf["k_sigma"], conf["tol_min_m"], conf["tol_rel"])[:, None]
        cons = np.abs(resid) <= tau
        viol = resid > tau  # the point lies in front of what j observed there: j saw through it
        nc, nv = cons.sum(axis=1), viol.sum(axis=1)
        # no verdict where no neighbour saw the spot (outside its image, no depth, occluded there)
        keep = (nc >= nv) & ~((nc == 0) & (nv > 0))
        znew = z.copy()
        if conf["average"]:
            znew = z + np.where(cons, resid, 0.0).sum(axis=1) / (1 + nc)
        f = np.array(d, dtype=np.float32, copy=True)
        f[v, u] = np.where(keep, znew, 0.0)
        out.append(f)
        kept += int(keep.sum())
        total += len(z)
    return out, noise, {"noise": noise.to_json(), "applied": True, "kept_fraction": kept / max(total, 1)}
