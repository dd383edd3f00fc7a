"""View-conditioned mask relation graph (VMRG) and its edge-aware GNN (CoRef-GS §III-C).

Inputs, per visible candidate C_i rendered alone from the querying view π^v (paper Eq.
mask_render): a binary mask M_i (H×W), its depth map D_i, and a semantic embedding (the paper's
CLIP embedding of the masked crop; here whatever embedding the caller has, e.g. the leaf's).

Node geometry (paper, the equation after Eq. relation_graph), image coordinates normalised by W
and H with pixel centres at (u + 0.5, v + 0.5):

    g_i = [c_x, c_y, d̄, x_min, y_min, x_max, y_max]

c = mask centroid, d̄ = mean of D_i over M_i, box = the mask's pixel extent ([u_min/W,
(u_max+1)/W] …). Node input = [embedding (L2-normalised), g_i], projected by an MLP to h_i.

Edge features r_ij, target i → landmark j (paper Eq. edge_geometry), exactly these 11, in order:

    Δx = c_x(i) − c_x(j), Δy = c_y(i) − c_y(j), d = √(Δx² + Δy²), Δd̄ = d̄_i − d̄_j,
    IoU = |M_i ∩ M_j| / |M_i ∪ M_j|,
    η_{i→j} = |M_i ∩ M_j| / |M_i|   (how much of i the mask of j covers),
    η_{j→i} = |M_i ∩ M_j| / |M_j|,
    sin θ, cos θ with θ = atan2(Δy, Δx) (both 0 when d = 0),
    ρ_mask = |M_i| / |M_j|,  ρ_bbox = box area(i) / box area(j).

(The paper names η "directional mask coverage" and ρ "relative mask/bounding-box area" without
formulas; the ones above are our reading.) The image y axis points down, so "left of" in the
query view is Δx < 0 and "above" in the image is Δy < 0.

Graph (paper Eq. relation_graph): nodes = visible targets ∪ visible landmarks; the scored edges
are all (i, j), i a target, j a landmark, i ≠ j. Message passing runs over every ordered pair
of distinct nodes, so a target also sees the other targets (its distractors).

GNN: an input MLP per node and per edge, then `layers` edge-conditioned message-passing layers
(ReLaGS-style): m_ij = MLP([h_i, h_j, e_ij]); e_ij ← e_ij + m_ij; h_i ← LN(h_i + MLP([h_i,
mean_j m_ij])); readout z_ij = Norm(MLP([h_i, h_j, e_ij])) in the text space. Score of an edge
for relation R (paper Eq. relation_grounding): z_ijᵀ φ_R with φ_R = Norm(Φ_text(R)); the best
edge is rejected when its score is below τ_R = 0.05. The two area ratios enter the network as
logs (a fixed input transform; `edge_features` returns the raw ratios).

Training (paper "Relation Reasoning and Offline Supervision"): a multi-positive contrastive
objective aligning z_ij with the text embeddings of the predicates that hold for (i, j), at
temperature 0.07 with 32 negatives per edge; see `contrastive_loss` for the exact form.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from coquad.errors import CoquadError
from coquad.io import atomic_write_bytes

NODE_GEOM_DIM = 7
EDGE_DIM = 11
EDGE_FEATURE_NAMES = (
    "dx",
    "dy",
    "dist",
    "d_depth",
    "iou",
    "cover_i_by_j",
    "cover_j_by_i",
    "sin",
    "cos",
    "mask_area_ratio",
    "bbox_area_ratio",
)
#: rejection threshold on the best edge score (paper implementation details)
TAU_R = 0.05
TEMPERATURE = 0.07
NEGATIVES_PER_EDGE = 32
_RATIO_COLS = (9, 10)
_FORMAT = "coquad-relation-gnn-1"


class RelationGraphError(CoquadError):
    """Malformed masks, depths, embeddings or labels, or an unreadable weights file."""


# --------------------------------------------------------------------------- features


def node_geometry(masks: np.ndarray, depths: np.ndarray | None = None) -> np.ndarray:
    """g_i = [c_x, c_y, d̄, x_min, y_min, x_max, y_max] of every mask (N, H, W) → (N, 7);
    coordinates normalised by W and H (module doc). Masks must be non-empty."""
    M = np.asarray(masks, dtype=bool)
    N, H, W = M.shape
    area = M.reshape(N, -1).sum(1)
    if np.any(area == 0):
        raise RelationGraphError(f"empty masks at {np.nonzero(area == 0)[0].tolist()}: drop invisible candidates first")
    cols, rows = M.any(1), M.any(2)  # (N, W), (N, H)
    u = (np.arange(W) + 0.5) / W
    v = (np.arange(H) + 0.5) / H
    cx = (M.sum(1) * u).sum(1) / area
    cy = (M.sum(2) * v).sum(1) / area
    x_min = cols.argmax(1) / W
    x_max = (W - cols[:, ::-1].argmax(1)) / W
    y_min = rows.argmax(1) / H
    y_max = (H - rows[:, ::-1].argmax(1)) / H
    if depths is None:
        dbar = np.zeros(N)
    else:
        D = np.asarray(depths, dtype=np.float64)
        if D.shape != M.shape:
            raise RelationGraphError(f"depths {D.shape} must match masks {M.shape}")
        dbar = np.where(M, D, 0.0).reshape(N, -1).sum(1) / area
    return np.stack([cx, cy, dbar, x_min, y_min, x_max, y_max], axis=1)


def edge_features(masks: np.ndarray, geometry: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """r_ij of the paper's Eq. edge_geometry (module doc) for node pairs (E, 2) = (i, j) → (E, 11),
    from the masks (N, H, W) and `node_geometry(masks, depths)`."""
    M = np.asarray(masks, dtype=bool).reshape(len(masks), -1).astype(np.float32)
    g = np.asarray(geometry, dtype=np.float64)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    area = M.sum(1).astype(np.float64)
    inter = np.einsum("ep,ep->e", M[i], M[j]).astype(np.float64)
    dx, dy = g[i, 0] - g[j, 0], g[i, 1] - g[j, 1]
    dist = np.hypot(dx, dy)
    safe = np.where(dist > 0, dist, 1.0)
    sin, cos = np.where(dist > 0, dy / safe, 0.0), np.where(dist > 0, dx / safe, 0.0)
    box = (g[:, 5] - g[:, 3]) * (g[:, 6] - g[:, 4])
    return np.stack(
        [
            dx,
            dy,
            dist,
            g[i, 2] - g[j, 2],
            inter / (area[i] + area[j] - inter),
            inter / area[i],
            inter / area[j],
            sin,
            cos,
            area[i] / area[j],
            box[i] / box[j],
        ],
        axis=1,
    )


@dataclass
class RelationGraph:
    """One view's relation graph. Node k is the caller's candidate `node_ids[k]`; `edges` (E, 2)
    are all ordered pairs of distinct nodes (message passing), `query_edges` the positions in
    `edges` of the target → landmark pairs that are scored."""

    node_ids: list
    node_x: np.ndarray  # (N, D_emb + 7): [embedding, g]
    geometry: np.ndarray  # (N, 7)
    edges: np.ndarray  # (E, 2) node indices
    edge_x: np.ndarray  # (E, 11)
    query_edges: np.ndarray  # (Q,) indices into edges
    is_target: np.ndarray  # (N,) bool
    is_landmark: np.ndarray  # (N,) bool

    @property
    def num_nodes(self) -> int:
        return len(self.node_ids)

    def edge_position(self, i: int, j: int) -> int:
        """Index in `edges` of node pair (i, j)."""
        hit = np.nonzero((self.edges[:, 0] == i) & (self.edges[:, 1] == j))[0]
        if len(hit) == 0:
            raise RelationGraphError(f"no edge ({i}, {j})")
        return int(hit[0])


def build_relation_graph(
    masks: np.ndarray,
    depths: np.ndarray | None,
    embeddings: np.ndarray,
    is_target: Sequence[bool],
    is_landmark: Sequence[bool],
    node_ids: Sequence | None = None,
    min_pixels: int = 1,
) -> RelationGraph:
    """The VMRG of one view from per-candidate masks (N, H, W) bool (M_i = α_i > τ_α), depths
    (N, H, W) (or None), embeddings (N, D) and the target/landmark flags (a candidate may be
    both). Candidates with fewer than `min_pixels` mask pixels are not visible and are dropped."""
    M = np.asarray(masks, dtype=bool)
    if M.ndim != 3:
        raise RelationGraphError(f"masks must be (N, H, W), got {M.shape}")
    N = len(M)
    E = np.asarray(embeddings, dtype=np.float64)
    if E.ndim != 2 or len(E) != N:
        raise RelationGraphError(f"embeddings must be (N, D) with N = {N} candidates, got {E.shape}")
    tgt, lmk = np.asarray(is_target, bool).reshape(-1), np.asarray(is_landmark, bool).reshape(-1)
    if len(tgt) != N or len(lmk) != N:
        raise RelationGraphError("the target and landmark flags must have one entry per candidate")
    ids = list(range(N)) if node_ids is None else list(node_ids)
    if len(ids) != N:
        raise RelationGraphError("node_ids must have one entry per candidate")
    keep = np.nonzero(M.reshape(N, -1).sum(1) >= max(1, min_pixels))[0]
    M, tgt, lmk, E = M[keep], tgt[keep], lmk[keep], E[keep]
    D = None if depths is None else np.asarray(depths, dtype=np.float64)[keep]
    ids = [ids[k] for k in keep]
    n = len(keep)
    geom = node_geometry(M, D) if n else np.zeros((0, NODE_GEOM_DIM))
    E = E / np.maximum(np.linalg.norm(E, axis=1, keepdims=True), 1e-12)
    node_x = np.concatenate([E, geom], axis=1).astype(np.float32)
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    off = ii != jj
    pairs = np.stack([ii[off], jj[off]], axis=1)
    edge_x = edge_features(M, geom, pairs).astype(np.float32) if len(pairs) else np.zeros((0, EDGE_DIM), np.float32)
    query = np.nonzero(tgt[pairs[:, 0]] & lmk[pairs[:, 1]])[0] if len(pairs) else np.zeros(0, np.int64)
    return RelationGraph(ids, node_x, geom, pairs.astype(np.int64), edge_x, query.astype(np.int64), tgt, lmk)


# --------------------------------------------------------------------------- network


def _mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.ReLU(), nn.Linear(d_hidden, d_out))


class _EdgeConv(nn.Module):
    """One edge-conditioned message-passing layer (module doc)."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.msg = _mlp(3 * hidden, hidden, hidden)
        self.upd = _mlp(2 * hidden, hidden, hidden)
        self.norm_h = nn.LayerNorm(hidden)
        self.norm_e = nn.LayerNorm(hidden)

    def forward(self, h: torch.Tensor, e: torch.Tensor, src: torch.Tensor, dst: torch.Tensor):
        m = self.msg(torch.cat([h[src], h[dst], e], dim=1))
        agg = torch.zeros_like(h).index_add_(0, src, m)
        cnt = torch.zeros(len(h), 1, dtype=h.dtype).index_add_(0, src, torch.ones(len(src), 1, dtype=h.dtype))
        agg = agg / cnt.clamp(min=1.0)
        return self.norm_h(h + self.upd(torch.cat([h, agg], dim=1))), self.norm_e(e + m)


