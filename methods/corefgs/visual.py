"""The image side of CoRef-GS's shared semantic space: a small visual head that embeds masked
crops of object segments into the text space of `text_encoder`. In the paper it is CLIP's: the
leaf embedding e_z is "the CLIP-aligned semantic embedding" (§III-B, Instance-aware Local Semantic
Map) and each relation-graph node "combines the CLIP embedding of its masked RGB crop" with its
geometry (§III-C).

No CLIP weights can be installed offline (method notes §0, §4), so the text side is MiniLM
(384-D) and the image side is this head, trained by our own code on the `train` split with
ground-truth instance masks and labels (allowed there, DESIGN §3). It is a stand-in for CLIP's
image tower, closed-vocabulary in effect (the categories and colours of the train split), and its
scores are not comparable to the paper's.

Input of one segment (`crop_inputs`):

* a 4-channel crop, `CROP_SIZE`² pixels: the square box around the mask's bounding box, its side
  1.15 × the longer bbox side, centred on the bbox, padded where it leaves the image; RGB in
  [0, 1] with the pixels outside the mask set to 0.5 grey, and the mask itself as channel 3.
  The mask is applied at full resolution and both are then resized (area averaging), so at the
  resized mask's soft border the RGB is exactly the blend m·c + (1 − m)·0.5;
* 4 extras: log metric width and height of the bbox (pixel extent × median mask depth / fx, fy,
  metres), log median depth (metres) and the mask's fill of its bbox (area / bbox area). Where no
  depth is given (`depth_m=None`, the rgb track) or the mask has no valid depth, the median depth
  defaults to `DEFAULT_DEPTH_M` = 2 m, a typical indoor viewing distance, so the sizes are those
  of the segment seen at 2 m; training sees that case too (`conf["no_depth_prob"]`).

Network (`VisualHead`, ≈0.6 M parameters at width 32): a 7-layer 3×3 CNN (BN, ReLU; a stride-2
stem, then 24² → 12² → 6² → 3²) pooled by mean and max, an MLP on the standardised extras, and an
MLP to D, L2-normalised.

Training (`train_visual_head`), contrastive against fixed text anchors φ = Φ_text(·): with
z the unit embedding of a crop and T = 0.07 (the CLIP/paper temperature),

    L = CE(z·Φ_phrase / T, y_phrase) + CE(z·Φ_cat / T, y_cat) + CE(z·Φ_col / T, y_col)       (1)

over (a) the phrases "<colour> <category>" of every category × colour seen in training, (b) the
category words, (c) the colour words. Light augmentation: horizontal flip, brightness ±10 % of
the object's pixels, a small random shift/scale of the crop box, and dropping the depth (the
no-depth extras).
"""

from __future__ import annotations

import io
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

import torch
import torch.nn.functional as F
from torch import nn

from coquad.errors import CoquadError

CROP_SIZE = 48
#: the box around a mask's bbox is this much larger than the bbox's longer side
CROP_EXPAND = 1.15
#: median depth assumed where none is known (no depth image, or no valid depth in the mask), metres
DEFAULT_DEPTH_M = 2.0
EXTRAS_NAMES = ("log_width_m", "log_height_m", "log_median_depth_m", "bbox_fill")
TEMPERATURE = 0.07
DEFAULT_WEIGHTS = Path(__file__).with_name("weights") / "visual_head.pt"
_FORMAT = "coquad-visual-head-1"
_GREY = 0.5
# CLIP's image normalisation (OpenAI CLIP; open_clip.constants OPENAI_DATASET_MEAN/STD)
_CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
_CLIP_STD = (0.26862954, 0.26130258, 0.27577711)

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


class VisualError(CoquadError):
    """Bad crop inputs, an unreadable or missing weights file, or training data that cannot be used."""


# --------------------------------------------------------------------------- crops


