"""CoQuad-Ref dataset format 1: readers, writers, the `coquad.json` manifest and `coquad check`.

Layout (DESIGN §3; every field, unit and frame is documented in docs/FORMAT.md):

    <root>/coquad.json
    <root>/<split>/<scene>/scene.json, queries.json
    <root>/<split>/<scene>/agent_<X>/camera.json, poses.txt, timestamps.txt,
        rgb/NNNNNN.png, depth/NNNNNN.png, masks2d/NNNNNN.png,
        query_views/rgb/vNNN.png, query_views/poses.txt
    <root>/annotations/<split>/<scene>/gt.json, masks/<query_id>.json,
        agent_<X>/poses_world.txt, agent_<X>/instance/NNNNNN.png,
        agent_<X>/query_views_poses_world.txt, agent_<X>/query_views/instance/vNNN.png

Methods read only the public part (`Scene`); the evaluator reads `SceneTruth` too.
"""

from __future__ import annotations

import math
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from coquad import DATASET_FORMAT, __version__
from coquad.errors import CoquadError
from coquad.geometry import GeometryError, Sim3, axis_angle_rotation
from coquad.io import (
    IOFormatError,
    Trajectory,
    atomic_write_json,
    atomic_write_text,
    read_depth_m,
    read_instance_png,
    read_json,
    read_png,
    read_tum,
    rle_encode,
    rle_to_coco,
    sha256_file,
    write_depth_mm,
    write_instance_png,
    write_png,
    write_tum,
)

MANIFEST = "coquad.json"
ANNOTATIONS = "annotations"
SCENE_FORMAT = "coquad-scene/1"
GT_FORMAT = "coquad-gt/1"
AGENT_RE = re.compile(r"^[A-Z]$")
QUERY_ID_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
QUERY_KINDS = ("local", "cooperative")
RELATION_TYPES = ("view-dependent", "view-independent", "none")
MASK_TYPES = ("amodal", "visible")


class DatasetError(CoquadError):
    """A dataset that is missing, malformed or inconsistent."""


def frame_name(i: int) -> str:
    return f"{i:06d}"


def view_name(i: int) -> str:
    return f"v{i:03d}"


def scene_key(split: str, scene: str) -> str:
    return f"{split}/{scene}"


def _need(obj: Any, key: str, where: str, types: Any = None) -> Any:
    """`obj[key]`, or a DatasetError naming the file and field; bools are not ints here."""
    if not isinstance(obj, dict) or key not in obj:
        raise DatasetError(f"{where}: missing field '{key}'")
    v = obj[key]
    if types is not None:
        allowed = types if isinstance(types, tuple) else (types,)
        if not isinstance(v, allowed) or (isinstance(v, bool) and bool not in allowed):
            raise DatasetError(f"{where}: field '{key}' has the wrong type ({type(v).__name__})")
    return v


# --------------------------------------------------------------------------- typed records


