"""Referring: shared semantics on leaf instances, candidate retrieval, cross-map fusion and
view-conditioned relation grounding (CoRef-GS §III-C and the association of §III-D).

Stages (each a function; `answer_scene` composes them):

1. `semantic_map` — every leaf instance of an agent's map gets a semantic embedding: the mean
   visual-head embedding (`methods.corefgs.visual`) of the masked crops of the 2D segments it is
   lifted from, over the agent's mapping frames (OpenGaussian's 2D–3D association, Eq. 5, with
   the segment a leaf dominates standing in for the IoU×feature match), plus its mean instance
   feature, centroid and box.
2. `fuse_maps` — cross-map association (`association.associate`, the paper's affinity and
   thresholds) gives global identities; the fused map is A's Gaussians ∪ S·B's (paper Eq.
   fused_map), nothing averaged or retrained.
3. `retrieve` — relevancy (LangSplat) of each instance to the parsed target phrase against the
   canonical negatives; instances with rel ≥ τ_rel grouped into object candidates by instance-
   feature affinity ≥ τ_inst (and touching boxes); best first.
4. `render_candidate` — each candidate rendered from the query view alone (amodal mask =
   α > τ_α, its depth); a candidate is in view when its mask is not empty.
5. `answer_query` — attribute-only queries take the most relevant in-view target; unary ones
   (`UNARY_RELATIONS`: leftmost, 2nd from the right, closest to me, to my left, biggest, …) rank
   the in-view targets by their 3D centroids in the query camera (x right, z forward) or their
   box volumes (`_unary_choice`, no landmark, no GNN); relational ones build the view-conditioned
   relation graph over in-view targets ∪ landmarks (`relation_graph.build_relation_graph`, node
   embeddings from masked crops of the query image) and take the best target→landmark edge of
   the GNN (paper Eq. relation_grounding), rejected below τ_R (then: the most relevant target);
   between / closest_to / farthest_from by 3D centroids (`_geometric_choice`). A negated query
   ("the chair not next to the table") takes the target whose best edge score to the most
   relevant in-view landmark is lowest (`_negated_choice`; the geometric relations: the
   opposite choice). The answer is the candidate's amodal mask.

Only public inputs are read: the agents' frames, depth, masks2d, poses, query-view images and
poses, and queries.json.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from coquad.confs import resolve_conf
from coquad.errors import CoquadError
from coquad.geometry import SE3, Sim3, invert_T, transform_points
from coquad.relations import UNARY_RELATIONS as _UNARY
from methods.corefgs.rgb_track import usable_frames

confs = {
    "default": {
        "embed_frame_stride": 4,  # frames whose segments give leaf embeddings
        "min_segment_pixels": 150,
        "segment_leaf_frac": 0.6,  # a segment is a leaf's when ≥ 60 % of its visible Gaussians are
        "segment_min_gaussians": 8,
        "tau_rel": 0.4,  # paper: high-confidence leaves
        "tau_inst": 0.9,  # paper: instance-feature affinity for grouping leaves
        "group_gap_m": 0.05,  # grouped leaves must also touch (box gap ≤ 5 cm)
        "tau_alpha": 0.4,  # paper: mask = rendered opacity > 0.4
        "tau_R": 0.05,  # paper: relation rejection
        "max_candidates": 6,
        "select_scale": 0.25,  # candidates compared at quarter resolution (160×120)
        "mask_scale": 0.5,  # the chosen candidate's mask rendered at half resolution, α upsampled
        "silhouette_sigma": 0.45,  # splat σ × 0.45 for silhouettes (see `_silhouette`)
        "min_visible_pixels": 4,  # in-view test, at select scale
        "relevancy_weight": 0.5,  # edge score + w·(cos_target + cos_landmark)
        # unary / negated queries rank the targets of the named class only: in-view candidates
        # within this cosine of the best one (a "chair" query retrieves tables at rel ≥ τ_rel too)
        "class_cos_margin": 0.2,
        "policy": "corefgs",  # or a referring baseline's rule: see POLICIES
    },
}
confs["fast"] = {**confs["default"], "embed_frame_stride": 8, "mask_scale": 0.25}
DEFAULT_CONF = "default"
SETTINGS = ("A", "B", "fused")
#: How the answer is chosen among the retrieved candidates. "corefgs": the method (relation graph
#: and GNN); the others are the referring baselines on the same maps, semantics and candidates:
#: "semantic-only" the most relevant in-view target (no relation reasoning), "nearest-landmark"
#: the in-view target whose 3D centroid is nearest the most relevant landmark, "random-candidate"
#: a uniformly drawn in-view target (seeded by the query text and view).
POLICIES = ("corefgs", "semantic-only", "nearest-landmark", "random-candidate")
#: Relations without a landmark (coquad.relations.UNARY_RELATIONS), chosen among the in-view
#: targets from their geometry in the query camera (`_unary_choice`).
UNARY_RELATIONS = tuple(_UNARY)

EmbedFn = Callable[[np.ndarray, np.ndarray, "np.ndarray | None", np.ndarray], np.ndarray]


class ReferringError(CoquadError):
    """Inputs the referring stage cannot use (no leaves, widths that differ, an unknown view)."""


# --------------------------------------------------------------------------- maps with semantics


@dataclass
class MapInstance:
    """One object instance of a semantic map: a leaf (local maps) or a global identity (fused).
    `members` are (agent, leaf_id) pairs; `index` its Gaussians in the map's `gmap`."""

    key: str
    members: list[tuple[str, int]]
    index: np.ndarray
    embedding: np.ndarray
    instance_feat: np.ndarray
    centroid: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray


@dataclass
class SemanticMap:
    """Gaussians in one frame (`gmap.frame`) with their object instances."""

    gmap: object  # GaussianMap
    instances: list[MapInstance]

    @property
    def frame(self) -> str:
        return self.gmap.frame

    def transformed(self, S: Sim3, frame: str) -> SemanticMap:
        """The same map moved by S into `frame` (means, covariances, centroids and boxes)."""
        from methods.corefgs.association import transform_box

        inst = []
        for m in self.instances:
            lo, hi = transform_box(S, m.box_min, m.box_max)
            inst.append(
                MapInstance(
                    m.key, list(m.members), m.index, m.embedding, m.instance_feat, S.apply(m.centroid[None])[0], lo, hi
                )
            )
        return SemanticMap(self.gmap.transformed(S, frame), inst)


def _unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def _summary(key, members, index, gmap, emb) -> MapInstance:
    pts = gmap.means[index].astype(np.float64)
    lo, hi = np.percentile(pts, (5.0, 95.0), axis=0)
    f = _unit(gmap.instance_feats[index].astype(np.float64)).mean(0)
    return MapInstance(key, members, index, _unit(emb), _unit(f), np.median(pts, axis=0), lo, hi)


def leaf_embeddings(
    gmap, scene, agent: str, embed_fn: EmbedFn, conf: dict, record: list | None = None
) -> dict[int, np.ndarray]:
    """Leaf id → mean crop embedding over the segments it dominates (stage 1). `record`: a list
    that gets one (agent, frame, leaf id, segment area in pixels, embedding) per segment used."""
    from methods.corefgs import lifting

    lconf = resolve_conf(lifting.confs, what="lifting conf")
    K = np.asarray(scene.camera(agent).K, float)
    frames = usable_frames(scene, agent, range(0, len(scene.timestamps(agent)), conf["embed_frame_stride"]))
    acc: dict[int, np.ndarray] = {}
    wsum: dict[int, float] = {}
    traj = scene.poses(agent)
    for i in frames:
        seg = scene.masks2d(agent, i)
        depth = scene.depth_m(agent, i)
        p = lifting.project_visible(
            gmap.means, traj.pose(i).matrix(), K, depth, seg, lconf["depth_tol_m"], lconf["depth_tol_rel"], i
        )
        leaf = gmap.leaf_ids[p.index]
        owners, masks = [], []
        ids, area = np.unique(seg, return_counts=True)
        for s, a in zip(ids.tolist(), area.tolist()):
            if s == 0 or a < conf["min_segment_pixels"]:
                continue
            lv = leaf[p.segment == s]
            lv = lv[lv >= 0]
            if len(lv) < conf["segment_min_gaussians"]:
                continue
            vals, cnt = np.unique(lv, return_counts=True)
            k = int(cnt.argmax())
            if cnt[k] < conf["segment_leaf_frac"] * len(lv):
                continue
            owners.append((int(vals[k]), float(a)))
            masks.append(seg == s)
        if not masks:
            continue
        E = np.asarray(embed_fn(scene.rgb(agent, i), np.stack(masks), depth, K), np.float64)
        for (lid, a), e in zip(owners, E):
            if record is not None:
                record.append((agent, i, lid, a, e))
            w = math.sqrt(a)
            acc[lid] = acc.get(lid, 0.0) + w * _unit(e)
            wsum[lid] = wsum.get(lid, 0.0) + w
    return {lid: _unit(acc[lid] / wsum[lid]) for lid in acc}


def semantic_map(gmap, scene, agent: str, embed_fn: EmbedFn, conf: dict | str = DEFAULT_CONF) -> SemanticMap:
    """An agent's map with one instance per embedded leaf, in the map's own frame (stage 1)."""
    conf = resolve_conf(confs, conf, DEFAULT_CONF, "referring conf")
    return semantic_map_from_embeddings(gmap, agent, leaf_embeddings(gmap, scene, agent, embed_fn, conf))


