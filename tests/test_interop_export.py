"""interop/export.py: COLMAP and nerfstudio exports of one agent, read back independently."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from coquad.dataset import Dataset
from coquad.errors import CoquadError
from coquad.io import read_png
from coquad.toyscene import ToyConfig, make_toy_dataset
from interop.export import ExportError, export_colmap, export_nerfstudio, main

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
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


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
        "cameras.txt",
        "images.txt",
        "points3D.txt",
    ]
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
    for iid, (q, t, _, _name) in images.items():
        R = _quat_wxyz_to_R(q)
        p_C = xyz @ R.T + t
        uvw = p_C @ K.T
        uv = uvw[:, :2] / uvw[:, 2:3]
        r = np.round(uv)
        # a point back-projected from this frame lands on a pixel centre, with that pixel's depth
        hit = (
            (p_C[:, 2] > 0)
            & (np.abs(uv - r).max(1) < 1e-5)
            & (r[:, 0] >= 0)
            & (r[:, 0] < w)
            & (r[:, 1] >= 0)
            & (r[:, 1] < h)
        )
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
    import interop.export as ex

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
    from coquad.cli import main as cli_main

    # `--scene` takes the scene's name as well as split/scene
    assert (
        cli_main(
            ["export", str(toy), "--scene", "T0", "--agent", "A", "--format", "colmap", "--out", str(tmp_path / "c")]
        )
        == 0
    )
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "colmap" in out[0] and "LA" in out[0]
    readme = (tmp_path / "c" / "README.txt").read_text()
    assert "coquad export" in readme and "--format colmap" in readme


# --------------------------------------------------------------------------- query views as evaluation cameras


def _sim3(scale: float, seed: int):
    """A known Sim(3), independent of the scene (for the scale ≠ 1 and S⁻¹ checks)."""
    from coquad.geometry import Sim3, random_rotation

    rng = np.random.default_rng(seed)
    return Sim3(scale, random_rotation(rng), rng.normal(size=3) * 3)


def _write_sub(path: Path, scenes: dict, track: str = "rgbd-posed") -> Path:
    from coquad.submission import MethodInfo, write_submission

    return write_submission(path, MethodInfo("test", track=track), scenes)


@pytest.fixture(scope="module")
def truth_sub(toy, tmp_path_factory) -> Path:
    """A submission holding the true T_B_to_A of the toy scene (from the annotations)."""
    S = Dataset(toy).annotations("sim/T0").truth.T_to_A("B")
    return _write_sub(tmp_path_factory.mktemp("sub") / "truth", {"sim/T0": {"registration": {"T_B_to_A": S}}})


def _export_qv_argv(toy, out, truth_sub) -> list[str]:
    """`coquad export` of agent A with its query views, placed by the true transforms."""
    return ["export", str(toy), "--scene", "sim/T0", "--agent", "A", "--format", "colmap", "--out", str(out),
            "--query-views", "--transform", str(truth_sub)]  # fmt: skip


@pytest.fixture(scope="module")
def qv_A(toy, truth_sub, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("qv") / "A"
    from coquad.cli import main as cli_main

    assert cli_main(_export_qv_argv(toy, out, truth_sub)) == 0
    return out


def _c2w(q, t) -> np.ndarray:
    """Camera-to-frame 4×4 from a COLMAP world-to-camera line."""
    R = _quat_wxyz_to_R(q)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R.T, -R.T @ t
    return T


def _views(scene) -> list[tuple[str, str]]:
    """(agent, view) in the documented camera order, computed here: A's v000, v001, …, then B's."""
    return [(a, f"v{v:03d}") for a in sorted(scene.info.agents) for v in range(scene.info.agents[a].num_query_views)]


def _manifest(out: Path) -> dict:
    return json.loads((out / "query_views" / "query_views.json").read_text())


def _order(out: Path) -> list[tuple[str, str]]:
    return [tuple(ln.split()) for ln in _data_lines(out / "query_views" / "view_order.txt")]


def test_query_views_colmap_poses_in_A(qv_A, scene, toy):
    """A's views as in poses.txt; B's = S·T_B_C (S the submission's T_B_to_A) = the truth's S_W_LA⁻¹·T_W_C."""
    (w, h, K), images, _ = _read_colmap(qv_A / "query_views" / "sparse" / "0")
    assert (w, h) == (scene.info.width, scene.info.height)
    assert np.allclose(K, scene.camera("B").K, atol=1e-12)
    views = _views(scene)
    assert sorted(images) == list(range(1, len(views) + 1))
    assert _order(qv_A) == views
    ann = Dataset(toy).annotations("sim/T0")
    S = _T_B_to_A_from_manifest(qv_A)
    S_W_LA = ann.truth.S_W_L["A"].matrix()
    local = {a: _tum(scene.agent_dir(a) / "query_views" / "poses.txt") for a in "AB"}
    world = {a: ann.query_view_world_poses(a).matrices() for a in "AB"}
    for iid, (q, t, cid, name) in images.items():
        a, v = views[iid - 1]
        assert name == f"frame_{iid:05d}.png" and cid == 1
        T = _c2w(q, t)
        T_local = local[a][int(v[1:])]
        expected = T_local if a == "A" else S @ T_local
        np.testing.assert_allclose(T, expected, atol=1e-9, rtol=0)
        # and the truth, independently: the view's world pose brought into L_A
        np.testing.assert_allclose(T, np.linalg.solve(S_W_LA, world[a][int(v[1:])]), atol=1e-9, rtol=0)
    assert (qv_A / "query_views/sparse/0/points3D.txt").read_bytes() == (qv_A / "sparse/0/points3D.txt").read_bytes()


def _T_B_to_A_from_manifest(out: Path) -> np.ndarray:
    """The 4×4 of T_B_to_A as the truth gives it (the fixture's submission holds exactly that)."""
    from coquad.geometry import Sim3

    return Sim3.from_json(_manifest(out)["transform"]["T_B_to_A"]).matrix()


def test_query_views_images_and_manifest(qv_A, scene, toy):
    m = _manifest(qv_A)
    views = _views(scene)
    assert m["scene"] == "sim/T0" and m["map_agent"] == "A" and m["frame"] == "LA"
    assert m["settings"] == ["A", "fused"] and m["complete"] is True and m["queries_without_camera"] == []
    names = sorted(p.name for p in (qv_A / "query_views" / "images").iterdir())
    assert names == [f"frame_{j + 1:05d}.png" for j in range(len(views))]
    for j, (cam, (a, v)) in enumerate(zip(m["cameras"], views)):
        assert (cam["name"], cam["agent"], cam["view"], cam["index"]) == (f"frame_{j + 1:05d}", a, v, j)
        assert cam["moved_by_transform"] == (a == "B")
        src = toy / "sim" / "T0" / f"agent_{a}" / "query_views" / "rgb" / f"{v}.png"
        assert (qv_A / "query_views" / cam["image"]).read_bytes() == src.read_bytes()
    # every query of the scene exactly once, at the camera of its own view, with its text
    listed = [(qq["query_id"], qq["text"], c["agent"], c["view"]) for c in m["cameras"] for qq in c["queries"]]
    truth = [(q.query_id, q.text, q.agent, q.view) for q in scene.queries()]
    assert len(listed) == len(truth) and sorted(listed) == sorted(truth)
    readme = (qv_A / "README.txt").read_text()
    assert "--query-views --transform" in readme and "query_views/view_order.txt" in readme


def test_query_views_pycolmap_reads_it(qv_A, scene):
    pycolmap = pytest.importorskip("pycolmap")
    rec = pycolmap.Reconstruction(str(qv_A / "query_views" / "sparse" / "0"))
    assert len(rec.images) == len(_views(scene))
    m = _manifest(qv_A)
    for iid, im in rec.images.items():
        T = np.array(m["cameras"][iid - 1]["T_L_C"])
        np.testing.assert_allclose(im.projection_center(), T[:3, 3], atol=1e-9, rtol=0)


def test_query_views_scaled_transform_both_directions(toy, scene, tmp_path):
    """A known Sim(3) with scale 2: into A, centre s R c + t and rotation R R_C; into B, S⁻¹."""
    S = _sim3(2.0, seed=11)
    sub = _write_sub(tmp_path / "sub", {"sim/T0": {"registration": {"T_B_to_A": S}}})
    views = _views(scene)
    local = {a: _tum(scene.agent_dir(a) / "query_views" / "poses.txt") for a in "AB"}
    S_inv_R, S_inv_t = S.R.T, -S.R.T @ S.t / S.scale
    for agent in "AB":
        out = tmp_path / agent
        main(str(toy), "sim/T0", agent, "colmap", str(out), query_views=True, transform=str(sub))
        _, images, _ = _read_colmap(out / "query_views" / "sparse" / "0")
        for iid, (q, t, _, _) in images.items():
            a, v = views[iid - 1]
            T, T_Y = _c2w(q, t), local[a][int(v[1:])]
            if a == agent:
                np.testing.assert_allclose(T, T_Y, atol=1e-9, rtol=0)
            elif agent == "A":  # B's view into A
                np.testing.assert_allclose(T[:3, :3], S.R @ T_Y[:3, :3], atol=1e-9, rtol=0)
                np.testing.assert_allclose(T[:3, 3], S.scale * S.R @ T_Y[:3, 3] + S.t, atol=1e-9, rtol=0)
            else:  # A's view into B: the inverse similarity
                np.testing.assert_allclose(T[:3, :3], S_inv_R @ T_Y[:3, :3], atol=1e-9, rtol=0)
                np.testing.assert_allclose(T[:3, 3], S_inv_R @ T_Y[:3, 3] / S.scale + S_inv_t, atol=1e-9, rtol=0)
        m = _manifest(out)
        assert m["settings"] == (["A", "fused"] if agent == "A" else ["B"])
        ids = sorted(qq["query_id"] for c in m["cameras"] for qq in c["queries"])
        assert ids == sorted(q.query_id for q in scene.queries())  # once per map


def test_query_views_without_transform_own_views_only(toy, scene, tmp_path):
    out = tmp_path / "B"
    export_colmap(scene, "B", out, points_per_frame=50, query_views=True)
    m = _manifest(out)
    nB = scene.info.agents["B"].num_query_views
    assert _order(out) == [("B", f"v{v:03d}") for v in range(nB)]
    assert [c["name"] for c in m["cameras"]] == [f"frame_{j + 1:05d}" for j in range(nB)]
    assert m["complete"] is False and m["settings"] == ["B"] and m["transform"] is None
    assert sorted(x["query_id"] for x in m["queries_without_camera"]) == sorted(
        q.query_id for q in scene.queries() if q.agent == "A"
    )
    assert sorted(qq["query_id"] for c in m["cameras"] for qq in c["queries"]) == sorted(
        q.query_id for q in scene.queries() if q.agent == "B"
    )
    _, images, _ = _read_colmap(out / "query_views" / "sparse" / "0")
    T = _tum(scene.agent_dir("B") / "query_views" / "poses.txt")
    for iid, (q, t, _, _) in images.items():
        np.testing.assert_allclose(_c2w(q, t), T[iid - 1], atol=1e-9, rtol=0)


def _fake_masks(out: Path, root: Path, layout: str, scene) -> dict[str, np.ndarray]:
    """Write masks as a method would at the exported cameras (prompt = the query text), one
    distinct mask per query; returns query id → mask."""
    from coquad.io import write_mask_png, write_png

    H, W = scene.info.height, scene.info.width
    truth, k = {}, 0
    for j, cam in enumerate(_manifest(out)["cameras"]):
        for qq in cam["queries"]:
            mask = np.zeros((H, W), bool)
            mask.flat[k * 7 : (k * 7) + 5] = True  # a different mask per query
            k += 1
            truth[qq["query_id"]] = mask
            if layout == "opengaussian":  # <image_name>_<text>.png, image_name = the camera name
                p = root / f"{cam['name']}_{qq['text']}.png"
            elif layout == "langsplat":  # <n:05d>/chosen_<text>.png, n = position + 1 in its frame list
                p = root / f"{j + 1:05d}" / f"chosen_{qq['text']}.png"
            elif layout == "refersplat":  # '{:05d}'.format(first number of the image name) + category
                p = root / f"{int(cam['name'].split('_')[1]):05d}{qq['text']}.npy"
            else:  # reasongrounder: <prompt>/<j:05d>.png, j = position in its frame list, colour-mapped
                p = root / qq["text"] / f"{j:05d}.png"
            p.parent.mkdir(parents=True, exist_ok=True)
            if layout == "refersplat":
                np.save(p, mask[..., None].astype(np.float32))
            elif layout == "reasongrounder":
                rgb = np.empty(mask.shape + (3,), np.uint8)
                rgb[:] = (48, 18, 59)  # the colour of similarity 0
                rgb[mask] = (250, 230, 30)
                write_png(p, rgb)
            else:
                write_mask_png(p, mask)
    return truth


@pytest.mark.parametrize(
    "agent,transform,layout",
    [
        ("A", True, "opengaussian"),
        ("B", False, "langsplat"),
        ("B", True, "opengaussian"),
        ("A", True, "refersplat"),
        ("B", False, "reasongrounder"),
        ("B", True, "langsplat"),
    ],
)
def test_query_views_names_map_back_through_adapters(toy, scene, truth_sub, tmp_path, agent, transform, layout):
    """Masks named after the exported cameras come back to their query ids in `coquad adapt`'s
    matcher (by view number and text), given the export's view_order.txt."""
    from coquad.io import rle_decode
    from interop.adapters.masks import match_masks
    from interop.query_views import read_view_order

    out = tmp_path / "exp"
    main(
        str(toy), "sim/T0", agent, "colmap", str(out), query_views=True, transform=str(truth_sub) if transform else None
    )
    native = tmp_path / "native"
    truth = _fake_masks(out, native, layout, scene)
    vidx = read_view_order(out / "query_views" / "view_order.txt", scene)
    preds, rep = match_masks(layout, native, scene, agent, vidx)
    assert not rep.unmatched and not rep.ambiguous and not rep.duplicates
    assert sorted(preds) == sorted(truth)
    for qid, mask in truth.items():
        assert np.array_equal(rle_decode(preds[qid]), mask), qid
    if transform:  # every view exported, in query_view_index order: the adapters' default order fits
        preds_default, _ = match_masks(layout, native, scene, agent)
        assert preds_default == preds


def test_query_views_nerfstudio_split(toy, scene, truth_sub, tmp_path):
    out = tmp_path / "ns"
    main(str(toy), "sim/T0", "B", "nerfstudio", str(out), query_views=True, transform=str(truth_sub))
    meta = json.loads((out / "transforms.json").read_text())
    views = _views(scene)
    mapping, qframes = meta["frames"][:FRAMES], meta["frames"][FRAMES:]
    assert len(qframes) == len(views)
    assert meta["train_filenames"] == [fr["file_path"] for fr in mapping]
    assert meta["val_filenames"] == meta["test_filenames"] == [fr["file_path"] for fr in qframes]
    # nerfstudio needs depth on every frame or none, and sorts frames by file name
    assert all("depth_file_path" in fr for fr in meta["frames"])
    assert sorted(meta["val_filenames"]) == meta["val_filenames"]
    S_inv = np.linalg.inv(_true_T_B_to_A(toy))
    local = {a: _tum(scene.agent_dir(a) / "query_views" / "poses.txt") for a in "AB"}
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    for j, (fr, (a, v)) in enumerate(zip(qframes, views)):
        assert fr["file_path"] == f"query_views/images/frame_{j + 1:05d}.png"
        assert fr["coquad_query_view"] == {"name": f"frame_{j + 1:05d}", "agent": a, "view": v}
        T_Y = local[a][int(v[1:])]
        expected = T_Y if a == "B" else S_inv @ T_Y
        np.testing.assert_allclose(np.array(fr["transform_matrix"]) @ flip, expected, atol=1e-9, rtol=0)
        src = toy / "sim" / "T0" / f"agent_{a}" / "query_views" / "rgb" / f"{v}.png"
        assert (out / fr["file_path"]).read_bytes() == src.read_bytes()
        d = read_png(out / fr["depth_file_path"])
        assert d.dtype == np.uint16 and d.shape == (scene.info.height, scene.info.width) and not d.any()
    assert "fl_x" in meta and not any("fl_x" in fr for fr in meta["frames"])  # one shared camera
    assert _order(out) == views


def _true_T_B_to_A(toy: Path) -> np.ndarray:
    return Dataset(toy).annotations("sim/T0").truth.T_to_A("B").matrix()


def test_query_views_other_agent_intrinsics(toy, tmp_path):
    """B's views keep B's camera when it differs from A's: a second COLMAP camera, per-frame
    intrinsics in transforms.json."""
    data = tmp_path / "data"
    shutil.copytree(toy, data)
    cj = data / "sim" / "T0" / "agent_B" / "camera.json"
    c = json.loads(cj.read_text())
    c["K"][0][0] *= 1.25
    c["K"][1][2] += 1.0
    cj.write_text(json.dumps(c))
    scene = Dataset(data).scene("sim/T0")
    sub = _write_sub(tmp_path / "sub", {"sim/T0": {"registration": {"T_B_to_A": _sim3(1.0, 3)}}})
    main(str(data), "sim/T0", "A", "colmap", str(tmp_path / "c"), query_views=True, transform=str(sub))
    sp = tmp_path / "c" / "query_views" / "sparse" / "0"
    cams = {int(e[0]): [float(x) for x in e[4:]] for e in (ln.split() for ln in _data_lines(sp / "cameras.txt"))}
    KA, KB = scene.camera("A").K, scene.camera("B").K
    assert cams == {
        1: [KA[0, 0], KA[1, 1], KA[0, 2] + 0.5, KA[1, 2] + 0.5],
        2: [KB[0, 0], KB[1, 1], KB[0, 2] + 0.5, KB[1, 2] + 0.5],
    }
    ids = [int(ln.split()[8]) for ln in _data_lines(sp / "images.txt")]
    assert ids == [1 if a == "A" else 2 for a, _ in _views(scene)]
    main(str(data), "sim/T0", "A", "nerfstudio", str(tmp_path / "n"), query_views=True, transform=str(sub))
    meta = json.loads((tmp_path / "n" / "transforms.json").read_text())
    assert "fl_x" not in meta
    for fr in meta["frames"]:
        K = KB if fr.get("coquad_query_view", {}).get("agent") == "B" else KA
        assert [fr["fl_x"], fr["fl_y"], fr["cx"] - 0.5, fr["cy"] - 0.5] == [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]


def test_query_views_bad_input(toy, scene, truth_sub, tmp_path):
    """Each: one line, nothing written."""
    out = tmp_path / "x"
    S = {"T_B_to_A": _sim3(1.0, 1)}
    other_scene = _write_sub(tmp_path / "s1", {"sim/T9": {"registration": S}})
    no_T = _write_sub(tmp_path / "s2", {"sim/T0": {"registration": {}}})
    rgb_track = _write_sub(tmp_path / "s3", {"sim/T0": {"registration": S}}, track="rgb")
    cases = [
        (("sim/NOPE", "A", str(truth_sub), True), "sim/NOPE"),
        (("sim/T0", "A", str(other_scene), True), "sim/T0"),
        (("sim/T0", "B", str(no_T), True), "T_B_to_A"),
        (("sim/T0", "A", str(rgb_track), True), "rgbd-posed"),
        (("sim/T0", "A", str(tmp_path / "missing_sub"), True), "missing_sub"),
        (("sim/T0", "A", str(truth_sub), False), "--query-views"),
        (("sim/T0", "Z", None, True), "'Z'"),
    ]
    for (key, agent, sub, qv), needle in cases:
        with pytest.raises(ExportError) as e:
            main(str(toy), key, agent, "colmap", str(out), query_views=qv, transform=sub)
        assert needle in _one_line(e), (key, agent, sub)
        assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s1", "s2", "s3"]


def test_query_views_cli(toy, truth_sub, tmp_path, capsys):
    from coquad.cli import main as cli_main

    out = tmp_path / "e"
    assert cli_main(_export_qv_argv(toy, out, truth_sub)) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 1 and "query-view camera(s)" in printed[0]
    assert (out / "query_views" / "query_views.json").is_file()
    rc = cli_main(
        [
            "export",
            str(toy),
            "--scene",
            "sim/T0",
            "--agent",
            "A",
            "--format",
            "colmap",
            "--out",
            str(tmp_path / "f"),
            "--transform",
            str(truth_sub),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and not (tmp_path / "f").exists()


def test_query_views_failure_leaves_nothing(scene, tmp_path, monkeypatch):
    import interop.export as ex

    def boom(*a, **k):
        raise ExportError("simulated failure")

    monkeypatch.setattr(ex, "_write_query_views_colmap", boom)
    with pytest.raises(ExportError):
        export_colmap(scene, "A", tmp_path / "out", points_per_frame=50, query_views=True)
    assert list(tmp_path.iterdir()) == []
