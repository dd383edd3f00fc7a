"""Robust Sim(3) synchronisation: from pairwise agent-to-agent estimates, some of them wrong, to
one consistent `S_X_to_<reference>` per agent (docs/METHOD.md §4.7.1).

    synchronize_sim3(edges, agents, reference="A") -> SyncResult

Notation: each agent X has an unknown `S_X = S_X_to_ref` (the reference's is the identity); an
edge `X → Y` measures `S_XY` with `x_Y = S_XY x_X`, so ideally `S_Y ∘ S_XY = S_X`. An edge's
residual against a solution compares both sides in the reference frame:

    rot_deg   = ∠(R_Xᵀ R_Y R_XY)                       (geodesic angle, `rotation_angles_between_rad`)
    trans     = ‖(d_X, d_Y)‖ / √2                      (reference units; `trans / L` is "relative")
    d_X       = s_Y R_Y t_XY + t_Y − t_X               (where X's origin lands, through the edge vs S_X)
    d_Y       = s_X R_X S_XY⁻¹(0) + t_X − t_Y          (the same for Y's origin)
    log_scale = log s_Y + log s_XY − log s_X

(`pivot` "src" or "dst" keeps d_X or d_Y alone; both is robust to an edge's error being a
rotation about either origin or between them: 0.12° against 0.15° for the wrong single pivot
on the tests' graphs.)

with the scene scale `L` = median ‖t_XY‖ over the edges (1 when that is 0). An edge is
*consistent* when rot_deg ≤ max_rot_deg, trans / L ≤ max_trans_rel and |log_scale| ≤
max_log_scale (the last only with estimate_scale).

1. Initialisation, a consensus over spanning trees: the maximum-weight spanning tree (Kruskal,
   ties by input order) and up to `max_trees` random spanning trees (Kruskal on the keys
   u^(1/w), u ~ U(0, 1), the Efraimidis–Spirakis weighted order: heavier edges come first more
   often; `seed` makes it deterministic), each propagated from the reference along its edges
   (`S_X = S_Y ∘ S_XY`, or `S_Y = S_X ∘ S_XY⁻¹` for an edge walked backwards). A tree scores the
   edges consistent with its solution: with `score="count"` their number, ties by their summed
   weight (a single wrong edge cannot outvote the cycles that contradict it, whatever its
   weight); with `score="weight"` their summed weight first. The best tree wins (the
   maximum-weight tree on a tie).
2. The edges inconsistent with that solution are `rejected`; the others are `kept` (the tree's
   own edges are always kept: their residuals are zero).
3. Pose-graph optimisation over the kept edges when they hold a cycle (otherwise the tree's
   solution is the answer, exactly: a chain returns the composition of its edges, one edge
   into the reference returns that edge's Sim3 itself). Parameters per non-reference agent:
   a rotation vector δ_X around the initial rotation (R_X = exp([δ_X]×) R⁰_X), the translation
   t_X / L and, with estimate_scale, log s_X; `scipy.optimize.least_squares` with a robust loss
   (`loss`, `loss_scale`) minimises Σ_e ρ(‖r_e‖²) over

       r_e = √(w_e / w̄) · [ log(R_Xᵀ R_Y R_XY) / σ_rot,
                            (d_X, d_Y) / (√2 L σ_t),
                            (log s_Y + log s_XY − log s_X) / σ_s ]

   (w̄ the mean kept weight, so `loss_scale` is in σ units whatever the weights' units). With
   estimate_scale False every scale is 1 (the edges' scales are ignored, and so is their
   log-scale residual in the consistency test; it is still reported).

Agents that no edge connects to the reference are `unreached` (no transform; not an error).
Edges between two unreached agents are neither kept nor rejected (listed in stats["unused"]).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coquad.confs import resolve_conf
from coquad.errors import CoquadError
from coquad.geometry import Sim3, matrix_to_rotvec, rotation_angles_between_rad, rotvec_to_matrix

confs: dict[str, dict[str, Any]] = {
    "default": {
        # consistency thresholds (steps 1–2)
        "max_rot_deg": 5.0,
        "max_trans_rel": 0.1,  # of the scene scale L
        "max_log_scale": 0.1,  # |log s| (≈ 10 %)
        # the tree consensus
        "max_trees": 200,  # random spanning trees drawn besides the maximum-weight one
        "seed": 0,
        "score": "count",  # "count" (ties by weight) or "weight"
        # the pose-graph optimisation (step 3)
        "rot_sigma_deg": 1.0,
        "trans_sigma_rel": 0.01,
        "log_scale_sigma": 0.01,
        "loss": "soft_l1",  # any loss of scipy.optimize.least_squares
        "loss_scale": 2.0,  # its f_scale, in σ units
        "max_nfev": 200,
        "pivot": "both",  # where the translation residual is taken: "src", "dst" origin or "both"
    }
}


class SynchronizationError(CoquadError):
    """Input that synchronisation refuses: an edge naming an unknown agent or the same agent twice,
    a weight that is not > 0, the reference not among the agents, a repeated edge."""


@dataclass(frozen=True)
class PairwiseSim3:
    """One measured transform between two agents: `x_dst = S_src_to_dst(x_src)`; `weight` > 0 is
    its confidence (e.g. verified image pairs, inliers, ICP fitness)."""

    src: str
    dst: str
    S_src_to_dst: Sim3
    weight: float = 1.0


@dataclass
class SyncResult:
    S_to_reference: dict[str, Sim3]  # every reached agent → S_X_to_<reference> (reference: identity)
    unreached: list[str]  # agents no kept edge connects to the reference (no transform)
    kept: list[tuple[str, str]]  # (src, dst) edges consistent with the solution, used in the optimisation
    rejected: list[tuple[str, str]]  # edges rejected as outliers
    residuals: dict[tuple[str, str], dict] = field(default_factory=dict)  # {"rot_deg", "trans", "log_scale"}
    stats: dict = field(default_factory=dict)  # json-able: trees, consensus, costs, seconds …


# --------------------------------------------------------------------------- internals


class _Graph:
    """The edges as arrays: indices of src / dst agents, scales, rotations, translations, weights."""

    def __init__(self, edges: Sequence[PairwiseSim3], index: Mapping[str, int], estimate_scale: bool) -> None:
        self.src = np.array([index[e.src] for e in edges], dtype=np.int64)
        self.dst = np.array([index[e.dst] for e in edges], dtype=np.int64)
        self.true_log_s = np.array([math.log(e.S_src_to_dst.scale) for e in edges])
        self.log_s = self.true_log_s if estimate_scale else np.zeros(len(edges))
        self.R = np.array([e.S_src_to_dst.R for e in edges]).reshape(-1, 3, 3)
        self.t = np.array([e.S_src_to_dst.t for e in edges]).reshape(-1, 3)
        self.w = np.array([float(e.weight) for e in edges])
        # the origin of Y in X's frame, S_XY⁻¹(0) = −R_XYᵀ t_XY / s_XY
        self.o = -np.einsum("nji,nj->ni", self.R, self.t) * np.exp(-self.log_s)[:, None]


def _trans_residuals(log_s, R, t, g: _Graph, idx: np.ndarray, pivot: str) -> np.ndarray:
    """Translation residuals (n, 3) or (n, 6) in the reference frame: where X's origin lands
    through the edge and through S_X (`src`), where Y's origin does (`dst`), or both / √2."""
    x, y = g.src[idx], g.dst[idx]
    parts = []
    if pivot in ("src", "both"):
        parts.append(np.exp(log_s[y])[:, None] * np.einsum("nij,nj->ni", R[y], g.t[idx]) + t[y] - t[x])
    if pivot in ("dst", "both"):
        parts.append(np.exp(log_s[x])[:, None] * np.einsum("nij,nj->ni", R[x], g.o[idx]) + t[x] - t[y])
    r = np.concatenate(parts, axis=1)
    return r / math.sqrt(len(parts))