def semantic_map_from_embeddings(gmap, agent: str, emb: dict[int, np.ndarray]) -> SemanticMap:
    """An agent's map with one instance per leaf of `emb` (leaf id → embedding), in the map's frame."""
    inst = []
    for lid in sorted(emb):
        index = np.nonzero(gmap.leaf_ids == lid)[0]
        if len(index):
            inst.append(_summary(f"{agent}:{lid}", [(agent, lid)], index, gmap, emb[lid]))
    return SemanticMap(gmap, inst)


@dataclass
class Fusion:
    fused: SemanticMap
    matches: list[tuple[int, int, float]]
    stats: dict = field(default_factory=dict)


def fuse_maps(map_A: SemanticMap, map_B: SemanticMap, S_B_to_A: Sim3, associate: bool = True) -> Fusion:
    """Stage 2: global identities by the paper's association, fused map = A ∪ S·B in A's frame.
    `associate=False` is the ablation without instance fusion (every leaf its own identity)."""
    from methods.corefgs.association import LeafSummary, fuse_identities
    from methods.corefgs.association import associate as greedy

    def leaves(m: SemanticMap):
        return [
            LeafSummary(k, x.embedding, x.centroid, x.box_min, x.box_max, len(x.index))
            for k, x in enumerate(m.instances)
        ]

    lA, lB = leaves(map_A), leaves(map_B)
    matches = greedy(lA, lB, S_B_to_A) if associate and lA and lB else []
    ids = fuse_identities(lA, lB, matches)
    B_in_A = map_B.transformed(S_B_to_A, map_A.frame)
    gmap = map_A.gmap.concat(B_in_A.gmap)
    gmap.frame = map_A.frame
    offset = len(map_A.gmap)
    inst = []
    for g, members in ids.members.items():
        idx, embs, mem = [], [], []
        for side, k in members:
            src = map_A.instances[k] if side == "A" else B_in_A.instances[k]
            idx.append(src.index if side == "A" else src.index + offset)
            embs.append(src.embedding)
            mem += src.members
        index = np.concatenate(idx)
        inst.append(_summary(f"G:{g}", mem, index, gmap, np.mean(embs, axis=0)))
    return Fusion(
        SemanticMap(gmap, inst),
        matches,
        {"matched": len(matches), "instances_A": len(lA), "instances_B": len(lB), "global": ids.num_global},
    )


# --------------------------------------------------------------------------- retrieval


@dataclass
class Candidate:
    """An object candidate: instances of a semantic map grouped (stage 3), its relevancy and the
    cosine to the query phrase (the ranking: relevancy saturates at 1 for every near-synonym)."""

    instances: list[int]
    relevancy: float
    cosine: float


def group_leaves(smap: SemanticMap, chosen: Sequence[int], tau_inst: float, gap_m: float) -> list[list[int]]:
    """Connected groups of instances whose mean instance features have cosine ≥ τ_inst and whose
    boxes are within `gap_m` of each other (union–find over the chosen instances)."""
    chosen = list(chosen)
    parent = {c: c for c in chosen}

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a_pos, a in enumerate(chosen):
        for b in chosen[a_pos + 1 :]:
            ia, ib = smap.instances[a], smap.instances[b]
            gap = np.maximum(0.0, np.maximum(ia.box_min - ib.box_max, ib.box_min - ia.box_max))
            if float(ia.instance_feat @ ib.instance_feat) >= tau_inst and float(np.linalg.norm(gap)) <= gap_m:
                parent[find(b)] = find(a)
    groups: dict = {}
    for c in chosen:
        groups.setdefault(find(c), []).append(c)
    return list(groups.values())


def retrieve(smap: SemanticMap, rel: np.ndarray, cos: np.ndarray, conf: dict) -> list[Candidate]:
    """Stage 3 from per-instance relevancies and cosines: candidates best first by cosine (at
    least the best instance, when nothing reaches τ_rel)."""
    rel, cos = np.asarray(rel, np.float64), np.asarray(cos, np.float64)
    if len(rel) == 0:
        return []
    chosen = [int(i) for i in np.nonzero(rel >= conf["tau_rel"])[0]]
    if not chosen:
        chosen = [int(np.argmax(cos))]
    groups = group_leaves(smap, chosen, conf["tau_inst"], conf["group_gap_m"])
    cands = [Candidate(sorted(g), float(rel[g].max()), float(cos[g].max())) for g in groups]
    cands.sort(key=lambda c: (-c.cosine, c.instances[0]))
    return cands[: conf["max_candidates"]]


# --------------------------------------------------------------------------- rendering


@dataclass
class CandidateView:
    """A candidate seen from the query view at selection resolution: amodal α, mask and the
    depth inside it."""

    alpha: np.ndarray
    mask: np.ndarray
    depth: np.ndarray


