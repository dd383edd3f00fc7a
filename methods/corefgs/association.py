"""Cross-map instance association (CoRef-GS §III-D, "Cross-map Instance Association";
docs/METHOD.md §4.8).

Each local leaf instance is summarised by a semantic descriptor e, a robust 3D centroid c and an
axis-aligned box B (`LeafSummary`). For a leaf i of map A and a leaf j of map B brought into A's
frame by the refined T*_{B→A} = S (paper Eq. instance_affinity):

    S_ij = λ_s cos(e_i, e_j) + λ_c exp(−‖c_i − S(c_j)‖₂ / σ) + λ_b IoU3D(B_i, S(B_j))

with S(B_j) the axis-aligned box of the 8 transformed corners of B_j. Matching is greedy and
one-to-one by descending S_ij; a pair is accepted when both leaves are still free, S_ij ≥ τ_s and
(‖c_i − S(c_j)‖ ≤ τ_c or IoU3D ≥ τ_b). Matched pairs share one global identity, unmatched leaves
keep their own; nothing is averaged or relearnt (`fuse_identities`).

Parameters are the paper's implementation details: (λ_s, λ_c, λ_b) = (0.45, 0.30, 0.15) — they
sum to 0.9 as published and are used as published, not renormalised — σ = 0.5, τ_s = 0.45,
τ_c = 0.75 (map units of A), τ_b = 0.01.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import Sim3


class AssociationError(CoquadError):
    """Malformed leaf summaries or association parameters."""


LAMBDAS = (0.45, 0.30, 0.15)
SIGMA = 0.5
TAU_S = 0.45
TAU_C = 0.75
TAU_B = 0.01
#: the percentile box of a leaf's Gaussian means (robust to floaters)
BOX_PERCENTILES = (5.0, 95.0)


@dataclass
class LeafSummary:
    """One leaf instance in its own map's frame: embedding (D,), centroid (3,) = per-axis median
    of its Gaussian means, box_min/box_max (3,) = 5th/95th percentiles of the means, and its
    Gaussian count."""

    leaf_id: int
    embedding: np.ndarray
    centroid: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    n_gaussians: int

    def __post_init__(self) -> None:
        self.leaf_id = int(self.leaf_id)
        self.embedding = np.asarray(self.embedding, dtype=np.float64).reshape(-1)
        for name in ("centroid", "box_min", "box_max"):
            v = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise AssociationError(f"leaf {self.leaf_id}: {name} must be 3 finite numbers, got {v!r}")
            setattr(self, name, v)
        if np.any(self.box_max < self.box_min):
            raise AssociationError(f"leaf {self.leaf_id}: box_max < box_min")
        if not np.all(np.isfinite(self.embedding)) or self.embedding.size == 0:
            raise AssociationError(f"leaf {self.leaf_id}: the embedding must be finite and non-empty")
        self.n_gaussians = int(self.n_gaussians)


def summarize_leaves(
    means: np.ndarray,
    leaf_ids: np.ndarray,
    embeddings: Mapping[int, Any] | np.ndarray,
    min_gaussians: int = 1,
    percentiles: tuple[float, float] = BOX_PERCENTILES,
) -> list[LeafSummary]:
    """`LeafSummary` of every leaf id ≥ 0 in `leaf_ids` (N,) over Gaussian `means` (N, 3).

    `embeddings[leaf_id]` is the leaf's semantic embedding (a mapping, or an array indexed by leaf
    id). Leaves with fewer than `min_gaussians` Gaussians, or without an embedding, are skipped.
    Ids < 0 mean "no leaf".
    """
    means = np.asarray(means, dtype=np.float64)
    leaf_ids = np.asarray(leaf_ids).reshape(-1)
    if means.ndim != 2 or means.shape[1] != 3 or len(means) != len(leaf_ids):
        raise AssociationError(f"means (N, 3) and leaf_ids (N,) must match, got {means.shape} and {leaf_ids.shape}")
    out = []
    ids, inv = np.unique(leaf_ids, return_inverse=True)
    for k, lid in enumerate(ids.tolist()):
        if lid < 0:
            continue
        pts = means[inv == k]
        if len(pts) < min_gaussians:
            continue
        if isinstance(embeddings, Mapping):
            if lid not in embeddings:
                continue
            e = embeddings[lid]
        else:
            if lid >= len(embeddings):
                continue
            e = embeddings[lid]
        lo, hi = np.percentile(pts, percentiles, axis=0)
        out.append(LeafSummary(lid, e, np.median(pts, axis=0), lo, hi, len(pts)))
    return out


def transform_box(S: Sim3, box_min: np.ndarray, box_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box of the 8 corners of [box_min, box_max] mapped by S (boxes (..., 3))."""
    lo, hi = np.asarray(box_min, np.float64), np.asarray(box_max, np.float64)
    sel = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], dtype=bool)  # (8, 3)
    corners = np.where(sel, hi[..., None, :], lo[..., None, :])  # (..., 8, 3)
    moved = S.apply(corners.reshape(-1, 3)).reshape(corners.shape)
    return moved.min(axis=-2), moved.max(axis=-2)


