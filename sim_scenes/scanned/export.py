"""A procedural coquad room written in Replica's and HM3D-Semantics' exact file layouts.

Tests and benches get scanned-format scenes without the real datasets: `room_mesh` turns a
`sim_scenes.layout.Layout` into one vertex-coloured triangle mesh (world metres, z up) with an
instance id per face, and `write_replica` / `write_hm3d` write it as the dataset does, so that
`sim_scenes.scanned.load_scanned` reads it back through the same code as the real data:

- Replica (`write_replica`): `mesh.ply` (binary, vertex x y z nx ny nz red green blue),
  `habitat/mesh_semantic.ply` (faces `list uchar int vertex_indices` + `int object_id`; quads
  where two consecutive triangles form one, as in the real data) and `habitat/info_semantic.json`
  (classes, objects with their oriented boxes, id_to_label);
- HM3D-Semantics v0.2 (`write_hm3d`): `<id>.glb` (a texture atlas image + UVs), `<id>.semantic.glb`
  (one unique per-vertex colour per instance, vertices unshared between instances) and
  `<id>.semantic.txt`; both glb files y-up, as glTF is.

The room's floor, walls, ceiling and partitions are subdivided (`CELL_M`) and take their vertex
colours from `sim_scenes.textures` images, so the surfaces carry texture for registration.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from coquad.geometry import axis_angle_rotation, matrix_to_quat_xyzw
from sim_scenes.scanned.model import R_ZUP_FROM_YUP, ScannedSceneError, yaw_box

#: Subdivision of the room surfaces (metres): vertex colours are sampled at this spacing, like a
#: decimated scan. At 10 cm the walls were too blurred for SIFT: CoRef-GS found no cross-agent
#: pair on a 320×240 office; at 4 cm it kept 10 pairs and its coarse rotation was 0.64° off.
CELL_M = 0.04
#: Pixels per metre of the room texture images before they are area-averaged to `CELL_M`.
TEXTURE_PX_PER_M = 40
#: Tessellation of the curved primitives.
CYLINDER_SECTIONS = 24
SPHERE_SUBDIVISIONS = 2
CAPSULE_COUNT = (16, 8)
#: Side (pixels) of one colour cell of the HM3D visual's texture atlas, and the colour quantum.
ATLAS_CELL_PX = 4
ATLAS_COLOUR_STEP = 8


# --------------------------------------------------------------------------- the room as a mesh
def _grid(origin, u, v, nu: int, nv: int, normal) -> tuple[np.ndarray, np.ndarray]:
    """A parallelogram origin + s·u + t·v (s, t ∈ [0, 1]) as nu × nv quads, two triangles each,
    (q0, q1, q2), (q2, q3, q0), wound so the faces point along `normal`."""
    origin, u, v = (np.asarray(a, float) for a in (origin, u, v))
    if np.dot(np.cross(u, v), normal) < 0:
        u, v, nu, nv = v, u, nv, nu
    s = np.linspace(0.0, 1.0, nu + 1)
    t = np.linspace(0.0, 1.0, nv + 1)
    S, T = np.meshgrid(s, t, indexing="ij")  # (nu+1, nv+1)
    V = origin + S.reshape(-1, 1) * u + T.reshape(-1, 1) * v
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    q0, q1, q2, q3 = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    q = np.stack([q0, q1, q2, q3], -1).reshape(-1, 4)
    F = np.stack([q[:, [0, 1, 2]], q[:, [2, 3, 0]]], 1).reshape(-1, 3)
    return V, F


def _n(length: float, cell: float) -> int:
    return max(1, math.ceil(length / cell - 1e-9))


def _sampler(img: np.ndarray, height_m: float, width_m: float, cell: float):
    """Bilinear colour lookup of `img` (rows along height_m, columns along width_m) after area
    averaging to one pixel per `cell`: (row_m, col_m) arrays → (N, 3) uint8."""
    import cv2

    small = cv2.resize(
        np.ascontiguousarray(img[..., :3], np.uint8),
        (max(1, round(width_m / cell)), max(1, round(height_m / cell))),
        interpolation=cv2.INTER_AREA,
    )
    h, w = small.shape[:2]

    def sample(row_m: np.ndarray, col_m: np.ndarray) -> np.ndarray:
        y = (np.asarray(row_m, float).ravel() / max(height_m, 1e-9) * h - 0.5).astype(np.float32)
        x = (np.asarray(col_m, float).ravel() / max(width_m, 1e-9) * w - 0.5).astype(np.float32)
        # remap's maps must stay under 32767 a side: the points as rows of 1024
        n = len(x)
        pad = (-n) % 1024
        x, y = np.pad(x, (0, pad)).reshape(-1, 1024), np.pad(y, (0, pad)).reshape(-1, 1024)
        out = cv2.remap(small, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(-1, 3)[:n]

    return sample


def _tex_px(metres: float) -> int:
    return max(16, round(metres * TEXTURE_PX_PER_M))


def _primitive(part):
    """The trimesh of one asset part in the part frame (MuJoCo's size convention)."""
    import trimesh

    s = part.size
    if part.kind == "box":
        return trimesh.creation.box(extents=2.0 * np.asarray(s[:3], float))
    if part.kind == "cylinder":
        return trimesh.creation.cylinder(radius=s[0], height=2.0 * s[1], sections=CYLINDER_SECTIONS)
    if part.kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=s[0])
    if part.kind == "capsule":
        return trimesh.creation.capsule(height=2.0 * s[1], radius=s[0], count=list(CAPSULE_COUNT))
    if part.kind == "ellipsoid":
        m = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=1.0)
        m.vertices = m.vertices * np.asarray(s[:3], float)
        return m
    if part.kind == "mesh":
        return trimesh.Trimesh(np.asarray(part.mesh_vertices, float), np.asarray(part.mesh_faces), process=False)
    raise ValueError(f"unknown part kind {part.kind!r}")


