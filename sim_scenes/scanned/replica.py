"""Replica scenes (the layout habitat-sim reads) as a `ScannedScene`, without Habitat.

A scene folder holds

- `mesh.ply`: the vertex-coloured render mesh (x y z nx ny nz red green blue; quads in the real
  data, triangles accepted): `visual`, rendered unlit (the colours have the lighting baked in);
- `habitat/mesh_semantic.ply`: faces `list uchar int vertex_indices` (quads or triangles) with
  `int object_id`: `semantic` and `face_instance`. A quad (q0, q1, q2, q3) is split into
  (q0, q1, q2), (q2, q3, q0), both with its object id; triangles with a repeated vertex (a
  degenerate quad's second half) are dropped;
- `habitat/info_semantic.json`: classes and objects with their oriented boxes. As habitat-sim
  reads it, the box-to-world transform is SE3(rotation, translation) (rotation a quaternion in
  Eigen's coefficient order x, y, z, w), the box centre that transform applied to `abb.center`,
  its size `abb.sizes` along the rotation's axes.

Replica is z up (habitat rotates its −z gravity into a y-up world), so nothing is converted:
`R_world_from_file` is the identity. A box with one axis within `VERTICAL_TOL_DEG` of world z
becomes the instance's yaw box directly (yaw from an in-plane axis, size[2] the extent along
z); any other box falls back to `yaw_box` of the object's semantic faces (or of the box's
corners when it has none). Objects keep the dataset's ids (an id ≤ 0 is unlabelled); face ids
without an object are set to 0.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from coquad.geometry import quats_xyzw_to_matrices
from sim_scenes.scanned.gltf import scene_error
from sim_scenes.scanned.model import ScannedInstance, ScannedScene, canonical_yaw, map_category, yaw_box

#: How far a box axis may lean from world z and still count as vertical (degrees).
VERTICAL_TOL_DEG = 5.0
#: Replica class names that mean "no class" (flagged structural, never a query target).
UNLABELLED_CLASSES = frozenset({"undefined"})


def _scene_dir(path: Path) -> Path:
    if path.is_dir():
        return path
    if path.name == "mesh.ply":
        return path.parent
    if path.parent.name == "habitat" and path.name in ("mesh_semantic.ply", "info_semantic.json"):
        return path.parent.parent
    raise scene_error(path, "is not a Replica scene folder (one holding mesh.ply and habitat/)")


def _read_ply(path: Path):
    """trimesh's PLY load (process=False): vertices as written, the raw elements in
    `metadata['_ply_raw']`."""
    import trimesh

    if not path.is_file():
        raise scene_error(path, "no such file")
    with open(path, "rb") as f:
        if f.read(4) not in (b"ply\n", b"ply\r"):
            raise scene_error(path, "is not a PLY file (no 'ply' magic line)")
    try:
        mesh = trimesh.load(str(path), file_type="ply", process=False)
    except Exception as e:
        raise scene_error(path, "cannot be read as PLY", e) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) == 0:
        raise scene_error(path, "holds no mesh")
    return mesh


def split_faces(lists, object_id: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles and their ids from PLY face lists: quads (q0, q1, q2, q3) → (q0, q1, q2),
    (q2, q3, q0); larger polygons as fans; triangles with a repeated vertex dropped."""
    oid = np.asarray(object_id, np.int64).reshape(-1)
    if isinstance(lists, np.ndarray) and lists.dtype != object and lists.ndim == 2:
        groups = [(np.asarray(lists, np.int64), np.arange(len(lists)))]
    else:  # one list per face, of any lengths (trimesh's ASCII reading of mixed faces)
        lens = np.array([len(x) for x in lists])
        groups = []
        for k in np.unique(lens):
            sel = np.flatnonzero(lens == k)
            groups.append((np.array([lists[i] for i in sel], np.int64).reshape(len(sel), k), sel))
    if len(oid) != sum(len(sel) for _, sel in groups):
        raise ValueError(f"{len(oid)} object ids for {sum(len(sel) for _, sel in groups)} faces")
    tris, face_of, part = [], [], []
    for L, sel in groups:
        k = L.shape[1]
        if k < 3:
            continue
        if k == 4:
            t = np.stack([L[:, [0, 1, 2]], L[:, [2, 3, 0]]], 1)
        else:
            t = np.stack([L[:, [0, j, j + 1]] for j in range(1, k - 1)], 1)
        tris.append(t.reshape(-1, 3))
        face_of.append(np.repeat(sel, k - 2))
        part.append(np.tile(np.arange(k - 2), len(L)))
    if not tris:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    face_of = np.concatenate(face_of)
    s = np.lexsort((np.concatenate(part), face_of))  # faces in file order, a face's triangles together
    T, I = np.concatenate(tris)[s], oid[face_of[s]]
    ok = (T[:, 0] != T[:, 1]) & (T[:, 1] != T[:, 2]) & (T[:, 2] != T[:, 0])
    return T[ok], I[ok]


