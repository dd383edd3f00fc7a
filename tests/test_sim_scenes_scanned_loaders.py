"""Scanned-scene loaders (sim_scenes.scanned.replica / .hm3d / .gltf) and the procedural exporter
that writes coquad rooms in Replica's and HM3D's file layouts (sim_scenes.scanned.export)."""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("cv2")

from sim_scenes.layout import make_layout  # noqa: E402
from sim_scenes.scanned import (  # noqa: E402
    R_ZUP_FROM_YUP,
    ScannedSceneError,
    load_scanned,
    map_category,
)
from sim_scenes.scanned.export import (  # noqa: E402
    instance_colour,
    room_mesh,
    write_hm3d,
    write_replica,
)
from sim_scenes.scanned.gltf import load_gltf, rotation_from_up_front  # noqa: E402
from sim_scenes.scanned.replica import split_faces  # noqa: E402

DATA = Path(__file__).parent / "data" / "habitat_test_scenes"
SIMPLE_ROOM = DATA / "simple_room.glb"


@pytest.fixture(scope="module")
def room():
    """A procedural office (layout, mesh, face ids, categories), made once."""
    layout = make_layout(np.random.default_rng(0), "office")
    mesh, face_instance, categories = room_mesh(layout, np.random.default_rng(1))
    return layout, mesh, face_instance, categories


@pytest.fixture(scope="module")
def replica_dir(room, tmp_path_factory):
    layout, mesh, face_instance, categories = room
    out = tmp_path_factory.mktemp("replica") / "office_0"
    return write_replica(out, mesh, face_instance, categories, boxes={o.id: o.obb() for o in layout.objects})


@pytest.fixture(scope="module")
def hm3d_dir(room, tmp_path_factory):
    _, mesh, face_instance, categories = room
    return write_hm3d(tmp_path_factory.mktemp("hm3d") / "00000-R01", "R01", mesh, face_instance, categories)


def _same_yaw_box(a, b, tol=0.02) -> bool:
    """Whether two (centre, size, yaw) boxes agree within `tol` metres, up to the box's symmetry
    under quarter turns (a quarter turn swaps the footprint's sides)."""
    (ca, sa, ya), (cb, sb, yb) = a, b
    if np.abs(np.asarray(ca) - cb).max() > tol:
        return False
    d = (ya - yb) % math.pi
    quarter = round(d / (math.pi / 2)) % 2
    if min(abs(d - k * math.pi / 2) for k in range(3)) > math.radians(1):
        return False
    sb = np.asarray(sb)[[1, 0, 2]] if quarter else np.asarray(sb)
    return np.abs(np.asarray(sa) - sb).max() <= tol


def _one_line_error(excinfo, *names):
    msg = str(excinfo.value)
    assert "\n" not in msg and msg.strip() == msg
    for n in names:
        assert n in msg, (n, msg)


# --------------------------------------------------------------------------- the exporter
def test_room_mesh_of_an_L_shaped_room_is_textured_modest_and_fast():
    t = time.perf_counter()
    layout = make_layout(np.random.default_rng(0), "dining")  # an L-shaped room
    mesh, fi, cats = room_mesh(layout, np.random.default_rng(1))
    assert time.perf_counter() - t < 5.0
    assert layout.room.kind == "L" and len(mesh.faces) < 300_000 and len(fi) == len(mesh.faces)
    assert {o.id for o in layout.objects} <= set(cats) and {"floor", "wall", "ceiling"} <= set(cats.values())
    assert np.asarray(mesh.visual.vertex_colors).dtype == np.uint8
    floor = next(i for i, c in cats.items() if c == "floor")
    V, F = mesh.vertices, mesh.faces[fi == floor]
    assert np.allclose(V[F][..., 2], 0.0) and np.all(mesh.face_normals[fi == floor][:, 2] > 0.99)
    # inside the outline only (the L's missing corner has no floor)
    assert layout.room.contains(V[F].mean(1)[:, :2]).all()
    # not a flat colour: the floor texture shows through the vertex colours
    assert np.asarray(mesh.visual.vertex_colors)[np.unique(F), :3].std(0).max() > 3
    ceiling = next(i for i, c in cats.items() if c == "ceiling")
    assert np.all(mesh.face_normals[fi == ceiling][:, 2] < -0.99)


