"""The typed records of dataset format 1 (docs/FORMAT.md §6–9): cameras, scene info, queries,
instances and the per-query truth, each with its JSON reader and writer."""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coquad import limits
from coquad.dataset.layout import AGENT_RE, scene_key
from coquad.errors import CoquadError
from coquad.geometry import GeometryError, Sim3, project_points

SCENE_FORMAT = "coquad-scene/1"
GT_FORMAT = "coquad-gt/1"
QUERY_KINDS = ("local", "cooperative")
RELATION_TYPES = ("view-dependent", "view-independent", "none")
MASK_TYPES = ("amodal", "visible")
SENSOR_FORMAT = "coquad-sensor/1"
#: how a non-ideal sensor record was made: rendered by the generator, or derived from ideal frames
SENSOR_DERIVED_BY = ("generate", "corrupt")
SENSOR_NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


class DatasetError(CoquadError):
    """A dataset that is missing, malformed or inconsistent."""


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


def _float(obj: Any, key: str, where: str, default: float) -> float:
    """A finite number field (default when absent), or a DatasetError naming the file and field."""
    v = obj.get(key, default) if isinstance(obj, dict) else default
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise DatasetError(f"{where}: field '{key}' must be a finite number")
    return float(v)


def _floats(obj: Any, key: str, where: str, default: Any, n: int | None = None) -> tuple[float, ...]:
    """A list of finite numbers (of length n if given), or a DatasetError naming the field."""
    v = obj.get(key, default) if isinstance(obj, dict) else default
    if (
        not isinstance(v, (list, tuple))
        or (n is not None and len(v) != n)
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    ):
        raise DatasetError(f"{where}: field '{key}' must be a list of {n or 'some'} finite numbers")
    return tuple(float(x) for x in v)


def _dict(obj: Any, key: str, where: str) -> dict:
    v = obj.get(key, {}) if isinstance(obj, dict) else {}
    if not isinstance(v, dict):
        raise DatasetError(f"{where}: field '{key}' must be an object")
    return dict(v)


def sensor_condition(model: str, derived_by: str, params: dict, default_params: bool) -> str:
    """The sensor condition results are grouped by (docs/FORMAT.md §8.1): the model, `-derived`
    when it was derived from ideal frames (`coquad corrupt`), and `@` + the first 8 hex digits of
    the sha256 of the parameters (canonical JSON) when they are not the model's defaults."""
    if model == "ideal":
        return "ideal"
    c = model + ("-derived" if derived_by == "corrupt" else "")
    if not default_params:
        c += "@" + hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:8]
    return c


@dataclass(frozen=True)
class SensorRecord:
    """The sensor that produced an agent's images (`camera.json` and `scene.json` field `sensor`,
    docs/FORMAT.md §8.1). `ideal`: the renders as they are (also what an absent record means)."""

    model: str = "ideal"
    derived_by: str = "generate"
    params: dict = field(default_factory=dict, hash=False, compare=True)
    effects: tuple[str, ...] = ()
    default_params: bool = True

    @property
    def condition(self) -> str:
        return sensor_condition(self.model, self.derived_by, self.params, self.default_params)

    def to_json(self) -> dict:
        r = {"format": SENSOR_FORMAT, "model": self.model, "condition": self.condition, "derived_by": self.derived_by}
        if self.model != "ideal":
            r.update(params=dict(self.params), effects=list(self.effects), default_params=self.default_params)
        return r

    @staticmethod
    def from_json(obj: Any, where: str = "camera.json: sensor") -> SensorRecord:
        if obj is None:
            return SensorRecord()
        if _need(obj, "format", where, str) != SENSOR_FORMAT:
            raise DatasetError(f"{where}: format is {obj['format']!r}, expected {SENSOR_FORMAT!r}")
        model = _need(obj, "model", where, str)
        if not SENSOR_NAME_RE.match(model):
            raise DatasetError(f"{where}: model {model!r} is not a sensor name")
        derived_by = _need(obj, "derived_by", where, str)
        if derived_by not in SENSOR_DERIVED_BY:
            raise DatasetError(f"{where}: derived_by must be one of {', '.join(SENSOR_DERIVED_BY)}")
        if model == "ideal":
            rec = SensorRecord()
        else:
            params = _need(obj, "params", where, dict)
            for k, v in params.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise DatasetError(f"{where}: params.{k} must be a finite number")
            effects = _need(obj, "effects", where, list)
            if not all(isinstance(e, str) for e in effects):
                raise DatasetError(f"{where}: effects must be a list of strings")
            rec = SensorRecord(
                model, derived_by, dict(params), tuple(effects), _need(obj, "default_params", where, bool)
            )
        if _need(obj, "condition", where, str) != rec.condition:
            raise DatasetError(f"{where}: condition {obj['condition']!r} does not match the record ({rec.condition!r})")
        return rec