def _kruskal(order: Iterable[int], g: _Graph, n: int) -> list[int]:
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    tree = []
    for e in order:
        a, b = find(int(g.src[e])), find(int(g.dst[e]))
        if a != b:
            parent[a] = b
            tree.append(int(e))
    return tree


def _propagate(tree: list[int], g: _Graph, n: int, ref: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Log-scales (n,), rotations (n, 3, 3), translations (n, 3) of the agents the tree reaches from
    `ref` (NaN elsewhere), and for each reached agent the tree edge that reached it."""
    log_s = np.full(n, np.nan)
    R = np.full((n, 3, 3), np.nan)
    t = np.full((n, 3), np.nan)
    log_s[ref], R[ref], t[ref] = 0.0, np.eye(3), np.zeros(3)
    adj: dict[int, list[int]] = {}
    for e in tree:
        adj.setdefault(int(g.src[e]), []).append(e)
        adj.setdefault(int(g.dst[e]), []).append(e)
    via: dict[int, int] = {}
    stack = [ref]
    while stack:
        u = stack.pop()
        for e in adj.get(u, []):
            x, y = int(g.src[e]), int(g.dst[e])
            s_e = math.exp(g.log_s[e])
            if y == u and x not in via and x != ref:  # S_X = S_Y ∘ S_XY
                log_s[x] = log_s[y] + g.log_s[e]
                R[x] = R[y] @ g.R[e]
                t[x] = math.exp(log_s[y]) * (R[y] @ g.t[e]) + t[y]
                via[x] = e
                stack.append(x)
            elif x == u and y not in via and y != ref:  # S_Y = S_X ∘ S_XY⁻¹
                Rt = g.R[e].T
                log_s[y] = log_s[x] - g.log_s[e]
                R[y] = R[x] @ Rt
                t[y] = math.exp(log_s[x]) * (R[x] @ (-(Rt @ g.t[e]) / s_e)) + t[x]
                via[y] = e
                stack.append(y)
    return log_s, R, t, via


def _residuals(log_s, R, t, g: _Graph, idx: np.ndarray, pivot: str, true_scale: bool = False):
    """rot (rad), trans (reference units), log-scale residuals of edges `idx`."""
    x, y = g.src[idx], g.dst[idx]
    rot = rotation_angles_between_rad(R[x], R[y] @ g.R[idx])
    dt = _trans_residuals(log_s, R, t, g, idx, pivot)
    ls = (g.true_log_s if true_scale else g.log_s)[idx]
    dls = log_s[y] + ls - log_s[x]
    return rot, np.linalg.norm(dt, axis=1), dls


def _robust_cost(r: np.ndarray, loss: str, f: float) -> float:
    """0.5 Σ f² ρ((r / f)²), scipy's cost of `least_squares` for the residual vector r."""
    z = (np.asarray(r) / f) ** 2
    rho = {
        "linear": lambda z: z,
        "soft_l1": lambda z: 2 * (np.sqrt(1 + z) - 1),
        "huber": lambda z: np.where(z <= 1, z, 2 * np.sqrt(z) - 1),
        "cauchy": lambda z: np.log1p(z),
        "arctan": lambda z: np.arctan(z),
    }[loss](z)
    return float(0.5 * f * f * np.sum(rho))


def _check(edges: Sequence[PairwiseSim3], agents: Sequence[str], reference: str) -> None:
    if len(set(agents)) != len(agents):
        raise SynchronizationError(f"agents repeat: {', '.join(agents)}")
    if reference not in agents:
        raise SynchronizationError(f"the reference {reference!r} is not among the agents ({', '.join(agents)})")
    seen = set()
    for i, e in enumerate(edges):
        if not isinstance(e, PairwiseSim3) or not isinstance(e.S_src_to_dst, Sim3):
            raise SynchronizationError(f"edge {i}: expected a PairwiseSim3 holding a Sim3, got {e!r:.80}")
        for a in (e.src, e.dst):
            if a not in agents:
                raise SynchronizationError(f"edge {e.src}->{e.dst}: unknown agent {a!r} (agents: {', '.join(agents)})")
        if e.src == e.dst:
            raise SynchronizationError(f"edge {e.src}->{e.dst}: a self-loop")
        w = e.weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w <= 0:
            raise SynchronizationError(f"edge {e.src}->{e.dst}: the weight must be finite and > 0, got {w!r}")
        if (e.src, e.dst) in seen:
            raise SynchronizationError(f"edge {e.src}->{e.dst} given twice")
        seen.add((e.src, e.dst))


# --------------------------------------------------------------------------- the entry point


def synchronize_sim3(
    edges: Sequence[PairwiseSim3],
    agents: Sequence[str],
    reference: str = "A",
    estimate_scale: bool = True,
    conf: str | Mapping[str, Any] | None = None,
) -> SyncResult:
    """Globally consistent `S_X_to_<reference>` for every agent an edge chain connects to the
    reference, robust to wrong edges (the module's docstring gives the equations; docs/METHOD.md
    §4.7.1). `conf`: a name of `confs` or settings over its "default". Bad input raises a
    SynchronizationError; wrong edges are rejected, not raised."""
    t_start = time.perf_counter()
    c = resolve_conf(confs, conf, what="synchronisation conf")
    if c["score"] not in ("count", "weight"):
        raise SynchronizationError(f"score must be 'count' or 'weight', got {c['score']!r}")
    if c["pivot"] not in ("src", "dst", "both"):
        raise SynchronizationError(f"pivot must be 'src', 'dst' or 'both', got {c['pivot']!r}")
    edges = list(edges)
    agents = list(agents)
    _check(edges, agents, reference)
    index = {a: i for i, a in enumerate(agents)}
    n, ref = len(agents), index[reference]
    names = [(e.src, e.dst) for e in edges]
    g = _Graph(edges, index, estimate_scale)
    m = len(edges)
    tnorm = np.linalg.norm(g.t, axis=1)
    L = float(np.median(tnorm)) if m else 1.0
    L = L if L > 0 else 1.0

    def consistent(log_s, R, t, idx):
        rot, tr, dls = _residuals(log_s, R, t, g, idx, c["pivot"])
        ok = (np.degrees(rot) <= c["max_rot_deg"]) & (tr / L <= c["max_trans_rel"])
        if estimate_scale:
            ok &= np.abs(dls) <= c["max_log_scale"]
        return ok

    # 1. consensus over spanning trees
    if m:
        first = _kruskal(sorted(range(m), key=lambda e: (-g.w[e], e)), g, n)
    else:
        first = []
    log_s0, R0, t0, via0 = _propagate(first, g, n, ref)
    reached = np.isfinite(log_s0)
    live = np.flatnonzero(reached[g.src] & reached[g.dst]) if m else np.zeros(0, dtype=np.int64)
    rng = np.random.default_rng(int(c["seed"]))
    best = None
    seen_trees: set[frozenset] = set()
    drawn = 0
    for k in range(int(c["max_trees"]) + 1):
        if k == 0:
            tree = first
        else:
            if len(live) <= int(reached.sum()) - 1:  # the tree is the whole graph: nothing else to draw
                break
            drawn += 1
            keys = np.log(rng.uniform(size=m)) / g.w  # log u^(1/w), the larger the earlier
            tree = _kruskal(np.argsort(-keys, kind="stable"), g, n)
        key = frozenset(tree)
        if key in seen_trees:
            continue
        seen_trees.add(key)
        sol = _propagate(tree, g, n, ref) if k else (log_s0, R0, t0, via0)
        ok = consistent(sol[0], sol[1], sol[2], live)
        cnt, wsum = int(ok.sum()), float(g.w[live][ok].sum())
        score = (cnt, wsum) if c["score"] == "count" else (wsum, cnt)
        if best is None or score > best[0]:
            best = (score, tree, sol, ok)
    assert best is not None
    _, tree, (log_s, R, t, _via), ok = best

    # 2. rejection
    kept_idx = live[ok]
    rej_idx = live[~ok]

    # 3. pose-graph optimisation when the kept edges hold a cycle
    n_reached = int(reached.sum())
    stats: dict[str, Any] = {
        "edges": m,
        "scene_scale": L,
        "trees_drawn": drawn,
        "trees_distinct": len(seen_trees),
        "tree_edges": [list(names[e]) for e in tree],
        "consensus_edges": int(len(kept_idx)),
        "consensus_weight": float(g.w[kept_idx].sum()) if len(kept_idx) else 0.0,
        "score": c["score"],
        "optimised": False,
        "iterations": 0,
        "cost_before": 0.0,
        "cost_after": 0.0,
    }
    variables = [i for i in range(n) if reached[i] and i != ref]
    if len(kept_idx) > n_reached - 1 and variables:
        log_s, R, t, info = _optimise(g, kept_idx, variables, ref, log_s, R, t, L, estimate_scale, c)
        stats.update(info, optimised=True)

    # the answer
    out: dict[str, Sim3] = {reference: Sim3.identity()}
    optimised = stats["optimised"]
    for i in variables:
        e = _via[i] if not optimised else None
        if e is not None and int(g.dst[e]) == ref and int(g.src[e]) == i and estimate_scale:
            out[agents[i]] = edges[e].S_src_to_dst  # one edge into the reference: that edge itself
        else:
            out[agents[i]] = Sim3(math.exp(log_s[i]), R[i], t[i])
    S_by_agent = [out.get(a) for a in agents]
    # residuals of every live edge against the final solution, from the returned Sim3s
    ls_f = np.array([math.log(S.scale) if S is not None else np.nan for S in S_by_agent])
    R_f = np.array([S.R if S is not None else np.full((3, 3), np.nan) for S in S_by_agent])
    t_f = np.array([S.t if S is not None else np.full(3, np.nan) for S in S_by_agent])
    residuals: dict[tuple[str, str], dict] = {}
    if len(live):
        rot, tr, dls = _residuals(ls_f, R_f, t_f, g, live, c["pivot"], true_scale=True)
        for j, e in enumerate(live):
            residuals[names[e]] = {"rot_deg": math.degrees(rot[j]), "trans": float(tr[j]), "log_scale": float(dls[j])}
    unused = sorted(set(range(m)) - set(live.tolist()))
    stats["unused"] = [list(names[e]) for e in unused]
    stats["seconds"] = time.perf_counter() - t_start
    return SyncResult(
        S_to_reference=out,
        unreached=[a for i, a in enumerate(agents) if not reached[i]],
        kept=[names[e] for e in kept_idx],
        rejected=[names[e] for e in rej_idx],
        residuals=residuals,
        stats=stats,
    )


def _optimise(g: _Graph, kept: np.ndarray, variables: list[int], ref: int, log_s, R, t, L, estimate_scale, c):
    """Step 3: least squares over the kept edges from the tree's solution; returns the new
    log-scales, rotations, translations and the stats of the solve."""
    from scipy.optimize import least_squares

    nv = len(variables)
    per = 7 if estimate_scale else 6
    R0 = R.copy()
    x0 = np.zeros(nv * per)
    for k, i in enumerate(variables):
        x0[k * per + 3 : k * per + 6] = t[i] / L
        if estimate_scale:
            x0[k * per + 6] = log_s[i]
    sw = np.sqrt(g.w[kept] / g.w[kept].mean())[:, None]
    x, y = g.src[kept], g.dst[kept]
    sig_r, sig_t, sig_s = math.radians(c["rot_sigma_deg"]), c["trans_sigma_rel"], c["log_scale_sigma"]
    vidx = np.array(variables)

    def unpack(p):
        P = p.reshape(nv, per)
        ls, RR, tt = log_s.copy(), R0.copy(), t.copy()
        RR[vidx] = rotvec_to_matrix(P[:, :3]) @ R0[vidx]
        tt[vidx] = P[:, 3:6] * L
        ls[vidx] = P[:, 6] if estimate_scale else 0.0
        return ls, RR, tt

    def fun(p):
        ls, RR, tt = unpack(p)
        r_rot = matrix_to_rotvec(np.swapaxes(RR[x], -1, -2) @ RR[y] @ g.R[kept]) / sig_r
        dt = _trans_residuals(ls, RR, tt, g, kept, c["pivot"])
        parts = [r_rot, dt / (L * sig_t)]
        if estimate_scale:
            parts.append(((ls[y] + g.log_s[kept] - ls[x]) / sig_s)[:, None])
        return (sw * np.concatenate(parts, axis=1)).ravel()

    f = float(c["loss_scale"])
    before = _robust_cost(fun(x0), c["loss"], f)
    res = least_squares(fun, x0, loss=c["loss"], f_scale=f, max_nfev=int(c["max_nfev"]), method="trf")
    ls, RR, tt = unpack(res.x)
    return ls, RR, tt, {"iterations": int(res.nfev), "cost_before": before, "cost_after": float(res.cost)}
