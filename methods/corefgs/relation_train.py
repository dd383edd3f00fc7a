"""Offline training of CoRef-GS's relation GNN on the `train` split (paper "Relation Reasoning and
Offline Supervision"), with labels from `coquad.relations` instead of the paper's VLM.

One training graph per mapping view (`view_sample`): the nodes are the ground-truth instances
visible in the view (their visible masks from the annotation instance image, the frame depth
inside each mask, an embedding of each masked crop), every node is both a target and a
landmark, and the positives of the edge (t, a) are the names of the relations of
`coquad.relations` that hold for target t and anchor a under the view's ground frame
`ViewFrame.from_pose(T_W_C)` — the same predicates the query generator uses for its ground truth.
At query time the node masks are the *visible* masks of candidates rendered from the query
view, so visible GT masks are the matching training input.

`collect_relation_samples` walks a split's finished scenes (annotations included: allowed for
the train split only, docs/METHOD.md §4.10), `train_relation_gnn` (relation_graph.py) fits the
network with predicate embeddings φ_R = Φ_text(relation_text(R)) from the MiniLM text encoder,
and `evaluate_grounding` scores held-out views the way the query-time argmax uses the network.
`main` does all of it and writes the weights (`save_relation_gnn`); `coquad train corefgs` runs
it with the visual head's embeddings.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coquad.confs import ConfError, resolve_conf
from coquad.errors import CoquadError
from coquad.geometry import invert_T, transform_points
from coquad.relations import RELATIONS as _COQUAD_RELATIONS
from coquad.relations import VIEW_DEPENDENT, RelationError, ViewFrame, as_box, get_relation, holds
from methods.corefgs.relation_graph import (
    RELATION_TEXT,
    RelationGraphError,
    RelationSample,
    build_relation_graph,
    edge_embeddings,
    relation_text,
)
from methods.corefgs.visual_train import annotated_scene_keys


class RelationTrainError(CoquadError):
    """Bad views, instances, embedder outputs, scenes or training settings."""


#: embed_fn(rgb uint8 (H, W, 3), masks bool (N, H, W), depth_m (H, W) NaN = invalid or None, K 3×3) → (N, D)
EmbedFn = Callable[[np.ndarray, np.ndarray, "np.ndarray | None", np.ndarray], np.ndarray]

#: The coquad.relations predicates that have a text phrase in relation_graph.RELATION_TEXT (the
#: phrase-only ones — between, closest_to, farthest_from — need more than a pair of objects).
TRAIN_RELATIONS: tuple[str, ...] = tuple(n for n in _COQUAD_RELATIONS if n in RELATION_TEXT)

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "relation_gnn.pt"
#: the width of `colour_embed_fn`'s vectors
COLOUR_EMBED_DIM = 16

#: Training settings. `val_scenes`: the held-out scenes, a list of names, or an int n = the last n
#: finished scenes in name order. `refit_all`: after the held-out evaluation, train again on all
#: scenes and save that model (the held-out figures are those of the first model). `graph_scale`
#: 0.25 mirrors referring.confs["default"]["select_scale"] (candidates compared at 160×120).
confs: dict[str, dict[str, Any]] = {
    "default": {
        "epochs": 60,
        "lr": 2e-3,
        "hidden": 64,
        "layers": 2,
        "batch_graphs": 16,
        "frame_step": 10,
        "min_pixels": 150,
        "seed": 0,
        "val_scenes": 2,
        "refit_all": True,
        "use_query_views": False,
        "graph_scale": 0.25,
    },
}
confs["fast"] = {**confs["default"], "epochs": 15, "frame_step": 40, "refit_all": False}
DEFAULT_CONF = "default"


# --------------------------------------------------------------------------- embedders


def colour_embed_fn(rgb: np.ndarray, masks: np.ndarray, depth_m: np.ndarray | None, K: np.ndarray) -> np.ndarray:
    """A weight-free stand-in for the crop embedder: per mask, mean and std of its RGB / 255, its
    area fraction, its box's width, height (fractions of the image) and fill ratio (area / box
    area), its mean valid depth / 10 m; zero-padded to COLOUR_EMBED_DIM. For tests and development."""
    img = np.asarray(rgb, dtype=np.float64) / 255.0
    M = np.asarray(masks, dtype=bool)
    N, H, W = M.shape
    out = np.zeros((N, COLOUR_EMBED_DIM), np.float32)
    for k in range(N):
        m = M[k]
        px = img[m]
        if len(px) == 0:
            continue
        rows, cols = np.nonzero(m.any(1))[0], np.nonzero(m.any(0))[0]
        bh, bw = (rows[-1] - rows[0] + 1) / H, (cols[-1] - cols[0] + 1) / W
        d = np.asarray(depth_m, np.float64)[m] if depth_m is not None else np.zeros(0)
        d = d[np.isfinite(d)]
        dbar = float(d.mean()) / 10.0 if len(d) else 0.0
        out[k, :10] = [*px.mean(0), *px.std(0), len(px) / (H * W), bw, bh, len(px) / (bh * bw * H * W)]
        out[k, 10] = dbar
    return out


def _embedder_name(embed_fn: Callable) -> str:
    owner = getattr(embed_fn, "__self__", None)
    if owner is not None:
        return str(getattr(owner, "name", type(owner).__name__))
    return str(getattr(embed_fn, "__qualname__", type(embed_fn).__name__))


# --------------------------------------------------------------------------- one view


def _check_relations(relations: Sequence[str]) -> list[str]:
    names = []
    for r in relations:
        try:
            name = get_relation(r).name
        except RelationError as e:
            raise RelationTrainError(str(e)) from None
        if name not in RELATION_TEXT:
            raise RelationTrainError(f"relation {name!r} has no text phrase in relation_graph.RELATION_TEXT")
        names.append(name)
    if not names:
        raise RelationTrainError("relations must name at least one relation")
    return names


def _pose_matrix(T_W_C: Any) -> np.ndarray:
    T = T_W_C.matrix() if hasattr(T_W_C, "matrix") and callable(T_W_C.matrix) else T_W_C
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise RelationTrainError(f"T_W_C must be a finite 4×4 camera-to-world pose, got shape {T.shape}")
    R = T[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-4 or np.linalg.det(R) < 0:
        raise RelationTrainError("T_W_C: the rotation part is not a rotation")
    return T


def view_sample(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    instance_ids: np.ndarray,
    K: np.ndarray,
    T_W_C: Any,
    instances: Mapping[int, Any],
    embed_fn: EmbedFn = colour_embed_fn,
    min_pixels: int = 150,
    relations: Sequence[str] = TRAIN_RELATIONS,
    graph_scale: float = 1.0,
) -> RelationSample | None:
    """The labelled relation graph of one view, or None if fewer than 2 instances are visible
    (or the camera looks straight down, when a view-dependent relation is asked for: no ground
    frame, so left/right/front/behind are undefined).

    Nodes: the instances of `instances` (id → `coquad.relations.Box` or `coquad.dataset.Instance`)
    with ≥ `min_pixels` pixels in `instance_ids` (uint16, 0 = background; ids missing from
    `instances` are ignored). Mask = the instance's visible pixels; the node's mean depth d̄ = the
    mean of `depth_m` (metres, NaN = invalid) over the mask's valid pixels (0 if none). Every node
    is a target and a landmark; `positives[(t, a)]` = the names in `relations` for which
    `coquad.relations.holds` is true for target t, anchor a, view `ViewFrame.from_pose(T_W_C)`.

    The embeddings always come from the full-resolution masks; the graph's masks are resized by
    `graph_scale` (area averaging, kept where ≥ half covered), as the query side builds its graph
    from candidates rendered at a reduced scale (referring.confs "select_scale"). A node whose
    resized mask is empty is dropped.
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise RelationTrainError(f"rgb must be a uint8 (H, W, 3) image, got {img.dtype} {img.shape}")
    H, W = img.shape[:2]
    ids = np.asarray(instance_ids)
    if ids.shape != (H, W) or not np.issubdtype(ids.dtype, np.integer):
        raise RelationTrainError(f"instance_ids must be an integer ({H}, {W}) image, got {ids.dtype} {ids.shape}")
    D = np.asarray(depth_m, dtype=np.float64)
    if D.shape != (H, W):
        raise RelationTrainError(f"depth_m must be ({H}, {W}) metres, got {D.shape}")
    Km = np.asarray(K, dtype=np.float64)
    if Km.shape != (3, 3) or not np.all(np.isfinite(Km)) or Km[0, 0] <= 0 or Km[1, 1] <= 0:
        raise RelationTrainError("K must be a finite 3×3 intrinsic matrix with positive focal lengths")
    T = _pose_matrix(T_W_C)
    if not isinstance(instances, Mapping):
        raise RelationTrainError(f"instances must be a mapping id → Box/Instance, got {type(instances).__name__}")
    if isinstance(min_pixels, bool) or not isinstance(min_pixels, (int, np.integer)) or min_pixels < 1:
        raise RelationTrainError(f"min_pixels must be an integer ≥ 1, got {min_pixels!r}")
    scale = float(graph_scale) if isinstance(graph_scale, (int, float, np.floating)) else float("nan")
    if not 0 < scale <= 1:
        raise RelationTrainError(f"graph_scale must be in (0, 1], got {graph_scale!r}")
    names = _check_relations(relations)
    try:
        boxes = {int(k): as_box(v) for k, v in instances.items()}
    except RelationError as e:
        raise RelationTrainError(str(e)) from None
    for k, b in boxes.items():
        if b.id != k:
            raise RelationTrainError(f"instances[{k}] is the box of instance {b.id}")

    present, counts = np.unique(ids[ids != 0], return_counts=True)
    node_ids = [int(i) for i, c in zip(present, counts) if c >= min_pixels and int(i) in boxes]
    if len(node_ids) < 2:
        return None
    view = None
    try:
        view = ViewFrame.from_pose(T)
    except RelationError:  # the rotation is checked above: the camera looks straight down or up
        if any(n in VIEW_DEPENDENT for n in names):
            return None

    masks = np.stack([ids == i for i in node_ids])
    dbar = np.zeros(len(node_ids))
    for k, m in enumerate(masks):
        d = D[m]
        d = d[np.isfinite(d)]
        dbar[k] = float(d.mean()) if len(d) else 0.0
    emb = np.asarray(embed_fn(img, masks, np.asarray(depth_m), Km), dtype=np.float64)
    if emb.ndim != 2 or len(emb) != len(node_ids) or not np.all(np.isfinite(emb)):
        raise RelationTrainError(f"embed_fn must return finite ({len(node_ids)}, D) embeddings, got {emb.shape}")
    if scale < 1:
        import cv2

        size = (max(1, round(W * scale)), max(1, round(H * scale)))
        masks = np.stack([cv2.resize(m.astype(np.float32), size, interpolation=cv2.INTER_AREA) >= 0.5 for m in masks])
    # a constant depth image per node: node_geometry's mean over the mask is then exactly d̄
    depths = np.broadcast_to(dbar[:, None, None], masks.shape)
    flags = np.ones(len(node_ids), bool)
    try:
        graph = build_relation_graph(masks, depths, emb, flags, flags, node_ids=node_ids, min_pixels=1)
    except RelationGraphError as e:
        raise RelationTrainError(str(e)) from None
    if graph.num_nodes < 2:
        return None
    positives: dict[tuple, list[str]] = {}
    for t in graph.node_ids:
        for a in graph.node_ids:
            if t != a:
                held = [n for n in names if holds(n, boxes[t], boxes[a], view)]
                if held:
                    positives[(t, a)] = held
    return RelationSample(graph, positives)