@dataclass(frozen=True, eq=False)
class Camera:
    """Pinhole intrinsics, OpenCV convention (pixel centres at integer coordinates)."""

    K: np.ndarray
    width: int
    height: int
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # OpenCV k1 k2 p1 p2 k3
    depth_scale: float = 0.001  # metres per depth PNG unit (millimetres)
    sensor: SensorRecord = field(default_factory=SensorRecord)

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
            "sensor": self.sensor.to_json(),
        }

    @staticmethod
    def from_json(obj: Any, where: str = "camera.json") -> Camera:
        rows = _need(obj, "K", where, list)
        if len(rows) != 3:
            raise DatasetError(f"{where}: K must be a 3×3 matrix with positive focal lengths")
        K = np.array([_floats({"K": r}, "K", where, None, 3) for r in rows], dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise DatasetError(f"{where}: K must be a 3×3 matrix with positive focal lengths")
        w = _need(obj, "width", where, int)
        h = _need(obj, "height", where, int)
        if w <= 0 or h <= 0:
            raise DatasetError(f"{where}: width and height must be positive")
        dist = _floats(obj, "distortion", where, [0.0] * 5)
        scale = _float(obj, "depth_scale_m_per_unit", where, 0.001)
        if not math.isfinite(scale) or scale <= 0:
            raise DatasetError(f"{where}: depth_scale_m_per_unit must be > 0")
        return Camera(K, w, h, dist, scale, SensorRecord.from_json(obj.get("sensor"), f"{where}: sensor"))

    def project(self, p_C: np.ndarray) -> np.ndarray:
        """Pixel coordinates (…, 2) of points in the OpenCV camera frame (no distortion)."""
        return project_points(self.K, p_C)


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
    sensor: SensorRecord = field(default_factory=SensorRecord)
    #: truth, not for methods: which agents' regions overlap (docs/FORMAT.md §6, `overlap_graph`);
    #: written for scenes of more than two agents, None otherwise
    overlap_graph: dict | None = None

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
            "sensor": self.sensor.to_json(),
            **({"overlap_graph": self.overlap_graph} if self.overlap_graph is not None else {}),
            **({"extra": self.extra} if self.extra else {}),
        }

    @staticmethod
    def from_json(obj: Any, where: str = "scene.json") -> SceneInfo:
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
            if agents[a].num_frames < 0 or agents[a].num_query_views < 0:
                raise DatasetError(f"{where}: agents.{a}: frame counts must be ≥ 0")
        if "A" not in agents:
            raise DatasetError(f"{where}: agent A (the reference frame) is missing")
        source = _need(obj, "source", where, str)
        if source not in ("sim", "real"):
            raise DatasetError(f"{where}: source must be 'sim' or 'real', got {source!r}")
        w = _need(size, "width", f"{where}: image_size", int)
        h = _need(size, "height", f"{where}: image_size", int)
        if not (0 < w <= limits.MAX_IMAGE_SIDE and 0 < h <= limits.MAX_IMAGE_SIDE):
            raise DatasetError(f"{where}: image_size must be 1–{limits.MAX_IMAGE_SIDE} pixels a side")
        tracks = obj.get("tracks", ["rgbd-posed", "rgb"])
        if not isinstance(tracks, list) or not all(isinstance(t, str) for t in tracks):
            raise DatasetError(f"{where}: field 'tracks' must be a list of strings")
        return SceneInfo(
            split=_need(obj, "split", where, str),
            scene=_need(obj, "scene", where, str),
            source=source,
            width=w,
            height=h,
            agents=agents,
            tracks=list(tracks),
            fps=_float(obj, "fps", where, 10.0),
            query_stats=_dict(obj, "query_stats", where),
            extra=_dict(obj, "extra", where),
            sensor=SensorRecord.from_json(obj.get("sensor"), f"{where}: sensor"),
            overlap_graph=_overlap_graph(obj.get("overlap_graph"), agents, f"{where}: overlap_graph"),
        )


