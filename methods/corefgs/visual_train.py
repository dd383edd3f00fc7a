"""Training of the visual head (`methods.corefgs.visual`) on the `train` split, with ground-truth
instance masks and labels (allowed there only, docs/METHOD.md §4.10); `coquad train corefgs`
runs `main`.

Training (`train_visual_head`), contrastive against fixed text anchors φ = Φ_text(·): with
z the unit embedding of a crop and T = 0.07 (the CLIP/paper temperature),

    L = CE(z·Φ_phrase / T, y_phrase) + CE(z·Φ_cat / T, y_cat) + CE(z·Φ_col / T, y_col)       (1)

over (a) the phrases "<colour> <category>" of every category × colour seen in training, (b) the
category words, (c) the colour words. Light augmentation: horizontal flip, brightness ±10 % of
the object's pixels, a small random shift/scale of the crop box, and dropping the depth (the
no-depth extras).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from coquad.confs import ConfError, resolve_conf
from coquad.errors import CoquadError
from methods.corefgs.visual import (
    _GREY,
    CROP_SIZE,
    DEFAULT_WEIGHTS,
    TEMPERATURE,
    VisualError,
    VisualHead,
    _forward_batched,
    crop_inputs,
    extras_without_depth,
    save_visual_head,
)

confs: dict[str, dict[str, Any]] = {
    "default": {
        "epochs": 30,
        "lr": 2e-3,
        "weight_decay": 1e-4,
        "batch": 128,
        "temperature": TEMPERATURE,
        "width": 32,
        "frame_step": 5,
        "min_pixels": 150,
        "seed": 0,
        "threads": 2,
        "flip": True,
        "brightness": 0.10,
        "shift": 0.06,  # crop-box jitter: ± this fraction of the crop side
        "scale": 0.08,  # and ± this relative zoom
        "no_depth_prob": 0.1,
        "recolour_prob": 0.0,
        "dropout": 0.0,
        "balance": 0.5,  # sampling weight ∝ (category count)^-balance; 0 = the data's own frequencies
        "val_scenes": [],
    },
}
confs["fast"] = {**confs["default"], "epochs": 12, "frame_step": 10}


# --------------------------------------------------------------------------- training data


@dataclass
class CropSet:
    """Labelled crops for training: images (N, 4, S, S) f32, extras (N, 4) f32, and per crop its
    category, colour, scene key ("train/T01") and instance id."""

    images: np.ndarray
    extras: np.ndarray
    category: list[str]
    colour: list[str]
    scene: list[str]
    instance: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = len(self.images)
        if not self.instance:
            self.instance = [0] * n
        if not (
            len(self.extras) == len(self.category) == len(self.colour) == len(self.scene) == len(self.instance) == n
        ):
            raise VisualError("CropSet fields must all have one entry per crop")

    def __len__(self) -> int:
        return len(self.images)

    def subset(self, idx: Sequence[int] | np.ndarray) -> CropSet:
        idx = np.asarray(idx, dtype=np.int64)
        return CropSet(
            self.images[idx],
            self.extras[idx],
            [self.category[i] for i in idx],
            [self.colour[i] for i in idx],
            [self.scene[i] for i in idx],
            [self.instance[i] for i in idx],
        )

    @staticmethod
    def concat(sets: Sequence[CropSet], size: int = CROP_SIZE) -> CropSet:
        sets = [s for s in sets if len(s)]
        if not sets:
            return CropSet(np.zeros((0, 4, size, size), np.float32), np.zeros((0, 4), np.float32), [], [], [], [])
        return CropSet(
            np.concatenate([s.images for s in sets]),
            np.concatenate([s.extras for s in sets]),
            sum((s.category for s in sets), []),
            sum((s.colour for s in sets), []),
            sum((s.scene for s in sets), []),
            sum((s.instance for s in sets), []),
        )


def annotated_scene_keys(
    root: str | os.PathLike, split: str, scenes: Sequence[str] | None = None, error: type[CoquadError] = CoquadError
) -> list[str]:
    """The finished scenes of `split` that have annotations (`coquad.dataset.finished_scene_keys`
    and `has_annotations`: the training data), as keys; `scenes` (names or keys, as `--scenes`
    takes them: `coquad.clikit.resolve_scenes`) picks some. None found, or a scene that is not
    among them, raises `error`."""
    from coquad.clikit import UsageError, resolve_scenes
    from coquad.dataset import finished_scene_keys, has_annotations

    have = [k for k in finished_scene_keys(root, split) if has_annotations(root, k)]
    if not have:
        raise error(
            f"{root}: no finished {split} scenes (each needs {split}/<scene>/scene.json and "
            f"annotations/{split}/<scene>/gt.json)"
        )
    try:
        return resolve_scenes(have, scenes, f"the finished {split} scenes of {root}")
    except UsageError as e:
        raise error(str(e)) from None


def collect_training_crops(
    dataset_root: str | os.PathLike,
    split: str = "train",
    scenes: Sequence[str] | None = None,
    frame_step: int = 10,
    min_pixels: int = 150,
    progress: bool = False,
) -> CropSet:
    """Crops and labels of every ground-truth instance segment with ≥ min_pixels pixels, in every
    frame_step-th mapping frame of every agent of the split's finished scenes (or `scenes`):
    rgb, depth (metres) and the agent's K from the public scene; the instance map and the
    instances' category and attributes["colour"] from the annotations (train split only)."""
    from coquad.dataset import DatasetError, Scene, SceneAnnotations

    root = Path(dataset_root)
    names = [k.split("/", 1)[1] for k in annotated_scene_keys(root, split, scenes, VisualError)]
    if int(frame_step) < 1:
        raise VisualError(f"frame_step must be ≥ 1, got {frame_step}")
    jobs = []
    try:
        opened = [(Scene(root, split, n), SceneAnnotations(root, split, n)) for n in names]
    except DatasetError as e:
        raise VisualError(str(e)) from None
    for sc, ann in opened:
        for a in sc.agents:
            jobs.extend((sc, ann, a, i) for i in range(0, sc.info.agents[a].num_frames, int(frame_step)))
    it = jobs
    if progress:
        from tqdm import tqdm

        it = tqdm(jobs, desc="visual head crops", unit="frame", leave=False)
    parts: list[CropSet] = []
    labels: dict[str, dict[int, tuple[str, str]]] = {}
    for sc, ann, a, i in it:
        lab = labels.get(sc.key)
        if lab is None:
            lab = labels[sc.key] = {
                inst.id: (inst.category, str(inst.attributes.get("colour", ""))) for inst in ann.truth.instances
            }
        try:
            ids = ann.instance_map(a, i)
            u, cnt = np.unique(ids[ids > 0], return_counts=True)
            keep = [int(k) for k, c in zip(u, cnt) if c >= min_pixels and k in lab and lab[int(k)][1]]
            if not keep:
                continue
            rgb, depth = sc.rgb(a, i), sc.depth_m(a, i)
            K = sc.camera(a).K
        except (DatasetError, CoquadError) as e:
            raise VisualError(str(e)) from None
        masks = ids[None] == np.asarray(keep, dtype=ids.dtype)[:, None, None]
        images, extras = crop_inputs(rgb, masks, depth, K)
        parts.append(
            CropSet(images, extras, [lab[k][0] for k in keep], [lab[k][1] for k in keep], [sc.key] * len(keep), keep)
        )
    return CropSet.concat(parts)


