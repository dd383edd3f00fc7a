"""`coquad check`: a dataset's files against its manifest, and each scene's format."""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coquad.dataset.layout import ANNOTATIONS, MANIFEST, view_name
from coquad.dataset.read import Dataset
from coquad.dataset.records import MASK_TYPES, DatasetError
from coquad.dataset.write import _walk_files
from coquad.io import IOFormatError, rle_to_coco, sha256_file


@dataclass
class CheckReport:
    root: Path
    problems: list[str] = field(default_factory=list)
    checked_files: int = 0
    annotations_present: bool = True

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> str:
        lines = []
        ann = "present" if self.annotations_present else "absent (public copy)"
        if self.ok:
            lines.append(f"OK: {self.root}: {self.checked_files} files match the manifest; annotations {ann}")
        else:
            lines.append(f"FAILED: {self.root}: {len(self.problems)} problem(s); annotations {ann}")
            shown = self.problems[:50]
            lines.extend(f"  - {p}" for p in shown)
            if len(self.problems) > len(shown):
                lines.append(f"  … and {len(self.problems) - len(shown)} more")
        return "\n".join(lines)


def check_dataset(root: str | os.PathLike, progress: bool = False) -> CheckReport:
    """Check format and checksums: every listed file present and intact, nothing unlisted,
    every scene's JSON valid and its frame counts matching the files."""
    ds = Dataset(root)  # raises DatasetError for a root that is not a dataset at all
    rep = CheckReport(ds.root)
    man = ds.manifest
    files = man.get("files", {})
    ann_files = man.get("annotation_files", {})
    if not isinstance(files, dict) or not isinstance(ann_files, dict):
        rep.problems.append(f"{MANIFEST}: 'files' and 'annotation_files' must be objects")
        return rep
    rep.annotations_present = (ds.root / ANNOTATIONS).is_dir()
    todo = list(files.items()) + (list(ann_files.items()) if rep.annotations_present else [])
    it: Iterable = todo
    if progress:
        from tqdm import tqdm

        it = tqdm(todo, desc="checksums", unit="file", leave=False)
    for rel, digest in it:
        p = ds.root / rel
        if ".." in Path(rel).parts or Path(rel).is_absolute():
            rep.problems.append(f"{MANIFEST}: unsafe path {rel!r}")
        elif not p.is_file():
            rep.problems.append(f"missing: {rel}")
        elif sha256_file(p) != digest:
            rep.problems.append(f"corrupt (sha256 differs): {rel}")
        else:
            rep.checked_files += 1
    listed = set(files) | set(ann_files)
    for k in ds.scene_keys:
        if not (ds.root / k).is_dir():
            rep.problems.append(f"missing scene folder: {k}")
            continue
        for p in _walk_files(ds.root / k):
            rel = p.relative_to(ds.root).as_posix()
            if rel not in listed:
                rep.problems.append(f"not in manifest: {rel}")
        if rep.annotations_present and (ds.root / ANNOTATIONS / k).is_dir():
            for p in _walk_files(ds.root / ANNOTATIONS / k):
                rel = p.relative_to(ds.root).as_posix()
                if rel not in listed:
                    rep.problems.append(f"not in manifest: {rel}")
        rep.problems.extend(_check_scene_structure(ds, k, rep.annotations_present))
    return rep


def _check_scene_structure(ds: Dataset, key: str, with_annotations: bool) -> list[str]:
    """Format checks of one scene: JSON valid, counts and image sizes consistent."""
    out: list[str] = []
    try:
        sc = ds.scene(key)
        W, H = sc.info.width, sc.info.height
        qs = sc.queries()
        for a in sc.agents:
            cam = sc.camera(a)
            if (cam.width, cam.height) != (W, H):
                out.append(f"{key}: agent {a}: camera.json size {cam.width}×{cam.height} ≠ scene {W}×{H}")
            if not np.array_equal(sc.poses(a).stamps, sc.timestamps(a)):
                out.append(f"{key}: agent_{a}: timestamps.txt differs from the stamps of poses.txt")
            nq = sc.info.agents[a].num_query_views
            if nq:
                sc.query_view_poses(a)
            ad = sc.agent_dir(a)
            for sub, n, pat in (
                ("rgb", sc.info.agents[a].num_frames, "{:06d}.png"),
                ("depth", sc.info.agents[a].num_frames, "{:06d}.png"),
                ("masks2d", sc.info.agents[a].num_frames, "{:06d}.png"),
                ("query_views/rgb", nq, "v{:03d}.png"),
            ):
                have = sorted(p.name for p in (ad / sub).glob("*.png")) if (ad / sub).is_dir() else []
                want = [pat.format(i) for i in range(n)]
                if have != want:
                    miss = sorted(set(want) - set(have))
                    extra = sorted(set(have) - set(want))
                    out.append(
                        f"{key}: agent_{a}/{sub}: expected {n} images"
                        + (f", missing {miss[:3]}{'…' if len(miss) > 3 else ''}" if miss else "")
                        + (f", unexpected {extra[:3]}" if extra else "")
                    )
            if sc.info.agents[a].num_frames:
                img = sc.rgb(a, 0)
                if img.shape[:2] != (H, W):
                    out.append(f"{key}: agent_{a}/rgb/000000.png is {img.shape[1]}×{img.shape[0]}, scene is {W}×{H}")
        views = {a: {view_name(i) for i in range(sc.info.agents[a].num_query_views)} for a in sc.agents}
        for q in qs:
            if q.view not in views[q.agent]:
                out.append(f"{key}: queries.json: query {q.query_id} names view {q.view!r} that agent {q.agent} lacks")
        if with_annotations:
            ann = ds.annotations(key)
            qids = {q.query_id for q in qs}
            if set(ann.truth.queries) != qids:
                d1 = sorted(qids - set(ann.truth.queries))
                d2 = sorted(set(ann.truth.queries) - qids)
                out.append(f"{key}: gt.json queries differ from queries.json (missing {d1[:3]}, extra {d2[:3]})")
            for a in sc.agents:
                if a not in ann.truth.S_W_L:
                    out.append(f"{key}: gt.json lacks S_W_L{a}")
                ann.world_poses(a, sc.info.agents[a].num_frames)
            for q in qs[:]:
                m = ann.query_masks_rle(q.query_id)
                for mt in MASK_TYPES:
                    coco = rle_to_coco(m[mt], f"{key}: masks/{q.query_id}.json: {mt}")
                    if list(coco["size"]) != [H, W]:
                        out.append(f"{key}: masks/{q.query_id}.json: {mt} is {coco['size']}, scene is [{H}, {W}]")
    except (DatasetError, IOFormatError) as e:
        out.append(str(e))
    return out