def _check_crop_args(rgb, masks, depth_m, K) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise VisualError(f"rgb must be a uint8 (H, W, 3) image, got {rgb.dtype} {rgb.shape}")
    H, W = rgb.shape[:2]
    masks = np.asarray(masks)
    if masks.ndim != 3 or masks.shape[1:] != (H, W):
        raise VisualError(f"masks must be (N, {H}, {W}) to match the image, got {masks.shape}")
    masks = masks.astype(bool, copy=False)
    if depth_m is not None:
        depth_m = np.asarray(depth_m, dtype=np.float64)
        if depth_m.shape != (H, W):
            raise VisualError(f"depth_m must be ({H}, {W}) to match the image, got {depth_m.shape}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise VisualError("K must be a finite 3×3 intrinsics matrix with positive focal lengths")
    return rgb, masks, depth_m, K


def crop_box(mask: np.ndarray) -> tuple[int, int, int, int, int]:
    """(x0, y0, x1, y1, side) of a non-empty mask: its bbox (x1, y1 exclusive) and the top-left
    corner and side of the square crop box (may leave the image), side = ceil(1.15·max(w, h))."""
    cols, rows = np.flatnonzero(mask.any(0)), np.flatnonzero(mask.any(1))
    x0, x1, y0, y1 = int(cols[0]), int(cols[-1]) + 1, int(rows[0]), int(rows[-1]) + 1
    return x0, y0, x1, y1, max(1, math.ceil(CROP_EXPAND * max(x1 - x0, y1 - y0) - 1e-9))


def _square(x0: int, y0: int, x1: int, y1: int, side: int) -> tuple[int, int]:
    """Top-left corner of the `side`-square centred on the bbox (integer pixels)."""
    return int(math.floor((x0 + x1 - side) / 2.0)), int(math.floor((y0 + y1 - side) / 2.0))


def crop_inputs(rgb: np.ndarray, masks: np.ndarray, depth_m: np.ndarray | None, K: np.ndarray,
                size: int = CROP_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """Masked crops and size extras of N segments of one image (module doc).

    rgb uint8 (H, W, 3); masks bool (N, H, W), may overlap; depth_m float (H, W) z-depth in metres,
    NaN (or ≤ 0) invalid, or None; K 3×3 intrinsics at this image size. Returns images float32
    (N, 4, size, size) — RGB in [0, 1] with outside-mask pixels 0.5, channel 3 the mask — and
    extras float32 (N, 4) = [log width_m, log height_m, log median depth_m, area / bbox area],
    width_m = bbox width px · d_med / fx, height_m = bbox height px · d_med / fy; d_med = 2 m
    (`DEFAULT_DEPTH_M`) where depth is None or has no valid value in the mask. Empty masks are an
    error (drop invisible segments first).
    """
    import cv2

    rgb, masks, depth_m, K = _check_crop_args(rgb, masks, depth_m, K)
    size = int(size)
    if size < 4:
        raise VisualError(f"crop size must be ≥ 4, got {size}")
    N, H, W = masks.shape
    images = np.empty((N, 4, size, size), np.float32)
    extras = np.empty((N, 4), np.float32)
    fx, fy = float(K[0, 0]), float(K[1, 1])
    area = masks.reshape(N, H * W).sum(1)
    if np.any(area == 0):
        raise VisualError(f"empty masks at {np.nonzero(area == 0)[0].tolist()}: drop invisible segments first")
    rgb01 = rgb.astype(np.float32) / 255.0
    for n in range(N):
        m = masks[n]
        x0, y0, x1, y1, side = crop_box(m)
        sx, sy = _square(x0, y0, x1, y1, side)
        # a grey, mask-free canvas, with the part of the square inside the image copied in
        canvas = np.empty((side, side, 4), np.float32)
        canvas[..., :3] = _GREY
        canvas[..., 3] = 0.0
        ix0, iy0, ix1, iy1 = max(sx, 0), max(sy, 0), min(sx + side, W), min(sy + side, H)
        sub_m = m[iy0:iy1, ix0:ix1]
        dst = canvas[iy0 - sy:iy1 - sy, ix0 - sx:ix1 - sx]
        dst[..., :3] = np.where(sub_m[..., None], rgb01[iy0:iy1, ix0:ix1], _GREY)
        dst[..., 3] = sub_m
        interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
        images[n] = cv2.resize(canvas, (size, size), interpolation=interp).transpose(2, 0, 1)
        d_med = DEFAULT_DEPTH_M
        if depth_m is not None:
            d = depth_m[m]
            d = d[np.isfinite(d) & (d > 0)]
            if d.size:
                d_med = float(np.median(d))
        bw, bh = x1 - x0, y1 - y0
        extras[n] = (math.log(bw * d_med / fx), math.log(bh * d_med / fy), math.log(d_med), area[n] / (bw * bh))
    return images, extras


def extras_without_depth(extras: np.ndarray) -> np.ndarray:
    """The extras `crop_inputs` would give for the same segments with depth_m=None: sizes rescaled
    from the median depth to `DEFAULT_DEPTH_M` (log w' = log w − log d + log 2 m)."""
    e = np.array(extras, dtype=np.float32, copy=True)
    shift = math.log(DEFAULT_DEPTH_M) - e[..., 2]
    e[..., 0] += shift
    e[..., 1] += shift
    e[..., 2] = math.log(DEFAULT_DEPTH_M)
    return e


# --------------------------------------------------------------------------- the network


class VisualHead(nn.Module):
    """Small CNN on the 4-channel crop + MLP on the extras → unit vector in R^out_dim (module doc)."""

    def __init__(self, out_dim: int = 384, width: int = 32, dropout: float = 0.0) -> None:
        super().__init__()
        if int(out_dim) < 1 or int(width) < 4 or not 0 <= float(dropout) < 1:
            raise VisualError(f"VisualHead needs out_dim ≥ 1, width ≥ 4, 0 ≤ dropout < 1; got {out_dim}, {width}, {dropout}")
        #: what save/load need to rebuild it
        self.config = {"out_dim": int(out_dim), "width": int(width), "dropout": float(dropout)}
        w = int(width)

        def blk(i: int, o: int, stride: int = 1) -> list:
            return [nn.Conv2d(i, o, 3, stride, 1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True)]

        # stride-2 stem: a full-resolution first layer cost ~5× the time per crop on 2 cores
        self.features = nn.Sequential(
            *blk(4, w, 2), *blk(w, w), nn.MaxPool2d(2),
            *blk(w, 2 * w), *blk(2 * w, 2 * w), nn.MaxPool2d(2),
            *blk(2 * w, 4 * w), *blk(4 * w, 4 * w), nn.MaxPool2d(2),
            *blk(4 * w, 4 * w))
        self.extras_mlp = nn.Sequential(nn.Linear(4, w), nn.ReLU(inplace=True), nn.Linear(w, w), nn.ReLU(inplace=True))
        self.head = nn.Sequential(nn.Dropout(float(dropout)), nn.Linear(8 * w + w, 8 * w), nn.ReLU(inplace=True),
                                  nn.Dropout(float(dropout)), nn.Linear(8 * w, int(out_dim)))
        # standardisation of the extras, set from the training set (saved with the weights)
        self.register_buffer("extras_mean", torch.zeros(4))
        self.register_buffer("extras_std", torch.ones(4))

    def forward(self, images: torch.Tensor, extras: torch.Tensor) -> torch.Tensor:
        """images (B, 4, S, S), extras (B, 4) → (B, out_dim) unit rows."""
        f = self.features(images)
        f = torch.cat([f.mean((2, 3)), f.amax((2, 3))], 1)
        e = self.extras_mlp((extras - self.extras_mean) / self.extras_std)
        return F.normalize(self.head(torch.cat([f, e], 1)), dim=1)


def _forward_batched(model, images: np.ndarray, extras: np.ndarray, batch: int = 256) -> np.ndarray:
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            out.append(model(torch.from_numpy(np.ascontiguousarray(images[i:i + batch])),
                             torch.from_numpy(np.ascontiguousarray(extras[i:i + batch]))).numpy())
    return np.concatenate(out).astype(np.float32) if out else np.zeros((0, model.config["out_dim"]), np.float32)


class CropEmbedder:
    """Embeds segments of an image with a trained `VisualHead`: `embed(rgb, masks, depth_m, K)`
    → (N, D) float32 unit rows (N may be 0 → (0, D)); batched, no grad, model in eval mode."""

    def __init__(self, model, name: str | None = None, batch_size: int = 256, meta: dict | None = None) -> None:
        self.model = model.eval()
        #: the weights file's meta (text encoder, vocabulary, scenes, accuracies), {} for a bare model
        self.meta = dict(meta or {})
        self.dim = int(model.config["out_dim"])
        self.name = name or f"coquad-visual-head(width={model.config['width']})"
        self.batch_size = int(batch_size)

    def embed(self, rgb: np.ndarray, masks: np.ndarray, depth_m: np.ndarray | None, K: np.ndarray) -> np.ndarray:
        images, extras = crop_inputs(rgb, masks, depth_m, K, CROP_SIZE)
        return _forward_batched(self.model, images, extras, self.batch_size)


def save_visual_head(model, path: str | os.PathLike, meta: dict | None = None) -> None:
    """Write `{"format", "config", "state_dict", "meta"}` with torch.save, atomically (meta must be
    JSON-able: it is checked here, so a file that `load_visual_head` can read is all that is written)."""
    from coquad.io import atomic_write_bytes

    meta = dict(meta or {})
    try:
        meta = json.loads(json.dumps(meta))  # plain types only: weights_only loading must read it back
    except (TypeError, ValueError) as e:
        raise VisualError(f"visual head meta must be JSON-able: {e}") from None
    buf = io.BytesIO()
    torch.save({"format": _FORMAT, "config": dict(model.config), "state_dict": model.state_dict(), "meta": meta}, buf)
    atomic_write_bytes(path, buf.getvalue())


def _one_line(e: Exception, limit: int = 200) -> str:
    """A torch.load/load_state_dict error as one short line (torch's are multi-line, with ANSI codes)."""
    import re

    text = re.sub(r"\x1b\[[0-9;]*m", "", str(e))
    m = re.search(r"Unsupported global: GLOBAL (\S+)", text)
    if m:  # weights_only refused a pickled object: say which, not torch's advice to bypass it
        return f"refused by weights_only loading (pickled object {m.group(1)}; a weights file holds only tensors)"
    text = " ".join(text.split())
    return f"{type(e).__name__}: {text[:limit]}{'…' if len(text) > limit else ''}"


def load_visual_head(path: str | os.PathLike) -> tuple[Any, dict]:
    """(VisualHead in eval mode, meta) from `save_visual_head`'s file, loaded with
    weights_only=True (no pickled code runs); anything else is a one-line VisualError."""
    path = Path(path)
    if not path.is_file():
        raise VisualError(f"visual head weights {path}: file not found")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise VisualError(f"cannot read visual head weights {path}: {_one_line(e)}") from None
    if not isinstance(blob, dict) or blob.get("format") != _FORMAT:
        raise VisualError(f"{path} is not a visual head weights file ({_FORMAT})")
    cfg, sd = blob.get("config"), blob.get("state_dict")
    if not isinstance(cfg, dict) or not isinstance(sd, dict):
        raise VisualError(f"{path}: visual head weights lack 'config' or 'state_dict'")
    try:
        model = VisualHead(**cfg)
        model.load_state_dict(sd)
    except VisualError:
        raise
    except Exception as e:
        raise VisualError(f"{path}: weights do not fit the visual head {cfg}: {_one_line(e)}") from None
    meta = blob.get("meta", {})
    return model.eval(), dict(meta) if isinstance(meta, dict) else {}


def load_crop_embedder(path: str | os.PathLike | None = None) -> CropEmbedder:
    """The `CropEmbedder` of a weights file (default: the shipped `DEFAULT_WEIGHTS`)."""
    p = Path(path) if path is not None else DEFAULT_WEIGHTS
    if not p.is_file():
        raise VisualError(f"visual head weights {p} not found: train them with `coquad train corefgs --data DATASET`")
    model, meta = load_visual_head(p)
    return CropEmbedder(model, name=f"coquad-visual-head:{p.name}:{meta.get('text_encoder', '?')}", meta=meta)


# --------------------------------------------------------------------------- open_clip


class OpenClipCropEmbedder:
    """The image tower of an open_clip model from a local checkpoint, on the same masked crops
    (grey outside the mask, resized to the model's input size, CLIP mean/std), with the `embed`
    API of `CropEmbedder`. Arguments and loading as `text_encoder.OpenClipEncoder` (nothing is
    downloaded); needs a working `open_clip_torch`, which this machine kind lacks (its PyPI
    torchvision dependency is a CUDA build)."""

    def __init__(self, model_name: str, checkpoint: str | os.PathLike, model_config: str | os.PathLike | None = None,
                 batch_size: int = 64, device: str = "cpu") -> None:
        from methods.corefgs.text_encoder import load_open_clip

        model, _ = load_open_clip(model_name, checkpoint, model_config, device, VisualError, "OpenClipCropEmbedder")
        ckpt = Path(checkpoint)
        self.model = model.eval()
        size = getattr(model.visual, "image_size", 224)
        self.image_size = int(size[0] if isinstance(size, (tuple, list)) else size)
        cfg = getattr(model.visual, "preprocess_cfg", None) or {}
        self.mean = tuple(cfg.get("mean", _CLIP_MEAN))
        self.std = tuple(cfg.get("std", _CLIP_STD))
        self.device = device
        self.batch_size = int(batch_size)
        self.name = f"open_clip:{model_name}:{ckpt.name}"
        probe = np.zeros((8, 8, 3), np.uint8)
        self.dim = int(self.embed(probe, np.ones((1, 8, 8), bool), None, np.eye(3)).shape[1])

    def pixels(self, rgb: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """(N, 3, S, S) float32 normalised model input of the masked crops."""
        images, _ = crop_inputs(rgb, masks, None, np.eye(3), self.image_size)
        mean = np.asarray(self.mean, np.float32)[None, :, None, None]
        std = np.asarray(self.std, np.float32)[None, :, None, None]
        return (images[:, :3] - mean) / std

    def embed(self, rgb: np.ndarray, masks: np.ndarray, depth_m: np.ndarray | None, K: np.ndarray) -> np.ndarray:
        _check_crop_args(rgb, masks, depth_m, K)
        x = self.pixels(rgb, masks)
        out = []
        with torch.no_grad():
            for i in range(0, len(x), self.batch_size):
                t = torch.from_numpy(x[i:i + self.batch_size]).to(self.device)
                out.append(self.model.encode_image(t, normalize=True).float().cpu().numpy())
        if not out:
            return np.zeros((0, getattr(self, "dim", 0)), np.float32)
        return np.concatenate(out).astype(np.float32)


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
        if not (len(self.extras) == len(self.category) == len(self.colour) == len(self.scene) == len(self.instance) == n):
            raise VisualError("CropSet fields must all have one entry per crop")

    def __len__(self) -> int:
        return len(self.images)

    def subset(self, idx: Sequence[int] | np.ndarray) -> "CropSet":
        idx = np.asarray(idx, dtype=np.int64)
        return CropSet(self.images[idx], self.extras[idx], [self.category[i] for i in idx], [self.colour[i] for i in idx],
                       [self.scene[i] for i in idx], [self.instance[i] for i in idx])

    @staticmethod
    def concat(sets: Sequence["CropSet"], size: int = CROP_SIZE) -> "CropSet":
        sets = [s for s in sets if len(s)]
        if not sets:
            return CropSet(np.zeros((0, 4, size, size), np.float32), np.zeros((0, 4), np.float32), [], [], [], [])
        return CropSet(np.concatenate([s.images for s in sets]), np.concatenate([s.extras for s in sets]),
                       sum((s.category for s in sets), []), sum((s.colour for s in sets), []),
                       sum((s.scene for s in sets), []), sum((s.instance for s in sets), []))


def finished_scenes(dataset_root: str | os.PathLike, split: str = "train") -> list[str]:
    """Scene names of `split` that are finished: public scene.json and annotations gt.json both
    present (a scene being generated has neither under its final name). The manifest is not
    consulted, so scenes can be used while the split is still being written."""
    root = Path(dataset_root)
    d = root / split
    if not d.is_dir():
        return []
    return sorted(p.name for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")
                  and (p / "scene.json").is_file() and (root / "annotations" / split / p.name / "gt.json").is_file())


def collect_training_crops(dataset_root: str | os.PathLike, split: str = "train", scenes: Sequence[str] | None = None,
                           frame_step: int = 10, min_pixels: int = 150, progress: bool = False) -> CropSet:
    """Crops and labels of every ground-truth instance segment with ≥ min_pixels pixels, in every
    frame_step-th mapping frame of every agent of the split's finished scenes (or `scenes`):
    rgb, depth (metres) and the agent's K from the public scene; the instance map and the
    instances' category and attributes["colour"] from the annotations (train split only)."""
    from coquad.dataset import DatasetError, Scene, SceneAnnotations

    root = Path(dataset_root)
    have = finished_scenes(root, split)
    names = list(have) if scenes is None else [s.split("/")[-1] for s in scenes]
    missing = [s for s in names if s not in have]
    if missing:
        raise VisualError(f"{root}: no finished {split} scene(s) {', '.join(missing)} (finished: {', '.join(have) or 'none'})")
    if not names:
        raise VisualError(f"{root}: no finished {split} scenes (each needs {split}/<scene>/scene.json and "
                          f"annotations/{split}/<scene>/gt.json)")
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
            lab = labels[sc.key] = {inst.id: (inst.category, str(inst.attributes.get("colour", "")))
                                    for inst in ann.truth.instances}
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
        parts.append(CropSet(images, extras, [lab[k][0] for k in keep], [lab[k][1] for k in keep],
                             [sc.key] * len(keep), keep))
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
        return (encoder.encode(self.phrases), encoder.encode([c.replace("_", " ") for c in self.categories]),
                encoder.encode(self.colours))

    @staticmethod
    def of(*sets: CropSet) -> "Vocabulary":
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


def train_visual_head(crops: CropSet, encoder, conf: dict | str = "default", progress: bool = False,
                      model=None) -> tuple[Any, dict]:
    """Train (or fine-tune `model`) with Eq. (1) on `crops` less the scenes in conf["val_scenes"]
    (names "T03" or keys "train/T03"), which are held out and scored. Returns (model in eval
    mode, history: per-epoch losses, train/held-out top-1 accuracies, vocabulary, seconds)."""
    conf = _resolve_conf(conf)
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
        model = VisualHead(out_dim=int(A_ph.shape[1]), width=int(conf["width"]), dropout=float(conf.get("dropout", 0.0)))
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
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=float(conf["lr"]), total_steps=int(conf["epochs"]) * steps,
                                                pct_start=0.15)
    hist: dict[str, Any] = {"epochs": [], "vocabulary": {"categories": vocab.categories, "colours": vocab.colours},
                            "n_train": n, "n_val": len(val_set), "train_scenes": sorted(set(train_set.scene)),
                            "val_scenes": sorted(set(val_set.scene)), "conf": conf}
    ep_iter = range(int(conf["epochs"]))
    if progress:
        from tqdm import tqdm

        ep_iter = tqdm(ep_iter, desc="visual head", unit="epoch", leave=False)
    for ep in ep_iter:
        model.train()
        order = rng.choice(n, size=n, replace=True, p=w) if conf.get("balance", 0.0) else rng.permutation(n)
        tot = np.zeros(3)
        for s in range(steps):
            idx = torch.from_numpy(order[s * B:(s + 1) * B])
            if len(idx) < 2:  # BatchNorm needs two samples
                continue
            x, ex, rec = _augment(images[idx], extras[idx], conf, gen)
            z = model(x, ex)
            yp, yc, yl = y_ph[idx].clone(), y_cat[idx], y_col[idx].clone()
            yp[rec], yl[rec] = -1, -1  # recoloured: category term only
            losses = [F.cross_entropy(z @ A.T / T, y, ignore_index=-1) if bool((y >= 0).any()) else z.sum() * 0
                      for A, y in ((A_ph, yp), (A_cat, yc), (A_col, yl))]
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


def _unknown_conf(name: str):
    raise VisualError(f"unknown visual head conf {name!r} (choose from {', '.join(confs)})")


def _resolve_conf(conf: dict | str) -> dict:
    if isinstance(conf, str):
        if conf not in confs:
            _unknown_conf(conf)
        return dict(confs[conf])
    return {**confs["default"], **conf}


def main(dataset_root: str | os.PathLike, out_path: str | os.PathLike = DEFAULT_WEIGHTS, conf: dict | str = "default",
         encoder=None, progress: bool = True, scenes: Sequence[str] | None = None) -> dict:
    """Collect the crops of the train split's finished scenes (or `scenes`), train Eq. (1), save
    the weights to `out_path` with meta (dataset generator/versions from coquad.json, scenes,
    conf, text encoder, accuracies); returns that summary."""
    from coquad.io import IOFormatError, read_json

    cfg = _resolve_conf(conf)
    root = Path(dataset_root)
    if encoder is None:
        from methods.corefgs.text_encoder import default_encoder

        encoder = default_encoder()
    t0 = time.time()
    crops = collect_training_crops(root, "train", scenes=scenes, frame_step=int(cfg["frame_step"]),
                                   min_pixels=int(cfg["min_pixels"]), progress=progress)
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


__all__ = ["CROP_SIZE", "CropEmbedder", "CropSet", "DEFAULT_DEPTH_M", "DEFAULT_WEIGHTS", "OpenClipCropEmbedder",
           "VisualError", "VisualHead", "Vocabulary", "accuracy", "collect_training_crops", "confs", "crop_box",
           "crop_inputs", "extras_without_depth", "finished_scenes", "load_crop_embedder", "load_visual_head", "main",
           "phrase", "save_visual_head", "train_visual_head"]
