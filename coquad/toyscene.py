"""A tiny analytic scene in dataset format 1, made without a renderer.

Oriented boxes on a textured floor, seen by two agents (or `ToyConfig.agents`: A, B, C, …) on
complementary arcs of a ring around them, ray-cast exactly in
numpy (depth, instance ids, amodal masks). It exists so the format, the evaluator and the
demo can be exercised end to end in a second, with geometry that is right by construction: depth
is the z-depth of the box hit, the instance map is the nearest box, the amodal mask is the box
cast alone. The real simulated split comes from `sim_scenes` (MuJoCo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coquad.dataset import (
    AgentInfo,
    Camera,
    Instance,
    Query,
    QueryTruth,
    SceneInfo,
    SceneTruth,
    SceneWriter,
    random_local_frame,
    shuffled_segments,
    view_name,
    write_manifest,
)
from coquad.geometry import SE3
from coquad.io import Trajectory

COLOURS = {"red": (200, 40, 40), "green": (40, 170, 60), "blue": (40, 70, 200), "yellow": (220, 200, 40)}
T_MJCAM_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class ToyConfig:
    width: int = 64
    height: int = 48
    frames: int = 8
    query_views: int = 3
    fov_deg: float = 70.0
    camera_height_m: float = 0.35
    #: agents A, B, C, … (1–26), each on its own arc of the ring (`toy_arcs`)
    agents: int = 2

    def manifest_json(self) -> dict:
        """The config as the manifest records it: `agents` only when it is not 2 (a two-agent
        dataset's coquad.json stays the bytes it was before agents could be chosen)."""
        d = dict(self.__dict__)
        if d["agents"] == 2:
            del d["agents"]
        return d


def toy_arcs(agents: int = 2) -> dict[str, tuple[float, float]]:
    """Each agent's arc (start, end angle in radians) on the ring of radius 2.6 m.

    Two agents: A on -100°…0°, B on 80°…200° (the arcs the toy scene always had). N agents:
    arcs centred at -50° + k·360°/N (A's centre as with two), each min(100°, 0.8·360°/N) wide, so
    neighbouring arcs never overlap."""
    if not 1 <= agents <= 26:
        raise ValueError(f"a toy scene has 1 to 26 agents (A…Z), got {agents}")
    if agents == 2:
        return {"A": (math.radians(-100), math.radians(0)), "B": (math.radians(80), math.radians(200))}
    span = min(100.0, 0.8 * 360.0 / agents)
    out = {}
    for k in range(agents):
        c = -50.0 + k * 360.0 / agents
        out[chr(ord("A") + k)] = (math.radians(c - span / 2), math.radians(c + span / 2))
    return out


def _look_at(eye: np.ndarray, target: np.ndarray) -> SE3:
    """`T_W_C` of an OpenCV camera at `eye` looking at `target`, world z up."""
    f = target - eye
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r = r / np.linalg.norm(r)
    d = np.cross(f, r)  # image y points down
    return SE3(np.stack([r, d, f], axis=1), eye)


def _ray_box(o: np.ndarray, d: np.ndarray, inst: Instance) -> np.ndarray:
    """Ray parameter of the first hit of rays `o + t d` (N×3) with an oriented box, inf if none."""
    c, s = math.cos(inst.yaw), math.sin(inst.yaw)
    Rt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])  # world → box axes
    ol = (o - np.asarray(inst.center)) @ Rt.T
    dl = d @ Rt.T
    half = np.asarray(inst.size) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - ol) / dl
        t2 = (half - ol) / dl
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (tmax >= tmin) & (tmax > 1e-6)
    t = np.where(tmin > 1e-6, tmin, tmax)
    return np.where(hit, t, np.inf)