@dataclass(frozen=True, eq=False)
class Camera:
    """Pinhole intrinsics, OpenCV convention (pixel centres at integer coordinates)."""

    K: np.ndarray
    width: int
    height: int
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # OpenCV k1 k2 p1 p2 k3
    depth_scale: float = 0.001  # metres per depth PNG unit (millimetres)

    def to_json(self) -> dict:
        return {
            "model": "pinhole",
            "K": np.asarray(self.K, dtype=float).tolist(),
            "width": int(self.width),
            "height": int(self.height),
            "distortion_model": "opencv",
            "distortion": [float(v) for v in self.distortion],
            "depth_scale_m_per_unit": float(self.depth_scale),
            "depth_kind": "z",
        }

    @staticmethod
    def from_json(obj: Any, where: str = "camera.json") -> "Camera":
        K = np.asarray(_need(obj, "K", where, list), dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise DatasetError(f"{where}: K must be a 3×3 matrix with positive focal lengths")
        w = _need(obj, "width", where, int)
        h = _need(obj, "height", where, int)
        if w <= 0 or h <= 0:
            raise DatasetError(f"{where}: width and height must be positive")
        dist = tuple(float(v) for v in obj.get("distortion", [0.0] * 5))
        scale = float(obj.get("depth_scale_m_per_unit", 0.001))
        if not math.isfinite(scale) or scale <= 0:
            raise DatasetError(f"{where}: depth_scale_m_per_unit must be > 0")
        return Camera(K, w, h, dist, scale)

    def project(self, p_C: np.ndarray) -> np.ndarray:
        """Pixel coordinates (…, 2) of points in the OpenCV camera frame (no distortion)."""
        p = np.asarray(p_C, dtype=np.float64)
        uvw = p @ np.asarray(self.K).T
        return uvw[..., :2] / uvw[..., 2:3]


@dataclass
class AgentInfo:
    num_frames: int
    num_query_views: int

    def to_json(self) -> dict:
        return {"num_frames": self.num_frames, "num_query_views": self.num_query_views}


@dataclass
class SceneInfo:
    """The public `scene.json` of one scene."""

    split: str
    scene: str
    source: str  # "sim" | "real"
    width: int
    height: int
    agents: dict[str, AgentInfo]
    tracks: list[str] = field(default_factory=lambda: ["rgbd-posed", "rgb"])
    fps: float = 10.0
    query_stats: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def key(self) -> str:
        return scene_key(self.split, self.scene)

    def to_json(self) -> dict:
        return {
            "format": SCENE_FORMAT,
            "split": self.split,
            "scene": self.scene,
            "source": self.source,
            "image_size": {"width": self.width, "height": self.height},
            "fps": self.fps,
            "agents": {a: info.to_json() for a, info in sorted(self.agents.items())},
            "reference_agent": "A",
            "tracks": list(self.tracks),
            "query_stats": self.query_stats,
            **({"extra": self.extra} if self.extra else {}),
        }

    @staticmethod
    def from_json(obj: Any, where: str = "scene.json") -> "SceneInfo":
        if _need(obj, "format", where, str) != SCENE_FORMAT:
            raise DatasetError(f"{where}: format is {obj['format']!r}, expected {SCENE_FORMAT!r}")
        size = _need(obj, "image_size", where, dict)
        agents_obj = _need(obj, "agents", where, dict)
        agents = {}
        for a, v in agents_obj.items():
            if not AGENT_RE.match(a):
                raise DatasetError(f"{where}: agent name {a!r} is not one capital letter")
            agents[a] = AgentInfo(
                _need(v, "num_frames", f"{where}: agents.{a}", int),
                _need(v, "num_query_views", f"{where}: agents.{a}", int),
            )
        if "A" not in agents:
            raise DatasetError(f"{where}: agent A (the reference frame) is missing")
        source = _need(obj, "source", where, str)
        if source not in ("sim", "real"):
            raise DatasetError(f"{where}: source must be 'sim' or 'real', got {source!r}")
        return SceneInfo(
            split=_need(obj, "split", where, str),
            scene=_need(obj, "scene", where, str),
            source=source,
            width=_need(size, "width", f"{where}: image_size", int),
            height=_need(size, "height", f"{where}: image_size", int),
            agents=agents,
            tracks=list(obj.get("tracks", ["rgbd-posed", "rgb"])),
            fps=float(obj.get("fps", 10.0)),
            query_stats=dict(obj.get("query_stats", {})),
            extra=dict(obj.get("extra", {})),
        )


@dataclass(frozen=True)
class Query:
    """One referring query, asked from a held-out view of one agent (public)."""

    query_id: str
    agent: str
    view: str  # "v003" ↔ agent_<agent>/query_views/rgb/v003.png
    text: str

    def to_json(self) -> dict:
        return {"query_id": self.query_id, "agent": self.agent, "view": self.view, "text": self.text}


@dataclass(frozen=True)
class Instance:
    """An object of the scene, in world coordinates (annotations)."""

    id: int
    category: str
    attributes: dict = field(default_factory=dict)
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)  # oriented box centre, W, metres
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)  # full extents along the box axes
    yaw: float = 0.0  # box rotation about world z, radians
    support_parent: int | None = None

    def to_json(self) -> dict:
        return {
            "id": self.id,
            "category": self.category,
            "attributes": self.attributes,
            "obb": {"center": list(self.center), "size": list(self.size), "yaw_rad": self.yaw},
            "support_parent": self.support_parent,
        }

    @staticmethod
    def from_json(o: Any, where: str) -> "Instance":
        obb = o.get("obb", {})
        return Instance(
            id=_need(o, "id", where, int),
            category=_need(o, "category", where, str),
            attributes=dict(o.get("attributes", {})),
            center=tuple(float(v) for v in obb.get("center", (0, 0, 0))),
            size=tuple(float(v) for v in obb.get("size", (0, 0, 0))),
            yaw=float(obb.get("yaw_rad", 0.0)),
            support_parent=o.get("support_parent"),
        )