# --------------------------------------------------------------------------- training


def phrase(category: str, colour: str | None) -> str:
    """The text anchor of a labelled object: "beige floor lamp" (underscores become spaces)."""
    cat = category.replace("_", " ").strip()
    col = (colour or "").replace("_", " ").strip()
    return f"{col} {cat}" if col else cat


@dataclass
class Vocabulary:
    """The anchor sets of Eq. (1): categories, colours and their phrases (category-major)."""

    categories: list[str]
    colours: list[str]

    @property
    def phrases(self) -> list[str]:
        return [phrase(c, col) for c in self.categories for col in self.colours]

    def labels(self, crops: CropSet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phrase, category, colour) indices of every crop; -1 where a label is outside the vocabulary."""
        ci = {c: i for i, c in enumerate(self.categories)}
        li = {c: i for i, c in enumerate(self.colours)}
        cat = np.array([ci.get(c, -1) for c in crops.category], dtype=np.int64)
        col = np.array([li.get(c, -1) for c in crops.colour], dtype=np.int64)
        ph = np.where((cat >= 0) & (col >= 0), cat * len(self.colours) + col, -1)
        return ph, cat, col

    def anchors(self, encoder) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            encoder.encode(self.phrases),
            encoder.encode([c.replace("_", " ") for c in self.categories]),
            encoder.encode(self.colours),
        )

    @staticmethod
    def of(*sets: CropSet) -> Vocabulary:
        cats = sorted({c for s in sets for c in s.category})
        cols = sorted({c for s in sets for c in s.colour})
        return Vocabulary(cats, cols)


def _augment(x, e, conf: dict, gen):
    """Eq. (1)'s light augmentation of a batch (torch tensors): flip, brightness of the object's
    pixels, small shift/zoom of the crop box (grey/empty fill), depth dropped from the extras;
    and, with probability conf["recolour_prob"], the RGB channels permuted (a hue change that
    leaves grey, black and white alone). Returns (x, e, recoloured (B,) bool): a recoloured
    crop's colour is no longer its label, so it only enters the category term of Eq. (1)."""
    B = x.shape[0]
    rgb, m = x[:, :3], x[:, 3:4]
    rec = torch.zeros(B, dtype=torch.bool)
    p = conf.get("recolour_prob", 0.0)
    if p > 0:
        rec = torch.rand(B, generator=gen) < p
        if rec.any():
            perms = torch.tensor([[0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]])
            pick = perms[torch.randint(len(perms), (int(rec.sum()),), generator=gen)]
            rgb = rgb.clone()
            rgb[rec] = torch.gather(rgb[rec], 1, pick[:, :, None, None].expand(-1, -1, *rgb.shape[2:]))
    if conf.get("brightness", 0) > 0:
        # x = m·c + (1 − m)·0.5 ⇒ the object's pixels scaled by f: f·x + (1 − f)(1 − m)·0.5, exact
        f = 1.0 + (torch.rand(B, 1, 1, 1, generator=gen) * 2 - 1) * conf["brightness"]
        rgb = (f * rgb + (1 - f) * (1 - m) * _GREY).clamp(0, 1)
    x = torch.cat([rgb - _GREY, m], 1)  # centre RGB on grey so zero padding is grey
    shift, scale = conf.get("shift", 0.0), conf.get("scale", 0.0)
    flip = conf.get("flip", False)
    if shift > 0 or scale > 0 or flip:
        s = 1.0 + (torch.rand(B, generator=gen) * 2 - 1) * scale
        sx = s * torch.where(torch.rand(B, generator=gen) < 0.5, -1.0, 1.0) if flip else s
        theta = torch.zeros(B, 2, 3)
        theta[:, 0, 0], theta[:, 1, 1] = sx, s
        theta[:, :, 2] = (torch.rand(B, 2, generator=gen) * 2 - 1) * 2 * shift
        grid = F.affine_grid(theta, list(x.shape), align_corners=False)
        x = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    x = torch.cat([x[:, :3] + _GREY, x[:, 3:]], 1)
    p = conf.get("no_depth_prob", 0.0)
    if p > 0:
        drop = torch.rand(B, generator=gen) < p
        if drop.any():
            e = e.clone()
            e[drop] = torch.from_numpy(extras_without_depth(e[drop].numpy()))
    return x, e, rec


