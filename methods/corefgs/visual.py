"""The image side of CoRef-GS's shared semantic space, at answer time: a small visual head that
embeds masked crops of object segments into the text space of `text_encoder`. In the paper it is
CLIP's: the leaf embedding e_z is "the CLIP-aligned semantic embedding" (§III-B, Instance-aware
Local Semantic Map) and each relation-graph node "combines the CLIP embedding of its masked RGB
crop" with its geometry (§III-C).

No CLIP weights can be installed offline (docs/METHOD.md §4.5), so the text side is MiniLM
(384-D) and the image side is this head, trained by `visual_train` on the `train` split with
ground-truth instance masks and labels (docs/METHOD.md §4.10). It is a stand-in for CLIP's image
tower, closed-vocabulary in effect (the categories and colours of the train split), and its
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
  of the segment seen at 2 m; training sees that case too (`visual_train.confs`, "no_depth_prob").

Network (`VisualHead`, ≈0.6 M parameters at width 32): a 7-layer 3×3 CNN (BN, ReLU; a stride-2
stem, then 24² → 12² → 6² → 3²) pooled by mean and max, an MLP on the standardised extras, and an
MLP to D, L2-normalised. `save_visual_head` / `load_visual_head` are its weights file.
"""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path
from typing import Any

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


def crop_inputs(
    rgb: np.ndarray, masks: np.ndarray, depth_m: np.ndarray | None, K: np.ndarray, size: int = CROP_SIZE
) -> tuple[np.ndarray, np.ndarray]:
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
        dst = canvas[iy0 - sy : iy1 - sy, ix0 - sx : ix1 - sx]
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
            raise VisualError(
                f"VisualHead needs out_dim ≥ 1, width ≥ 4, 0 ≤ dropout < 1; got {out_dim}, {width}, {dropout}"
            )
        #: what save/load need to rebuild it
        self.config = {"out_dim": int(out_dim), "width": int(width), "dropout": float(dropout)}
        w = int(width)

        def blk(i: int, o: int, stride: int = 1) -> list:
            return [nn.Conv2d(i, o, 3, stride, 1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True)]

        # stride-2 stem: a full-resolution first layer cost ~5× the time per crop on 2 cores
        self.features = nn.Sequential(
            *blk(4, w, 2),
            *blk(w, w),
            nn.MaxPool2d(2),
            *blk(w, 2 * w),
            *blk(2 * w, 2 * w),
            nn.MaxPool2d(2),
            *blk(2 * w, 4 * w),
            *blk(4 * w, 4 * w),
            nn.MaxPool2d(2),
            *blk(4 * w, 4 * w),
        )
        self.extras_mlp = nn.Sequential(nn.Linear(4, w), nn.ReLU(inplace=True), nn.Linear(w, w), nn.ReLU(inplace=True))
        self.head = nn.Sequential(
            nn.Dropout(float(dropout)),
            nn.Linear(8 * w + w, 8 * w),
            nn.ReLU(inplace=True),
            nn.Dropout(float(dropout)),
            nn.Linear(8 * w, int(out_dim)),
        )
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
            out.append(
                model(
                    torch.from_numpy(np.ascontiguousarray(images[i : i + batch])),
                    torch.from_numpy(np.ascontiguousarray(extras[i : i + batch])),
                ).numpy()
            )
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

    def __init__(
        self,
        model_name: str,
        checkpoint: str | os.PathLike,
        model_config: str | os.PathLike | None = None,
        batch_size: int = 64,
        device: str = "cpu",
    ) -> None:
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
                t = torch.from_numpy(x[i : i + self.batch_size]).to(self.device)
                out.append(self.model.encode_image(t, normalize=True).float().cpu().numpy())
        if not out:
            return np.zeros((0, getattr(self, "dim", 0)), np.float32)
        return np.concatenate(out).astype(np.float32)


__all__ = [
    "CROP_SIZE",
    "CropEmbedder",
    "DEFAULT_DEPTH_M",
    "DEFAULT_WEIGHTS",
    "OpenClipCropEmbedder",
    "TEMPERATURE",
    "VisualError",
    "VisualHead",
    "crop_box",
    "crop_inputs",
    "extras_without_depth",
    "load_crop_embedder",
    "load_visual_head",
    "save_visual_head",
]