@dataclass(frozen=True)
class QueryTruth:
    """The evaluator's truth for one query (annotations/…/gt.json)."""

    query_id: str
    target_id: int
    kind: str  # local | cooperative
    relation_type: str  # view-dependent | view-independent | none
    relation: str | None = None
    landmark_id: int | None = None
    num_distractors: int = 0
    visible_fraction: float = 1.0
    parse: dict = field(default_factory=dict)  # {"target": ..., "relation": ..., "landmark": ...}

    @property
    def view_dependent(self) -> bool:
        return self.relation_type == "view-dependent"

    def to_json(self) -> dict:
        return {
            "target_id": self.target_id,
            "landmark_id": self.landmark_id,
            "relation": self.relation,
            "relation_type": self.relation_type,
            "view_dependent": self.view_dependent,
            "kind": self.kind,
            "num_distractors": self.num_distractors,
            "visible_fraction": self.visible_fraction,
            "parse": self.parse,
            "masks": f"masks/{self.query_id}.json",
        }

    @staticmethod
    def from_json(qid: str, o: Any, where: str) -> "QueryTruth":
        kind = _need(o, "kind", where, str)
        rtype = _need(o, "relation_type", where, str)
        if kind not in QUERY_KINDS:
            raise DatasetError(f"{where}: kind must be one of {QUERY_KINDS}, got {kind!r}")
        if rtype not in RELATION_TYPES:
            raise DatasetError(f"{where}: relation_type must be one of {RELATION_TYPES}, got {rtype!r}")
        return QueryTruth(
            query_id=qid,
            target_id=_need(o, "target_id", where, int),
            kind=kind,
            relation_type=rtype,
            relation=o.get("relation"),
            landmark_id=o.get("landmark_id"),
            num_distractors=int(o.get("num_distractors", 0)),
            visible_fraction=float(o.get("visible_fraction", 1.0)),
            parse=dict(o.get("parse", {})),
        )


@dataclass
class SceneTruth:
    """annotations/<split>/<scene>/gt.json: frames, instances and per-query truth."""

    S_W_L: dict[str, Sim3]  # agent → similarity from its local frame L to the world W
    instances: list[Instance]
    queries: dict[str, QueryTruth]

    def T_to_A(self, agent: str) -> Sim3:
        """`T_<X>_to_A = S_W_LA⁻¹ ∘ S_W_LX` (DESIGN §3)."""
        return self.S_W_L["A"].inverse() @ self.S_W_L[agent]

    def to_json(self) -> dict:
        out: dict[str, Any] = {"format": GT_FORMAT}
        for a, S in sorted(self.S_W_L.items()):
            out[f"S_W_L{a}"] = S.to_json()
        for a in sorted(self.S_W_L):
            if a != "A":
                out[f"T_{a}_to_A"] = self.T_to_A(a).to_json()
        out["instances"] = [i.to_json() for i in self.instances]
        out["queries"] = {q: t.to_json() for q, t in self.queries.items()}
        return out

    @staticmethod
    def from_json(obj: Any, where: str = "gt.json") -> "SceneTruth":
        if _need(obj, "format", where, str) != GT_FORMAT:
            raise DatasetError(f"{where}: format is {obj['format']!r}, expected {GT_FORMAT!r}")
        S_W_L = {}
        for k, v in obj.items():
            m = re.match(r"^S_W_L([A-Z])$", k)
            if m:
                try:
                    S_W_L[m.group(1)] = Sim3.from_json(v)
                except GeometryError as e:
                    raise DatasetError(f"{where}: {k}: {e}") from None
        if "A" not in S_W_L:
            raise DatasetError(f"{where}: missing field 'S_W_LA'")
        inst = [Instance.from_json(o, f"{where}: instances[{i}]") for i, o in enumerate(obj.get("instances", []))]
        qs = {
            q: QueryTruth.from_json(q, o, f"{where}: queries.{q}")
            for q, o in _need(obj, "queries", where, dict).items()
        }
        return SceneTruth(S_W_L, inst, qs)


# --------------------------------------------------------------------------- reading


