"""baselines/export.py: COLMAP and nerfstudio exports of one agent, read back independently."""

import json
from pathlib import Path

import numpy as np
import pytest

from baselines.export import ExportError, export_colmap, export_nerfstudio, main
from coquad.dataset import Dataset
from coquad.errors import CoquadError
from coquad.io import read_png
from coquad.toyscene import ToyConfig, make_toy_dataset

FRAMES = 5
PPF = 300


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("export_toy") / "data"
    make_toy_dataset(root, ("T0",), seed=5, config=ToyConfig(frames=FRAMES, query_views=2))
    return root


@pytest.fixture(scope="module")
def scene(toy):
    return Dataset(toy).scene("sim/T0")


@pytest.fixture(scope="module")
def colmap_out(scene, tmp_path_factory) -> Path:
    return export_colmap(scene, "B", tmp_path_factory.mktemp("exp") / "colmap_B", points_per_frame=PPF)


@pytest.fixture(scope="module")
def ns_out(scene, tmp_path_factory) -> Path:
    return export_nerfstudio(scene, "A", tmp_path_factory.mktemp("exp") / "ns_A")


# --------------------------------------------------------------------------- an independent reader


def _data_lines(path: Path, keep_blank: bool = False) -> list[str]:
    out = []
    for ln in path.read_text().split("\n"):
        if ln.startswith("#"):
            continue
        if ln.strip() or keep_blank:
            out.append(ln.strip())
    return out


def _quat_wxyz_to_R(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _tum(path: Path) -> np.ndarray:
    """(N, 4, 4) camera-to-frame matrices of a TUM file, parsed here from scratch."""
    rows = np.array([[float(v) for v in ln.split()] for ln in _data_lines(path)])
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    for i, r in enumerate(rows):
        qx, qy, qz, qw = r[4:8]
        T[i, :3, :3] = _quat_wxyz_to_R([qw, qx, qy, qz])
        T[i, :3, 3] = r[1:4]
    return T


def _read_colmap(sp: Path):
    cams = [ln.split() for ln in _data_lines(sp / "cameras.txt")]
    assert len(cams) == 1
    cid, model, w, h, *params = cams[0]
    assert (cid, model) == ("1", "PINHOLE")
    fx, fy, cx, cy = map(float, params)
    # images.txt: two lines per image; the second (POINTS2D) may be empty but must be there
    lines = [ln for ln in sp.joinpath("images.txt").read_text().split("\n") if not ln.startswith("#")]
    images = {}
    i = 0
    while i < len(lines):
        if not lines[i].strip():
            i += 1
            continue
        e = lines[i].split()
        assert len(e) == 10, lines[i]
        assert i + 1 < len(lines) and lines[i + 1].strip() == "", "the POINTS2D line must follow, empty"
        images[int(e[0])] = (np.array(e[1:5], float), np.array(e[5:8], float), int(e[8]), e[9])
        i += 2
    pts = []
    for ln in _data_lines(sp / "points3D.txt"):
        e = ln.split()
        assert len(e) == 8, "no track expected"
        pts.append([float(v) for v in e[1:8]] + [int(e[0])])
    pts = np.array(pts)
    K = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1.0]])  # back to OpenCV
    return (int(w), int(h), K), images, pts


# --------------------------------------------------------------------------- COLMAP


def test_colmap_layout(colmap_out, scene, toy):
    assert colmap_out.is_dir()
    for sub in ("images", "depth", "masks2d"):
        files = sorted(p.name for p in (colmap_out / sub).iterdir())
        assert files == [f"{i:06d}.png" for i in range(FRAMES)], sub
    assert sorted(p.name for p in (colmap_out / "sparse" / "0").iterdir()) == [
        "cameras.txt", "images.txt", "points3D.txt"]
    a = toy / "sim" / "T0" / "agent_B"
    for i in range(FRAMES):  # exact copies of the public files
        n = f"{i:06d}.png"
        assert (colmap_out / "images" / n).read_bytes() == (a / "rgb" / n).read_bytes()
        assert (colmap_out / "depth" / n).read_bytes() == (a / "depth" / n).read_bytes()
        assert (colmap_out / "masks2d" / n).read_bytes() == (a / "masks2d" / n).read_bytes()
    assert read_png(colmap_out / "depth" / "000000.png").dtype == np.uint16
    readme = (colmap_out / "README.txt").read_text()
    assert "LB" in readme and "metres" in readme and "annotations/" in readme and "+ 0.5" in readme
    assert (colmap_out / "poses_T_L_C.txt").read_text() == (a / "poses.txt").read_text()
    # nothing left beside it
    assert [p.name for p in colmap_out.parent.iterdir()] == [colmap_out.name]