def iou3d(min_a: np.ndarray, max_a: np.ndarray, min_b: np.ndarray, max_b: np.ndarray) -> np.ndarray:
    """IoU of axis-aligned boxes, broadcasting over leading axes (boxes (..., 3)); 0 for two
    empty boxes."""
    inter = np.prod(np.clip(np.minimum(max_a, max_b) - np.maximum(min_a, min_b), 0.0, None), axis=-1)
    va, vb = np.prod(max_a - min_a, axis=-1), np.prod(max_b - min_b, axis=-1)
    union = va + vb - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


@dataclass
class Affinity:
    """The pairwise terms between A's leaves (rows) and B's leaves (columns), B moved into A."""

    score: np.ndarray  # S_ij
    cosine: np.ndarray  # cos(e_i, e_j)
    distance: np.ndarray  # ‖c_i − S(c_j)‖
    iou: np.ndarray  # IoU3D(B_i, S(B_j))


def affinity(
    leaves_A: Sequence[LeafSummary],
    leaves_B: Sequence[LeafSummary],
    S_B_to_A: Sim3,
    lambdas: tuple[float, float, float] = LAMBDAS,
    sigma: float = SIGMA,
) -> Affinity:
    """S_ij of the paper's instance-affinity equation for all pairs (module doc)."""
    if sigma <= 0:
        raise AssociationError(f"sigma must be > 0, got {sigma}")
    nA, nB = len(leaves_A), len(leaves_B)
    if nA == 0 or nB == 0:
        z = np.zeros((nA, nB))
        return Affinity(z, z.copy(), z.copy(), z.copy())
    eA = np.stack([l.embedding for l in leaves_A])
    eB = np.stack([l.embedding for l in leaves_B])
    if eA.shape[1] != eB.shape[1]:
        raise AssociationError(f"embedding widths differ: A {eA.shape[1]}, B {eB.shape[1]}")
    eA = eA / np.maximum(np.linalg.norm(eA, axis=1, keepdims=True), 1e-12)
    eB = eB / np.maximum(np.linalg.norm(eB, axis=1, keepdims=True), 1e-12)
    cos = eA @ eB.T
    cA = np.stack([l.centroid for l in leaves_A])
    cB = S_B_to_A.apply(np.stack([l.centroid for l in leaves_B]))
    dist = np.linalg.norm(cA[:, None, :] - cB[None, :, :], axis=-1)
    loB, hiB = transform_box(S_B_to_A, np.stack([l.box_min for l in leaves_B]), np.stack([l.box_max for l in leaves_B]))
    loA, hiA = np.stack([l.box_min for l in leaves_A]), np.stack([l.box_max for l in leaves_A])
    iou = iou3d(loA[:, None], hiA[:, None], loB[None], hiB[None])
    ls, lc, lb = lambdas
    score = ls * cos + lc * np.exp(-dist / sigma) + lb * iou
    return Affinity(score, cos, dist, iou)