class RelationGNN(nn.Module):
    """Edge-aware GNN of the module doc: edge embeddings z_ij (E, text_dim), L2-normalised."""

    def __init__(self, embed_dim: int, text_dim: int, hidden: int = 64, layers: int = 2) -> None:
        super().__init__()
        if not 1 <= layers <= 4:
            raise RelationGraphError(f"layers must be 1–4, got {layers}")
        self.config = {
            "embed_dim": int(embed_dim),
            "text_dim": int(text_dim),
            "hidden": int(hidden),
            "layers": int(layers),
        }
        self.node_in = _mlp(embed_dim + NODE_GEOM_DIM, hidden, hidden)
        self.edge_in = _mlp(EDGE_DIM, hidden, hidden)
        self.convs = nn.ModuleList(_EdgeConv(hidden) for _ in range(layers))
        self.out = _mlp(3 * hidden, hidden, text_dim)

    @staticmethod
    def _edge_input(edge_x: torch.Tensor) -> torch.Tensor:
        e = edge_x.clone()
        e[:, _RATIO_COLS] = torch.log(e[:, _RATIO_COLS].clamp(min=1e-6))
        return e

    def forward(self, node_x: torch.Tensor, edges: torch.Tensor, edge_x: torch.Tensor) -> torch.Tensor:
        src, dst = edges[:, 0], edges[:, 1]
        h = self.node_in(node_x)
        e = self.edge_in(self._edge_input(edge_x))
        for conv in self.convs:
            h, e = conv(h, e, src, dst)
        z = self.out(torch.cat([h[src], h[dst], e], dim=1))
        return nn.functional.normalize(z, dim=1)