def test_colmap_camera_centres_equal_local_poses(colmap_out, scene):
    (w, h, K), images, _ = _read_colmap(colmap_out / "sparse" / "0")
    assert (w, h) == (scene.info.width, scene.info.height)
    assert np.allclose(K, scene.camera("B").K, atol=1e-12)
    T = _tum(scene.agent_dir("B") / "poses.txt")
    assert sorted(images) == list(range(1, FRAMES + 1))
    for iid, (q, t, cid, name) in images.items():
        R = _quat_wxyz_to_R(q)
        assert cid == 1 and name == f"{iid - 1:06d}.png"
        np.testing.assert_allclose(-R.T @ t, T[iid - 1, :3, 3], atol=1e-9, rtol=0)
        np.testing.assert_allclose(R.T, T[iid - 1, :3, :3], atol=1e-9, rtol=0)


def test_colmap_points_project_onto_their_depth(colmap_out, scene):
    (w, h, K), images, pts = _read_colmap(colmap_out / "sparse" / "0")
    assert 0 < len(pts) <= FRAMES * PPF
    assert np.array_equal(pts[:, 7], np.arange(1, len(pts) + 1))
    xyz, rgb = pts[:, :3], pts[:, 3:6]
    found = np.zeros(len(pts), bool)
    for iid, (q, t, _, name) in images.items():
        R = _quat_wxyz_to_R(q)
        p_C = xyz @ R.T + t
        uvw = p_C @ K.T
        uv = uvw[:, :2] / uvw[:, 2:3]
        r = np.round(uv)
        # a point back-projected from this frame lands on a pixel centre, with that pixel's depth
        hit = (p_C[:, 2] > 0) & (np.abs(uv - r).max(1) < 1e-5) & (r[:, 0] >= 0) & (r[:, 0] < w) \
            & (r[:, 1] >= 0) & (r[:, 1] < h)
        depth = scene.depth_m("B", iid - 1)
        colour = scene.rgb("B", iid - 1)
        u, v = r[hit, 0].astype(int), r[hit, 1].astype(int)
        ok = np.abs(depth[v, u] - p_C[hit, 2]) < 0.01
        ok &= np.all(colour[v, u] == rgb[hit], axis=1)
        found[np.nonzero(hit)[0][ok]] = True
    assert found.all(), f"{(~found).sum()} of {len(pts)} points match no frame's depth"


def test_colmap_is_deterministic(scene, colmap_out, tmp_path):
    again = export_colmap(scene, "B", tmp_path / "again", points_per_frame=PPF, rng_seed=0)
    assert (again / "sparse/0/points3D.txt").read_text() == (colmap_out / "sparse/0/points3D.txt").read_text()
    other = export_colmap(scene, "B", tmp_path / "other", points_per_frame=PPF, rng_seed=1)
    assert (other / "sparse/0/points3D.txt").read_text() != (colmap_out / "sparse/0/points3D.txt").read_text()


def test_colmap_pycolmap_reads_it(colmap_out, scene):
    pycolmap = pytest.importorskip("pycolmap")
    rec = pycolmap.Reconstruction(str(colmap_out / "sparse" / "0"))
    assert len(rec.cameras) == 1 and len(rec.images) == FRAMES
    cam = rec.cameras[1]
    K = scene.camera("B").K
    np.testing.assert_allclose(cam.params, [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5], atol=1e-12)
    T = scene.poses("B").matrices()
    for iid, im in rec.images.items():
        np.testing.assert_allclose(im.projection_center(), T[iid - 1, :3, 3], atol=1e-9, rtol=0)
        R_cw = im.cam_from_world().rotation.matrix()
        np.testing.assert_allclose(R_cw.T, T[iid - 1, :3, :3], atol=1e-9, rtol=0)
    _, _, pts = _read_colmap(colmap_out / "sparse" / "0")
    assert len(rec.points3D) == len(pts)
    p = rec.points3D[1]
    np.testing.assert_allclose(p.xyz, pts[0, :3], atol=1e-6)
    assert p.track.length() == 0


# --------------------------------------------------------------------------- nerfstudio