# --------------------------------------------------------------------------- a split


def _box_depth_image(ids: np.ndarray, boxes: Mapping[int, Any], T_W_C: np.ndarray) -> np.ndarray:
    """Stand-in depth for query views (no depth on disk): each instance's pixels get the camera-frame
    z of its box centre; NaN elsewhere."""
    D = np.full(ids.shape, np.nan)
    T_C_W = invert_T(T_W_C)
    for i in np.unique(ids[ids != 0]):
        b = boxes.get(int(i))
        if b is not None:
            D[ids == i] = transform_points(T_C_W, np.asarray(b.center)[None])[0, 2]
    return D


def collect_relation_samples(
    dataset_root: str | Path,
    split: str = "train",
    scenes: Sequence[str] | None = None,
    frame_step: int = 10,
    embed_fn: EmbedFn | None = None,
    min_pixels: int = 150,
    use_query_views: bool = False,
    progress: bool = False,
    graph_scale: float = 1.0,
) -> list[RelationSample]:
    """`view_sample` of every `frame_step`-th mapping frame of every agent of the scenes (default:
    all finished scenes of the split): rgb and depth from the public part, the world pose from
    annotations/<split>/<scene>/agent_<X>/poses_world.txt, the GT instance image and the
    instances of gt.json. With `use_query_views` the held-out query views are added too (they
    have no depth on disk: each node's depth is its box centre's camera z, an approximation).
    `graph_scale`: see `view_sample`."""
    from coquad.dataset import DatasetError, Scene, SceneAnnotations
    from coquad.io import IOFormatError

    if isinstance(frame_step, bool) or not isinstance(frame_step, (int, np.integer)) or frame_step < 1:
        raise RelationTrainError(f"frame_step must be an integer ≥ 1, got {frame_step!r}")
    embed_fn = colour_embed_fn if embed_fn is None else embed_fn
    root = Path(dataset_root)
    names = [k.split("/", 1)[1] for k in annotated_scene_keys(root, split, scenes, RelationTrainError)]
    jobs = []  # (scene, ann, agent, kind, index)
    try:
        for name in names:
            sc, ann = Scene(root, split, name), SceneAnnotations(root, split, name)
            for a in sc.agents:
                jobs += [(sc, ann, a, "frame", i) for i in range(0, sc.info.agents[a].num_frames, frame_step)]
                if use_query_views:
                    jobs += [(sc, ann, a, "view", v) for v in range(sc.info.agents[a].num_query_views)]
    except DatasetError as e:
        raise RelationTrainError(str(e)) from None
    it: Any = jobs
    if progress:
        from tqdm import tqdm

        it = tqdm(jobs, desc="relation samples", unit="view")
    out: list[RelationSample] = []
    poses: dict[tuple, np.ndarray] = {}
    boxes: dict[str, dict[int, Any]] = {}
    for sc, ann, a, kind, i in it:
        try:
            if sc.name not in boxes:
                boxes[sc.name] = {inst.id: as_box(inst) for inst in ann.truth.instances}
            key = (sc.name, a, kind)
            if key not in poses:
                tr = (
                    ann.world_poses(a, sc.info.agents[a].num_frames)
                    if kind == "frame"
                    else ann.query_view_world_poses(a)
                )
                poses[key] = tr.matrices()
            T = poses[key][i]
            K = sc.camera(a).K
            if kind == "frame":
                rgb, depth, ids = sc.rgb(a, i), sc.depth_m(a, i), ann.instance_map(a, i)
            else:
                from coquad.dataset import view_name

                v = view_name(i)
                rgb, ids = sc.query_view_rgb(a, v), ann.query_view_instance_map(a, v)
                depth = _box_depth_image(ids, boxes[sc.name], T)
        except (DatasetError, IOFormatError, RelationError) as e:
            raise RelationTrainError(f"{split}/{sc.name} agent {a}: {e}") from None
        except IndexError:
            raise RelationTrainError(f"{split}/{sc.name} agent {a}: fewer poses than {kind}s") from None
        s = view_sample(rgb, depth, ids, K, T, boxes[sc.name], embed_fn, min_pixels, graph_scale=graph_scale)
        if s is not None:
            out.append(s)
    return out


