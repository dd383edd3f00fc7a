"""Leaf instances by multi-view lifting of the 2D segments (`masks2d`) onto the Gaussians.

OpenGaussian learns a 6-D instance feature per Gaussian over tens of thousands of iterations and
then quantises it with a two-level codebook (`mapping.cluster_leaves`). With the 150 iterations
a 2-core CPU affords, those features do not separate objects from the walls and floor around
them (measured on sim S1: the best leaf of an object holds 1–60 % object Gaussians, median ≈ 10 %).
This module gives the leaf instances another way, from the same input (the class-agnostic 2D
segments, our stand-in for SAM masks), in the spirit of SAM-lifting methods:

1. every lifted keyframe's segments become nodes; a Gaussian belongs to a node when it projects
   into that segment and agrees with the frame's depth (visible, not occluded);
2. nodes are merged greedily by descending overlap |G_a ∩ G_b| / min(|G_a|, |G_b|) ≥
   `min_overlap`, never merging two clusters that hold segments of the same frame (two segments
   of one frame are two objects);
3. each Gaussian takes the cluster that holds it in most of the keyframes where it is visible, if
   that is at least `min_vote_frac` of them; clusters with fewer than `min_leaf_gaussians`
   Gaussians are dropped. One cluster is one leaf instance.

Why not a library: this is a few sparse-matrix products and a union–find with a per-frame
exclusion rule that none of scipy's clustering routines supports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coquad.confs import resolve_conf
from coquad.errors import CoquadError
from coquad.geometry import project_points, transform_points
from methods.corefgs.rgb_track import usable_frames

confs = {
    "default": {
        "frame_stride": 2,  # every 2nd mapping frame is lifted
        "depth_tol_m": 0.03,  # visibility: |z − depth| < tol + rel·z
        "depth_tol_rel": 0.02,
        "min_segment_gaussians": 8,
        "min_overlap": 0.5,
        "min_vote_frac": 0.5,
        "min_leaf_gaussians": 20,
        # statistical outlier removal within each leaf (`prune_leaf_outliers`); None: off
        "outlier_k": 8,
        "outlier_std": 2.0,
    },
}
confs["fast"] = {**confs["default"], "frame_stride": 4}


class LiftingError(CoquadError):
    """No frame to lift, or inputs of the wrong shape."""


@dataclass
class FrameProjection:
    """Where the Gaussians fall in one frame: `index` (M,) of the visible Gaussians and their
    `segment` id (M,) in that frame's masks2d (0 = none)."""

    frame: int
    index: np.ndarray
    segment: np.ndarray


def project_visible(
    means_L: np.ndarray,
    T_L_C: np.ndarray,
    K: np.ndarray,
    depth_m: np.ndarray,
    segments: np.ndarray,
    tol_m: float,
    tol_rel: float,
    frame: int = -1,
) -> FrameProjection:
    """The Gaussians whose means project inside the image and agree with its depth (OpenCV
    pinhole, pixel centres at integers), with the segment id under each."""
    H, W = depth_m.shape
    X = transform_points(np.linalg.inv(T_L_C), means_L)
    z = X[:, 2]
    front = np.nonzero(z > 0.05)[0]
    u, v = np.rint(project_points(K, X[front])).astype(np.int64).T
    ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    idx, u, v = front[ok], u[ok], v[ok]
    d = depth_m[v, u]
    vis = np.isfinite(d) & (np.abs(z[idx] - d) < tol_m + tol_rel * z[idx])
    return FrameProjection(frame, idx[vis], segments[v[vis], u[vis]].astype(np.int64))


def project_frames(means_L: np.ndarray, scene, agent: str, frames: list[int], conf: dict) -> list[FrameProjection]:
    """`project_visible` for each frame of a coquad.dataset.Scene agent."""
    K = np.asarray(scene.camera(agent).K, float)
    traj = scene.poses(agent)
    return [
        project_visible(
            means_L,
            traj.pose(i).matrix(),
            K,
            scene.depth_m(agent, i),
            scene.masks2d(agent, i),
            conf["depth_tol_m"],
            conf["depth_tol_rel"],
            i,
        )
        for i in frames
    ]