def _material_rgb(material) -> np.ndarray:
    """Material rgba × the texture's mean colour, as uint8 RGB."""
    rgb = np.asarray(material.rgba[:3], float)
    if material.texture is not None:
        rgb = rgb * np.asarray(material.texture, float)[..., :3].reshape(-1, 3).mean(0) / 255.0
    return np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)


def room_mesh(layout, rng: np.random.Generator, *, cell_m: float = CELL_M):
    """The layout as one triangle mesh in world z-up metres with uint8 vertex colours.

    Returns (mesh, face_instance (F,) int64, categories {id: category name}). Objects keep their
    layout ids (`PlacedObject.id`); the room structure gets ids above the largest one, in the
    order floor, walls (`Room.walls()` order), ceiling, partitions ("floor" / "wall" / "ceiling";
    a partition is a "wall"). Room colours are drawn from `rng` (`sim_scenes.textures`)."""
    import trimesh

    from coquad.geometry import quats_wxyz_to_matrices
    from sim_scenes import textures

    room = layout.room
    Vs, Fs, Cs, Is = [], [], [], []
    n_v = 0

    def add(V, F, C, inst):
        nonlocal n_v
        Vs.append(np.asarray(V, float))
        Fs.append(np.asarray(F, np.int64) + n_v)
        Cs.append(np.broadcast_to(np.asarray(C, np.uint8), (len(V), 3)))
        Is.append(np.full(len(F), inst, np.int64))
        n_v += len(V)

    categories: dict[int, str] = {}
    for o in layout.objects:
        categories[int(o.id)] = o.category
        cy, sy = math.cos(o.yaw), math.sin(o.yaw)
        Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        for p in o.asset.parts:
            m = _primitive(p)
            R = Rz @ quats_wxyz_to_matrices(p.quat_wxyz, normalise=True)
            t = Rz @ np.asarray(p.pos, float) + np.asarray(o.pos, float)
            add(np.asarray(m.vertices) @ R.T + t, m.faces, _material_rgb(o.asset.materials[p.material]), o.id)

    walls = room.walls()
    base = max(categories, default=0) + 1
    floor_id, wall_ids, ceiling_id = base, [base + 1 + k for k in range(len(walls))], base + 1 + len(walls)
    xmin, xmax, ymin, ymax = room.bounds
    fw, fd, H = xmax - xmin, ymax - ymin, float(room.height)
    # floor and ceiling: the outline cut into the rectangles of its own x and y coordinates
    xs, ys = np.unique(room.outline[:, 0]), np.unique(room.outline[:, 1])
    cells = []
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            if room.contains(np.array([[(xs[i] + xs[i + 1]) / 2, (ys[j] + ys[j + 1]) / 2]]))[0]:
                cells.append((xs[i], xs[i + 1], ys[j], ys[j + 1]))
    floor_img = textures.floor(rng, (_tex_px(fd), _tex_px(fw)), metres=(fd, fw))
    ceil_img = textures.wallpaper(rng, (_tex_px(fd), _tex_px(fw)), family="plaster", metres=(fd, fw))
    for img, z, normal, inst, name in (
        (floor_img, 0.0, (0, 0, 1.0), floor_id, "floor"),
        (ceil_img, H, (0, 0, -1.0), ceiling_id, "ceiling"),
    ):
        sample = _sampler(img, fd, fw, cell_m)
        for x0, x1, y0, y1 in cells:
            V, F = _grid(
                (x0, y0, z), (x1 - x0, 0, 0), (0, y1 - y0, 0), _n(x1 - x0, cell_m), _n(y1 - y0, cell_m), normal
            )
            add(V, F, sample(ymax - V[:, 1], V[:, 0] - xmin), inst)
        categories[inst] = name
    # walls: one textured image each, from distinct families (as sim_scenes.build)
    lengths = [float(np.linalg.norm(b - a)) for a, b, _ in walls]
    images = textures.distinct_wall_textures(
        rng, len(walls), [(_tex_px(H), _tex_px(L)) for L in lengths], [(H, L) for L in lengths]
    )
    for k, ((a, b, n), L) in enumerate(zip(walls, lengths)):
        inst = wall_ids[k]
        V, F = _grid(
            (a[0], a[1], 0.0), (b[0] - a[0], b[1] - a[1], 0.0), (0, 0, H), _n(L, cell_m), _n(H, cell_m), (*n, 0)
        )
        along = (V[:, :2] - a) @ ((b - a) / L)
        add(V, F, _sampler(images[k], H, L, cell_m)(H - V[:, 2], along), inst)
        categories[inst] = "wall"
    # partitions: thin boxes, their four sides wrapped in one wallpaper, the top its mean colour
    for k, (x0, x1, y0, y1, h) in enumerate(room.partitions):
        inst = ceiling_id + 1 + k
        perim = 2 * ((x1 - x0) + (y1 - y0))
        img = textures.wallpaper(rng, (_tex_px(h), _tex_px(perim)), metres=(h, perim))
        sample = _sampler(img, h, perim, cell_m)
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        off = 0.0
        for c in range(4):
            a, b = np.array(corners[c]), np.array(corners[(c + 1) % 4])
            L = float(np.linalg.norm(b - a))
            d = (b - a) / L
            V, F = _grid((a[0], a[1], 0.0), (*(b - a), 0.0), (0, 0, h), _n(L, cell_m), _n(h, cell_m), (d[1], -d[0], 0))
            add(V, F, sample(h - V[:, 2], off + (V[:, :2] - a) @ d), inst)
            off += L
        V, F = _grid((x0, y0, h), (x1 - x0, 0, 0), (0, y1 - y0, 0), _n(x1 - x0, cell_m), _n(y1 - y0, cell_m), (0, 0, 1))
        add(V, F, img.reshape(-1, 3).mean(0).round(), inst)
        categories[inst] = "wall"

    C = np.concatenate(Cs)
    mesh = trimesh.Trimesh(
        np.concatenate(Vs),
        np.concatenate(Fs),
        vertex_colors=np.c_[C, np.full(len(C), 255, np.uint8)],
        process=False,
    )
    return mesh, np.concatenate(Is), categories