# --------------------------------------------------------------------------- evaluation


def evaluate_grounding(
    model, samples: Sequence[RelationSample], predicate_embeddings: Mapping[str, np.ndarray]
) -> dict:
    """Top-1 grounding accuracy as the query-time argmax uses the network (paper Eq.
    relation_grounding with a known landmark).

    A case is (view, relation R, landmark node a) with at least one target node t ≠ a for which R
    holds and one for which it does not; the prediction is argmax_t z_taᵀ φ_R over all t ≠ a, and
    it is correct when R holds for that t. Chance = the expected accuracy of a uniform pick
    (#holding / #candidates). Returns {"per_relation": {R: {n, top1, chance}}, "overall": {…}
    (micro mean over cases), "macro": {top1, chance} (mean over relations with cases),
    "view_dependent" / "view_independent": {…}}.
    """
    names = sorted(predicate_embeddings)
    phi = np.stack([np.asarray(predicate_embeddings[n], np.float64).reshape(-1) for n in names])
    phi /= np.maximum(np.linalg.norm(phi, axis=1, keepdims=True), 1e-12)
    hits: dict[str, list[tuple[bool, float]]] = {n: [] for n in names}
    for s in samples:
        g = s.graph
        if len(g.edges) == 0:
            continue
        score = edge_embeddings(model, g).astype(np.float64) @ phi.T  # (E, R)
        pos = {(a, b): set(p) for (a, b), p in s.positives.items()}
        src, dst = g.edges[:, 0], g.edges[:, 1]
        for j in np.nonzero(g.is_landmark)[0]:
            e = np.nonzero((dst == j) & g.is_target[src])[0]
            if len(e) < 2:
                continue
            lm = g.node_ids[j]
            holds_e = [pos.get((g.node_ids[src[k]], lm), set()) for k in e]
            for r, n in enumerate(names):
                y = np.array([n in h for h in holds_e])
                if y.all() or not y.any():
                    continue
                hits[n].append((bool(y[int(np.argmax(score[e, r]))]), float(y.mean())))

    def agg(cases: list[tuple[bool, float]]) -> dict:
        if not cases:
            return {"n": 0, "top1": float("nan"), "chance": float("nan")}
        c = np.asarray(cases, dtype=np.float64)
        return {"n": int(len(c)), "top1": float(c[:, 0].mean()), "chance": float(c[:, 1].mean())}

    per = {n: agg(hits[n]) for n in names}
    have = [n for n in names if per[n]["n"]]
    return {
        "per_relation": per,
        "overall": agg([h for n in names for h in hits[n]]),
        "macro": {
            "top1": float(np.mean([per[n]["top1"] for n in have])) if have else float("nan"),
            "chance": float(np.mean([per[n]["chance"] for n in have])) if have else float("nan"),
        },
        "view_dependent": agg([h for n in names if n in VIEW_DEPENDENT for h in hits[n]]),
        "view_independent": agg([h for n in names if n not in VIEW_DEPENDENT for h in hits[n]]),
    }


