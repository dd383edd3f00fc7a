"""Point clouds from an agent's public RGB-D frames, in its local frame `L<X>` (metres).

Only the rgbd-posed input is read: `depth/NNNNNN.png`, `camera.json` and `poses.txt` (`T_L_C`).
Nothing under `annotations/`.

Implemented with numpy and scipy's cKDTree, not Open3D: `pip install open3d-cpu` (0.20) installs
in ~40 s but brings 63 packages (~630 MB, dash/flask included) and its import fails without the
system library libusb-1.0 (an apt step CI does not have), for three small algorithms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coquad.dataset import Scene
from coquad.geometry import backproject_depth


@dataclass
class Cloud:
    """Points (N×3, metres, in the named frame) and, once estimated, unit normals (N×3)."""

    points: np.ndarray
    normals: np.ndarray | None = None
    frame: str = ""


def backproject_agent(
    scene: Scene, agent: str, pixel_stride: int = 4, frame_stride: int = 1, max_depth_m: float = 10.0
) -> Cloud:
    """Every `pixel_stride`-th pixel of every `frame_stride`-th frame with valid depth (≤
    `max_depth_m`), mapped into `L<agent>`: `p_L = T_L_C · (z K⁻¹ [u, v, 1]ᵀ)` (pinhole, OpenCV
    pixel centres, z-depth; `coquad.geometry.backproject_depth`)."""
    K = scene.camera(agent).K
    T = scene.poses(agent).matrices()
    out = [
        backproject_depth(scene.depth_m(agent, i), K, T[i], stride=pixel_stride, max_depth=max_depth_m)[0]
        for i in range(0, len(T), frame_stride)
    ]
    pts = np.concatenate(out) if out else np.zeros((0, 3))
    return Cloud(pts, None, f"L{agent}")


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point per occupied voxel of edge `voxel_m`: the mean of the points inside it."""
    if len(points) == 0:
        return points
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    sums = np.zeros((counts.size, 3))
    np.add.at(sums, inv, points)
    return sums / counts[:, None]


def estimate_normals(points: np.ndarray, radius_m: float, max_nn: int = 30) -> np.ndarray:
    """Unit normals by PCA of the neighbourhood (hybrid radius / k-NN search, as Open3D's
    `KDTreeSearchParamHybrid`): the eigenvector of the smallest eigenvalue of the covariance.
    Oriented towards +z of nothing in particular: point-to-plane ICP and FPFH do not need a
    consistent orientation here (FPFH's Darboux frame picks the source point per pair)."""
    from scipy.spatial import cKDTree

    n = len(points)
    if n < 3:
        return np.tile([0.0, 0.0, 1.0], (n, 1))
    tree = cKDTree(points)
    k = min(max_nn, n)
    d, idx = tree.query(points, k=k)
    nb = points[idx]  # N×k×3
    valid = (d <= radius_m)[..., None]
    valid[:, :3] = True  # at least 3 points for a plane
    w = valid.astype(np.float64)
    cnt = w.sum(axis=1)
    mu = (nb * w).sum(axis=1) / cnt
    c = (nb - mu[:, None]) * w
    cov = np.einsum("nki,nkj->nij", c, c) / cnt[..., None]
    _, vecs = np.linalg.eigh(cov)
    nrm = vecs[:, :, 0]
    return nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)


def prepare(cloud: Cloud, voxel_m: float, normal_radius_factor: float = 2.5) -> Cloud:
    """Downsample onto a `voxel_m` grid and estimate normals with radius `factor · voxel_m`."""
    pts = voxel_downsample(cloud.points, voxel_m)
    return Cloud(pts, estimate_normals(pts, normal_radius_factor * voxel_m), cloud.frame)