def collate(graphs: Sequence[RelationGraph]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, np.ndarray]:
    """Disjoint union of graphs: (node_x, edges, edge_x, edge offsets (len+1,))."""
    nodes, edges, ex, offs = [], [], [], [0]
    n0 = 0
    for g in graphs:
        nodes.append(g.node_x)
        edges.append(g.edges + n0)
        ex.append(g.edge_x)
        n0 += g.num_nodes
        offs.append(offs[-1] + len(g.edges))
    return (
        torch.from_numpy(np.concatenate(nodes)).float(),
        torch.from_numpy(np.concatenate(edges)).long(),
        torch.from_numpy(np.concatenate(ex)).float(),
        np.asarray(offs),
    )


def edge_embeddings(model: RelationGNN, graph: RelationGraph) -> np.ndarray:
    """z_ij of every edge of `graph` (E, text_dim)."""
    if len(graph.edges) == 0:
        return np.zeros((0, model.config["text_dim"]), np.float32)
    model.eval()
    with torch.no_grad():
        nx, ed, ex, _ = collate([graph])
        return model(nx, ed, ex).numpy()


@dataclass
class Grounding:
    """The answer of `ground_relation`: the chosen target and landmark (graph node indices and
    the caller's ids), its score, and every query edge's score."""

    target: int | None
    landmark: int | None
    target_id: object
    landmark_id: object
    score: float
    edge_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rejected: bool = False