def test_nerfstudio_poses_and_intrinsics(ns_out, scene, toy):
    meta = json.loads((ns_out / "transforms.json").read_text())
    K = scene.camera("A").K
    assert (meta["w"], meta["h"]) == (scene.info.width, scene.info.height)
    assert meta["camera_model"] == "OPENCV"
    K_back = np.array([[meta["fl_x"], 0, meta["cx"] - 0.5], [0, meta["fl_y"], meta["cy"] - 0.5], [0, 0, 1]])
    np.testing.assert_allclose(K_back, K, atol=1e-12)
    assert meta["depth_unit_scale_factor"] == 0.001
    T = _tum(scene.agent_dir("A") / "poses.txt")
    assert len(meta["frames"]) == FRAMES
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    for i, fr in enumerate(meta["frames"]):
        assert fr["file_path"] == f"images/{i:06d}.png"
        assert fr["depth_file_path"] == f"depth/{i:06d}.png"
        assert "mask_path" not in fr  # masks2d are segment ids, not nerfstudio keep-masks
        c2w_gl = np.array(fr["transform_matrix"])
        np.testing.assert_allclose(c2w_gl @ flip, T[i], atol=1e-9, rtol=0)
        # OpenGL camera: looks down -z, y up, i.e. the OpenCV z axis is -z_gl
        np.testing.assert_allclose(-c2w_gl[:3, 2], T[i, :3, 2], atol=1e-9)
        for key in ("file_path", "depth_file_path", "masks2d_path"):
            assert (ns_out / fr[key]).is_file()
    a = toy / "sim" / "T0" / "agent_A"
    assert (ns_out / "depth/000000.png").read_bytes() == (a / "depth/000000.png").read_bytes()
    ply = (ns_out / meta["ply_file_path"]).read_bytes()
    head, _, body = ply.partition(b"end_header\n")
    n = int(next(ln.split()[2] for ln in head.decode().splitlines() if ln.startswith("element vertex")))
    assert b"binary_little_endian" in head and len(body) == n * 15 and n > 0
    assert "LA" in (ns_out / "README.txt").read_text()


# --------------------------------------------------------------------------- bad input, atomicity


def _one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert isinstance(e.value, CoquadError) and msg and "\n" not in msg
    return msg


def test_unknown_agent(scene, tmp_path):
    with pytest.raises(ExportError) as e:
        export_colmap(scene, "Z", tmp_path / "x")
    assert "'Z'" in _one_line(e)
    assert not (tmp_path / "x").exists()
    with pytest.raises(ExportError):
        main(str(scene.root), "sim/T0", "Z", "nerfstudio", str(tmp_path / "y"))


def test_unknown_scene_dataset_and_format(toy, tmp_path):
    with pytest.raises(ExportError) as e:
        main(str(toy), "sim/NOPE", "A", "colmap", str(tmp_path / "x"))
    assert "sim/NOPE" in _one_line(e)
    with pytest.raises(ExportError) as e:
        main(str(tmp_path / "no_dataset"), "sim/T0", "A", "colmap", str(tmp_path / "x"))
    _one_line(e)
    with pytest.raises(ExportError) as e:
        main(str(toy), "sim/T0", "A", "ply", str(tmp_path / "x"))
    assert "colmap" in _one_line(e)
    assert not (tmp_path / "x").exists()


def test_existing_output(scene, tmp_path):
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    with pytest.raises(ExportError) as e:
        export_colmap(scene, "A", full)
    assert "not empty" in _one_line(e)
    assert [p.name for p in full.iterdir()] == ["keep.txt"]
    a_file = tmp_path / "file"
    a_file.write_text("x")
    with pytest.raises(ExportError):
        export_nerfstudio(scene, "A", a_file)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert export_nerfstudio(scene, "A", empty) == empty and (empty / "transforms.json").is_file()


def test_failure_leaves_nothing(scene, tmp_path, monkeypatch):
    import baselines.export as ex

    def boom(*a, **k):
        raise ExportError("simulated failure")

    monkeypatch.setattr(ex, "_backproject", boom)
    with pytest.raises(ExportError):
        export_colmap(scene, "A", tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_bad_points_per_frame(scene, tmp_path):
    with pytest.raises(ExportError) as e:
        export_colmap(scene, "A", tmp_path / "x", points_per_frame=0)
    _one_line(e)


def test_main_prints_one_line(toy, tmp_path, capsys):
    assert main(str(toy), "sim/T0", "A", "colmap", str(tmp_path / "c")) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "colmap" in out[0] and "LA" in out[0]
    readme = (tmp_path / "c" / "README.txt").read_text()
    assert "coquad export" in readme and "--format colmap" in readme