# --------------------------------------------------------------------------- Replica
def test_replica_round_trip(room, replica_dir):
    layout, mesh, face_instance, categories = room
    sem_ply = replica_dir / "habitat" / "mesh_semantic.ply"
    raw = trimesh.load(sem_ply, process=False).metadata["_ply_raw"]["face"]["data"]
    assert raw["vertex_indices"]["f1"].shape[1] == 4  # written as quads, as the real data
    assert len(raw) < len(mesh.faces)
    s = load_scanned(replica_dir, "replica")
    assert s.format == "replica" and not s.lit and np.array_equal(s.R_world_from_file, np.eye(3))
    # quads split back into exactly the written triangles, each with its object id
    assert np.array_equal(s.semantic.faces, mesh.faces)
    assert np.allclose(s.semantic.vertices, mesh.vertices, atol=1e-5)
    assert np.array_equal(s.face_instance, face_instance)
    assert {o.id for o in s.instances} == set(categories)
    for o in s.instances:
        assert o.source_category == categories[o.id]
        assert (o.category, o.structural) == map_category(categories[o.id])
        assert o.structural == (categories[o.id] in ("floor", "wall", "ceiling"))
    for p in layout.objects:
        assert _same_yaw_box(s.by_id(p.id).obb(), p.obb()), p.id
    vis = s.visual.geometry["mesh"]
    assert len(vis.faces) == len(mesh.faces)
    assert np.array_equal(np.asarray(vis.visual.vertex_colors)[:, :3], np.asarray(mesh.visual.vertex_colors)[:, :3])


def test_replica_triangle_semantic_mesh(room, tmp_path):
    _, mesh, face_instance, categories = room
    out = write_replica(tmp_path / "tri", mesh, face_instance, categories, quads=False)
    s = load_scanned(out / "mesh.ply", "replica")  # a file inside the folder also names the scene
    assert np.array_equal(s.semantic.faces, mesh.faces) and np.array_equal(s.face_instance, face_instance)
    assert s.name == "tri"


def test_split_faces_quads_and_mixed_ascii(tmp_path):
    F, ids = split_faces(np.array([[0, 1, 2, 3], [4, 5, 6, 6]]), np.array([7, 8]))
    assert F.tolist() == [[0, 1, 2], [2, 3, 0], [4, 5, 6]] and ids.tolist() == [7, 7, 8]
    # an ASCII semantic mesh mixing quads and triangles (trimesh keeps one list per face)
    d = tmp_path / "mixed"
    (d / "habitat").mkdir(parents=True)
    verts = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 2 0\n"
    head = "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
    (d / "mesh.ply").write_text(
        head + "element face 2\nproperty list uchar int vertex_indices\nend_header\n" + verts + "3 0 1 2\n3 1 4 2\n"
    )
    (d / "habitat" / "mesh_semantic.ply").write_text(
        head
        + "element face 3\nproperty list uchar int vertex_indices\nproperty int object_id\nend_header\n"
        + verts
        + "3 1 4 2 9\n4 0 1 2 3 7\n3 0 1 4 5\n"
    )
    info = {"classes": [{"id": 1, "name": "chair"}], "objects": [{"id": 7, "class_id": 1}, {"id": 9, "class_id": 1}]}
    (d / "habitat" / "info_semantic.json").write_text(json.dumps(info))
    s = load_scanned(d, "replica")
    assert s.semantic.faces.tolist() == [[1, 4, 2], [0, 1, 2], [2, 3, 0], [0, 1, 4]]
    assert s.face_instance.tolist() == [9, 7, 7, 0]  # id 5 has no object: unlabelled
    assert [(o.id, o.category) for o in s.instances] == [(7, "chair"), (9, "chair")]