def associate(
    leaves_A: Sequence[LeafSummary],
    leaves_B: Sequence[LeafSummary],
    S_B_to_A: Sim3,
    lambdas: tuple[float, float, float] = LAMBDAS,
    sigma: float = SIGMA,
    tau_s: float = TAU_S,
    tau_c: float = TAU_C,
    tau_b: float = TAU_B,
) -> list[tuple[int, int, float]]:
    """Greedy one-to-one cross-map association (module doc): the accepted (leaf_id of A,
    leaf_id of B, S_ij), in acceptance order (descending S_ij; ties by A then B position)."""
    aff = affinity(leaves_A, leaves_B, S_B_to_A, lambdas, sigma)
    nA, nB = aff.score.shape
    if nA == 0 or nB == 0:
        return []
    ok = (aff.score >= tau_s) & ((aff.distance <= tau_c) | (aff.iou >= tau_b))
    ii, jj = np.nonzero(ok)
    s = aff.score[ii, jj]
    order = np.lexsort((jj, ii, -s))
    usedA, usedB = np.zeros(nA, bool), np.zeros(nB, bool)
    out = []
    for k in order:
        i, j = ii[k], jj[k]
        if usedA[i] or usedB[j]:
            continue
        usedA[i] = usedB[j] = True
        out.append((leaves_A[i].leaf_id, leaves_B[j].leaf_id, float(s[k])))
    return out


@dataclass
class FusedIdentities:
    """Global identities over both maps' leaves: `global_A[leaf_id]`, `global_B[leaf_id]`, and
    `members[gid]` = [("A", leaf_id), ("B", leaf_id)…]. Ids: A's leaves first (in the order
    given), then B's unmatched leaves."""

    global_A: dict[int, int] = field(default_factory=dict)
    global_B: dict[int, int] = field(default_factory=dict)
    members: dict[int, list[tuple[str, int]]] = field(default_factory=dict)

    @property
    def num_global(self) -> int:
        return len(self.members)


def fuse_identities(
    leaves_A: Sequence[LeafSummary], leaves_B: Sequence[LeafSummary], matches: Sequence[tuple[int, int, float]]
) -> FusedIdentities:
    """Global identities from `associate`'s matches: a matched pair shares one id, every other
    leaf has its own (paper Eq. fused_map: G^F keeps both maps' Gaussians; embeddings untouched)."""
    idsA = [l.leaf_id for l in leaves_A]
    idsB = [l.leaf_id for l in leaves_B]
    if len(set(idsA)) != len(idsA) or len(set(idsB)) != len(idsB):
        raise AssociationError("leaf ids must be unique within each map")
    mA = {a: b for a, b, _ in matches}
    mB = {b: a for a, b, _ in matches}
    if len(mA) != len(matches) or len(mB) != len(matches):
        raise AssociationError("matches must be one-to-one")
    unknown = [a for a in mA if a not in set(idsA)] + [b for b in mB if b not in set(idsB)]
    if unknown:
        raise AssociationError(f"matches name leaves not in the maps: {unknown}")
    fused = FusedIdentities()
    for a in idsA:
        g = len(fused.members)
        fused.global_A[a] = g
        fused.members[g] = [("A", a)]
        if a in mA:
            fused.global_B[mA[a]] = g
            fused.members[g].append(("B", mA[a]))
    for b in idsB:
        if b not in fused.global_B:
            g = len(fused.members)
            fused.global_B[b] = g
            fused.members[g] = [("B", b)]
    return fused


__all__ = [
    "Affinity",
    "AssociationError",
    "BOX_PERCENTILES",
    "FusedIdentities",
    "LAMBDAS",
    "LeafSummary",
    "SIGMA",
    "TAU_B",
    "TAU_C",
    "TAU_S",
    "affinity",
    "associate",
    "fuse_identities",
    "iou3d",
    "summarize_leaves",
    "transform_box",
]