def format_grounding(metrics: dict) -> str:
    """A small text table of `evaluate_grounding`'s result."""
    lines = [f"{'relation':14} {'n':>6} {'top1':>7} {'chance':>7}"]
    rows = list(metrics["per_relation"].items()) + [
        ("view-dep.", metrics["view_dependent"]),
        ("view-indep.", metrics["view_independent"]),
        ("overall", metrics["overall"]),
    ]
    for n, m in rows:
        lines.append(
            f"{n:14} {m['n']:6d} {100 * m['top1']:6.1f}% {100 * m['chance']:6.1f}%"
            if m["n"]
            else f"{n:14} {0:6d} {'–':>7} {'–':>7}"
        )
    mac = metrics["macro"]
    lines.append(f"{'macro':14} {'':6} {100 * mac['top1']:6.1f}% {100 * mac['chance']:6.1f}%")
    return "\n".join(lines)


# --------------------------------------------------------------------------- entry point


def predicate_embeddings_for(encoder=None, relations: Sequence[str] = TRAIN_RELATIONS) -> dict[str, np.ndarray]:
    """φ_R = Φ_text(relation_text(R)) for each relation (default encoder: MiniLM, as at query time)."""
    if encoder is None:
        from methods.corefgs.text_encoder import default_encoder

        encoder = default_encoder()
    names = _check_relations(relations)
    emb = encoder.encode([relation_text(n) for n in names])
    return {n: np.asarray(e, np.float64) for n, e in zip(names, emb)}