def test_replica_oriented_box_conventions(room, tmp_path):
    """Boxes as habitat-sim reads them: centre = R·abb.center + t; a box with a vertical axis
    (any of the three) gives the yaw box directly, a tilted one falls back to the faces."""
    layout, mesh, face_instance, categories = room
    out = write_replica(tmp_path / "boxes", mesh, face_instance, categories, quads=False)
    info_path = out / "habitat" / "info_semantic.json"
    info = json.loads(info_path.read_text())
    by_id = {o["id"]: o for o in info["objects"]}
    a, b, c = (o.id for o in layout.objects[:3])
    yaw = math.radians(30)
    # a: rotated 30° about z with a translation and an off-centre abb
    by_id[a]["oriented_bbox"] = {
        "abb": {"center": [0.5, 0.0, 0.2], "sizes": [1.0, 2.0, 0.5]},
        "orientation": {"rotation": [0, 0, math.sin(yaw / 2), math.cos(yaw / 2)], "translation": [1.0, 2.0, 0.3]},
    }
    # b: a quarter turn about x: the box's y axis is vertical (sizes permuted: size[2] along z)
    by_id[b]["oriented_bbox"] = {
        "abb": {"center": [0.0, 0.0, 0.0], "sizes": [0.4, 1.5, 0.8]},
        "orientation": {"rotation": [math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)], "translation": [0, 0, 0.75]},
    }
    # c: tilted 30° about x: no vertical axis, the box comes from the object's faces
    by_id[c]["oriented_bbox"]["orientation"]["rotation"] = [math.sin(yaw / 2), 0, 0, math.cos(yaw / 2)]
    # an object without faces still counts when it has a box
    info["objects"].append(
        {
            "id": 999,
            "class_name": "couch",
            "oriented_bbox": {"abb": {"center": [0, 0, 0.4], "sizes": [2, 1, 0.8]}, "orientation": {}},
        }
    )
    info_path.write_text(json.dumps(info))
    s = load_scanned(out, "replica")
    ca, sa, ya = s.by_id(a).obb()
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    assert np.allclose(ca, R @ [0.5, 0.0, 0.2] + [1.0, 2.0, 0.3], atol=1e-6)
    assert np.allclose(sa, [1.0, 2.0, 0.5]) and math.isclose(ya, yaw, abs_tol=1e-6)
    cb, sb, _ = s.by_id(b).obb()
    assert np.allclose(cb, [0, 0, 0.75]) and np.allclose(sb, [0.4, 0.8, 1.5])
    assert _same_yaw_box(s.by_id(c).obb(), layout.objects[2].obb())
    extra = s.by_id(999)
    assert extra.category == "sofa" and np.allclose(extra.size, [2, 1, 0.8]) and not np.any(s.face_instance == 999)