def cast(cam: Camera, T_W_C: SE3, instances: list[Instance], only: int | None = None):
    """Ray-cast a view: (rgb uint8, z-depth m with NaN = none, instance ids uint16)."""
    H, W = cam.height, cam.width
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    K = np.asarray(cam.K)
    d_C = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
    d_W = d_C @ T_W_C.R.T  # z_C = 1, so the ray parameter t is the z-depth
    o = np.broadcast_to(T_W_C.t, d_W.shape)
    best_t = np.full(d_W.shape[0], np.inf)
    best_id = np.zeros(d_W.shape[0], dtype=np.uint16)
    for inst in instances:
        if only is not None and inst.id != only:
            continue
        t = _ray_box(o, d_W, inst)
        closer = t < best_t
        best_t[closer] = t[closer]
        best_id[closer] = inst.id
    floor_t = np.full_like(best_t, np.inf)
    if only is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            ft = -o[:, 2] / d_W[:, 2]
        floor_t = np.where((ft > 0) & (ft < 20), ft, np.inf)
    depth = np.minimum(best_t, floor_t)
    ids = np.where(best_t <= floor_t, best_id, 0).astype(np.uint16)
    # colours: each instance its attribute colour, shaded by depth; the floor a checkerboard
    rgb = np.zeros((d_W.shape[0], 3), dtype=np.float64)
    pts = o + d_W * np.where(np.isfinite(depth), depth, 0)[:, None]
    checker = ((np.floor(pts[:, 0] * 4) + np.floor(pts[:, 1] * 4)) % 2)[:, None]
    rgb[:] = np.where(checker > 0, 170.0, 90.0)
    for inst in instances:
        m = ids == inst.id
        rgb[m] = np.asarray(COLOURS.get(inst.attributes.get("colour", "red"), (128, 128, 128)), dtype=float)
    shade = np.clip(1.2 - 0.08 * np.nan_to_num(depth, nan=10.0, posinf=10.0), 0.3, 1.0)[:, None]
    rgb = np.where(np.isfinite(depth)[:, None], rgb * shade, 30.0)
    depth = np.where(np.isfinite(depth), depth, np.nan)
    return (
        np.clip(rgb, 0, 255).astype(np.uint8).reshape(H, W, 3),
        depth.reshape(H, W).astype(np.float32),
        ids.reshape(H, W),
    )


def toy_instances() -> list[Instance]:
    specs = [
        (1, "chair", "red", (-1.0, 0.6, 0.25), (0.5, 0.5, 0.5), 0.3),
        (2, "chair", "blue", (1.0, 0.7, 0.25), (0.5, 0.5, 0.5), -0.2),
        (3, "table", "green", (0.0, 0.0, 0.4), (1.2, 0.7, 0.8), 0.0),
        (4, "box", "yellow", (0.0, 0.0, 0.9), (0.25, 0.25, 0.2), 0.5),
        (5, "lamp", "blue", (-1.2, -0.9, 0.6), (0.3, 0.3, 1.2), 0.0),
        (6, "box", "red", (1.1, -0.8, 0.15), (0.3, 0.3, 0.3), 0.2),
        # behind one agent's arc: only the other agent sees them (cooperative queries)
        (7, "plant", "green", (3.36, -0.51, 0.4), (0.4, 0.4, 0.8), 0.0),
        (8, "bin", "yellow", (-3.33, -0.67, 0.3), (0.4, 0.4, 0.6), 0.0),
    ]
    return [
        Instance(i, cat, {"colour": col}, c, s, yaw, support_parent=3 if i == 4 else None)
        for i, cat, col, c, s, yaw in specs
    ]


def _arc_poses(n: int, a0: float, a1: float, radius: float, height: float, rng: np.random.Generator) -> list[SE3]:
    out = []
    for a in np.linspace(a0, a1, n):
        eye = np.array([radius * math.cos(a), radius * math.sin(a), height + rng.normal(0, 0.01)])
        # look past the room centre towards the agent's own side, so each agent misses some objects
        tgt = np.array([0.9 * math.cos(a), 0.9 * math.sin(a), 0.3]) + rng.normal(0, 0.05, 3)
        out.append(_look_at(eye, tgt))
    return out


