"""Reading a dataset: `Dataset` (the root and its manifest), `Scene` (the public part of one scene,
all a method may see) and `SceneAnnotations` (the evaluator's part)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from coquad import DATASET_FORMAT
from coquad.dataset.layout import (
    ANNOTATIONS,
    MANIFEST,
    NAME_RE,
    SCENE_FILE,
    frame_name,
    is_finished_scene,
    scene_key,
)
from coquad.dataset.records import (
    MASK_TYPES,
    Camera,
    DatasetError,
    Query,
    SceneInfo,
    SceneTruth,
    _need,
)
from coquad.io import (
    IOFormatError,
    ReadLedger,
    Trajectory,
    parse_json_text,
    read_bytes,
    read_depth_m,
    read_instance_png,
    read_json,
    read_png,
    read_text,
    read_tum,
)


class Scene:
    """The public part of one scene, read lazily. This is all a method may see."""

    def __init__(self, root: Path, split: str, scene: str, ledger: ReadLedger | None = None):
        self.root = Path(root)
        self.split, self.name = split, scene
        self.dir = self.root / split / scene
        self.ledger = ledger
        if not is_finished_scene(self.root, scene_key(split, scene)):
            raise DatasetError(f"{self.dir / SCENE_FILE}: file not found")
        try:
            self.info = SceneInfo.from_json(read_json(self.dir / SCENE_FILE, ledger), str(self.dir / SCENE_FILE))
        except IOFormatError as e:
            raise DatasetError(str(e)) from None
        self._cameras: dict[str, Camera] = {}
        self._queries: list[Query] | None = None

    @property
    def key(self) -> str:
        return scene_key(self.split, self.name)

    @property
    def agents(self) -> list[str]:
        return sorted(self.info.agents)

    def agent_dir(self, agent: str) -> Path:
        if agent not in self.info.agents:
            raise DatasetError(f"{self.key}: no agent {agent!r} (agents: {', '.join(self.agents)})")
        return self.dir / f"agent_{agent}"

    def camera(self, agent: str) -> Camera:
        if agent not in self._cameras:
            p = self.agent_dir(agent) / "camera.json"
            try:
                self._cameras[agent] = Camera.from_json(read_json(p, self.ledger), str(p))
            except IOFormatError as e:
                raise DatasetError(str(e)) from None
        return self._cameras[agent]

    def poses(self, agent: str) -> Trajectory:
        """`T_L_C` of the mapping frames, in the agent's own local frame (rgbd-posed track)."""
        return _read_traj(self.agent_dir(agent) / "poses.txt", self.info.agents[agent].num_frames, self.ledger)

    def timestamps(self, agent: str) -> np.ndarray:
        p = self.agent_dir(agent) / "timestamps.txt"
        try:
            text = read_text(p, self.ledger)
        except IOFormatError as e:
            raise DatasetError(str(e)) from None
        try:
            rows = [ln.split() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
            if any(len(r) != 2 for r in rows):
                raise ValueError
            t = np.array([float(r[1]) for r in rows])
        except (ValueError, IndexError):
            raise DatasetError(f"{p}: each line must be 'frame_name seconds'") from None
        if not np.all(np.isfinite(t)):
            raise DatasetError(f"{p}: timestamps must be finite")
        if len(t) != self.info.agents[agent].num_frames:
            raise DatasetError(f"{p}: {len(t)} lines, scene.json says {self.info.agents[agent].num_frames} frames")
        if [r[0] for r in rows] != self.frame_ids(agent):
            raise DatasetError(f"{p}: frame names must be {frame_name(0)}, {frame_name(1)}, … in order")
        if len(t) > 1 and not np.all(np.diff(t) > 0):
            raise DatasetError(f"{p}: timestamps must increase")
        return t

    def frame_ids(self, agent: str) -> list[str]:
        return [frame_name(i) for i in range(self.info.agents[agent].num_frames)]

    @property
    def size(self) -> tuple[int, int]:
        """(height, width) of every image of the scene."""
        return (self.info.height, self.info.width)

    def rgb(self, agent: str, i: int) -> np.ndarray:
        return read_png(self.agent_dir(agent) / "rgb" / f"{frame_name(i)}.png", np.uint8, 3, self.size)

    def depth_m(self, agent: str, i: int) -> np.ndarray:
        return read_depth_m(
            self.agent_dir(agent) / "depth" / f"{frame_name(i)}.png", self.camera(agent).depth_scale, self.size
        )

    def masks2d(self, agent: str, i: int) -> np.ndarray:
        """Class-agnostic segment ids (uint16, 0 = none), shuffled per frame."""
        return read_instance_png(self.agent_dir(agent) / "masks2d" / f"{frame_name(i)}.png", self.size)

    def query_view_poses(self, agent: str) -> Trajectory:
        """`T_L_C` of the held-out query views, in the agent's local frame."""
        return _read_traj(
            self.agent_dir(agent) / "query_views" / "poses.txt", self.info.agents[agent].num_query_views, self.ledger
        )

    def query_view_rgb(self, agent: str, view: str) -> np.ndarray:
        return read_png(self.agent_dir(agent) / "query_views" / "rgb" / f"{view}.png", np.uint8, 3, self.size)

    def queries(self) -> list[Query]:
        if self._queries is None:
            p = self.dir / "queries.json"
            try:
                obj = read_json(p, self.ledger)
            except IOFormatError as e:
                raise DatasetError(str(e)) from None
            if not isinstance(obj, list):
                raise DatasetError(f"{p}: must be a JSON list of queries")
            out, seen = [], set()
            for i, q in enumerate(obj):
                w = f"{p}: [{i}]"
                qid = _need(q, "query_id", w, str)
                if qid in seen:
                    raise DatasetError(f"{w}: duplicate query_id {qid!r}")
                seen.add(qid)
                agent = _need(q, "agent", w, str)
                if agent not in self.info.agents:
                    raise DatasetError(f"{w}: unknown agent {agent!r}")
                out.append(Query(qid, agent, _need(q, "view", w, str), _need(q, "text", w, str)))
            self._queries = out
        return self._queries


def _read_traj(path: Path, expected: int, ledger: ReadLedger | None = None) -> Trajectory:
    try:
        tr = read_tum(path, ledger=ledger)
    except IOFormatError as e:
        raise DatasetError(str(e)) from None
    if len(tr) != expected:
        raise DatasetError(f"{path}: {len(tr)} poses, scene.json says {expected}")
    return tr


class SceneAnnotations:
    """The evaluator's part of one scene (annotations/<split>/<scene>/)."""

    def __init__(self, root: Path, split: str, scene: str, ledger: ReadLedger | None = None):
        self.dir = Path(root) / ANNOTATIONS / split / scene
        self.ledger = ledger
        p = self.dir / "gt.json"
        if not p.is_file():
            raise DatasetError(f"{p}: file not found (is this a public copy without annotations/?)")
        try:
            self.truth = SceneTruth.from_json(read_json(p, ledger), str(p))
        except IOFormatError as e:
            raise DatasetError(str(e)) from None

    def world_poses(self, agent: str, expected: int | None = None) -> Trajectory:
        p = self.dir / f"agent_{agent}" / "poses_world.txt"
        try:
            tr = read_tum(p, ledger=self.ledger)
        except IOFormatError as e:
            raise DatasetError(str(e)) from None
        if expected is not None and len(tr) != expected:
            raise DatasetError(f"{p}: {len(tr)} poses, expected {expected}")
        return tr

    def instance_map(self, agent: str, i: int) -> np.ndarray:
        return read_instance_png(self.dir / f"agent_{agent}" / "instance" / f"{frame_name(i)}.png")

    def query_view_instance_map(self, agent: str, view: str) -> np.ndarray:
        return read_instance_png(self.dir / f"agent_{agent}" / "query_views" / "instance" / f"{view}.png")

    def query_view_world_poses(self, agent: str) -> Trajectory:
        p = self.dir / f"agent_{agent}" / "query_views_poses_world.txt"
        try:
            return read_tum(p, ledger=self.ledger)
        except IOFormatError as e:
            raise DatasetError(str(e)) from None

    def query_masks_rle(self, query_id: str) -> dict:
        """`{"amodal": RLE, "visible": RLE}` of a query, as stored (JSON RLE)."""
        p = self.dir / "masks" / f"{query_id}.json"
        try:
            obj = read_json(p, self.ledger)
        except IOFormatError as e:
            raise DatasetError(str(e)) from None
        if not isinstance(obj, dict):
            raise DatasetError(f"{p}: must be a JSON object with 'amodal' and 'visible'")
        for k in MASK_TYPES:
            if k not in obj:
                raise DatasetError(f"{p}: missing field '{k}'")
        return obj


class Dataset:
    """A CoQuad-Ref dataset root: its manifest and scenes.

    Every file read through it is recorded with its sha256 in `ledger` (the evaluator checks
    them against the manifest and records what it scored against)."""

    def __init__(self, root: str | os.PathLike):
        from coquad.dataset.transaction import recover_pending

        self.root = Path(root)
        self.ledger = ReadLedger()
        # an edit killed half-way (`coquad import annotations`) is finished or undone first, so
        # a reader sees the old state or the new one, whole (docs/FORMAT.md §1.1)
        recover_pending(self.root)
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: not a directory")
        mp = self.root / MANIFEST
        if not mp.is_file():
            raise DatasetError(f"{mp}: file not found (not a CoQuad-Ref dataset root)")
        try:
            data = read_bytes(mp, self.ledger)
            self.manifest = parse_json_text(data, str(mp))
        except IOFormatError as e:
            raise DatasetError(str(e)) from None
        self.manifest_sha256 = self.ledger.sha256[str(mp)]
        fmt = self.manifest.get("format") if isinstance(self.manifest, dict) else None
        if fmt != DATASET_FORMAT:
            raise DatasetError(f"{mp}: format is {fmt!r}, expected {DATASET_FORMAT!r}")
        scenes = self.manifest.get("scenes")
        if not isinstance(scenes, list) or not all(isinstance(s, str) for s in scenes):
            raise DatasetError(f"{mp}: 'scenes' must be a list of 'split/scene' names")
        for k in scenes:
            parts = k.split("/")
            # a key is two plain names: '..', '.', an absolute path or a third part would lead
            # the readers outside the dataset (docs/FORMAT.md §5)
            if len(parts) != 2 or not all(NAME_RE.match(x) for x in parts) or parts[0] == ANNOTATIONS:
                raise DatasetError(f"{mp}: scene key {k!r} is not 'split/scene' of names matching {NAME_RE.pattern}")
        if len(set(scenes)) != len(scenes):
            raise DatasetError(f"{mp}: a scene is listed twice in 'scenes'")
        for field in ("files", "annotation_files"):
            v = self.manifest.get(field, {})
            if not isinstance(v, dict) or not all(isinstance(d, str) for d in v.values()):
                raise DatasetError(f"{mp}: {field!r} must map relative paths to sha256 strings")
        self.scene_keys: list[str] = list(scenes)

    def scene(self, key: str) -> Scene:
        if key not in self.scene_keys:
            raise DatasetError(f"{self.root}: no scene {key!r} (scenes: {', '.join(self.scene_keys) or 'none'})")
        split, name = key.split("/")
        return Scene(self.root, split, name, self.ledger)

    def scenes(self, split: str | None = None) -> Iterator[Scene]:
        for k in self.scene_keys:
            if split is None or k.split("/")[0] == split:
                yield self.scene(k)

    def annotations(self, key: str) -> SceneAnnotations:
        if key not in self.scene_keys:
            raise DatasetError(f"{self.root}: no scene {key!r} (scenes: {', '.join(self.scene_keys) or 'none'})")
        split, name = key.split("/")
        return SceneAnnotations(self.root, split, name, self.ledger)

    def manifest_digest(self, path: str | os.PathLike) -> str | None:
        """The sha256 the manifest lists for a file of the dataset (None: not listed)."""
        try:
            rel = Path(path).relative_to(self.root).as_posix()
        except ValueError:
            return None
        return self.manifest.get("files", {}).get(rel) or self.manifest.get("annotation_files", {}).get(rel)