def _semantic(path: Path):
    import trimesh

    mesh = _read_ply(path)
    raw = mesh.metadata.get("_ply_raw", {})
    face = raw.get("face", {})
    data = face.get("data")
    try:
        if isinstance(data, dict):
            lists = data.get("vertex_indices", data.get("vertex_index"))
            oid = data["object_id"]
        elif isinstance(data, np.ndarray) and data.dtype.names:
            name = "vertex_indices" if "vertex_indices" in data.dtype.names else "vertex_index"
            lists = data[name]["f1"] if data[name].dtype.names else data[name]
            oid = data["object_id"]
        else:
            raise KeyError("face")
        if lists is None:
            raise KeyError("vertex_indices")
    except (KeyError, ValueError, IndexError) as e:
        raise scene_error(path, "has no face element with 'vertex_indices' and 'object_id'", e) from None
    try:
        F, ids = split_faces(lists, oid)
    except (ValueError, TypeError) as e:
        raise scene_error(path, "has unreadable face lists", e) from None
    V = np.asarray(mesh.vertices, float)
    if len(F) == 0:
        raise scene_error(path, "holds no faces")
    if F.min() < 0 or F.max() >= len(V):
        raise scene_error(path, f"has face indices outside its {len(V)} vertices")
    return trimesh.Trimesh(V, F, process=False), ids


def obb_world(obb: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, sizes, R whose columns are the box axes) in the world, as habitat-sim reads an
    `oriented_bbox`: centre = R·abb.center + translation."""
    abb = obb["abb"]
    if "sizes" in abb:
        size = np.asarray(abb["sizes"], float)
        c = np.asarray(abb["center"], float) if "center" in abb else np.zeros(3)
    else:
        lo, hi = np.asarray(abb["min"], float), np.asarray(abb["max"], float)
        size, c = hi - lo, (lo + hi) / 2
    ori = obb.get("orientation", {})
    q = np.asarray(ori.get("rotation", [0.0, 0.0, 0.0, 1.0]), float)
    R = quats_xyzw_to_matrices(q / np.linalg.norm(q))
    t = np.asarray(ori.get("translation", [0.0, 0.0, 0.0]), float)
    if (
        size.shape != (3,)
        or c.shape != (3,)
        or t.shape != (3,)
        or not np.all(np.isfinite(np.r_[size, c, t, R.ravel()]))
    ):
        raise ValueError("abb / orientation are not 3-vectors and a quaternion")
    return R @ c + t, np.abs(size), R


def yaw_box_of_obb(centre, size, R, tol_deg: float = VERTICAL_TOL_DEG):
    """(centre, size, yaw) of an oriented box with one axis within `tol_deg` of world z, else None."""
    k = int(np.argmax(np.abs(R[2])))
    if abs(R[2, k]) < math.cos(math.radians(tol_deg)):
        return None
    i, j = (a for a in range(3) if a != k)
    yaw = canonical_yaw(math.atan2(R[1, i], R[0, i]))
    return np.asarray(centre, float), np.array([size[i], size[j], size[k]], float), yaw


def _corners(centre, size, R) -> np.ndarray:
    s = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]) * size
    return centre + s @ R.T


def load_replica(path: str | Path, name: str | None = None) -> ScannedScene:
    """Load a Replica scene folder (or its mesh.ply / habitat/ file) as described in the module
    docstring."""
    import trimesh

    root = _scene_dir(Path(path))
    info_path = root / "habitat" / "info_semantic.json"
    sem_path = root / "habitat" / "mesh_semantic.ply"
    visual_mesh = _read_ply(root / "mesh.ply")
    semantic, face_instance = _semantic(sem_path)
    if not info_path.is_file():
        raise scene_error(info_path, "no such file")
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
        classes = {int(c["id"]): str(c["name"]) for c in info.get("classes", [])}
        objects = info["objects"]
        if not isinstance(objects, list):
            raise TypeError("'objects' is not a list")
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as e:
        raise scene_error(info_path, "is not a readable info_semantic.json", e) from None

    V, F = np.asarray(semantic.vertices), np.asarray(semantic.faces)
    order = np.argsort(face_instance, kind="stable")
    ids_sorted = face_instance[order]
    instances: list[ScannedInstance] = []
    seen: set[int] = set()
    for k, ob in enumerate(objects):
        try:
            i = int(ob["id"])
            cls = ob.get("class_name")
            if cls is None:
                cls = classes.get(int(ob.get("class_id", -1)), "unknown")
            cls = str(cls)
            box = obb_world(ob["oriented_bbox"]) if "oriented_bbox" in ob else None
        except (KeyError, ValueError, TypeError, AttributeError) as e:
            raise scene_error(info_path, f"object {k} is not readable", e) from None
        if i <= 0 or i in seen:
            continue
        seen.add(i)
        lo, hi = np.searchsorted(ids_sorted, [i, i + 1])
        faces = order[lo:hi]
        yb = None if box is None else yaw_box_of_obb(*box)
        if yb is None and len(faces):
            yb = yaw_box(V[np.unique(F[faces])])
        if yb is None and box is not None:
            yb = yaw_box(_corners(*box))
        if yb is None:
            continue  # neither a box nor faces
        cat, structural = map_category(cls)
        structural = structural or cls.strip().lower() in UNLABELLED_CLASSES
        instances.append(ScannedInstance(i, cat, cls, yb[0], yb[1], yb[2], structural))
    known = np.array(sorted({o.id for o in instances}), np.int64)
    face_instance = np.where(np.isin(face_instance, known), face_instance, 0).astype(np.int64)
    return ScannedScene(
        name=name or root.name,
        format="replica",
        source=str(root),
        visual=trimesh.Scene(geometry={"mesh": visual_mesh}),
        semantic=semantic,
        face_instance=face_instance,
        instances=sorted(instances, key=lambda o: o.id),
        lit=False,
        R_world_from_file=np.eye(3),
    )