def lift_segments(num_gaussians: int, projections: list[FrameProjection], conf: dict) -> np.ndarray:
    """Leaf id (N,) per Gaussian (−1 = none) from per-frame projections (module doc, steps 2–3)."""
    from scipy import sparse

    if not projections:
        raise LiftingError("no frame to lift the segments from")
    rows, cols, node_frame = [], [], []
    visible_count = np.zeros(num_gaussians, np.int64)
    for k, p in enumerate(projections):
        visible_count[p.index] += 1
        for s in np.unique(p.segment):
            if s == 0:
                continue
            members = p.index[p.segment == s]
            if len(members) < conf["min_segment_gaussians"]:
                continue
            rows.append(members)
            cols.append(np.full(len(members), len(node_frame)))
            node_frame.append(k)
    n_nodes = len(node_frame)
    if n_nodes == 0:
        return np.full(num_gaussians, -1, np.int32)
    r, c = np.concatenate(rows), np.concatenate(cols)
    A = sparse.csr_matrix((np.ones(len(r), np.float32), (r, c)), shape=(num_gaussians, n_nodes))
    size = np.asarray(A.sum(0)).ravel()
    O = (A.T @ A).tocoo()
    node_frame = np.asarray(node_frame)
    a, b, inter = O.row, O.col, O.data
    keep = (a < b) & (node_frame[a] != node_frame[b])
    a, b, inter = a[keep], b[keep], inter[keep]
    ratio = inter / np.minimum(size[a], size[b])
    good = ratio >= conf["min_overlap"]
    order = np.argsort(-ratio[good], kind="stable")
    a, b = a[good][order], b[good][order]
    # union–find with the one-segment-per-frame rule
    parent = np.arange(n_nodes)
    frames_of = [{int(f)} for f in node_frame]

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for x, y in zip(a.tolist(), b.tolist()):
        rx, ry = find(x), find(y)
        if rx == ry or frames_of[rx] & frames_of[ry]:
            continue
        if len(frames_of[rx]) < len(frames_of[ry]):
            rx, ry = ry, rx
        parent[ry] = rx
        frames_of[rx] |= frames_of[ry]
    roots = np.array([find(x) for x in range(n_nodes)])
    _, cluster = np.unique(roots, return_inverse=True)
    C = sparse.csr_matrix((np.ones(n_nodes, np.float32), (np.arange(n_nodes), cluster)))
    votes = (A @ C).tocsr()
    leaf = np.full(num_gaussians, -1, np.int64)
    best = np.asarray(votes.argmax(axis=1)).ravel()
    top = np.asarray(votes.max(axis=1).todense()).ravel()
    ok = (top > 0) & (top >= conf["min_vote_frac"] * np.maximum(visible_count, 1))
    leaf[ok] = best[ok]
    ids, counts = np.unique(leaf[leaf >= 0], return_counts=True)
    small = ids[counts < conf["min_leaf_gaussians"]]
    leaf[np.isin(leaf, small)] = -1
    # dense renumbering 0 … L−1 in order of first appearance (deterministic)
    out = np.full(num_gaussians, -1, np.int32)
    kept = np.unique(leaf[leaf >= 0])
    out[leaf >= 0] = np.searchsorted(kept, leaf[leaf >= 0])
    return out


def main(gmap, scene, agent: str, conf: dict | str = "default") -> np.ndarray:
    """Leaf ids (N,) of an agent's GaussianMap (in its local frame) from its masks2d."""
    conf = resolve_conf(confs, conf, what="lifting conf")
    frames = usable_frames(scene, agent, range(0, len(scene.timestamps(agent)), conf["frame_stride"]))
    leaf = lift_segments(len(gmap), project_frames(gmap.means, scene, agent, frames, conf), conf)
    if conf.get("outlier_std"):
        leaf = prune_leaf_outliers(gmap.means, leaf, conf["outlier_k"], conf["outlier_std"])
    return leaf


def prune_leaf_outliers(means: np.ndarray, leaf: np.ndarray, k: int, std_ratio: float) -> np.ndarray:
    """Leaf ids with each leaf's stray Gaussians set to −1: those whose mean distance to their k
    nearest Gaussians of the same leaf exceeds the leaf's mean of that distance by `std_ratio`
    standard deviations (the statistical outlier removal of PCL / Open3D, applied per leaf). A
    noisy depth pixel that landed inside an object's segment in a few frames is a lone splat away
    from the object, and every amodal mask of the object would carry it."""
    from scipy.spatial import cKDTree

    out = leaf.copy()
    for lid in np.unique(leaf[leaf >= 0]):
        idx = np.nonzero(leaf == lid)[0]
        if len(idx) <= k + 1:
            continue
        d, _ = cKDTree(means[idx]).query(means[idx], k=k + 1)
        m = d[:, 1:].mean(axis=1)
        out[idx[m > m.mean() + std_ratio * m.std()]] = -1
    return out