def ground_relation(model: RelationGNN, graph: RelationGraph, phi_R: np.ndarray, tau_R: float = TAU_R) -> Grounding:
    """(i*, j*) = argmax over target→landmark edges of z_ijᵀ φ_R (paper Eq. relation_grounding),
    rejected (target None) when the best score is below τ_R or there is no edge."""
    phi = np.asarray(phi_R, dtype=np.float64).reshape(-1)
    phi = phi / max(np.linalg.norm(phi), 1e-12)
    if len(graph.query_edges) == 0:
        return Grounding(None, None, None, None, float("-inf"), np.zeros(0), True)
    z = edge_embeddings(model, graph)[graph.query_edges].astype(np.float64)
    s = z @ phi
    k = int(np.argmax(s))
    i, j = (int(v) for v in graph.edges[graph.query_edges[k]])
    if s[k] < tau_R:
        return Grounding(None, None, None, None, float(s[k]), s, True)
    return Grounding(i, j, graph.node_ids[i], graph.node_ids[j], float(s[k]), s, False)


# --------------------------------------------------------------------------- training


@dataclass
class RelationSample:
    """A training graph and its labels: `positives[(id_i, id_j)]` = the predicate names that hold
    for candidate id_i (as the target) and id_j (as the landmark), ids as in `graph.node_ids`.
    Edges without an entry hold no predicate and serve only as negatives."""

    graph: RelationGraph
    positives: Mapping[tuple, Sequence[str]]


