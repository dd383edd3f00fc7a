"""Writing a dataset: `SceneWriter` (one scene, all or nothing) and the `coquad.json` manifest."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from coquad import DATASET_FORMAT, __version__
from coquad.dataset.layout import (
    AGENT_RE,
    ANNOTATIONS,
    MANIFEST,
    NAME_RE,
    QUERY_ID_RE,
    SCENE_FILE,
    finished_scene_keys,
    frame_name,
    view_name,
)
from coquad.dataset.records import Camera, DatasetError, Query, SceneInfo, SceneTruth
from coquad.geometry import Sim3, axis_angle_rotation
from coquad.io import (
    IOFormatError,
    Trajectory,
    atomic_write_json,
    atomic_write_text,
    read_json,
    rle_encode,
    sha256_file,
    write_depth_mm,
    write_instance_png,
    write_png,
    write_tum,
)


def random_local_frame(rng: np.random.Generator) -> Sim3:
    """`S_W_L`: a robot's odometry frame, a rigid transform of the world far from identity."""
    R = axis_angle_rotation([0, 0, 1], float(rng.uniform(30, 330))) @ axis_angle_rotation(
        rng.normal(size=3), float(rng.uniform(0.5, 3.0))
    )
    t = np.r_[rng.uniform(2.0, 6.0, 2) * rng.choice([-1, 1], 2), rng.uniform(-0.5, 0.5)]
    return Sim3(1.0, R, t)


def shuffled_segments(ids: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Class-agnostic segments as SAM would give them: same regions, ids shuffled per frame."""
    present = np.unique(ids)
    present = present[present > 0]
    lut = np.zeros(int(ids.max()) + 1 if ids.size else 1, dtype=np.uint16)
    lut[present] = rng.permutation(len(present)) + 1
    return lut[ids]


class SceneWriter:
    """Writes one scene into temporary folders; `close()` renames both into place.

    Annotations are moved first and the public folder last, so a public `scene.json` means a
    finished scene (`--resume` can rely on it). On an exception nothing is left behind.
    """

    def __init__(self, root: str | os.PathLike, split: str, scene: str, overwrite: bool = False):
        if not NAME_RE.match(split) or not NAME_RE.match(scene):
            raise DatasetError(f"split and scene names must match {NAME_RE.pattern}: {split!r}, {scene!r}")
        self.root = Path(root)
        self.split, self.scene = split, scene
        self.final_pub = self.root / split / scene
        self.final_ann = self.root / ANNOTATIONS / split / scene
        for p in (self.final_pub, self.final_ann):
            if p.exists() and not overwrite:
                raise DatasetError(f"{p}: already exists")
        self.overwrite = overwrite
        self.pub = self.root / split / f".{scene}.partial"
        self.ann = self.root / ANNOTATIONS / split / f".{scene}.partial"
        for p in (self.pub, self.ann):
            shutil.rmtree(p, ignore_errors=True)
            p.mkdir(parents=True)
        self._closed = False

    def __enter__(self) -> SceneWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None and not self._closed:
            raise DatasetError("SceneWriter left without close(scene_info)")
        if exc_type is not None:
            self.abort()

    def abort(self) -> None:
        shutil.rmtree(self.pub, ignore_errors=True)
        shutil.rmtree(self.ann, ignore_errors=True)

    def _a(self, agent: str) -> Path:
        if not AGENT_RE.match(agent):
            raise DatasetError(f"agent name {agent!r} is not one capital letter")
        return self.pub / f"agent_{agent}"

    def write_camera(self, agent: str, cam: Camera) -> None:
        atomic_write_json(self._a(agent) / "camera.json", cam.to_json())

    def write_frame(
        self,
        agent: str,
        i: int,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        masks2d: np.ndarray,
        instance: np.ndarray,
    ) -> None:
        a = self._a(agent)
        n = frame_name(i)
        write_png(a / "rgb" / f"{n}.png", np.asarray(rgb, dtype=np.uint8))
        write_depth_mm(a / "depth" / f"{n}.png", depth_m)
        write_instance_png(a / "masks2d" / f"{n}.png", masks2d)
        write_instance_png(self.ann / f"agent_{agent}" / "instance" / f"{n}.png", instance)

    def write_poses(self, agent: str, T_L_C: Trajectory, T_W_C: Trajectory) -> None:
        a = self._a(agent)
        write_tum(a / "poses.txt", T_L_C, header=f"T_L_C of agent {agent}, local frame L (camera-to-local), TUM")
        write_tum(
            self.ann / f"agent_{agent}" / "poses_world.txt",
            T_W_C,
            header=f"T_W_C of agent {agent}, world frame W (camera-to-world), TUM",
        )
        atomic_write_text(
            a / "timestamps.txt",
            "# frame_name seconds (RGB capture time)\n"
            + "".join(f"{frame_name(i)} {float(t)!r}\n" for i, t in enumerate(T_L_C.stamps)),
        )

    def write_query_view(self, agent: str, v: int, rgb: np.ndarray) -> None:
        write_png(self._a(agent) / "query_views" / "rgb" / f"{view_name(v)}.png", np.asarray(rgb, dtype=np.uint8))

    def write_query_view_poses(self, agent: str, T_L_C: Trajectory, T_W_C: Trajectory) -> None:
        write_tum(self._a(agent) / "query_views" / "poses.txt", T_L_C, header=f"T_L_C of agent {agent}'s query views")
        write_tum(
            self.ann / f"agent_{agent}" / "query_views_poses_world.txt",
            T_W_C,
            header=f"T_W_C of agent {agent}'s query views",
        )

    def write_query_view_instance(self, agent: str, v: int, instance: np.ndarray) -> None:
        """The query view's global instance map (annotations: the query generator's input)."""
        self._a(agent)
        write_instance_png(self.ann / f"agent_{agent}" / "query_views" / "instance" / f"{view_name(v)}.png", instance)

    def write_query_masks(self, query_id: str, amodal: np.ndarray, visible: np.ndarray) -> None:
        _write_masks(self.ann, query_id, *check_query_masks(query_id, amodal, visible))

    def write_queries(self, queries: list[Query]) -> None:
        atomic_write_json(self.pub / "queries.json", [q.to_json() for q in queries])

    def write_truth(self, truth: SceneTruth) -> None:
        atomic_write_json(self.ann / "gt.json", truth.to_json())

    def close(self, info: SceneInfo) -> None:
        """Write scene.json and move the scene into place (annotations first)."""
        atomic_write_json(self.pub / SCENE_FILE, info.to_json())
        for tmp, final in ((self.ann, self.final_ann), (self.pub, self.final_pub)):
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
        self._closed = True


def check_query_masks(query_id: str, amodal: np.ndarray, visible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The truth masks of a query as booleans, or a DatasetError: the id must be valid, the amodal
    mask non-empty and the visible mask inside it (docs/FORMAT.md §9.2)."""
    if not isinstance(query_id, str) or not QUERY_ID_RE.match(query_id):
        raise DatasetError(f"query id {query_id!r} must match {QUERY_ID_RE.pattern}")
    amodal, visible = np.asarray(amodal, bool), np.asarray(visible, bool)
    if amodal.shape != visible.shape or amodal.ndim != 2:
        raise DatasetError(f"query {query_id}: amodal and visible masks must be 2-D of one size")
    if not amodal.any():
        raise DatasetError(f"query {query_id}: empty amodal mask (ground truth must be non-empty)")
    if (visible & ~amodal).any():
        raise DatasetError(f"query {query_id}: visible mask is not inside the amodal mask")
    return amodal, visible