def make_toy_scene(
    root: str | Path, split: str = "sim", scene: str = "T0", seed: int = 0, config: ToyConfig = ToyConfig()
) -> None:
    """Write one toy scene (public part and annotations) under `root`."""
    ss = np.random.SeedSequence([seed, sum(map(ord, scene))])
    rng_paths, rng_frames, rng_queries = (np.random.default_rng(s) for s in ss.spawn(3))
    W, H = config.width, config.height
    f = 0.5 * H / math.tan(math.radians(config.fov_deg) / 2)
    cam = Camera(np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1]]), W, H)
    instances = toy_instances()
    arcs = toy_arcs(config.agents)
    S_W_L = {a: random_local_frame(rng_paths) for a in arcs}
    queries: list[Query] = []
    truths: dict[str, QueryTruth] = {}
    seen: dict[str, set[int]] = {}
    fps = 10.0
    with SceneWriter(root, split, scene, overwrite=True) as w:
        masks_todo = []
        for a, (a0, a1) in arcs.items():
            w.write_camera(a, cam)
            poses_W = _arc_poses(config.frames, a0, a1, 2.6, config.camera_height_m, rng_paths)
            stamps = np.arange(config.frames) / fps
            L_from_W = S_W_L[a].inverse()
            poses_L = [L_from_W.apply_to_pose(p) for p in poses_W]
            w.write_poses(a, Trajectory.from_poses(stamps, poses_L), Trajectory.from_poses(stamps, poses_W))
            seen[a] = set()
            for i, T_W_C in enumerate(poses_W):
                rgb, depth, ids = cast(cam, T_W_C, instances)
                present = [int(x) for x in np.unique(ids) if x]
                seen[a].update(present)
                masks2d = shuffled_segments(ids, rng_frames)
                w.write_frame(a, i, rgb, depth, masks2d, ids)
            # held-out query views: between the mapping frames, a little higher
            qv_W = _arc_poses(config.query_views, a0 + 0.15, a1 - 0.15, 2.3, config.camera_height_m + 0.1, rng_paths)
            qstamps = 100.0 + np.arange(config.query_views) / fps
            # the last query view turns round, towards what only the other agent mapped
            turned = qv_W[-1]
            qv_W[-1] = _look_at(turned.t, turned.t + np.array([turned.t[0], turned.t[1], -0.6]))
            w.write_query_view_poses(
                a,
                Trajectory.from_poses(qstamps, [L_from_W.apply_to_pose(p) for p in qv_W]),
                Trajectory.from_poses(qstamps, qv_W),
            )
            for v, T_W_C in enumerate(qv_W):
                rgb, _, ids = cast(cam, T_W_C, instances)
                w.write_query_view(a, v, rgb)
                masks_todo.append((a, v, T_W_C, ids))
        for a, v, T_W_C, ids in masks_todo:
            other = set().union(*(s for b, s in seen.items() if b != a))
            for inst in instances:
                _, _, amodal_ids = cast(cam, T_W_C, instances, only=inst.id)
                amodal = amodal_ids == inst.id
                visible = ids == inst.id
                if amodal.sum() < 6:
                    continue
                same = [o for o in instances if o.category == inst.category and o.id != inst.id]
                col = inst.attributes["colour"]
                if inst.category == "table":
                    text, rel, lm, rtype = f"the {col} {inst.category}", None, None, "none"
                elif inst.support_parent:
                    parent = next(o for o in instances if o.id == inst.support_parent)
                    text, rel, lm, rtype = (
                        f"the {inst.category} on the {parent.category}",
                        "on",
                        parent.id,
                        "view-independent",
                    )
                elif same:
                    text, rel, lm, rtype = f"the {col} {inst.category}", None, None, "none"
                else:
                    # left/right of the table as seen from this view (ground-projected camera right)
                    table = next(o for o in instances if o.category == "table")
                    r = T_W_C.R[:, 0]
                    side = "left" if (np.asarray(inst.center) - np.asarray(table.center)) @ r < 0 else "right"
                    text, rel, lm, rtype = (
                        f"the {inst.category} to the {side} of the table",
                        f"{side} of",
                        table.id,
                        "view-dependent",
                    )
                qid = f"{a}-{view_name(v)}-{inst.id:02d}"
                lm_ids = {inst.id} | ({lm} if lm else set())
                kind = "local" if lm_ids <= seen[a] else "cooperative"
                if kind == "cooperative" and not lm_ids <= (seen[a] | other):
                    continue
                queries.append(Query(qid, a, view_name(v), text))
                truths[qid] = QueryTruth(
                    qid,
                    inst.id,
                    kind,
                    rtype,
                    rel,
                    lm,
                    len(same),
                    float(visible.sum() / amodal.sum()),
                    {
                        "target": inst.category,
                        "relation": rel,
                        "landmark": None if lm is None else next(o.category for o in instances if o.id == lm),
                    },
                )
                w.write_query_masks(qid, amodal, visible)
        w.write_queries(queries)
        w.write_truth(SceneTruth(S_W_L, instances, truths))
        counts = {
            "num_queries": len(queries),
            "cooperative": sum(t.kind == "cooperative" for t in truths.values()),
            "view_dependent": sum(t.relation_type == "view-dependent" for t in truths.values()),
            "attribute_only": sum(t.relation_type == "none" for t in truths.values()),
        }
        info = SceneInfo(
            split,
            scene,
            "sim",
            W,
            H,
            {a: AgentInfo(config.frames, config.query_views) for a in arcs},
            fps=fps,
            query_stats=counts,
            extra={"generator": "coquad.toyscene"},
        )
        w.close(info)


def make_toy_dataset(
    root: str | Path,
    scenes: tuple[str, ...] = ("T0", "T1"),
    split: str = "sim",
    seed: int = 0,
    config: ToyConfig = ToyConfig(),
) -> Path:
    """A toy dataset of a few scenes with its manifest; returns the root."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for i, s in enumerate(scenes):
        make_toy_scene(root, split, s, seed + i, config)
    write_manifest(root, generator={"name": "coquad.toyscene", "seed": seed, "config": config.manifest_json()})
    return root