def _label_matrix(graph: RelationGraph, positives: Mapping[tuple, Sequence[str]], names: list[str]) -> np.ndarray:
    col = {n: k for k, n in enumerate(names)}
    pos = {nid: k for k, nid in enumerate(graph.node_ids)}
    Y = np.zeros((len(graph.edges), len(names)), bool)
    for (a, b), preds in positives.items():
        if a not in pos or b not in pos:
            continue  # a candidate that is not visible in this view
        e = graph.edge_position(pos[a], pos[b])
        for p in preds:
            if p not in col:
                raise RelationGraphError(f"predicate {p!r} has no text embedding")
            Y[e, col[p]] = True
    return Y


def contrastive_loss(
    z: torch.Tensor,
    phi: torch.Tensor,
    Y: torch.Tensor,
    negatives: int = NEGATIVES_PER_EDGE,
    temperature: float = TEMPERATURE,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Multi-positive contrastive loss over edge embeddings z (E, D), predicate text embeddings
    phi (R, D) (both unit) and labels Y (E, R) bool.

    For every positive (e, r) (predicate r holds for edge e), with s(e, r) = z_eᵀ φ_r / T:

        L_er = −s(e, r) + log[ exp s(e, r) + Σ_{r' ∉ P_e} exp s(e, r') + Σ_{k=1}^{32} exp s(e_k, r) ]

    where P_e is e's set of positive predicates (its other positives are neither in the
    numerator nor among the negatives — the multi-positive part), and e_1 … e_32 are edges of
    the batch for which r does not hold, drawn uniformly with replacement (the 32 negatives per
    edge). The mean over all positives is returned; 0 when there is none.
    """
    s = z @ phi.T / temperature  # (E, R)
    pe, pr = torch.nonzero(Y, as_tuple=True)
    if len(pe) == 0:
        return s.sum() * 0.0
    # predicate negatives: e's row without its other positives
    row = s[pe]  # (P, R)
    other_pos = Y[pe].clone()
    other_pos[torch.arange(len(pe)), pr] = False
    row = row.masked_fill(other_pos, float("-inf"))
    # edge negatives: per positive, `negatives` edges lacking r
    neg_ok = ~Y[:, pr].T  # (P, E)
    has = neg_ok.any(1)
    w = torch.where(has[:, None], neg_ok.float(), torch.ones_like(neg_ok, dtype=torch.float))
    idx = torch.multinomial(w, negatives, replacement=True, generator=generator)  # (P, K)
    edge_neg = s[idx, pr[:, None]]
    edge_neg = edge_neg.masked_fill(~has[:, None], float("-inf"))
    logits = torch.cat([row, edge_neg], dim=1)
    return (torch.logsumexp(logits, dim=1) - s[pe, pr]).mean()


def train_relation_gnn(
    samples: Sequence[RelationSample],
    predicate_embeddings: Mapping[str, np.ndarray],
    *,
    model: RelationGNN | None = None,
    hidden: int = 64,
    layers: int = 2,
    epochs: int = 30,
    lr: float = 1e-3,
    batch_graphs: int = 16,
    negatives: int = NEGATIVES_PER_EDGE,
    temperature: float = TEMPERATURE,
    seed: int = 0,
    progress: bool = False,
) -> tuple[RelationGNN, list[float]]:
    """Train (or fine-tune `model`) with `contrastive_loss` on labelled graphs; returns the model
    (in eval mode) and the mean loss of each epoch. `predicate_embeddings[name]` = Φ_text of the
    predicate's phrase (use `relation_text(name)` with the encoder used at query time)."""
    samples = [s for s in samples if len(s.graph.edges)]
    if not samples:
        raise RelationGraphError("no training graph has an edge")
    names = sorted(predicate_embeddings)
    phi_np = np.stack([np.asarray(predicate_embeddings[n], np.float64).reshape(-1) for n in names])
    phi = torch.from_numpy(phi_np / np.linalg.norm(phi_np, axis=1, keepdims=True)).float()
    emb_dim = samples[0].graph.node_x.shape[1] - NODE_GEOM_DIM
    if any(s.graph.node_x.shape[1] != emb_dim + NODE_GEOM_DIM for s in samples):
        raise RelationGraphError("all training graphs must have the same node embedding width")
    torch.manual_seed(seed)
    if model is None:
        model = RelationGNN(emb_dim, phi.shape[1], hidden, layers)
    elif model.config["text_dim"] != phi.shape[1] or model.config["embed_dim"] != emb_dim:
        raise RelationGraphError("the model's embedding widths do not match the data")
    labels = [torch.from_numpy(_label_matrix(s.graph, s.positives, names)) for s in samples]
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    history = []
    it = range(epochs)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="relation GNN", unit="epoch")
    model.train()
    for _ in it:
        order = rng.permutation(len(samples))
        losses = []
        for b in range(0, len(order), batch_graphs):
            batch = [int(k) for k in order[b : b + batch_graphs]]
            nx, ed, ex, _ = collate([samples[k].graph for k in batch])
            Y = torch.cat([labels[k] for k in batch])
            loss = contrastive_loss(model(nx, ed, ex), phi, Y, negatives, temperature, gen)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        history.append(float(np.mean(losses)))
    model.eval()
    return model, history


