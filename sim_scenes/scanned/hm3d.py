"""HM3D-Semantics v0.2 scenes as a `ScannedScene`, without Habitat.

A scene folder such as `00800-TEEsavR23oF/` holds

- `TEEsavR23oF.glb`: the textured render mesh (the `hm3d-*-glb-v0.2` download): `visual`,
  rendered unlit (the textures have the lighting baked in);
- `TEEsavR23oF.semantic.glb`: the same scene with every instance painted one unique colour per
  vertex (glTF COLOR_0; a texture-painted one is sampled at each face's centre instead);
- `TEEsavR23oF.semantic.txt`: the first line `HM3D Semantic Annotations`, then one line per
  instance `instance_id,HEXRGB,"category name",region_id` (e.g. `1,9A2E3B,"wall",0`).

(the last two are the `hm3d-*-semantic-annots-v0.2` download). Both glb files are glTF, y up:
R_ZUP_FROM_YUP is applied to both once, at load. A face's instance is the colour of its
vertices (the majority of the three; the first vertex's when all differ) looked up in the txt;
colours not in it are 0 (unlabelled). HM3D has no boxes: they are `instances_from_faces`, the
region kept as the attribute "region". The `*.basis.glb` files of the "habitat" download have
Basis-Universal-compressed textures that trimesh cannot decode: they are refused with the name
of the download to use instead.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from sim_scenes.scanned.gltf import concatenate_nodes, geometry_nodes, load_trimesh_scene, scene_error, uses_basisu
from sim_scenes.scanned.model import R_ZUP_FROM_YUP, ScannedScene, instances_from_faces

HEADER = "HM3D Semantic Annotations"
BASIS_MESSAGE = (
    "is a Basis-Universal-compressed HM3D mesh (the 'habitat' download, *.basis.glb), which trimesh cannot decode; "
    "download the uncompressed 'glb' variant (hm3d-*-glb-v0.2) and, for the semantic files, hm3d-*-semantic-annots-v0.2"
)


def _scene_files(path: Path) -> tuple[Path, str]:
    """(folder, scene id) of an HM3D scene given as a folder or one of its files."""
    if path.is_file():
        n = path.name
        if n.lower().endswith(".basis.glb"):
            raise scene_error(path, BASIS_MESSAGE)
        for suffix in (".semantic.glb", ".semantic.txt", ".glb"):
            if n.endswith(suffix):
                return path.parent, n[: -len(suffix)]
        raise scene_error(path, "is not an HM3D scene file (<id>.glb, <id>.semantic.glb or <id>.semantic.txt)")
    if not path.is_dir():
        raise scene_error(path, "no such file or folder")
    names = [p.name for p in path.iterdir() if p.is_file()]
    visual = sorted(n[:-4] for n in names if n.endswith(".glb") and not n.endswith((".semantic.glb", ".basis.glb")))
    if not visual:
        if any(n.endswith(".basis.glb") for n in names):
            raise scene_error(path, BASIS_MESSAGE.replace("is a ", "holds only ", 1))
        raise scene_error(path, "holds no <id>.glb (not an HM3D scene folder)")
    if len(visual) > 1:
        tail = path.name.split("-", 1)[-1]
        if tail not in visual:
            raise scene_error(path, f"holds several scenes ({', '.join(visual)}); name the .glb")
        return path, tail
    return path, visual[0]


def read_semantic_txt(path: Path) -> dict[int, tuple[int, str, int]]:
    """{packed 0xRRGGBB colour: (instance id, category name, region id)} of a `.semantic.txt`."""
    if not path.is_file():
        raise scene_error(path, "no such file (the semantic annotations are the hm3d-*-semantic-annots-v0.2 download)")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise scene_error(path, "cannot be read as text", e) from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        raise scene_error(path, f"does not start with the line {HEADER!r}")
    out: dict[int, tuple[int, str, int]] = {}
    for k, row in enumerate(csv.reader(io.StringIO("\n".join(lines[1:]))), start=2):
        if not row or not "".join(row).strip():
            continue
        try:
            if len(row) < 3:
                raise ValueError(f"{len(row)} fields")
            i = int(row[0])
            hx = row[1].strip().lstrip("#")
            if len(hx) != 6:
                raise ValueError(f"colour {row[1]!r} is not 6 hex digits")
            colour = int(hx, 16)
            region = int(row[3]) if len(row) > 3 and row[3].strip() else -1
        except ValueError as e:
            raise scene_error(path, f"line {k} is not 'id,HEXRGB,\"name\",region'", e) from None
        out.setdefault(colour, (i, row[2].strip().strip('"'), region))
    return out


def _face_colours(g) -> np.ndarray:
    """Packed 0xRRGGBB colour of each face of one semantic mesh (−1 where it has none)."""
    F = np.asarray(g.faces)
    vis = g.visual
    if vis.kind == "vertex":
        c = np.asarray(vis.vertex_colors)[:, :3].astype(np.int64)
        packed = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
        a, b, d = packed[F[:, 0]], packed[F[:, 1]], packed[F[:, 2]]
        return np.where((b == d) & (a != b), b, a)
    if vis.kind == "face":
        c = np.asarray(vis.face_colors)[:, :3].astype(np.int64)
        return (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    if vis.kind == "texture" and getattr(vis, "uv", None) is not None:
        img = getattr(vis.material, "baseColorTexture", None) or getattr(vis.material, "image", None)
        if img is not None:
            im = np.asarray(img.convert("RGB"))
            h, w = im.shape[:2]
            uv = np.asarray(vis.uv, float)[F].mean(1)  # trimesh's uv: v up
            x = np.clip((uv[:, 0] % 1.0) * w, 0, w - 1).astype(np.int64)
            y = np.clip((1.0 - uv[:, 1] % 1.0) * h, 0, h - 1).astype(np.int64)
            c = im[y, x].astype(np.int64)
            return (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    return np.full(len(F), -1, np.int64)


def load_hm3d(path: str | Path, name: str | None = None) -> ScannedScene:
    """Load an HM3D-Semantics v0.2 scene (its folder, or one of its files) as described in the
    module docstring."""
    folder, sid = _scene_files(Path(path))
    visual_path = folder / f"{sid}.glb"
    sem_path = folder / f"{sid}.semantic.glb"
    txt_path = folder / f"{sid}.semantic.txt"
    if not visual_path.is_file():
        basis = folder / f"{sid}.basis.glb"
        raise scene_error(
            basis if basis.is_file() else visual_path, BASIS_MESSAGE if basis.is_file() else "no such file"
        )
    if uses_basisu(visual_path):
        raise scene_error(visual_path, BASIS_MESSAGE)
    if not sem_path.is_file():
        raise scene_error(
            sem_path, "no such file (the semantic annotations are the hm3d-*-semantic-annots-v0.2 download)"
        )
    table = read_semantic_txt(txt_path)

    T = np.eye(4)
    T[:3, :3] = R_ZUP_FROM_YUP
    visual = load_trimesh_scene(visual_path)
    visual.apply_transform(T)
    sem_scene = load_trimesh_scene(sem_path)
    sem_scene.apply_transform(T)
    nodes = geometry_nodes(sem_scene)
    semantic, _ = concatenate_nodes(nodes)
    colours = np.concatenate([_face_colours(g) for _, g, _ in nodes])

    keys = np.array(sorted(table), np.int64)
    vals = np.array([table[k][0] for k in keys], np.int64)
    pos = np.clip(np.searchsorted(keys, colours), 0, max(len(keys) - 1, 0))
    hit = (keys[pos] == colours) if len(keys) else np.zeros(len(colours), bool)
    face_instance = np.where(hit, vals[pos] if len(keys) else 0, 0).astype(np.int64)
    face_instance[face_instance < 0] = 0

    categories = {i: n for i, n, _ in table.values() if i > 0}
    region = {i: r for i, _, r in table.values()}
    instances = instances_from_faces(semantic, face_instance, categories)
    for o in instances:
        o.attributes["region"] = int(region.get(o.id, -1))
    return ScannedScene(
        name=name or folder.name,
        format="hm3d",
        source=str(visual_path),
        visual=visual,
        semantic=semantic,
        face_instance=face_instance,
        instances=instances,
        lit=False,
        R_world_from_file=R_ZUP_FROM_YUP.copy(),
    )