def _resolve_conf(conf: str | Mapping | None) -> dict:
    try:
        return resolve_conf(confs, conf, DEFAULT_CONF, "relation GNN conf")
    except ConfError as e:
        raise RelationTrainError(str(e)) from None


def _val_split(names: list[str], val: Any) -> tuple[list[str], list[str]]:
    if isinstance(val, (int, np.integer)) and not isinstance(val, bool):
        if not 0 <= val < len(names):
            raise RelationTrainError(f"val_scenes = {val} needs more than {val} finished scenes, have {len(names)}")
        held = names[len(names) - int(val) :] if val else []
    else:
        held = [str(v).split("/")[-1] for v in val]
        missing = [v for v in held if v not in names]
        if missing:
            raise RelationTrainError(f"held-out scene(s) {', '.join(missing)} are not among {', '.join(names)}")
    train = [n for n in names if n not in held]
    if not train:
        raise RelationTrainError("no scene is left for training after holding out val_scenes")
    return train, held


def _manifest_info(root: Path) -> dict:
    from coquad.io import read_json

    p = root / "coquad.json"
    if not p.is_file():
        return {}
    try:
        m = read_json(p)
    except Exception:  # a manifest being rewritten by the generator: meta only, never fatal
        return {}
    if not isinstance(m, dict):
        return {}
    return {k: m[k] for k in ("format", "coquad_version", "generator") if k in m}


def main(
    dataset_root: str | Path,
    out_path: str | Path | None = DEFAULT_WEIGHTS,
    conf: str | Mapping = DEFAULT_CONF,
    embed_fn: EmbedFn | None = None,
    encoder=None,
    progress: bool = True,
    scenes: Sequence[str] | None = None,
    extra_meta: Mapping | None = None,
) -> dict:
    """Collect samples from the finished train scenes (or `scenes`), train on all but the held-out
    `val_scenes`, evaluate both parts with `evaluate_grounding`, optionally refit on every scene
    (`refit_all`), and save the weights with their meta (plus `extra_meta`) to `out_path` (None: do not save).
    Returns the summary (scenes, sample counts, losses, train and held-out metrics, seconds)."""
    import torch

    c = _resolve_conf(conf)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)  # the reference machine's two cores; restored on return
    try:
        return _main(Path(dataset_root), out_path, c, embed_fn, encoder, progress, scenes, extra_meta)
    finally:
        torch.set_num_threads(threads)


