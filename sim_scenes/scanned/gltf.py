"""Any trimesh-loadable room (.glb / .gltf / .obj / .ply) as a `ScannedScene`.

Axis rule (the first that applies decides the file's up axis, converted to z up once at load and
recorded in `R_world_from_file`):

1. a Habitat stage config `<stem>.stage_config.json` next to the file: its "up" vector (and its
   "front", Habitat's default −z when absent or not perpendicular; the file's front becomes
   world +y, which is where Habitat's −z forward lands in our z-up world);
2. the `up` argument, "y" or "z";
3. the format's own convention: glTF / GLB are y up (the glTF 2.0 specification, "Coordinate
   System and Units"), OBJ, PLY and the rest z up.

Instances rule: a sidecar `<stem>.instances.json` next to the file, when there is one, decides:

    {"instances": [{"nodes": ["Cube.002", "Cube.003"], "category": "table"}, ...],
     "structure": ["Cube"]}

Ids are 1, 2, … in the listed order; a listed name is a scene-graph node (with every geometry
node below it) or a geometry name; nodes under "structure" and nodes listed nowhere are id 0
(unlabelled / structure). An entry may carry "attributes" (a dict, kept on the instance).
Without a sidecar every geometry node is one instance (trimesh's per-primitive child nodes of one
glTF node count as that node), its category `map_category` of the node name ("Chair.001" →
chair, "table_2" → table) and structural names (wall, floor, ceiling, …) flagged structural.

`semantic` is the visual scene's geometry concatenated in world coordinates, `face_instance` the
id of the node each face came from. The appearance is PBR: `lit` is True.

The helpers here (`scene_error`, `load_trimesh_scene`, `geometry_nodes`, `concatenate_nodes`,
`uses_basisu`) are shared with `sim_scenes.scanned.hm3d`.
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np

from sim_scenes.scanned.model import (
    R_ZUP_FROM_YUP,
    ScannedInstance,
    ScannedScene,
    ScannedSceneError,
    instances_from_faces,
)

GLTF_SUFFIXES = (".glb", ".gltf")
SUFFIXES = (".glb", ".gltf", ".obj", ".ply")
#: Habitat's default front when a stage config gives "up" only.
HABITAT_FRONT = (0.0, 0.0, -1.0)


# --------------------------------------------------------------------------- shared helpers
def scene_error(path, msg: str, exc: BaseException | None = None) -> ScannedSceneError:
    """One ScannedSceneError whose message is one line naming `path`."""
    text = f"{path}: {msg}"
    if exc is not None:
        text += f" ({type(exc).__name__}: {exc})" if str(exc) else f" ({type(exc).__name__})"
    return ScannedSceneError(re.sub(r"\s+", " ", text).strip())


def uses_basisu(path: Path) -> bool:
    """Whether a .glb / .gltf file's JSON names the KHR_texture_basisu extension (Basis-Universal
    textures, which trimesh cannot decode). Unreadable headers count as False (the load says why)."""
    try:
        with open(path, "rb") as f:
            head = f.read(20)
            if head[:4] == b"glTF" and len(head) == 20:
                (n,) = struct.unpack("<I", head[12:16])
                text = head[20:] + f.read(min(n, 64 << 20))
            else:
                f.seek(0)
                text = f.read(64 << 20)
        return b"KHR_texture_basisu" in text
    except OSError:
        return False


def load_trimesh_scene(path: Path):
    """`trimesh.load` of a file as a Scene (process=False, so vertices and face order stay as
    written), every failure one ScannedSceneError."""
    import trimesh

    if not path.is_file():
        raise scene_error(path, "no such file")
    try:
        scene = trimesh.load(str(path), force="scene", process=False)
    except Exception as e:  # trimesh raises anything from KeyError to struct.error on bad files
        raise scene_error(path, "cannot be read as a mesh", e) from None
    if not geometry_nodes(scene):
        raise scene_error(path, "holds no triangle geometry")
    return scene


def geometry_nodes(scene) -> list[tuple[str, object, np.ndarray]]:
    """(node name, Trimesh, 4×4 world transform) of every node holding triangles, in the scene
    graph's order."""
    import trimesh

    out = []
    for node in scene.graph.nodes_geometry:
        T, gname = scene.graph[node]
        g = scene.geometry.get(gname)
        if isinstance(g, trimesh.Trimesh) and len(g.faces):
            out.append((node, g, np.asarray(T, float)))
    return out