# --------------------------------------------------------------------------- HM3D
def test_hm3d_round_trip(room, hm3d_dir):
    _, mesh, face_instance, categories = room
    # the files are y up: the room's height runs along the glb's y
    raw = trimesh.load(hm3d_dir / "R01.semantic.glb", force="scene", process=False)
    assert np.allclose(raw.bounds[:, 1], mesh.bounds[:, 2], atol=1e-5)
    s = load_scanned(hm3d_dir, "hm3d")
    assert s.format == "hm3d" and not s.lit and np.allclose(s.R_world_from_file, R_ZUP_FROM_YUP)
    # the axis conversion is exact: the loaded triangles are the z-up originals
    assert len(s.semantic.faces) == len(mesh.faces)
    assert np.abs(s.semantic.vertices[s.semantic.faces] - mesh.vertices[mesh.faces]).max() < 1e-5
    assert np.mean(s.face_instance == face_instance) >= 0.999
    assert {o.id for o in s.instances} == set(categories)
    for o in s.instances:
        assert (o.category, o.structural) == map_category(categories[o.id]) and o.attributes["region"] == 0
    # the visual is a real glTF image texture, converted to z up as well
    geoms = list(s.visual.geometry.values())
    assert all(isinstance(g.visual, trimesh.visual.TextureVisuals) for g in geoms)
    assert geoms[0].visual.material.baseColorTexture is not None
    assert np.allclose(s.visual.bounds, mesh.bounds, atol=1e-5)
    # the txt is the exact format
    lines = (hm3d_dir / "R01.semantic.txt").read_text().splitlines()
    i = min(categories)
    r, g, b = instance_colour(i)
    assert lines[0] == "HM3D Semantic Annotations" and lines[1] == f'{i},{r:02X}{g:02X}{b:02X},"{categories[i]}",0'
    # the scene may also be named by one of its files
    assert load_scanned(hm3d_dir / "R01.glb", "hm3d").summary() == s.summary()


def test_hm3d_basis_glb_is_refused_in_one_line(tmp_path):
    d = tmp_path / "00800-TEEsavR23oF"
    d.mkdir()
    (d / "TEEsavR23oF.basis.glb").write_bytes(b"glTF\x02\x00\x00\x00" + bytes(64))
    (d / "TEEsavR23oF.basis.navmesh").write_bytes(bytes(8))
    for p in (d, d / "TEEsavR23oF.basis.glb"):
        with pytest.raises(ScannedSceneError) as e:
            load_scanned(p, "hm3d")
        _one_line_error(e, "TEEsavR23oF", "basis", "hm3d-*-glb-v0.2", "hm3d-*-semantic-annots-v0.2")
    # a plain-named glb whose textures are Basis-compressed (KHR_texture_basisu) is refused too
    doc = json.dumps({"asset": {"version": "2.0"}, "extensionsRequired": ["KHR_texture_basisu"]}).encode()
    doc += b" " * (-len(doc) % 4)
    glb = b"glTF" + (2).to_bytes(4, "little") + (20 + len(doc)).to_bytes(4, "little")
    (d / "TEEsavR23oF.glb").write_bytes(glb + len(doc).to_bytes(4, "little") + b"JSON" + doc)
    with pytest.raises(ScannedSceneError) as e:
        load_scanned(d, "hm3d")
    _one_line_error(e, "TEEsavR23oF.glb", "hm3d-*-glb-v0.2")


def test_hm3d_texture_painted_semantic_mesh(tmp_path, monkeypatch):
    """A semantic glb painted by texture instead of vertex colours is sampled at face centres."""
    import PIL.Image

    from sim_scenes.scanned import export

    a = trimesh.creation.box(extents=[1, 1, 1])
    b = trimesh.creation.box(extents=[1, 1, 1], transform=trimesh.transformations.translation_matrix([3, 0, 0]))
    mesh = trimesh.util.concatenate([a, b])
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.full((len(mesh.vertices), 4), 200, np.uint8))
    ids = np.repeat([4, 9], [len(a.faces), len(b.faces)])
    out = write_hm3d(tmp_path / "00001-TX", "TX", mesh, ids, {4: "Couch", 9: "trash can"})
    # repaint the semantic glb with a texture: one exact-colour atlas cell per instance
    monkeypatch.setattr(export, "ATLAS_COLOUR_STEP", 1)
    face_rgb = np.array([instance_colour(i) for i in ids], float)
    img, cell, uv = export._atlas(face_rgb)
    VF, vsrc, vcell = export._unshare(np.asarray(mesh.faces), cell, len(uv))
    tex = trimesh.visual.TextureVisuals(uv=uv[vcell], image=PIL.Image.fromarray(img))
    painted = trimesh.Trimesh(np.asarray(mesh.vertices)[vsrc] @ R_ZUP_FROM_YUP, VF, visual=tex, process=False)
    trimesh.Scene(geometry={"semantic": painted}).export(out / "TX.semantic.glb")
    s = load_scanned(out, "hm3d")
    assert np.array_equal(s.face_instance, ids)
    assert [(o.id, o.category) for o in s.instances] == [(4, "sofa"), (9, "bin")]
    assert np.allclose(s.by_id(9).center, [3, 0, 0], atol=1e-6)