def view_camera(K: np.ndarray, width: int, height: int, T_F_C: np.ndarray, scale: float):
    """The rasterizer camera of a query view (camera-to-map-frame pose T_F_C) at `scale`."""
    from methods.corefgs.rasterizer import Camera

    return Camera.from_opencv(K, width, height, np.linalg.inv(T_F_C)).scaled(scale)


def _silhouette(smap: SemanticMap, index: np.ndarray, cam, conf: dict):
    """Render a candidate's Gaussians alone with their σ × `silhouette_sigma`.

    Seeded Gaussians are isotropic with σ = one 4×4-pixel block at the seeding distance, so a
    silhouette at α > τ_α is dilated by ≈ 1.2 σ on every side; thinner splats keep the colour-
    and depth-fitted centres and draw the outline where the surface is. Chosen on the train split
    (train/T01, true transform, best instance per query): amodal IoU 0.70 / 0.73 / 0.74 / 0.73 at
    σ × 0.25 / 0.35 / 0.45 / 0.6 (and ≈ 0.38 at σ × 1 on a sim scene)."""
    from methods.corefgs.rasterizer import render_map

    sub = smap.gmap.subset(index)
    sub.log_scales = (sub.log_scales + np.float32(math.log(conf["silhouette_sigma"]))).astype(np.float32)
    return render_map(sub, cam, features=np.zeros((len(index), 1), np.float32))


def render_candidate(smap: SemanticMap, group: Sequence[int], cam, conf: dict) -> CandidateView:
    """Stage 4 for one candidate at selection resolution: rendered alone, its mask α > τ_α and
    its depth. The mask is amodal (paper Eq. mask_render): a target may be hidden in the query
    view by something else — the benchmark's masks are amodal, and cooperative targets often
    are occluded for the asking robot."""
    index = np.concatenate([smap.instances[i].index for i in group])
    r = _silhouette(smap, index, cam, conf)
    a, d = r.alpha.numpy(), r.depth.numpy()
    mask = a > conf["tau_alpha"]
    return CandidateView(a, mask, np.where(mask, d, 0.0))


def candidate_mask(
    smap: SemanticMap, group: Sequence[int], K: np.ndarray, width: int, height: int, T_F_C: np.ndarray, conf: dict
) -> np.ndarray:
    """The answer mask: the candidate's amodal α > τ_α, rendered at `mask_scale` and upsampled."""
    import cv2

    cam = view_camera(K, width, height, T_F_C, conf["mask_scale"])
    index = np.concatenate([smap.instances[i].index for i in group])
    a = _silhouette(smap, index, cam, conf).alpha.numpy()
    if (width, height) != (cam.width, cam.height):
        a = cv2.resize(a, (width, height), interpolation=cv2.INTER_LINEAR)
    return a > conf["tau_alpha"]


# --------------------------------------------------------------------------- answering


@dataclass
class Models:
    """What answering needs: the text encoder, the crop embedder, the relation GNN (or None)."""

    encoder: object
    embed_fn: EmbedFn
    gnn: object | None = None

    def __post_init__(self) -> None:
        from methods.corefgs.relevancy import RelevancyScorer

        self.scorer = RelevancyScorer(self.encoder)


@dataclass
class Answer:
    mask: np.ndarray  # (H, W) bool, full resolution
    target: list[int] | None  # instance indices of the chosen candidate
    how: str  # "relation", "negated", "geometric", "relevancy", "rejected", "fallback", "none", …
    score: float = float("nan")


def _cos(phi: np.ndarray, encoder, text: str) -> np.ndarray:
    return _unit(phi) @ _unit(encoder.encode([text])[0])