# --------------------------------------------------------------------------- Replica
def _pair_quads(F: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces as quads: consecutive triangles (a, b, c), (c, d, a) of one instance become the quad
    (a, b, c, d); a triangle left over becomes the degenerate quad (a, b, c, c), which splits
    back into the triangle and a zero-area one that the loader drops."""
    F = np.asarray(F, np.int64)
    cand = np.flatnonzero((F[1:, 0] == F[:-1, 2]) & (F[1:, 2] == F[:-1, 0]) & (ids[1:] == ids[:-1]))
    first = np.zeros(len(F), bool)
    taken = np.zeros(len(F), bool)
    for i in cand.tolist():
        if not taken[i] and not taken[i + 1]:
            first[i] = taken[i] = taken[i + 1] = True
    second = np.zeros(len(F), bool)
    second[1:] = first[:-1]
    keep = ~second  # the first triangle of a pair, or a lone triangle
    Q = np.c_[F, F[:, 2]]
    Q[first, 3] = F[np.flatnonzero(first) + 1, 1]
    return Q[keep], ids[keep]


def _ply_bytes(vertex_fields: list[tuple[str, str, np.ndarray]], faces: np.ndarray, face_ids=None) -> bytes:
    """A binary little-endian PLY: vertex properties (name, ply type, values) and faces (F, 3|4)
    as `list uchar int vertex_indices` (+ `int object_id`)."""
    np_type = {"float": "<f4", "uchar": "u1", "int": "<i4"}
    n = len(vertex_fields[0][2])
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    head += [f"property {t} {name}" for name, t, _ in vertex_fields]
    head += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    if face_ids is not None:
        head.append("property int object_id")
    head.append("end_header")
    vd = np.empty(n, dtype=[(name, np_type[t]) for name, t, _ in vertex_fields])
    for name, _, values in vertex_fields:
        vd[name] = values
    k = faces.shape[1]
    fdt = [("n", "u1"), ("v", "<i4", (k,))] + ([("id", "<i4")] if face_ids is not None else [])
    fd = np.empty(len(faces), dtype=fdt)
    fd["n"] = k
    fd["v"] = faces
    if face_ids is not None:
        fd["id"] = face_ids
    return ("\n".join(head) + "\n").encode("ascii") + vd.tobytes() + fd.tobytes()


def _boxes(mesh, face_instance, categories, boxes) -> dict[int, tuple[np.ndarray, np.ndarray, float]]:
    """(centre, size, yaw) per id: given in `boxes`, else `yaw_box` of the id's faces."""
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    out = {}
    for i in sorted(categories):
        if boxes is not None and i in boxes:
            c, s, y = boxes[i]
            out[i] = (np.asarray(c, float), np.asarray(s, float), float(y))
        elif np.any(face_instance == i):
            out[i] = yaw_box(V[np.unique(F[face_instance == i])])
    return out


def write_replica(
    out_dir: str | Path, mesh, face_instance, categories: dict[int, str], *, boxes=None, quads: bool = True
) -> Path:
    """Write `mesh` (z-up metres, vertex colours) as a Replica scene folder; returns the folder.

    `face_instance` holds the object id of each face (0: unlabelled), `categories` id → class
    name, `boxes` optionally id → (centre, full size, yaw) (an object's `obb()`; ids without one
    get `yaw_box` of their faces). `quads`: write the semantic mesh's faces as quads (the real
    data's form; consecutive triangle pairs, see `_pair_quads`), else as triangles. The oriented
    box of an object is written with `orientation.translation` = 0 and `abb.center` = Rᵀ·centre:
    every version of habitat-sim's reader (SE3(R, t)·c, R·(c + t) and R·c) then agrees on it."""
    out = Path(out_dir)
    (out / "habitat").mkdir(parents=True, exist_ok=True)
    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    ids = np.asarray(face_instance, np.int64)
    if len(ids) != len(F):
        raise ScannedSceneError(f"face_instance has {len(ids)} entries for {len(F)} faces")
    C = np.asarray(mesh.visual.vertex_colors)[:, :3] if mesh.visual.kind == "vertex" else np.full((len(V), 3), 200)
    Nrm = np.asarray(mesh.vertex_normals, float)
    xyz = [("x", "float", V[:, 0]), ("y", "float", V[:, 1]), ("z", "float", V[:, 2])]
    rgb = [("red", "uchar", C[:, 0]), ("green", "uchar", C[:, 1]), ("blue", "uchar", C[:, 2])]
    nrm = [("nx", "float", Nrm[:, 0]), ("ny", "float", Nrm[:, 1]), ("nz", "float", Nrm[:, 2])]
    (out / "mesh.ply").write_bytes(_ply_bytes(xyz + nrm + rgb, F))
    SF, sids = _pair_quads(F, ids) if quads else (F, ids)
    (out / "habitat" / "mesh_semantic.ply").write_bytes(_ply_bytes(xyz + rgb, SF, sids))

    names = sorted(set(categories.values()))
    class_id = {n: k for k, n in enumerate(names, start=1)}
    objects = []
    for i, (c, s, yaw) in _boxes(mesh, ids, categories, boxes).items():
        cy, sy = math.cos(yaw), math.sin(yaw)
        R = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        centre_box = R.T @ c
        objects.append(
            {
                "id": int(i),
                "class_id": class_id[categories[i]],
                "class_name": categories[i],
                "oriented_bbox": {
                    "abb": {
                        "center": centre_box.tolist(),
                        "sizes": s.tolist(),
                        "min": (centre_box - s / 2).tolist(),
                        "max": (centre_box + s / 2).tolist(),
                    },
                    "orientation": {
                        "rotation": matrix_to_quat_xyzw(axis_angle_rotation([0, 0, 1], math.degrees(yaw))).tolist(),
                        "translation": [0.0, 0.0, 0.0],
                    },
                },
            }
        )
    top = max(categories, default=0)
    id_to_label = [-1] * (top + 1)
    for i, n in categories.items():
        id_to_label[i] = class_id[n]
    info = {
        "classes": [{"id": k, "name": n} for n, k in class_id.items()],
        "objects": objects,
        "id_to_label": id_to_label,
    }
    (out / "habitat" / "info_semantic.json").write_text(json.dumps(info), encoding="utf-8")
    return out


# --------------------------------------------------------------------------- HM3D
def instance_colour(i: int) -> tuple[int, int, int]:
    """A unique colour per id (an odd multiplier is a bijection modulo 2²⁴; never black for ids
    below 2²⁴)."""
    c = (int(i) * 2654435761) % (1 << 24)
    return (c >> 16) & 255, (c >> 8) & 255, c & 255


def _atlas(face_rgb: np.ndarray):
    """A texture atlas of the faces' (quantised) colours: (image (H, W, 3) uint8, cell index per
    face, uv (cells, 2) in trimesh's convention (v up) at each cell's centre)."""
    q = (np.asarray(face_rgb, float) / ATLAS_COLOUR_STEP).round().clip(0, 255 // ATLAS_COLOUR_STEP).astype(np.int64)
    key = (q[:, 0] << 16) | (q[:, 1] << 8) | q[:, 2]
    uniq, cell = np.unique(key, return_inverse=True)
    n = len(uniq)
    side = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / side)
    colours = np.stack([(uniq >> 16) & 255, (uniq >> 8) & 255, uniq & 255], 1) * ATLAS_COLOUR_STEP
    colours = colours.clip(0, 255).astype(np.uint8)
    P = ATLAS_CELL_PX
    img = np.zeros((rows * P, side * P, 3), np.uint8)
    grid = np.zeros((rows * side, 3), np.uint8)
    grid[:n] = colours
    img[:] = np.repeat(np.repeat(grid.reshape(rows, side, 3), P, 0), P, 1)
    k = np.arange(n)
    u = ((k % side) * P + P / 2) / (side * P)
    v = 1.0 - ((k // side) * P + P / 2) / (rows * P)
    return img, cell.reshape(-1), np.c_[u, v]


def _unshare(F: np.ndarray, group: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces re-indexed so that no vertex is shared between faces of different groups: (new faces,
    the original vertex of each new vertex, the group of each new vertex)."""
    key = F.reshape(-1) * n_groups + np.repeat(group, 3)
    uniq, inv = np.unique(key, return_inverse=True)
    return inv.reshape(-1, 3), uniq // n_groups, uniq % n_groups


def write_hm3d(
    out_dir: str | Path, scene_id: str, mesh, face_instance, categories: dict[int, str], *, regions=None
) -> Path:
    """Write `mesh` (z-up metres, vertex colours) as an HM3D-Semantics v0.2 scene folder
    (`<scene_id>.glb`, `.semantic.glb`, `.semantic.txt`); returns the folder.

    The visual glb is textured: each face samples its (quantised) colour from a cell of one atlas
    image. The semantic glb paints every instance with `instance_colour(id)` per vertex
    (unlabelled faces black). Both are written y-up (R_ZUP_FROM_YUPᵀ applied). `regions`: id →
    region id of the txt (default 0)."""
    import PIL.Image
    import trimesh

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    ids = np.asarray(face_instance, np.int64)
    if len(ids) != len(F):
        raise ScannedSceneError(f"face_instance has {len(ids)} entries for {len(F)} faces")
    Vy = V @ R_ZUP_FROM_YUP  # row vectors: (R⁻¹ v)ᵀ = vᵀ R, R orthonormal
    C = np.asarray(mesh.visual.vertex_colors)[:, :3] if mesh.visual.kind == "vertex" else np.full((len(V), 3), 200)

    img, cell, uv = _atlas(C[F].astype(float).mean(1))
    VF, vsrc, vcell = _unshare(F, cell, len(uv))
    tex = trimesh.visual.TextureVisuals(
        uv=uv[vcell],
        material=trimesh.visual.material.PBRMaterial(
            name="atlas", baseColorTexture=PIL.Image.fromarray(img), metallicFactor=0.0, roughnessFactor=1.0
        ),
    )
    vis = trimesh.Trimesh(Vy[vsrc], VF, visual=tex, process=False)
    trimesh.Scene(geometry={"mesh": vis}).export(out / f"{scene_id}.glb")

    uids, inst_index = np.unique(ids, return_inverse=True)
    SF, ssrc, sgroup = _unshare(F, inst_index.reshape(-1), len(uids))
    palette = np.array([(0, 0, 0) if i == 0 else instance_colour(i) for i in uids], np.uint8)
    sc = palette[sgroup]
    sem = trimesh.Trimesh(Vy[ssrc], SF, vertex_colors=np.c_[sc, np.full(len(sc), 255, np.uint8)], process=False)
    trimesh.Scene(geometry={"semantic": sem}).export(out / f"{scene_id}.semantic.glb")

    lines = ["HM3D Semantic Annotations"]
    for i in sorted(categories):
        if i <= 0:
            continue
        r, g, b = instance_colour(i)
        region = 0 if regions is None else int(regions.get(i, 0))
        lines.append(f'{i},{r:02X}{g:02X}{b:02X},"{categories[i]}",{region}')
    (out / f"{scene_id}.semantic.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


# --------------------------------------------------------------------------- convenience
def export_procedural(
    out_dir: str | Path, fmt: str, room_type: str = "office", seed: int = 0, scene_id: str = "R01", **kw
) -> Path:
    """Make a procedural layout (`room_type`, `seed`), turn it into a mesh and write it in `fmt`
    ("replica" | "hm3d") under `out_dir`; returns the path to give `load_scanned(path, fmt)`.
    Extra keywords go to `room_mesh` (`cell_m`) and the writer (`quads`)."""
    from sim_scenes.layout import make_layout

    if fmt not in ("replica", "hm3d"):
        raise ScannedSceneError(f"export_procedural writes 'replica' or 'hm3d', not {fmt!r}")
    layout = make_layout(np.random.default_rng(seed), room_type)
    mesh_kw = {k: kw.pop(k) for k in ("cell_m",) if k in kw}
    mesh, face_instance, categories = room_mesh(layout, np.random.default_rng(seed + 1), **mesh_kw)
    if fmt == "replica":
        boxes = {o.id: o.obb() for o in layout.objects}
        return write_replica(out_dir, mesh, face_instance, categories, boxes=boxes, **kw)
    return write_hm3d(out_dir, scene_id, mesh, face_instance, categories, **kw)
