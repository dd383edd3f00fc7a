"""A per-map semantic space, the variant of the paper's map-compatibility check (Table 3a;
docs/METHOD.md §4.12): LangSplat / ReferSplat's scene-specific compression of the image
embeddings, learned per agent on that agent's own frames, so that each map lives in a latent
space of its own.

- `train_space`: a small autoencoder (`LatentAutoencoder`: embedding → `latent_dim`-D latent →
  embedding, L2 + cosine loss, torch CPU, seeded) on the crop embeddings of one agent's segments.
- `latent_map_from_records` / `latent_map`: the agent's map storing one latent code per leaf
  instance (`LatentMap`); `LatentMap.queried_with(space)` decodes the codes with a chosen
  decoder into the shared embedding space, where CoRef-GS's retrieval, candidates and relation
  grounding run unchanged (`referring.answer_query`).
- `setting_maps`, `answer_settings`: the three settings of Table 3a (`SETTINGS`) for B's queries,
  for a `LatentMap` and for CoRef-GS's `SemanticMap` (whose decoder is the identity of the shared
  space, so its settings differ only in coordinates).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from torch import nn

from coquad.confs import resolve_conf
from coquad.errors import CoquadError
from coquad.geometry import Sim3
from methods.corefgs import referring

confs = {
    "default": {
        "latent_dim": 3,  # LangSplat's 3-D language latent per Gaussian
        "hidden": [128, 64],  # encoder D → 128 → 64 → latent, the decoder mirrored
        "epochs": 300,
        "batch_size": 128,
        "lr": 1e-3,
        "cos_weight": 1.0,  # loss = ‖x̂ − x‖² + w·(1 − cos(x̂, x)) per sample
        "seed": 0,  # the same for every map: one recipe, run once per map
    },
}
confs["fast"] = {**confs["default"], "epochs": 60}
DEFAULT_CONF = "default"

#: Table 3a's settings, B's queries throughout: B's map in B's frame with B's decoder; B's map
#: moved into A's frame by S_B_to_A and decoded with A's decoder (the fused-map situation); moved,
#: decoded with B's own decoder (coordinates only).
SETTINGS = ("own", "other_decoder", "coordinates_only")
SETTING_LABELS = {
    "own": "B",
    "other_decoder": "B→A, A's decoder",
    "coordinates_only": "B→A, B's decoder (coordinates only)",
}


class PerMapError(CoquadError):
    """Inputs the per-map space cannot use (no segments, another agent's segments, bad sizes)."""


class LatentAutoencoder(nn.Module):
    """embedding (D) → MLP → latent (d) → MLP → unit embedding (D); ReLU between layers."""

    def __init__(self, dim: int, latent_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        sizes = [int(dim), *map(int, hidden), int(latent_dim)]
        enc: list[nn.Module] = []
        for i, o in zip(sizes[:-1], sizes[1:]):
            enc += [nn.Linear(i, o), nn.ReLU()]
        self.encoder = nn.Sequential(*enc[:-1])
        back = sizes[::-1]
        dec: list[nn.Module] = []
        for i, o in zip(back[:-1], back[1:]):
            dec += [nn.Linear(i, o), nn.ReLU()]
        self.decoder = nn.Sequential(*dec[:-1])

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return nn.functional.normalize(self.decoder(z), dim=-1)


@dataclass
class PerMapSpace:
    """One agent's learned semantic space: its autoencoder and what it was trained on."""

    agent: str
    model: LatentAutoencoder
    trained_on: list[tuple[str, int]]  # the (agent, frame) pairs whose segment crops trained it
    num_segments: int
    stats: dict = field(default_factory=dict)

    def encode(self, phi: np.ndarray) -> np.ndarray:
        """Embeddings (N, D) → latent codes (N, d)."""
        with torch.no_grad():
            return self.model.encode(torch.as_tensor(_unit(phi), dtype=torch.float32)).numpy().astype(np.float64)

    def decode(self, z: np.ndarray) -> np.ndarray:
        """Latent codes (N, d) → unit embeddings (N, D) in the shared space."""
        with torch.no_grad():
            return self.model.decode(torch.as_tensor(np.asarray(z), dtype=torch.float32)).numpy().astype(np.float64)


def _unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def train_space(
    embeddings: np.ndarray, agent: str, trained_on: Sequence[tuple[str, int]], conf: dict | str = DEFAULT_CONF
) -> PerMapSpace:
    """The autoencoder of one map, trained on `embeddings` (N, D; unit-normalised here), the crops
    of the frames `trained_on` of `agent`: Adam, minibatches in a seeded order, loss
    ‖x̂ − x‖² + w·(1 − cos(x̂, x)) averaged over the batch. x̂ and x are unit vectors, so
    ‖x̂ − x‖² = 2(1 − cos) and the loss is (2 + w)(1 − cos): LangSplat's L2 + cosine form."""
    conf = resolve_conf(confs, conf, DEFAULT_CONF, "per-map conf")
    X = np.asarray(embeddings, np.float64)
    if X.ndim != 2 or len(X) == 0:
        raise PerMapError(f"agent {agent}: no segment embeddings to train a per-map space on (got {X.shape})")
    t0 = time.time()
    gen = torch.Generator().manual_seed(int(conf["seed"]))
    with torch.random.fork_rng(devices=[]):  # the initial weights are seeded; the global RNG is left alone
        torch.manual_seed(int(conf["seed"]))
        model = LatentAutoencoder(X.shape[1], conf["latent_dim"], conf["hidden"])
    x = torch.as_tensor(_unit(X), dtype=torch.float32)
    opt = torch.optim.Adam(model.parameters(), lr=float(conf["lr"]))
    bs = int(conf["batch_size"])

    def loss_of(xb: torch.Tensor) -> torch.Tensor:
        y = model.decode(model.encode(xb))
        return (((y - xb) ** 2).sum(1) + conf["cos_weight"] * (1.0 - (y * xb).sum(1))).mean()

    for _ in range(int(conf["epochs"])):
        for idx in torch.randperm(len(x), generator=gen).split(bs):
            opt.zero_grad()
            loss = loss_of(x[idx])
            loss.backward()
            opt.step()
    model.eval()
    with torch.no_grad():
        final = float(loss_of(x))
        cos = (model.decode(model.encode(x)) * x).sum(1).numpy()
    pairs = sorted({(str(a), int(i)) for a, i in trained_on})
    stats = {"loss": final, "mean_cos": float(cos.mean()), "seconds": time.time() - t0, "epochs": int(conf["epochs"])}
    return PerMapSpace(agent, model, pairs, len(X), stats)


@dataclass
class LatentMap:
    """An agent's map in its own semantic space: `smap` holds the geometry and the instances (their
    embeddings decoded by the map's own decoder), `latents[k]` is instance k's latent code."""

    smap: referring.SemanticMap
    latents: np.ndarray  # (N, latent_dim)
    space: PerMapSpace  # the map's own space (its decoder is the one the map was made with)

    def transformed(self, S: Sim3, frame: str) -> LatentMap:
        """The same map moved by S into `frame`: coordinates move, the latent codes do not."""
        return LatentMap(self.smap.transformed(S, frame), self.latents, self.space)

    def queried_with(self, decoder: PerMapSpace) -> referring.SemanticMap:
        """The map as a query sees it through `decoder`: each instance's embedding the decoded code."""
        emb = decoder.decode(self.latents) if len(self.latents) else np.zeros((0, 1))
        return referring.SemanticMap(
            self.smap.gmap, [replace(m, embedding=e) for m, e in zip(self.smap.instances, emb)]
        )


def latent_map_from_records(gmap, agent: str, records: Sequence[tuple], conf: dict | str = DEFAULT_CONF) -> LatentMap:
    """The per-map variant of `agent`'s map from the segment records of `referring.leaf_embeddings`
    ((agent, frame, leaf id, area in pixels, embedding) per segment a leaf dominates): the space
    is trained on those embeddings, each leaf's code is the √area-weighted mean of its segments'
    codes (what a Gaussian's latent converges to when fitted to every view's). Records of another
    agent are refused: a map's space learns from its own frames only."""
    other = sorted({r[0] for r in records} - {agent})
    if other:
        raise PerMapError(f"agent {agent}'s per-map space was given segments of agent(s) {', '.join(other)}")
    if not records:
        raise PerMapError(f"agent {agent}: no segment a leaf dominates, nothing to train a per-map space on")
    E = np.stack([np.asarray(r[4], np.float64) for r in records])
    space = train_space(E, agent, [(r[0], r[1]) for r in records], conf)
    Z = space.encode(E)
    w = np.sqrt(np.array([float(r[3]) for r in records]))
    leaf = np.array([int(r[2]) for r in records])
    codes = {int(lid): (w[leaf == lid, None] * Z[leaf == lid]).sum(0) / w[leaf == lid].sum() for lid in np.unique(leaf)}
    decoded = dict(zip(codes, space.decode(np.stack(list(codes.values())))))
    smap = referring.semantic_map_from_embeddings(gmap, agent, decoded)
    latents = np.stack([codes[m.members[0][1]] for m in smap.instances]) if smap.instances else np.zeros((0, 1))
    return LatentMap(smap, latents, space)


def latent_map(
    gmap,
    scene,
    agent: str,
    embed_fn: referring.EmbedFn,
    conf: dict | str = DEFAULT_CONF,
    referring_conf: dict | str = referring.DEFAULT_CONF,
) -> LatentMap:
    """`agent`'s map in a space learned from its own frames: the segments `referring.semantic_map`
    embeds (the same frames, segments and crops), then `latent_map_from_records`."""
    rconf = resolve_conf(referring.confs, referring_conf, referring.DEFAULT_CONF, "referring conf")
    records: list = []
    referring.leaf_embeddings(gmap, scene, agent, embed_fn, rconf, records)
    return latent_map_from_records(gmap, agent, records, conf)


# --------------------------------------------------------------------------- Table 3a's settings


def setting_maps(
    map_B: LatentMap | referring.SemanticMap, S_B_to_A: Sim3, frame_A: str, decoder_A: PerMapSpace | None = None
) -> dict[str, tuple[referring.SemanticMap, str]]:
    """{setting: (the map a query is answered on, the agent whose frame it is in)} for B's map.
    A `LatentMap` needs A's space (`decoder_A`); a CoRef-GS `SemanticMap` is in the shared space,
    so its decoders are the identity and its moved settings are the same map."""
    if isinstance(map_B, LatentMap):
        if decoder_A is None:
            raise PerMapError("a per-map space's setting 'other_decoder' needs A's decoder")
        moved = map_B.transformed(S_B_to_A, frame_A)
        return {
            "own": (map_B.queried_with(map_B.space), "B"),
            "other_decoder": (moved.queried_with(decoder_A), "A"),
            "coordinates_only": (moved.queried_with(map_B.space), "A"),
        }
    moved = map_B.transformed(S_B_to_A, frame_A)
    return {"own": (map_B, "B"), "other_decoder": (moved, "A"), "coordinates_only": (moved, "A")}


def answer_settings(
    scene,
    maps: dict[str, tuple[referring.SemanticMap, str]],
    S_B_to_A: Sim3,
    models: referring.Models,
    conf: dict | str = referring.DEFAULT_CONF,
    query_agent: str = "B",
) -> dict[str, dict[str, referring.Answer]]:
    """{setting: {query id: Answer}} for every query of `query_agent` (B) of `scene`, each answered
    on the setting's map from its view, the view's pose moved into the map's frame
    (`referring.query_pose_in`) — as `referring.answer_scene` answers a query."""
    conf = resolve_conf(referring.confs, conf, referring.DEFAULT_CONF, "referring conf")
    poses = scene.query_view_poses(query_agent)
    K = np.asarray(scene.camera(query_agent).K, float)
    registered = getattr(scene, "query_view_registered", None)
    out: dict[str, dict[str, referring.Answer]] = {s: {} for s in maps}
    caches: dict = {}
    views: dict = {}
    for q in scene.queries():
        if q.agent != query_agent or (registered is not None and not registered(q.agent, q.view)):
            continue
        if q.view not in views:
            views[q.view] = scene.query_view_rgb(q.agent, q.view)
        T_Q_C = poses.pose(int(q.view[1:])).matrix()
        for s, (smap, frame_agent) in maps.items():
            T_F_C = referring.query_pose_in(frame_agent, q.agent, T_Q_C, S_B_to_A)
            cache = caches.setdefault((s, q.view), {})
            out[s][q.query_id] = referring.answer_query(smap, q.text, views[q.view], K, T_F_C, models, conf, cache)
    return out