def _main(root: Path, out_path, c: dict, embed_fn, encoder, progress: bool, scenes, extra_meta) -> dict:
    from methods.corefgs.relation_graph import save_relation_gnn, train_relation_gnn

    embed_fn = colour_embed_fn if embed_fn is None else embed_fn
    t0 = time.time()
    names = [k.split("/", 1)[1] for k in annotated_scene_keys(root, "train", scenes, RelationTrainError)]
    train_names, val_names = _val_split(names, c["val_scenes"])
    if encoder is None:
        from methods.corefgs.text_encoder import default_encoder

        encoder = default_encoder()
    phi = predicate_embeddings_for(encoder)
    kw = dict(
        frame_step=c["frame_step"],
        embed_fn=embed_fn,
        min_pixels=c["min_pixels"],
        use_query_views=c["use_query_views"],
        progress=progress,
        graph_scale=c["graph_scale"],
    )
    train_s = collect_relation_samples(root, "train", train_names, **kw)
    val_s = collect_relation_samples(root, "train", val_names, **kw) if val_names else []
    t_collect = time.time() - t0
    if not train_s:
        raise RelationTrainError("no training view has two visible instances")
    hp = dict(
        hidden=c["hidden"],
        layers=c["layers"],
        epochs=c["epochs"],
        lr=c["lr"],
        batch_graphs=c["batch_graphs"],
        seed=c["seed"],
        progress=progress,
    )
    try:
        model, hist = train_relation_gnn(train_s, phi, **hp)
    except RelationGraphError as e:
        raise RelationTrainError(str(e)) from None
    train_m = evaluate_grounding(model, train_s, phi)
    val_m = evaluate_grounding(model, val_s, phi) if val_s else None
    refit_hist = None
    if c["refit_all"] and val_s:
        model, refit_hist = train_relation_gnn(train_s + val_s, phi, **hp)
    t_total = time.time() - t0
    summary = {
        "scenes": names,
        "train_scenes": train_names,
        "val_scenes": val_names,
        "num_samples": {"train": len(train_s), "val": len(val_s)},
        "num_edges": {
            "train": int(sum(len(s.graph.edges) for s in train_s)),
            "val": int(sum(len(s.graph.edges) for s in val_s)),
        },
        "loss": hist,
        "refit_loss": refit_hist,
        "train_metrics": train_m,
        "val_metrics": val_m,
        "embedder": _embedder_name(embed_fn),
        "embed_dim": int(model.config["embed_dim"]),
        "text_encoder": str(getattr(encoder, "name", type(encoder).__name__)),
        "relations": list(TRAIN_RELATIONS),
        "conf": c,
        "seconds": {"collect": t_collect, "total": t_total},
        "weights_trained_on": names if c["refit_all"] and val_s else train_names,
    }
    if out_path is not None:
        meta = {
            **{
                k: summary[k]
                for k in (
                    "scenes",
                    "train_scenes",
                    "val_scenes",
                    "num_samples",
                    "embedder",
                    "embed_dim",
                    "text_encoder",
                    "relations",
                    "conf",
                    "weights_trained_on",
                )
            },
            "dataset": _manifest_info(root),
            "labels": "coquad.relations (geometric predicates)",
            "relation_text": {n: relation_text(n) for n in TRAIN_RELATIONS},
            "val_metrics": _json_safe(val_m),
            "train_metrics": _json_safe(train_m),
            **dict(extra_meta or {}),
        }
        Path(out_path).parent.mkdir(parents=True, exist_ok=True)
        save_relation_gnn(model, out_path, meta)
        summary["out_path"] = str(out_path)
        summary["weights_bytes"] = Path(out_path).stat().st_size
    return summary


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


__all__ = [
    "COLOUR_EMBED_DIM",
    "DEFAULT_WEIGHTS",
    "EmbedFn",
    "RelationTrainError",
    "TRAIN_RELATIONS",
    "collect_relation_samples",
    "colour_embed_fn",
    "confs",
    "evaluate_grounding",
    "format_grounding",
    "main",
    "predicate_embeddings_for",
    "view_sample",
]