def concatenate_nodes(nodes) -> tuple[object, np.ndarray]:
    """One Trimesh of the nodes' triangles in world coordinates, and the node index of each face."""
    import trimesh

    Vs, Fs, idx = [], [], []
    n = 0
    for k, (_, g, T) in enumerate(nodes):
        V = np.asarray(g.vertices, float) @ T[:3, :3].T + T[:3, 3]
        F = np.asarray(g.faces, np.int64)
        if np.linalg.det(T[:3, :3]) < 0:  # a mirroring transform: keep the faces' outward winding
            F = F[:, ::-1]
        Vs.append(V)
        Fs.append(F + n)
        idx.append(np.full(len(F), k, np.int64))
        n += len(V)
    return trimesh.Trimesh(np.concatenate(Vs), np.concatenate(Fs), process=False), np.concatenate(idx)


def rotation_from_up_front(up, front=None) -> np.ndarray:
    """The rotation taking a file's `up` to world +z and its `front` to world +y (Habitat's −z
    forward in our z-up world)."""
    u = np.asarray(up, float)
    if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) < 1e-9:
        raise ValueError(f"up {up!r} is not a 3-vector")
    u = u / np.linalg.norm(u)
    cands = ([] if front is None else [front]) + [HABITAT_FRONT, (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]
    for c in cands:
        f = np.asarray(c, float)
        if f.shape != (3,) or not np.all(np.isfinite(f)) or np.linalg.norm(f) < 1e-9:
            if c is front:
                raise ValueError(f"front {front!r} is not a 3-vector")
            continue
        f = f / np.linalg.norm(f)
        if abs(f @ u) < 0.9:
            break
    f = f - (f @ u) * u
    f /= np.linalg.norm(f)
    r = np.cross(f, u)
    R = np.stack([r, f, u])
    R[np.abs(R) < 1e-12] = 0.0
    return R


def _stem(path: Path) -> str:
    return path.name[: -len(path.suffix)] if path.suffix else path.name


def _axis(path: Path, up: str | None) -> tuple[np.ndarray, str]:
    """(R_world_from_file, what decided it) by the module docstring's axis rule."""
    cfg = path.with_name(f"{_stem(path)}.stage_config.json")
    if cfg.is_file():
        try:
            data = json.loads(cfg.read_text(encoding="utf-8"))
            if not isinstance(data, dict):
                raise ValueError("not a JSON object")
            if "up" in data:
                return rotation_from_up_front(data["up"], data.get("front")), f"{cfg.name} up={data['up']}"
        except (ValueError, TypeError, UnicodeDecodeError) as e:
            raise scene_error(cfg, "is not a readable stage config", e) from None
    if up is not None:
        if up == "y":
            return R_ZUP_FROM_YUP.copy(), "up='y'"
        if up == "z":
            return np.eye(3), "up='z'"
        raise scene_error(path, f"up must be 'y' or 'z', not {up!r}")
    if path.suffix.lower() in GLTF_SUFFIXES:
        return R_ZUP_FROM_YUP.copy(), "glTF default (y up)"
    return np.eye(3), "default (z up)"


def _resolve(path: Path) -> Path:
    if path.is_dir():
        files = sorted(
            p for p in path.iterdir() if p.suffix.lower() in SUFFIXES and not p.name.lower().endswith(".basis.glb")
        )
        if len(files) != 1:
            raise scene_error(
                path, f"a folder must hold exactly one {'/'.join(SUFFIXES)} file, found {len(files)}; name the file"
            )
        return files[0]
    if not path.is_file():
        raise scene_error(path, "no such file")
    return path


def _instance_key(scene, node: str) -> str:
    """The glTF node a geometry node stands for: trimesh splits a node of several primitives into
    identity-transform child nodes named after it; those count as the parent."""
    parent = scene.graph.transforms.parents.get(node)
    if parent is None or parent == scene.graph.base_frame or not node.startswith(parent):
        return node
    if parent in scene.graph.nodes_geometry:
        return node
    T = scene.graph.transforms.edge_data.get((parent, node), {}).get("matrix")
    if T is not None and not np.allclose(T, np.eye(4)):
        return node
    return parent


def _sidecar(scene, nodes, sidecar: Path) -> tuple[np.ndarray, dict[int, str], dict[int, dict]]:
    """(instance id per node, id → category, id → attributes) from a `.instances.json`."""
    try:
        data = json.loads(sidecar.read_text(encoding="utf-8"))
        entries = data.get("instances", [])
        structure = data.get("structure", [])
        if not isinstance(entries, list) or not isinstance(structure, list):
            raise ValueError("'instances' and 'structure' must be lists")
    except (ValueError, TypeError, AttributeError, UnicodeDecodeError) as e:
        raise scene_error(sidecar, "is not a readable instances sidecar", e) from None
    names = [n for n, _, _ in nodes]
    geom_of = {n: scene.graph[n][1] for n in names}

    def members(name) -> list[int]:
        if not isinstance(name, str):
            raise scene_error(sidecar, f"node names must be strings, not {name!r}")
        if name in scene.graph.nodes:
            below = scene.graph.transforms.successors(name)
            out = [k for k, n in enumerate(names) if n == name or n in below]
        else:
            out = [k for k, n in enumerate(names) if geom_of[n] == name]
        if not out:
            raise scene_error(sidecar, f"names {name!r}, which is no geometry node or geometry of the scene")
        return out

    ids = np.zeros(len(nodes), np.int64)
    claimed: dict[int, str] = {}
    categories: dict[int, str] = {}
    attributes: dict[int, dict] = {}

    def claim(k: int, who: str):
        if k in claimed:
            raise scene_error(sidecar, f"node {names[k]!r} is listed twice ({claimed[k]} and {who})")
        claimed[k] = who

    for name in structure:
        for k in members(name):
            claim(k, "structure")
    for i, e in enumerate(entries, start=1):
        if not isinstance(e, dict) or not isinstance(e.get("category"), str) or not isinstance(e.get("nodes"), list):
            raise scene_error(sidecar, f"instance {i} needs 'nodes' (a list) and 'category' (a string)")
        for name in e["nodes"]:
            for k in members(name):
                claim(k, f"instance {i}")
                ids[k] = i
        categories[i] = e["category"]
        if isinstance(e.get("attributes"), dict):
            attributes[i] = dict(e["attributes"])
    return ids, categories, attributes


# --------------------------------------------------------------------------- the loader
def load_gltf(path: str | Path, name: str | None = None, up: str | None = None) -> ScannedScene:
    """Load a .glb / .gltf / .obj / .ply room (or a folder holding one) by the module docstring's
    axis and instances rules."""
    p = _resolve(Path(path))
    if p.suffix.lower() in GLTF_SUFFIXES and (p.name.lower().endswith(".basis.glb") or uses_basisu(p)):
        raise scene_error(
            p,
            "has Basis-Universal-compressed textures (KHR_texture_basisu), which trimesh cannot decode; use a glb "
            "with PNG / JPEG textures",
        )
    R, axis_source = _axis(p, up)
    scene = load_trimesh_scene(p)
    if not np.allclose(R, np.eye(3)):
        T = np.eye(4)
        T[:3, :3] = R
        scene.apply_transform(T)
    nodes = geometry_nodes(scene)
    sidecar = p.with_name(f"{_stem(p)}.instances.json")
    attributes: dict[int, dict] = {}
    if sidecar.is_file():
        node_ids, categories, attributes = _sidecar(scene, nodes, sidecar)
        instance_source = sidecar.name
    else:
        keys = [_instance_key(scene, n) for n, _, _ in nodes]
        order = {k: i for i, k in enumerate(sorted(set(keys)), start=1)}
        node_ids = np.array([order[k] for k in keys], np.int64)
        categories = {i: k for k, i in order.items()}
        instance_source = "node names"
    semantic, node_of_face = concatenate_nodes(nodes)
    face_instance = node_ids[node_of_face]
    instances: list[ScannedInstance] = instances_from_faces(semantic, face_instance, categories)
    for o in instances:
        o.attributes.update(attributes.get(o.id, {}))
    # ids listed in a sidecar whose nodes hold no triangles cannot be boxed: they are dropped
    scene.metadata["coquad_axis"] = axis_source
    scene.metadata["coquad_instances"] = instance_source
    return ScannedScene(
        name=name or _stem(p),
        format="gltf",
        source=str(p),
        visual=scene,
        semantic=semantic,
        face_instance=face_instance,
        instances=instances,
        lit=True,
        R_world_from_file=R,
    )