def accuracy(model, crops: CropSet, vocab: Vocabulary, anchors) -> dict[str, float]:
    """Top-1 accuracy of cos(z, φ) over the phrase, category and colour anchors (crops whose
    label is outside the vocabulary count as wrong)."""
    if not len(crops):
        return {"phrase": float("nan"), "category": float("nan"), "colour": float("nan"), "n": 0}
    model.eval()
    z = _forward_batched(model, crops.images, crops.extras)
    out: dict[str, float] = {}
    for key, y, A in zip(("phrase", "category", "colour"), vocab.labels(crops), anchors):
        out[key] = float(np.mean(np.argmax(z @ A.T, 1) == y))
    out["n"] = len(crops)
    return out


def train_visual_head(
    crops: CropSet, encoder, conf: dict | str = "default", progress: bool = False, model=None
) -> tuple[Any, dict]:
    """Train (or fine-tune `model`) with Eq. (1) on `crops` less the scenes in conf["val_scenes"]
    (names "T03" or keys "train/T03"), which are held out and scored. Returns (model in eval
    mode, history: per-epoch losses, train/held-out top-1 accuracies, vocabulary, seconds)."""
    conf = _conf(conf)
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(int(conf.get("threads", 2)))  # the machine is shared; restored on return
    try:
        return _train(crops, encoder, conf, progress, model)
    finally:
        torch.set_num_threads(prev_threads)