def answer_query(
    smap: SemanticMap,
    text: str,
    rgb: np.ndarray,
    K: np.ndarray,
    T_F_C: np.ndarray,
    models: Models,
    conf: dict,
    cache: dict | None = None,
) -> Answer:
    """Stage 5 for one query seen from a view with camera-to-map pose T_F_C."""
    from methods.corefgs.parse import parse_query
    from methods.corefgs.relation_graph import build_relation_graph, ground_relation, relation_text

    H, W = rgb.shape[:2]
    empty = np.zeros((H, W), bool)
    if not smap.instances:
        return Answer(empty, None, "none")
    parsed = parse_query(text)
    phi = np.stack([m.embedding for m in smap.instances])
    target_text = parsed.target_phrase or "object"
    targets = retrieve(smap, models.scorer.score(phi, target_text), _cos(phi, models.encoder, target_text), conf)
    cache = {} if cache is None else cache

    cam = view_camera(K, W, H, T_F_C, conf["select_scale"])

    def views(cands: list[Candidate]) -> list[CandidateView]:
        for c in cands:
            k = tuple(c.instances)
            if k not in cache:
                cache[k] = render_candidate(smap, c.instances, cam, conf)
        return [cache[tuple(c.instances)] for c in cands]

    def answer(k_or_cand, how: str, score: float = float("nan")) -> Answer:
        c = k_or_cand
        key = ("mask",) + tuple(c.instances)
        if key not in cache:
            cache[key] = candidate_mask(smap, c.instances, K, W, H, T_F_C, conf)
        return Answer(cache[key], c.instances, how, score)

    t_views = views(targets)
    vis_t = [k for k, v in enumerate(t_views) if v.mask.sum() >= conf["min_visible_pixels"]]
    if not vis_t:
        # no candidate in the view: the most relevant one's (empty or nearly) mask
        if not targets:
            return Answer(empty, None, "none")
        return answer(targets[0], "fallback")
    best_rel = vis_t[0]  # candidates are sorted by cosine to the phrase
    rel_name = parsed.relation
    policy = conf.get("policy", "corefgs")
    if policy not in POLICIES:
        raise ReferringError(f"unknown policy {policy!r} (have {', '.join(POLICIES)})")
    # the parser's ordinal / negation (getattr: a ParsedQuery without them reads as neither)
    ordinal = getattr(parsed, "ordinal", None)
    negated = bool(getattr(parsed, "negated", False)) and policy == "corefgs"
    if policy == "random-candidate":
        import zlib

        rng = np.random.default_rng(zlib.crc32(f"{text}|{np.round(T_F_C, 3).tobytes().hex()}".encode()))
        return answer(targets[vis_t[int(rng.integers(len(vis_t)))]], "random")
    if policy == "semantic-only" or (policy == "nearest-landmark" and parsed.landmark_phrase is None):
        return answer(targets[best_rel], "relevancy", targets[best_rel].cosine)
    if policy == "corefgs" and rel_name in UNARY_RELATIONS:
        pool = _class_pool(targets, vis_t, conf.get("class_cos_margin", 0.2))
        cen_C, vol = _candidate_geometry(smap, [targets[k] for k in pool], T_F_C)
        return answer(targets[pool[_unary_choice(cen_C, vol, rel_name, ordinal)]], "geometric")
    if rel_name is None or parsed.landmark_phrase is None:
        return answer(targets[best_rel], "relevancy", targets[best_rel].cosine)
    landmarks = retrieve(
        smap, models.scorer.score(phi, parsed.landmark_phrase), _cos(phi, models.encoder, parsed.landmark_phrase), conf
    )
    l_views = views(landmarks)
    vis_l = [k for k, v in enumerate(l_views) if v.mask.sum() >= conf["min_visible_pixels"]]
    if policy == "nearest-landmark":
        k = _geometric_choice(smap, targets, vis_t, landmarks, vis_l or list(range(len(landmarks))), "closest_to")
        return answer(targets[best_rel if k is None else k], "nearest-landmark")
    # "the chair not next to the table" is chosen among the named class only
    pool = _class_pool(targets, vis_t, conf.get("class_cos_margin", 0.2)) if negated else vis_t
    if not vis_l or rel_name in ("between", "closest_to", "farthest_from") or models.gnn is None:
        choice = _geometric_choice(smap, targets, pool, landmarks, vis_l, rel_name, negated)
        k = best_rel if choice is None else choice
        return answer(targets[k], "geometric" if choice is not None else "fallback")
    # nodes: in-view targets ∪ in-view landmarks (a candidate may be both)
    nodes: dict[tuple, dict] = {}
    for k in vis_t:
        nodes.setdefault(tuple(targets[k].instances), {"view": t_views[k], "t": None, "l": None})["t"] = k
    for k in vis_l:
        nodes.setdefault(tuple(landmarks[k].instances), {"view": l_views[k], "t": None, "l": None})["l"] = k
    keys = list(nodes)
    if len(keys) < 2:
        return answer(targets[best_rel], "fallback")
    masks = np.stack([nodes[k]["view"].mask for k in keys])
    depths = np.stack([nodes[k]["view"].depth for k in keys])
    import cv2

    full_masks = np.stack([cv2.resize(m.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0 for m in masks])
    near = np.where(masks, depths, np.inf).min(axis=0)  # the nearest candidate surface per pixel
    near = cv2.resize(near.astype(np.float32), (W, H), interpolation=cv2.INTER_NEAREST)
    emb = np.asarray(models.embed_fn(rgb, full_masks, np.where(np.isfinite(near), near, np.nan), K))
    graph = build_relation_graph(
        masks,
        depths,
        emb,
        [nodes[k]["t"] is not None for k in keys],
        [nodes[k]["l"] is not None for k in keys],
        node_ids=list(range(len(keys))),
    )
    phi_R = models.encoder.encode([relation_text(rel_name)])[0]
    g = ground_relation(models.gnn, graph, phi_R, conf["tau_R"])
    if len(graph.query_edges) == 0:
        return answer(targets[best_rel], "fallback")
    # combine the edge score with the relevancy of both ends
    e = graph.edges[graph.query_edges]
    tk = np.array([nodes[keys[graph.node_ids[i]]]["t"] for i in e[:, 0]])
    lk = np.array([nodes[keys[graph.node_ids[j]]]["l"] for j in e[:, 1]])
    if negated:
        # the target that least satisfies the relation to the most relevant in-view landmark
        lm = vis_l[0]
        out = [k for k in vis_t if k not in pool or targets[k].instances == landmarks[lm].instances]
        neg = _negated_choice(tk, lk, g.edge_scores, lm, out)
        if neg is None:
            return answer(targets[best_rel], "fallback")
        return answer(targets[neg[0]], "negated", neg[1])
    total = g.edge_scores + conf["relevancy_weight"] * (
        np.array([targets[k].cosine for k in tk]) + np.array([landmarks[k].cosine for k in lk])
    )
    best = int(np.argmax(total))
    if g.edge_scores[best] < conf["tau_R"]:
        return answer(targets[best_rel], "rejected", float(g.score))
    k = int(tk[best])
    return answer(targets[k], "relation", float(g.edge_scores[best]))


def _geometric_choice(smap, targets, vis_t, landmarks, vis_l, rel_name, negated: bool = False) -> int | None:
    """closest_to / farthest_from / between on 3D centroids (no learned part); None otherwise.
    `negated` ("not closest to") takes the opposite end of the same ranking."""
    if not vis_l or rel_name not in ("closest_to", "farthest_from", "between"):
        return None
    cen = lambda c: np.mean([smap.instances[i].centroid for i in c.instances], axis=0)  # noqa: E731
    ref = cen(landmarks[vis_l[0]])
    if rel_name == "between" and len(vis_l) >= 2:
        ref = 0.5 * (ref + cen(landmarks[vis_l[1]]))
    # a target is never its own landmark
    pool = [k for k in vis_t if targets[k].instances != landmarks[vis_l[0]].instances] or list(vis_t)
    d = [np.linalg.norm(cen(targets[k]) - ref) for k in pool]
    far = (rel_name == "farthest_from") != negated
    return pool[int(np.argmax(d) if far else np.argmin(d))]


def _class_pool(targets: Sequence[Candidate], vis_t: Sequence[int], margin: float) -> list[int]:
    """The in-view targets (indices into `targets`, most relevant first) whose cosine to the
    target phrase is within `margin` of the best in-view one's: the candidates of the named
    class, which a ranking ("the leftmost chair", "the chair not on the rug") is over."""
    if not vis_t:
        return []
    best = max(targets[k].cosine for k in vis_t)
    return [k for k in vis_t if targets[k].cosine >= best - margin]


def _candidate_geometry(smap: SemanticMap, cands: Sequence[Candidate], T_F_C: np.ndarray):
    """Each candidate's centroid (mean of its instances' centroids) in the camera frame of the
    camera-to-map pose T_F_C, p_C = T_F_C⁻¹ p_F (OpenCV: x right, y down, z forward), (N, 3),
    and the volume of the union of its instances' boxes, (N,)."""
    cen = np.array([np.mean([smap.instances[i].centroid for i in c.instances], axis=0) for c in cands], np.float64)
    cen_C = transform_points(invert_T(T_F_C), cen.reshape(-1, 3))
    vol = []
    for c in cands:
        lo = np.min([smap.instances[i].box_min for i in c.instances], axis=0)
        hi = np.max([smap.instances[i].box_max for i in c.instances], axis=0)
        vol.append(float(np.prod(np.maximum(np.asarray(hi, np.float64) - lo, 0.0))))
    return cen_C, np.asarray(vol, np.float64)


def _unary_choice(centroids_C, volumes, relation: str, ordinal: int | None = None) -> int:
    """The index of the candidate a unary relation picks, from centroids in the query camera's
    frame (N, 3: x right, y down, z forward) and box volumes (N,). The camera is taken as level:
    x is the ground-projected right coordinate, z the forward one, y ignored.

    leftmost / rightmost: min / max x. nth_from_left / nth_from_right: x ascending / descending,
    position `ordinal` − 1 (None = 1; past the end: the last). closest_to_me / farthest_from_me:
    min / max horizontal distance hypot(x, z). left_of_me / right_of_me: those left (x < 0) /
    right (x > 0) of the optical-axis line, the one furthest to that side (none there: the one
    furthest to that side anyway — the same candidate as leftmost / rightmost). biggest /
    smallest: max / min volume. Ties go to the earlier (more relevant) candidate."""
    P = np.asarray(centroids_C, np.float64).reshape(-1, 3)
    v = np.asarray(volumes, np.float64).reshape(-1)
    if len(P) == 0 or len(v) != len(P):
        raise ReferringError(f"unary relation over {len(P)} centroids and {len(v)} volumes")
    x, z = P[:, 0], P[:, 2]
    if relation in ("leftmost", "left_of_me"):
        return int(np.argmin(x))
    if relation in ("rightmost", "right_of_me"):
        return int(np.argmax(x))
    if relation in ("nth_from_left", "nth_from_right"):
        order = np.argsort(x if relation == "nth_from_left" else -x, kind="stable")
        n = 1 if ordinal is None else max(int(ordinal), 1)
        return int(order[min(n, len(order)) - 1])
    if relation in ("closest_to_me", "farthest_from_me"):
        d = np.hypot(x, z)
        return int(np.argmin(d) if relation == "closest_to_me" else np.argmax(d))
    if relation in ("biggest", "smallest"):
        return int(np.argmax(v) if relation == "biggest" else np.argmin(v))
    raise ReferringError(f"unknown unary relation {relation!r} (have {', '.join(UNARY_RELATIONS)})")


def _negated_choice(edge_targets, edge_landmarks, scores, landmark, exclude=()) -> tuple[int, float] | None:
    """Negation on the relation graph: (target, its score) for the target whose best score over
    its edges to `landmark` is the lowest — the one that least satisfies the relation. Edges are
    given by their target and landmark ids and scores (Q,); targets in `exclude` (the landmark
    itself) are left out. None when no edge to `landmark` remains."""
    best: dict = {}
    for t, lm, sc in zip(list(edge_targets), list(edge_landmarks), np.asarray(scores, np.float64).reshape(-1)):
        if lm != landmark or t in exclude:
            continue
        t = int(t)
        best[t] = max(best.get(t, -np.inf), float(sc))
    if not best:
        return None
    t = min(best, key=lambda k: (best[k], k))
    return t, best[t]


# --------------------------------------------------------------------------- a scene


def query_pose_in(frame_agent: str, query_agent: str, T_Q_C: np.ndarray, S_to_A: Sim3 | dict) -> np.ndarray:
    """A query view's camera-to-frame pose moved from its agent's frame into `frame_agent`'s
    (rigid part; CoRef-GS on rgbd-posed input keeps s = 1). `S_to_A`: agent X → S_X_to_A, or
    (two agents) S_B_to_A alone."""
    if frame_agent == query_agent:
        return T_Q_C
    if not isinstance(S_to_A, dict):
        S = S_to_A if query_agent == "B" else S_to_A.inverse()
    elif frame_agent == "A":
        S = S_to_A[query_agent]
    elif query_agent == "A":
        S = S_to_A[frame_agent].inverse()
    else:  # X's view into Y's frame: through A
        S = S_to_A[frame_agent].inverse() @ S_to_A[query_agent]
    return S.apply_to_pose(SE3.from_matrix(T_Q_C)).matrix()


def fuse_all(sem: dict, S_to_A: dict, associate: bool = True, agents: Sequence[str] | None = None) -> Fusion:
    """The fused map of every agent placed in A's frame: A's map, then each other agent's fused
    in turn by the two-map association (`fuse_maps`; docs/METHOD.md §6). Agents without a
    transform are left out of it (`stats.left_out`). `agents`: only these (e.g. a pair, for
    the bench's best pair of maps); the first is moved into A's frame when it is not A."""
    names = sorted(sem) if agents is None else list(agents)
    first = names[0]
    base = sem[first] if first == "A" else sem[first].transformed(S_to_A[first], sem["A"].gmap.frame)
    fus = Fusion(base, [], {})
    per_agent, placed = {}, [first]
    for x in names[1:]:
        if x not in S_to_A:
            continue
        fus_x = fuse_maps(fus.fused, sem[x], S_to_A[x], associate=associate)
        per_agent[x] = fus_x.stats
        fus = Fusion(fus_x.fused, fus.matches + [(x, i, j, c) for i, j, c in fus_x.matches], {})
        placed.append(x)
    left_out = sorted(set(names) - set(placed))
    return Fusion(
        fus.fused,
        fus.matches,
        {"fused_agents": placed, "left_out": left_out, "steps": per_agent, "global": len(fus.fused.instances)},
    )


def answer_scene(
    scene,
    maps: dict,
    S_to_A: Sim3 | dict,
    models: Models,
    conf: dict | str = DEFAULT_CONF,
    settings: Sequence[str] = SETTINGS,
    fusion: bool = True,
    progress: bool = False,
) -> dict:
    """Masks for every query of a scene in each setting: {setting: {query_id: mask}} plus stats.
    `maps[agent]` are the agents' GaussianMaps in their local frames (with leaf ids); `S_to_A`:
    agent X → S_X_to_A (the fused setting fuses every agent with one; a query from or into an
    agent without one is not answered there), or, two agents, S_B_to_A alone. A setting
    `fused:XY` (not a submission setting; the bench's pairs) fuses the maps of X and Y alone."""
    from tqdm import tqdm

    conf = resolve_conf(confs, conf, DEFAULT_CONF, "referring conf")
    t0 = time.time()
    agents = tuple(scene.agents) if isinstance(S_to_A, dict) else ("A", "B")
    placed = {"A", *S_to_A} if isinstance(S_to_A, dict) else set(agents)
    sem = {ag: semantic_map(maps[ag], scene, ag, models.embed_fn, conf) for ag in agents}
    t_sem = time.time() - t0
    extra = {}  # "fused:XY": the maps of X and Y alone, fused in A's frame (the bench's pairs)
    for s_ in settings:
        if s_.startswith("fused:"):
            extra[s_] = fuse_all(sem, S_to_A, associate=fusion, agents=list(s_[6:])).fused
    if len(agents) > 2:
        fus = fuse_all(sem, S_to_A, associate=fusion)
    else:  # two agents: the paper's fusion of two maps
        S = S_to_A["B"] if isinstance(S_to_A, dict) else S_to_A
        fus = fuse_maps(sem["A"], sem["B"], S, associate=fusion)
    home = {**sem, "fused": fus.fused, **extra}
    home_agent = {**{ag: ag for ag in agents}, "fused": "A", **dict.fromkeys(extra, "A")}
    queries = scene.queries()
    out: dict = {s: {} for s in settings}
    how: dict = {s: {} for s in settings}
    caches: dict = {}
    poses = {ag: scene.query_view_poses(ag) for ag in agents}
    views = {}
    it = tqdm(queries, desc=f"{scene.key}: queries", unit="query", disable=not progress, leave=False)
    unposed = 0
    for q in it:
        key = (q.agent, q.view)
        registered = getattr(scene, "query_view_registered", None)
        if registered is not None and not registered(q.agent, q.view):
            unposed += 1  # the rgb track: a query view SfM did not register has no pose to answer from
            continue
        if key not in views:
            views[key] = scene.query_view_rgb(q.agent, q.view)
        rgb = views[key]
        K = np.asarray(scene.camera(q.agent).K, float)
        T_Q_C = poses[q.agent].pose(int(q.view[1:])).matrix()
        for s in settings:
            smap = home[s]
            if s != q.agent and not {q.agent, home_agent[s]} <= placed:
                continue  # an agent without a transform: its view has no pose in the other's map
            T_F_C = query_pose_in(home_agent[s], q.agent, T_Q_C, S_to_A)
            cache = caches.setdefault((s, q.agent, q.view), {})
            a = answer_query(smap, q.text, rgb, K, T_F_C, models, conf, cache)
            out[s][q.query_id] = a.mask
            how[s][a.how] = how[s].get(a.how, 0) + 1
    stats = {
        "instances": {ag: len(sem[ag].instances) for ag in sem},
        "fusion": fus.stats,
        "answers": how,
        "queries_without_view_pose": unposed,
        "seconds": {"semantics": t_sem, "total": time.time() - t0},
    }
    return {"masks": out, "stats": stats}


def load_models(visual_weights=None, gnn_weights=None) -> Models:
    """The shipped (or given) visual head and relation GNN, with the MiniLM text encoder."""
    import hashlib
    import sys
    from pathlib import Path

    from methods.corefgs.relation_graph import load_relation_gnn
    from methods.corefgs.text_encoder import default_encoder
    from methods.corefgs.visual import DEFAULT_WEIGHTS, load_crop_embedder

    emb = load_crop_embedder(visual_weights)
    p = Path(gnn_weights) if gnn_weights else Path(__file__).with_name("weights") / "relation_gnn.pt"
    if not p.is_file():
        raise ReferringError(f"{p}: no relation GNN weights; run `coquad train corefgs --data DATASET`")
    gnn, meta = load_relation_gnn(p)
    # the GNN's node inputs are that head's embeddings: a retrained head needs a retrained GNN
    want = (meta.get("meta", meta) or {}).get("embedder_weights_sha256")
    head = Path(visual_weights) if visual_weights else DEFAULT_WEIGHTS
    if want and head.is_file() and hashlib.sha256(head.read_bytes()).hexdigest() != want:
        print(
            f"warning: {p.name} was trained with another visual head than {head}; retrain both with "
            "`coquad train corefgs --data DATASET`",
            file=sys.stderr,
        )
    return Models(default_encoder(), emb.embed, gnn)