#: The text embedded for each relation name (φ_R at query time and in training).
RELATION_TEXT = {
    "left_of": "left of",
    "right_of": "right of",
    "in_front_of": "in front of",
    "behind": "behind",
    "on": "on top of",
    "above": "above",
    "beneath": "beneath",
    "inside": "inside",
    "next_to": "next to",
    "far_from": "far from",
    "higher_than": "higher than",
    "lower_than": "lower than",
    "bigger_than": "bigger than",
    "smaller_than": "smaller than",
    "between": "between",
    "closest_to": "closest to",
    "farthest_from": "farthest from",
}


def relation_text(name: str) -> str:
    """The phrase whose text embedding stands for relation `name`."""
    try:
        return RELATION_TEXT[name]
    except KeyError:
        raise RelationGraphError(f"unknown relation {name!r}; known: {', '.join(RELATION_TEXT)}") from None


# --------------------------------------------------------------------------- weights


def save_relation_gnn(model: RelationGNN, path: str | Path, meta: Mapping | None = None) -> None:
    """Write the weights and config (plus optional JSON-able `meta`, e.g. the text encoder's name)."""
    buf = io.BytesIO()
    torch.save(
        {"format": _FORMAT, "config": model.config, "state_dict": model.state_dict(), "meta": dict(meta or {})}, buf
    )
    atomic_write_bytes(path, buf.getvalue())


def load_relation_gnn(path: str | Path) -> tuple[RelationGNN, dict]:
    """(model in eval mode, meta) from `save_relation_gnn`'s file."""
    try:
        blob = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception as e:
        raise RelationGraphError(f"cannot read relation GNN weights {path}: {e}") from None
    if not isinstance(blob, dict) or blob.get("format") != _FORMAT:
        raise RelationGraphError(f"{path} is not a relation GNN weights file ({_FORMAT})")
    model = RelationGNN(**blob["config"])
    model.load_state_dict(blob["state_dict"])
    return model.eval(), dict(blob.get("meta", {}))


__all__ = [
    "EDGE_DIM",
    "EDGE_FEATURE_NAMES",
    "Grounding",
    "NEGATIVES_PER_EDGE",
    "NODE_GEOM_DIM",
    "RELATION_TEXT",
    "RelationGNN",
    "RelationGraph",
    "RelationGraphError",
    "RelationSample",
    "TAU_R",
    "TEMPERATURE",
    "build_relation_graph",
    "collate",
    "contrastive_loss",
    "edge_embeddings",
    "edge_features",
    "ground_relation",
    "load_relation_gnn",
    "node_geometry",
    "relation_text",
    "save_relation_gnn",
    "train_relation_gnn",
]