def _train(crops: CropSet, encoder, conf: dict, progress: bool, model) -> tuple[Any, dict]:
    t0 = time.time()
    torch.manual_seed(int(conf["seed"]))
    gen = torch.Generator().manual_seed(int(conf["seed"]))
    rng = np.random.default_rng(int(conf["seed"]))
    val = {str(v).split("/")[-1] for v in conf.get("val_scenes", []) or []}
    is_val = np.array([s.split("/")[-1] in val for s in crops.scene], dtype=bool)
    train_set, val_set = crops.subset(np.flatnonzero(~is_val)), crops.subset(np.flatnonzero(is_val))
    if not len(train_set):
        raise VisualError("no training crops left (all scenes held out, or none collected)")
    vocab = Vocabulary.of(train_set)
    eval_vocab = Vocabulary.of(train_set, val_set)  # held-out labels the training never saw still count
    A_ph, A_cat, A_col = (torch.from_numpy(a) for a in vocab.anchors(encoder))
    y_ph, y_cat, y_col = (torch.from_numpy(y) for y in vocab.labels(train_set))
    if model is None:
        model = VisualHead(
            out_dim=int(A_ph.shape[1]), width=int(conf["width"]), dropout=float(conf.get("dropout", 0.0))
        )
        with torch.no_grad():  # a fine-tuned model keeps the standardisation it was trained with
            e = torch.from_numpy(train_set.extras)
            model.extras_mean.copy_(e.mean(0))
            model.extras_std.copy_(e.std(0).clamp(min=1e-3) if len(e) > 1 else torch.ones(4))
    elif model.config["out_dim"] != A_ph.shape[1]:
        raise VisualError(f"model out_dim {model.config['out_dim']} ≠ text encoder width {A_ph.shape[1]}")
    images, extras = torch.from_numpy(train_set.images), torch.from_numpy(train_set.extras)
    n, B, T = len(train_set), int(conf["batch"]), float(conf["temperature"])
    # category-balanced sampling, softened: p ∝ count^-balance (rugs and tables fill many frames)
    counts = np.bincount(y_cat.numpy(), minlength=len(vocab.categories)).astype(np.float64)
    w = counts[y_cat.numpy()] ** -float(conf.get("balance", 0.0))
    w /= w.sum()
    steps = max(1, math.ceil(n / B))
    opt = torch.optim.AdamW(model.parameters(), lr=float(conf["lr"]), weight_decay=float(conf["weight_decay"]))
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=float(conf["lr"]), total_steps=int(conf["epochs"]) * steps, pct_start=0.15
    )
    hist: dict[str, Any] = {
        "epochs": [],
        "vocabulary": {"categories": vocab.categories, "colours": vocab.colours},
        "n_train": n,
        "n_val": len(val_set),
        "train_scenes": sorted(set(train_set.scene)),
        "val_scenes": sorted(set(val_set.scene)),
        "conf": conf,
    }
    ep_iter = range(int(conf["epochs"]))
    if progress:
        from tqdm import tqdm

        ep_iter = tqdm(ep_iter, desc="visual head", unit="epoch", leave=False)
    for ep in ep_iter:
        model.train()
        order = rng.choice(n, size=n, replace=True, p=w) if conf.get("balance", 0.0) else rng.permutation(n)
        tot = np.zeros(3)
        for s in range(steps):
            idx = torch.from_numpy(order[s * B : (s + 1) * B])
            if len(idx) < 2:  # BatchNorm needs two samples
                continue
            x, ex, rec = _augment(images[idx], extras[idx], conf, gen)
            z = model(x, ex)
            yp, yc, yl = y_ph[idx].clone(), y_cat[idx], y_col[idx].clone()
            yp[rec], yl[rec] = -1, -1  # recoloured: category term only
            losses = [
                F.cross_entropy(z @ A.T / T, y, ignore_index=-1) if bool((y >= 0).any()) else z.sum() * 0
                for A, y in ((A_ph, yp), (A_cat, yc), (A_col, yl))
            ]
            loss = losses[0] + losses[1] + losses[2]
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += [float(v.detach()) * len(idx) for v in losses]
        row = dict(zip(("loss_phrase", "loss_category", "loss_colour"), (tot / n).tolist()))
        row["loss"] = float(sum(tot) / n)
        row["epoch"] = ep + 1
        hist["epochs"].append(row)
        if progress:
            ep_iter.set_postfix(loss=f"{row['loss']:.3f}")
    model.eval()
    hist["seconds"] = time.time() - t0
    hist["train_accuracy"] = accuracy(model, train_set, vocab, vocab.anchors(encoder))
    if len(val_set):
        hist["val_accuracy"] = accuracy(model, val_set, eval_vocab, eval_vocab.anchors(encoder))
        hist["val_vocabulary"] = {"categories": eval_vocab.categories, "colours": eval_vocab.colours}
    return model, hist