class Scene:
    """The public part of one scene, read lazily. This is all a method may see."""

    def __init__(self, root: Path, split: str, scene: str):
        self.root = Path(root)
        self.split, self.name = split, scene
        self.dir = self.root / split / scene
        if not (self.dir / "scene.json").is_file():
            raise DatasetError(f"{self.dir / 'scene.json'}: file not found")
        try:
            self.info = SceneInfo.from_json(read_json(self.dir / "scene.json"), str(self.dir / "scene.json"))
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
                self._cameras[agent] = Camera.from_json(read_json(p), str(p))
            except IOFormatError as e:
                raise DatasetError(str(e)) from None
        return self._cameras[agent]

    def poses(self, agent: str) -> Trajectory:
        """`T_L_C` of the mapping frames, in the agent's own local frame (rgbd-posed track)."""
        return _read_traj(self.agent_dir(agent) / "poses.txt", self.info.agents[agent].num_frames)

    def timestamps(self, agent: str) -> np.ndarray:
        p = self.agent_dir(agent) / "timestamps.txt"
        try:
            rows = [ln.split() for ln in p.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
            t = np.array([float(r[1]) for r in rows])
        except FileNotFoundError:
            raise DatasetError(f"{p}: file not found") from None
        except (ValueError, IndexError):
            raise DatasetError(f"{p}: each line must be 'frame_name seconds'") from None
        if len(t) != self.info.agents[agent].num_frames:
            raise DatasetError(f"{p}: {len(t)} lines, scene.json says {self.info.agents[agent].num_frames} frames")
        if [r[0] for r in rows] != self.frame_ids(agent):
            raise DatasetError(f"{p}: frame names must be {frame_name(0)}, {frame_name(1)}, … in order")
        if len(t) > 1 and not np.all(np.diff(t) > 0):
            raise DatasetError(f"{p}: timestamps must increase")
        return t

    def frame_ids(self, agent: str) -> list[str]:
        return [frame_name(i) for i in range(self.info.agents[agent].num_frames)]

    def rgb(self, agent: str, i: int) -> np.ndarray:
        return read_png(self.agent_dir(agent) / "rgb" / f"{frame_name(i)}.png", np.uint8, 3)

    def depth_m(self, agent: str, i: int) -> np.ndarray:
        return read_depth_m(self.agent_dir(agent) / "depth" / f"{frame_name(i)}.png", self.camera(agent).depth_scale)

    def masks2d(self, agent: str, i: int) -> np.ndarray:
        """Class-agnostic segment ids (uint16, 0 = none), shuffled per frame."""
        return read_instance_png(self.agent_dir(agent) / "masks2d" / f"{frame_name(i)}.png")

    def query_view_poses(self, agent: str) -> Trajectory:
        """`T_L_C` of the held-out query views, in the agent's local frame."""
        return _read_traj(
            self.agent_dir(agent) / "query_views" / "poses.txt", self.info.agents[agent].num_query_views
        )

    def query_view_rgb(self, agent: str, view: str) -> np.ndarray:
        return read_png(self.agent_dir(agent) / "query_views" / "rgb" / f"{view}.png", np.uint8, 3)

    def queries(self) -> list[Query]:
        if self._queries is None:
            p = self.dir / "queries.json"
            try:
                obj = read_json(p)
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


def _read_traj(path: Path, expected: int) -> Trajectory:
    try:
        tr = read_tum(path)
    except IOFormatError as e:
        raise DatasetError(str(e)) from None
    if len(tr) != expected:
        raise DatasetError(f"{path}: {len(tr)} poses, scene.json says {expected}")
    return tr


class SceneAnnotations:
    """The evaluator's part of one scene (annotations/<split>/<scene>/)."""

    def __init__(self, root: Path, split: str, scene: str):
        self.dir = Path(root) / ANNOTATIONS / split / scene
        p = self.dir / "gt.json"
        if not p.is_file():
            raise DatasetError(f"{p}: file not found (is this a public copy without annotations/?)")
        try:
            self.truth = SceneTruth.from_json(read_json(p), str(p))
        except IOFormatError as e:
            raise DatasetError(str(e)) from None

    def world_poses(self, agent: str, expected: int | None = None) -> Trajectory:
        p = self.dir / f"agent_{agent}" / "poses_world.txt"
        try:
            tr = read_tum(p)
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
            return read_tum(p)
        except IOFormatError as e:
            raise DatasetError(str(e)) from None

    def query_masks_rle(self, query_id: str) -> dict:
        """`{"amodal": RLE, "visible": RLE}` of a query, as stored (JSON RLE)."""
        p = self.dir / "masks" / f"{query_id}.json"
        try:
            obj = read_json(p)
        except IOFormatError as e:
            raise DatasetError(str(e)) from None
        for k in MASK_TYPES:
            if k not in obj:
                raise DatasetError(f"{p}: missing field '{k}'")
        return obj


class Dataset:
    """A CoQuad-Ref dataset root: its manifest and scenes."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: not a directory")
        mp = self.root / MANIFEST
        if not mp.is_file():
            raise DatasetError(f"{mp}: file not found (not a CoQuad-Ref dataset root)")
        try:
            self.manifest = read_json(mp)
        except IOFormatError as e:
            raise DatasetError(str(e)) from None
        fmt = self.manifest.get("format") if isinstance(self.manifest, dict) else None
        if fmt != DATASET_FORMAT:
            raise DatasetError(f"{mp}: format is {fmt!r}, expected {DATASET_FORMAT!r}")
        scenes = self.manifest.get("scenes")
        if not isinstance(scenes, list) or not all(isinstance(s, str) and s.count("/") == 1 for s in scenes):
            raise DatasetError(f"{mp}: 'scenes' must be a list of 'split/scene' names")
        self.scene_keys: list[str] = list(scenes)

    def scene(self, key: str) -> Scene:
        if key not in self.scene_keys:
            raise DatasetError(f"{self.root}: no scene {key!r} (scenes: {', '.join(self.scene_keys) or 'none'})")
        split, name = key.split("/")
        return Scene(self.root, split, name)

    def scenes(self, split: str | None = None) -> Iterator[Scene]:
        for k in self.scene_keys:
            if split is None or k.split("/")[0] == split:
                yield self.scene(k)

    def annotations(self, key: str) -> SceneAnnotations:
        split, name = key.split("/")
        return SceneAnnotations(self.root, split, name)

    @property
    def manifest_sha256(self) -> str:
        return sha256_file(self.root / MANIFEST)


# --------------------------------------------------------------------------- writing


def random_local_frame(rng: np.random.Generator) -> Sim3:
    """`S_W_L`: a robot's odometry frame, a rigid transform of the world far from identity."""
    R = axis_angle_rotation([0, 0, 1], float(rng.uniform(30, 330))) @ axis_angle_rotation(
        rng.normal(size=3), float(rng.uniform(0.5, 3.0)))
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

    def __enter__(self) -> "SceneWriter":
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
            self.ann / f"agent_{agent}" / "poses_world.txt", T_W_C,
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
            self.ann / f"agent_{agent}" / "query_views_poses_world.txt", T_W_C,
            header=f"T_W_C of agent {agent}'s query views",
        )

    def write_query_view_instance(self, agent: str, v: int, instance: np.ndarray) -> None:
        """The query view's global instance map (annotations: the query generator's input)."""
        self._a(agent)
        write_instance_png(self.ann / f"agent_{agent}" / "query_views" / "instance" / f"{view_name(v)}.png", instance)

    def write_query_masks(self, query_id: str, amodal: np.ndarray, visible: np.ndarray) -> None:
        if not QUERY_ID_RE.match(query_id):
            raise DatasetError(f"query id {query_id!r} must match {QUERY_ID_RE.pattern}")
        amodal, visible = np.asarray(amodal, bool), np.asarray(visible, bool)
        if not amodal.any():
            raise DatasetError(f"query {query_id}: empty amodal mask (ground truth must be non-empty)")
        if (visible & ~amodal).any():
            raise DatasetError(f"query {query_id}: visible mask is not inside the amodal mask")
        atomic_write_json(
            self.ann / "masks" / f"{query_id}.json",
            {"amodal": rle_encode(amodal), "visible": rle_encode(visible)},
            indent=None,
        )

    def write_queries(self, queries: list[Query]) -> None:
        atomic_write_json(self.pub / "queries.json", [q.to_json() for q in queries])

    def write_truth(self, truth: SceneTruth) -> None:
        atomic_write_json(self.ann / "gt.json", truth.to_json())

    def close(self, info: SceneInfo) -> None:
        """Write scene.json and move the scene into place (annotations first)."""
        atomic_write_json(self.pub / "scene.json", info.to_json())
        for tmp, final in ((self.ann, self.final_ann), (self.pub, self.final_pub)):
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
        self._closed = True


def _walk_files(root: Path) -> Iterator[Path]:
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for f in sorted(filenames):
            if not f.startswith("."):
                yield Path(dirpath) / f


def find_scene_keys(root: Path) -> list[str]:
    """Finished scenes under a root: `<split>/<scene>/scene.json` (temporary folders skipped)."""
    keys = []
    for split_dir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if split_dir.name == ANNOTATIONS:
            continue
        for sd in sorted(p for p in split_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
            if (sd / "scene.json").is_file():
                keys.append(scene_key(split_dir.name, sd.name))
    return keys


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


# --------------------------------------------------------------------------- checking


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
            for sub, n, pat in (("rgb", sc.info.agents[a].num_frames, "{:06d}.png"),
                                ("depth", sc.info.agents[a].num_frames, "{:06d}.png"),
                                ("masks2d", sc.info.agents[a].num_frames, "{:06d}.png"),
                                ("query_views/rgb", nq, "v{:03d}.png")):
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