def _write_masks(ann_dir: Path, query_id: str, amodal: np.ndarray, visible: np.ndarray) -> None:
    atomic_write_json(
        ann_dir / "masks" / f"{query_id}.json",
        {"amodal": rle_encode(amodal), "visible": rle_encode(visible)},
        indent=None,
    )


def write_scene_queries(
    root: str | os.PathLike,
    key: str,
    queries: list[Query],
    truth: SceneTruth,
    masks: dict[str, tuple[np.ndarray, np.ndarray]],
) -> None:
    """Give a finished scene a new set of queries: `queries.json`, gt.json (`truth`) and the truth
    masks of the queries in `masks` (query id → (amodal, visible)); masks of queries no longer
    asked are removed. For adding queries to a scene after it was written (drawn annotations);
    every check of `SceneWriter` is made, on everything, before anything is written.
    """
    from coquad.dataset.layout import annotations_dir, has_annotations, is_finished_scene, scene_dir

    root = Path(root)
    pub, ann = scene_dir(root, key), annotations_dir(root, key)
    if not is_finished_scene(root, key) or not has_annotations(root, key):
        raise DatasetError(f"{root}: no finished scene {key!r} with annotations")
    qids = [q.query_id for q in queries]
    if len(set(qids)) != len(qids):
        raise DatasetError(f"{key}: duplicate query ids")
    if set(truth.queries) != set(qids):
        raise DatasetError(f"{key}: the truth's queries differ from the queries")
    checked = {q: check_query_masks(q, *m) for q, m in masks.items()}
    missing = [q for q in qids if q not in checked and not (ann / "masks" / f"{q}.json").is_file()]
    if missing:
        raise DatasetError(f"{key}: no truth masks for {', '.join(missing[:5])}")
    for q, (amodal, visible) in checked.items():
        _write_masks(ann, q, amodal, visible)
    for p in sorted((ann / "masks").glob("*.json")) if (ann / "masks").is_dir() else []:
        if p.stem not in truth.queries:
            p.unlink()
    atomic_write_json(pub / "queries.json", [q.to_json() for q in queries])
    atomic_write_json(ann / "gt.json", truth.to_json())


def _walk_files(root: Path) -> Iterator[Path]:
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for f in sorted(filenames):
            if not f.startswith("."):
                yield Path(dirpath) / f


def find_scene_keys(root: Path) -> list[str]:
    """Finished scenes under a root (`coquad.dataset.layout.finished_scene_keys`)."""
    return finished_scene_keys(root)


def write_manifest(
    root: str | os.PathLike,
    generator: dict | None = None,
    progress: bool = False,
) -> dict:
    """(Re)write `<root>/coquad.json` over every finished scene, with a sha256 per file.

    Public files and annotation files are listed apart, so a copy without `annotations/` still
    checks clean.
    """
    root = Path(root)
    keys = find_scene_keys(root)
    files: dict[str, str] = {}
    ann_files: dict[str, str] = {}
    paths = []
    for k in keys:
        paths.extend((p, False) for p in _walk_files(root / k))
        ap = root / ANNOTATIONS / k
        if ap.is_dir():
            paths.extend((p, True) for p in _walk_files(ap))
    it: Iterable = paths
    if progress:
        from tqdm import tqdm

        it = tqdm(paths, desc="manifest", unit="file", leave=False)
    for p, is_ann in it:
        rel = p.relative_to(root).as_posix()
        (ann_files if is_ann else files)[rel] = sha256_file(p)
    old = {}
    if (root / MANIFEST).is_file():
        try:
            old = read_json(root / MANIFEST)
        except IOFormatError:
            old = {}
    manifest = {
        "format": DATASET_FORMAT,
        "format_version": 1,
        "coquad_version": __version__,
        "generator": generator if generator is not None else old.get("generator", {}),
        "scenes": keys,
        "files": files,
        "annotation_files": ann_files,
    }
    atomic_write_json(root / MANIFEST, manifest)
    return manifest