def _overlap_graph(obj: Any, agents: dict, where: str) -> dict | None:
    """scene.json `overlap_graph` (absent: None), checked: `edges` [[X, Y, fraction]] between two
    different agents of the scene, `region_fraction` {agent: fraction}, fractions in 0–1."""
    if obj is None:
        return None
    if not isinstance(obj, dict):
        raise DatasetError(f"{where}: must be an object")

    def frac(v: Any, what: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= float(v) <= 1.0:
            raise DatasetError(f"{where}: {what} must be a number in 0–1")
        return float(v)

    edges = _need(obj, "edges", where, list)
    for k, e in enumerate(edges):
        if not (isinstance(e, list) and len(e) == 3 and e[0] in agents and e[1] in agents and e[0] != e[1]):
            raise DatasetError(f"{where}: edges[{k}] must be [agent, another agent, fraction]")
        frac(e[2], f"edges[{k}] fraction")
    for a, v in _need(obj, "region_fraction", where, dict).items():
        if a not in agents:
            raise DatasetError(f"{where}: region_fraction names agent {a!r} that the scene lacks")
        frac(v, f"region_fraction.{a}")
    return dict(obj)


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
    def from_json(o: Any, where: str) -> Instance:
        obb = _dict(o, "obb", where)
        return Instance(
            id=_need(o, "id", where, int),
            category=_need(o, "category", where, str),
            attributes=_dict(o, "attributes", where),
            center=_floats(obb, "center", f"{where}: obb", (0, 0, 0), 3),
            size=_floats(obb, "size", f"{where}: obb", (0, 0, 0), 3),
            yaw=_float(obb, "yaw_rad", f"{where}: obb", 0.0),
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
    #: the agents whose maps hold the target / the landmark (generated scenes of more than two
    #: agents; None: not recorded, and the landmark's None when there is no landmark)
    target_seen_by: tuple[str, ...] | None = None
    landmark_seen_by: tuple[str, ...] | None = None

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
            **(
                {
                    "target_seen_by": list(self.target_seen_by),
                    "landmark_seen_by": None if self.landmark_seen_by is None else list(self.landmark_seen_by),
                }
                if self.target_seen_by is not None
                else {}
            ),
            "num_distractors": self.num_distractors,
            "visible_fraction": self.visible_fraction,
            "parse": self.parse,
            "masks": f"masks/{self.query_id}.json",
        }

    @staticmethod
    def from_json(qid: str, o: Any, where: str) -> QueryTruth:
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
            num_distractors=int(_float(o, "num_distractors", where, 0)),
            visible_fraction=_float(o, "visible_fraction", where, 1.0),
            parse=_dict(o, "parse", where),
            target_seen_by=_agent_list(o, "target_seen_by", where),
            landmark_seen_by=_agent_list(o, "landmark_seen_by", where),
        )


def _agent_list(o: Any, key: str, where: str) -> tuple[str, ...] | None:
    """An optional list of agent names (absent or null: None)."""
    v = o.get(key) if isinstance(o, dict) else None
    if v is None:
        return None
    if not isinstance(v, list) or not all(isinstance(a, str) and AGENT_RE.match(a) for a in v):
        raise DatasetError(f"{where}: field '{key}' must be a list of agent names")
    return tuple(v)


@dataclass
class SceneTruth:
    """annotations/<split>/<scene>/gt.json: frames, instances and per-query truth."""

    S_W_L: dict[str, Sim3]  # agent → similarity from its local frame L to the world W
    instances: list[Instance]
    queries: dict[str, QueryTruth]

    def T_to_A(self, agent: str) -> Sim3:
        """`T_<X>_to_A = S_W_LA⁻¹ ∘ S_W_LX` (docs/FORMAT.md §9.1)."""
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
    def from_json(obj: Any, where: str = "gt.json") -> SceneTruth:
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
        insts = obj.get("instances", [])
        if not isinstance(insts, list) or not all(isinstance(o, dict) for o in insts):
            raise DatasetError(f"{where}: field 'instances' must be a list of objects")
        inst = [Instance.from_json(o, f"{where}: instances[{i}]") for i, o in enumerate(insts)]
        qs = {
            q: QueryTruth.from_json(q, o, f"{where}: queries.{q}")
            for q, o in _need(obj, "queries", where, dict).items()
        }
        return SceneTruth(S_W_L, inst, qs)
