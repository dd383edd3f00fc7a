"""Referring-mask adapters: rendered masks of open-vocabulary / referring 3DGS methods → query ids.

A method is run with the query views as its evaluation cameras, in the query-view order
(`interop.query_views`) and named `frame_{k+1:05d}` (`coquad export --query-views`), and with
each query's prompt: the query id (best: it is unique) or its text. Each layout in `MASK_LAYOUTS`
is what the method's public code writes (the table in docs/BASELINES.md §2, "Mask adapters");
`n = k + 1` is the view number in the names. A file is matched to a query by (view number,
prompt), or by its prompt alone when that is a query id.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from coquad.dataset import Scene
from coquad.io import rle_encode
from interop.adapters.base import Adapter, AdapterError, AdapterOutput
from interop.query_views import query_view_index, read_view_order

#: ReasonGrounder colours similarity through its own 9-colour map; similarity 0 (no object) is
#: its first colour (0.19, 0.07, 0.23), written by torchvision's save_image as (48, 18, 59).
REASONGROUNDER_BACKGROUND_RGB = (48, 18, 59)


@dataclass
class MaskFile:
    path: Path
    view_number: int | None  # n = k + 1 (None when the name carries none)
    prompt: str


@dataclass
class MatchReport:
    method: str
    setting: str
    matched: dict[str, Path] = field(default_factory=dict)  # query id → file
    missing: list[str] = field(default_factory=list)  # query ids with no file
    unmatched: list[str] = field(default_factory=list)  # files matching no query
    ambiguous: list[str] = field(default_factory=list)  # files matching several queries
    duplicates: list[str] = field(default_factory=list)  # queries with several files (first kept)
    resized: int = 0

    def lines(self) -> list[str]:
        total = len(self.matched) + len(self.missing)
        out = [
            f"{self.method} → setting {self.setting}: {len(self.matched)}/{total} queries matched"
            + (f", {self.resized} mask(s) resized to the scene size (nearest)" if self.resized else "")
        ]
        for name, items in (
            ("no file for", self.missing),
            ("files matching no query", self.unmatched),
            ("files matching several queries", self.ambiguous),
            ("queries with several files (first used)", self.duplicates),
        ):
            if items:
                out.append(f"  {name} ({len(items)}): {', '.join(items[:8])}{' …' if len(items) > 8 else ''}")
        return out


def _norm(s: str) -> str:
    return re.sub(r"[\s_]+", " ", s.strip().lower())


# --------------------------------------------------------------------------- scanning per method


def _first_number(s: str) -> int | None:
    m = re.search(r"\d+", s)
    return int(m.group(0)) if m else None


def scan_opengaussian(root: Path) -> list[MaskFile]:
    d = root / "renders_cluster_silhouette" if (root / "renders_cluster_silhouette").is_dir() else root
    out = []
    for p in sorted(d.glob("*.png")):
        m = re.match(r"^(frame_\d+|[^_]+)_(.+)$", p.stem)
        if m:
            out.append(MaskFile(p, _first_number(m.group(1)), m.group(2)))
        else:
            out.append(MaskFile(p, None, p.stem))
    return out


def scan_langsplat(root: Path) -> list[MaskFile]:
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir() and re.fullmatch(r"\d+", p.name)):
        for p in sorted(d.glob("chosen_*.png")):
            out.append(MaskFile(p, int(d.name), p.stem[len("chosen_") :]))
    return out


def scan_langsplatv2(root: Path) -> list[MaskFile]:
    out = scan_langsplat(root)
    pred = root / "pred"
    if pred.is_dir():
        for d in sorted(p for p in pred.iterdir() if p.is_dir() and re.fullmatch(r"frame_\d+", p.name)):
            for p in sorted([*d.glob("*.jpg"), *d.glob("*.png")]):
                out.append(MaskFile(p, _first_number(d.name), p.stem))
    return out


def scan_refersplat(root: Path) -> list[MaskFile]:
    d = root / "renders_npy" if (root / "renders_npy").is_dir() else root
    out = []
    for p in sorted(d.glob("*.npy")):
        # render.py writes '{:05d}'.format(number) + category: the first 5 digits are the number
        # (a number ≥ 100000 has more digits; then the first digit run is taken)
        m = re.match(r"^(\d{5})(.*)$", p.stem) if not re.match(r"^\d{6,}", p.stem) else re.match(r"^(\d+)(.*)$", p.stem)
        out.append(MaskFile(p, int(m.group(1)), m.group(2)) if m else MaskFile(p, None, p.stem))
    return out


def scan_reasongrounder(root: Path) -> list[MaskFile]:
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        for p in sorted(d.glob("*.png")):
            if re.fullmatch(r"\d+", p.stem):  # skip <k>_gt.png
                out.append(MaskFile(p, int(p.stem) + 1, d.name))
    return out


# --------------------------------------------------------------------------- decoding per method


def _imread(path: Path):
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise AdapterError(f"{path}: not a readable image")
    return img


def _gray(img: np.ndarray) -> np.ndarray:
    import cv2

    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint16:
        img = (img // 257).astype(np.uint8)
    return img


def decode_gray(threshold: int):
    def f(path: Path) -> np.ndarray:
        return _gray(_imread(path)) > threshold

    return f


def decode_npy(path: Path) -> np.ndarray:
    try:
        a = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as e:
        raise AdapterError(f"{path}: not a readable .npy array ({e})") from None
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2 or not np.issubdtype(a.dtype, np.number):
        raise AdapterError(f"{path}: expected an H×W×1 (or H×W) numeric mask, got shape {a.shape} {a.dtype}")
    return a >= 0.5


def decode_reasongrounder(path: Path) -> np.ndarray:
    img = _imread(path)
    if img.ndim != 3 or img.shape[2] < 3:
        raise AdapterError(f"{path}: expected ReasonGrounder's colour-mapped similarity image (RGB)")
    rgb = img[..., 2::-1].astype(np.int16)
    return np.abs(rgb - np.array(REASONGROUNDER_BACKGROUND_RGB)).max(axis=2) > 8


@dataclass(frozen=True)
class MaskLayout:
    """How one method names and encodes its rendered masks."""

    name: str
    scan: Callable[[Path], list[MaskFile]]
    decode: Callable[[Path], np.ndarray]
    produced_by: str


MASK_LAYOUTS: dict[str, MaskLayout] = {
    "opengaussian": MaskLayout(
        "OpenGaussian",
        scan_opengaussian,
        decode_gray(10),
        "its text-query rendering (text2obj/ours_<it>/renders_cluster_silhouette/)",
    ),
    "langsplat": MaskLayout(
        "LangSplat", scan_langsplat, decode_gray(127), "eval/evaluate_iou_loc.py (--output_dir/<dataset>/)"
    ),
    "langsplatv2": MaskLayout(
        "LangSplatV2",
        scan_langsplatv2,
        decode_gray(127),
        "its LERF evaluation (LangSplat layout, or pred/frame_<n>/<prompt>.jpg)",
    ),
    "refersplat": MaskLayout(
        "ReferSplat", scan_refersplat, decode_npy, "render.py (<model>/testccc/ours_<it>/renders_npy/)"
    ),
    "reasongrounder": MaskLayout(
        "ReasonGrounder",
        scan_reasongrounder,
        decode_reasongrounder,
        "render.py --render_target 3DVQA (<model>/train/3DVQA/)",
    ),
    "relags": MaskLayout(
        "ReLaGS",
        scan_langsplat,
        decode_gray(127),
        "no published evaluation script: LangSplat's layout (<n:05d>/chosen_<prompt>.png)",
    ),
}


def match_masks(
    method_key: str, native: Path, scene: Scene, setting: str, view_index: dict[tuple[str, str], int] | None = None
) -> tuple[dict[str, dict], MatchReport]:
    """Read a method's mask folder and return ({query_id: RLE}, report)."""
    import cv2

    mm = MASK_LAYOUTS[method_key]
    native = Path(native)
    if not native.is_dir():
        raise AdapterError(f"{native}: not a folder of {mm.name} masks")
    vidx = view_index or query_view_index(scene)
    queries = scene.queries()
    by_id = {q.query_id: q for q in queries}
    by_view_prompt: dict[tuple[int, str], list[str]] = {}
    for q in queries:
        n = vidx[(q.agent, q.view)] + 1 if (q.agent, q.view) in vidx else None
        for key in {q.text, _norm(q.text), q.query_id}:
            by_view_prompt.setdefault((n, key), []).append(q.query_id)
    rep = MatchReport(mm.name, setting)
    files = mm.scan(native)
    if not files:
        raise AdapterError(f"{native}: no {mm.name} mask files found (expected {mm.produced_by})")
    chosen: dict[str, Path] = {}
    for f in files:
        rel = f.path.relative_to(native).as_posix()
        if f.prompt in by_id:
            hits = [f.prompt]
        else:
            hits = (
                by_view_prompt.get((f.view_number, f.prompt))
                or by_view_prompt.get((f.view_number, _norm(f.prompt)))
                or []
            )
            hits = list(dict.fromkeys(hits))
        if not hits:
            rep.unmatched.append(rel)
        elif len(hits) > 1:
            rep.ambiguous.append(rel)
        elif hits[0] in chosen:
            rep.duplicates.append(hits[0])
        else:
            chosen[hits[0]] = f.path
    H, W = scene.info.height, scene.info.width
    preds = {}
    for qid in (q.query_id for q in queries):
        if qid not in chosen:
            rep.missing.append(qid)
            continue
        m = mm.decode(chosen[qid])
        if m.shape != (H, W):
            m = cv2.resize(m.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
            rep.resized += 1
        preds[qid] = rle_encode(m)
        rep.matched[qid] = chosen[qid]
    return preds, rep


# --------------------------------------------------------------------------- the adapters


def read_masks(
    method_key: str, native: str | Path, scene: Scene, setting: str = "fused", view_order: str | Path | None = None
) -> AdapterOutput:
    """One `referring` setting of `scene` from a method's mask folder; `view_order` is the
    method's camera order (an export's view_order.txt; default: `query_view_index`)."""
    settings = ["fused"] + scene.agents
    if setting not in settings:
        raise AdapterError(f"--setting must be one of {', '.join(settings)}, got {setting!r}")
    vidx = read_view_order(Path(view_order), scene) if view_order else None
    preds, rep = match_masks(method_key, Path(native), scene, setting, vidx)
    name = MASK_LAYOUTS[method_key].name
    return AdapterOutput({"referring": {setting: preds}}, [f"{name} rendered masks ({setting})"], rep.lines())


def _mask_arguments(layout: MaskLayout, p: argparse.ArgumentParser) -> None:
    p.add_argument("native", metavar="NATIVE_OUTPUT", help=f"{layout.name}'s mask folder")
    p.add_argument(
        "--setting", default="fused", help="map the masks were rendered from: fused (default) or an agent letter"
    )
    p.add_argument(
        "--view-order", help="the method's query-view order, one 'AGENT VIEW' per line (default: A's views, then B's)"
    )


MASK_ADAPTERS: dict[str, Adapter] = {
    key: Adapter(
        key,
        mm.name,
        f"{mm.name}: rendered masks ({mm.produced_by})",
        partial(_mask_arguments, mm),
        partial(read_masks, key),
        ("setting", "view_order"),
        ("view_order",),
    )
    for key, mm in MASK_LAYOUTS.items()
}