def _conf(conf: dict | str | None) -> dict:
    try:
        return resolve_conf(confs, conf, what="visual head conf")
    except ConfError as e:
        raise VisualError(str(e)) from None


def main(
    dataset_root: str | os.PathLike,
    out_path: str | os.PathLike = DEFAULT_WEIGHTS,
    conf: dict | str = "default",
    encoder=None,
    progress: bool = True,
    scenes: Sequence[str] | None = None,
) -> dict:
    """Collect the crops of the train split's finished scenes (or `scenes`), train Eq. (1), save
    the weights to `out_path` with meta (dataset generator/versions from coquad.json, scenes,
    conf, text encoder, accuracies); returns that summary."""
    from coquad.io import IOFormatError, read_json

    cfg = _conf(conf)
    root = Path(dataset_root)
    if encoder is None:
        from methods.corefgs.text_encoder import default_encoder

        encoder = default_encoder()
    t0 = time.time()
    crops = collect_training_crops(
        root,
        "train",
        scenes=scenes,
        frame_step=int(cfg["frame_step"]),
        min_pixels=int(cfg["min_pixels"]),
        progress=progress,
    )
    t_collect = time.time() - t0
    model, hist = train_visual_head(crops, encoder, cfg, progress=progress)
    generator: dict = {}
    try:
        man = read_json(root / "coquad.json")
        if isinstance(man, dict):
            generator = {"generator": man.get("generator", {}), "coquad_version": man.get("coquad_version")}
    except IOFormatError:
        pass
    meta = {
        "dataset": generator,
        "scenes": sorted(set(crops.scene)),
        "train_scenes": hist["train_scenes"],
        "val_scenes": hist["val_scenes"],
        "conf": cfg,
        "text_encoder": getattr(encoder, "name", type(encoder).__name__),
        "dim": int(model.config["out_dim"]),
        "crop_size": CROP_SIZE,
        "vocabulary": hist["vocabulary"],
        "n_crops": len(crops),
        "train_accuracy": hist["train_accuracy"],
        "val_accuracy": hist.get("val_accuracy"),
        "final_loss": hist["epochs"][-1] if hist["epochs"] else None,
        "seconds_collect": t_collect,
        "seconds_train": hist["seconds"],
        "torch": torch.__version__,
    }
    save_visual_head(model, out_path, meta)
    return {**meta, "path": str(out_path), "bytes": Path(out_path).stat().st_size, "history": hist}


__all__ = [
    "CropSet",
    "Vocabulary",
    "accuracy",
    "annotated_scene_keys",
    "collect_training_crops",
    "confs",
    "main",
    "phrase",
    "train_visual_head",
]