# --------------------------------------------------------------------------- bad input
def _break(kind: str, replica_dir: Path, hm3d_dir: Path, tmp: Path) -> tuple[Path, str, str]:
    """A damaged copy of a scene: (path to load, format, a name the message must hold)."""
    if kind.startswith("replica"):
        d = tmp / "rep"
        shutil.copytree(replica_dir, d)
        hab = d / "habitat"
        if kind == "replica_missing_info":
            (hab / "info_semantic.json").unlink()
            return d, "replica", "info_semantic.json"
        if kind == "replica_missing_semantic":
            (hab / "mesh_semantic.ply").unlink()
            return d, "replica", "mesh_semantic.ply"
        if kind == "replica_garbled_mesh":
            (d / "mesh.ply").write_bytes(b"\x00\x01garbage" * 100)
            return d, "replica", "mesh.ply"
        if kind == "replica_truncated_semantic":
            data = (hab / "mesh_semantic.ply").read_bytes()
            (hab / "mesh_semantic.ply").write_bytes(data[: len(data) // 2])
            return d, "replica", "mesh_semantic.ply"
        if kind == "replica_no_object_id":
            (hab / "mesh_semantic.ply").write_bytes((d / "mesh.ply").read_bytes())
            return d, "replica", "mesh_semantic.ply"
        if kind == "replica_bad_json":
            (hab / "info_semantic.json").write_text("{not json")
            return d, "replica", "info_semantic.json"
        if kind == "replica_bad_object":
            (hab / "info_semantic.json").write_text(json.dumps({"objects": [{"id": "x"}]}))
            return d, "replica", "info_semantic.json"
        if kind == "replica_not_a_folder":
            return d / "habitat" / "nothing.txt", "replica", "nothing.txt"
    d = tmp / "00000-R01"
    shutil.copytree(hm3d_dir, d)
    if kind == "hm3d_wrong_header":
        txt = d / "R01.semantic.txt"
        txt.write_text("Matterport Annotations\n" + "\n".join(txt.read_text().splitlines()[1:]))
        return d, "hm3d", "R01.semantic.txt"
    if kind == "hm3d_bad_line":
        txt = d / "R01.semantic.txt"
        txt.write_text(txt.read_text() + 'x,ZZZ,"chair"\n')
        return d, "hm3d", "R01.semantic.txt"
    if kind == "hm3d_missing_txt":
        (d / "R01.semantic.txt").unlink()
        return d, "hm3d", "R01.semantic.txt"
    if kind == "hm3d_missing_semantic_glb":
        (d / "R01.semantic.glb").unlink()
        return d, "hm3d", "R01.semantic.glb"
    if kind == "hm3d_garbled_semantic_glb":
        (d / "R01.semantic.glb").write_bytes(b"glTF" + bytes(range(256)) * 4)
        return d, "hm3d", "R01.semantic.glb"
    if kind == "hm3d_garbled_glb":
        (d / "R01.glb").write_bytes(b"not a glb at all" * 10)
        return d, "hm3d", "R01.glb"
    raise AssertionError(kind)


BROKEN = [
    "replica_missing_info",
    "replica_missing_semantic",
    "replica_garbled_mesh",
    "replica_truncated_semantic",
    "replica_no_object_id",
    "replica_bad_json",
    "replica_bad_object",
    "replica_not_a_folder",
    "hm3d_wrong_header",
    "hm3d_bad_line",
    "hm3d_missing_txt",
    "hm3d_missing_semantic_glb",
    "hm3d_garbled_semantic_glb",
    "hm3d_garbled_glb",
]


@pytest.mark.parametrize("kind", BROKEN)
def test_bad_scanned_input_is_one_scanned_scene_error(kind, replica_dir, hm3d_dir, tmp_path):
    path, fmt, name = _break(kind, replica_dir, hm3d_dir, tmp_path)
    if kind == "replica_not_a_folder":
        path.write_text("x")
    with pytest.raises(ScannedSceneError) as e:
        load_scanned(path, fmt)
    _one_line_error(e, name)


def test_bad_gltf_input_is_one_scanned_scene_error(tmp_path):
    with pytest.raises(ScannedSceneError) as e:
        load_scanned(tmp_path / "missing.glb", "gltf")
    _one_line_error(e, "missing.glb")
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF" + bytes(100))
    with pytest.raises(ScannedSceneError) as e:
        load_gltf(bad)
    _one_line_error(e, "bad.glb")
    room = tmp_path / "simple_room.glb"
    shutil.copy(SIMPLE_ROOM, room)
    with pytest.raises(ScannedSceneError) as e:
        load_gltf(room, up="x")
    _one_line_error(e, "simple_room.glb")
    (tmp_path / "simple_room.stage_config.json").write_text('{"up": [0, 0]}')
    with pytest.raises(ScannedSceneError) as e:
        load_gltf(room)
    _one_line_error(e, "simple_room.stage_config.json")
    (tmp_path / "simple_room.stage_config.json").unlink()
    (tmp_path / "simple_room.instances.json").write_text(
        json.dumps({"instances": [{"nodes": ["Nope"], "category": "x"}]})
    )
    with pytest.raises(ScannedSceneError) as e:
        load_gltf(room)
    _one_line_error(e, "simple_room.instances.json", "Nope")
    with pytest.raises(ScannedSceneError) as e:
        load_scanned(room, "blender")
    _one_line_error(e, "blender")


# --------------------------------------------------------------------------- glTF
def test_simple_room_with_its_stage_config_and_sidecar():
    s = load_scanned(SIMPLE_ROOM, "gltf")
    assert s.format == "gltf" and s.lit and np.allclose(s.R_world_from_file, np.eye(3))  # up = [0, 0, 1]
    assert np.allclose(s.semantic.bounds[:, 2], [-0.06, 2.15], atol=0.01)
    assert np.allclose(s.visual.bounds, s.semantic.bounds)
    assert [(o.id, o.category) for o in s.instances] == [(1, "box"), (2, "table")]
    box, table = s.instances
    assert np.allclose(box.center, [2.37, -1.39, 1.15], atol=0.01) and np.allclose(box.size, 2.0, atol=0.01)
    c, sz = table.center, table.size
    lo, hi = c - sz / 2, c + sz / 2  # the table is axis-aligned: its yaw is a multiple of 90°
    assert np.allclose(lo, [-0.45, -0.45, 0.14], atol=0.01) and np.allclose(hi, [0.95, 0.95, 1.15], atol=0.01)
    # the floor slab is structure: unlabelled faces, no instance
    V, F = s.semantic.vertices, s.semantic.faces
    zero = F[s.face_instance == 0]
    assert len(zero) == 12 and np.allclose(V[zero].reshape(-1, 3).min(0), [-5.25, -5.40, -0.06], atol=0.01)
    assert all(not o.structural for o in s.instances)


def test_simple_room_without_stage_config_is_y_up_by_default(tmp_path):
    room = tmp_path / "simple_room.glb"
    shutil.copy(SIMPLE_ROOM, room)
    ref = load_gltf(SIMPLE_ROOM)
    s = load_gltf(room)  # glTF default: y up
    assert np.allclose(s.R_world_from_file, R_ZUP_FROM_YUP)
    assert np.allclose(s.semantic.bounds[:, 2], [-5.40, 5.45], atol=0.01)
    assert np.allclose(s.visual.bounds, s.semantic.bounds)
    z = load_gltf(room, up="z")
    assert np.allclose(z.semantic.bounds, ref.semantic.bounds) and np.allclose(z.visual.bounds, ref.visual.bounds)
    # no sidecar: every geometry node is an instance named after it
    assert [o.source_category for o in z.instances] == ["Cube"] + [f"Cube.00{k}" for k in range(1, 7)]
    assert {o.category for o in z.instances} == {"cube"}
    # a stage config saying y up (front −z) is Habitat's default: the same rotation
    (tmp_path / "simple_room.stage_config.json").write_text('{"up": [0, 1, 0], "front": [0, 0, -1]}')
    assert np.allclose(load_gltf(room).R_world_from_file, R_ZUP_FROM_YUP)
    assert np.allclose(rotation_from_up_front([0, 0, 1], [0, 1, 0]), np.eye(3))


def test_default_node_name_rule(tmp_path):
    boxes = {"Chair.001": (0, 0), "table_2": (2, 0), "Wall": (0, 3), "Trash Can": (3, 3)}
    scene = trimesh.Scene()
    for name, (x, y) in boxes.items():
        m = trimesh.creation.box(extents=[0.5, 0.5, 1.0])
        scene.add_geometry(
            m, node_name=name, geom_name=f"g_{name}", transform=trimesh.transformations.translation_matrix([x, y, 0])
        )
    path = tmp_path / "room.glb"
    scene.export(path)
    s = load_gltf(path, up="z")
    got = {o.source_category: (o.category, o.structural) for o in s.instances}
    assert got == {
        "Chair.001": ("chair", False),
        "table_2": ("table", False),
        "Wall": ("wall", True),
        "Trash Can": ("bin", False),
    }
    chair = next(o for o in s.instances if o.category == "chair")
    assert np.allclose(chair.center, [0, 0, 0], atol=1e-6) and np.allclose(sorted(chair.size), [0.5, 0.5, 1.0])
    assert len(np.unique(s.face_instance)) == 4 and 0 not in s.face_instance


def test_map_category_examples():
    assert map_category("couch") == ("sofa", False)
    assert map_category("Trash Can") == ("bin", False)
    assert map_category("wall") == ("wall", True)
    assert map_category("guitar") == ("guitar", False)
    assert map_category("Chair.001") == ("chair", False) and map_category("table_2") == ("table", False)


def test_primitives_of_one_node_are_one_instance(tmp_path):
    """trimesh splits a glTF node of several primitives into identity child nodes: one instance."""
    scene = trimesh.Scene()
    scene.graph.update(
        frame_from="world", frame_to="Chair", matrix=trimesh.transformations.translation_matrix([1, 0, 0])
    )
    for k in range(2):
        part = trimesh.creation.box(
            extents=[0.5, 0.5, 0.5], transform=trimesh.transformations.translation_matrix([0, 0, k])
        )
        scene.add_geometry(part, geom_name=f"Chair_prim{k}", node_name=f"Chair_{k + 1}", parent_node_name="Chair")
    scene.add_geometry(trimesh.creation.box(), geom_name="tbl", node_name="Table")
    scene.export(tmp_path / "parts.glb")
    s = load_gltf(tmp_path / "parts.glb", up="z")
    assert [(o.id, o.category) for o in s.instances] == [(1, "chair"), (2, "table")]
    assert np.allclose(s.by_id(1).center, [1, 0, 0.5]) and np.allclose(s.by_id(1).size[2], 1.5)


def test_cli_format_choices_are_the_loaders():
    from sim_scenes.cli import FORMAT_CHOICES
    from sim_scenes.scanned import FORMATS

    assert tuple(FORMAT_CHOICES) == FORMATS
