"""Scanned scenes through the generator: pyrender's truth checked like MuJoCo's, Replica- and
HM3D-layout scenes (written by the tests) and habitat-sim's simple_room.glb generated, checked and
scored, the free floor, the CLI's refusals, and the methods run unchanged on a scanned dataset."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import amodal_covers_visible, assert_refused, run_cli
from conftest import look_at as _look_at

from coquad.clikit import is_available
from coquad.dataset import Dataset, check_dataset
from sim_scenes.generate import GenerateConfig, generate_scene
from sim_scenes.splits import scanned_scene

# find_spec, not importorskip: importing pyrender imports PyOpenGL, which would bind it to no GL
# platform before sim_scenes.render chooses one (it must come first)
if not all(is_available(m) for m in ("mujoco", "pyrender", "trimesh")):
    pytest.skip("needs mujoco, pyrender and trimesh (the sim extra)", allow_module_level=True)

DATA = Path(__file__).parent / "data" / "habitat_test_scenes"
SMALL = GenerateConfig(frames=12, query_views=4, width=200, height=150, motion="kinematic", shadows=False)


@pytest.fixture(scope="module")
def replica_dir(tmp_path_factory) -> Path:
    from sim_scenes.scanned.export import export_procedural

    return export_procedural(tmp_path_factory.mktemp("replica") / "room_0", "replica", room_type="office", seed=3)


@pytest.fixture(scope="module")
def hm3d_dir(tmp_path_factory) -> Path:
    from sim_scenes.scanned.export import export_procedural

    return export_procedural(
        tmp_path_factory.mktemp("hm3d") / "00800-TEEsavR23oF",
        "hm3d",
        room_type="living",
        seed=5,
        scene_id="TEEsavR23oF",
    )


@pytest.fixture(scope="module")
def scanned_root(tmp_path_factory, replica_dir, hm3d_dir) -> Path:
    """scanned/R01 (Replica layout) and scanned/H01 (HM3D layout), small, through `coquad generate
    --split scanned --scene-list`."""
    tmp = tmp_path_factory.mktemp("scanned")
    lst = tmp / "scenes.json"
    scenes = [{"name": "R01", "format": "replica", "path": str(replica_dir)}]
    scenes.append({"name": "H01", "format": "hm3d", "path": str(hm3d_dir)})
    lst.write_text(json.dumps({"scenes": scenes}))
    c = SMALL
    p = run_cli(
        "generate", "--split", "scanned", "--scene-list", lst, "--out", tmp / "data", "--frames", c.frames,
        "--query-views", c.query_views, "--resolution", f"{c.width}x{c.height}", "--motion", c.motion, "--quiet",
        timeout=900,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    return tmp / "data"


def _renderer(path, fmt, W=160, H=120):
    from sim_scenes.render_pyrender import MeshRenderer
    from sim_scenes.scanned import load_scanned
    from sim_scenes.scanned.floor import ScannedLayout

    lay = ScannedLayout.from_scene(load_scanned(path, fmt))
    return lay, MeshRenderer(lay.scene, W, H, 58.0, lay.instance_of_face(), shadows=False)


@pytest.mark.parametrize("fmt", ["replica", "hm3d"])
def test_pyrender_depth_and_ids_agree_with_trimesh_ray_casts(fmt, replica_dir, hm3d_dir):
    lay, rend = _renderer(replica_dir if fmt == "replica" else hm3d_dir, fmt)
    rng = np.random.default_rng(0)
    free, origin, res = lay.occupancy()
    cells = np.argwhere(free)
    checked = hits = 0
    with rend:
        for k in range(3):
            c = cells[rng.integers(len(cells))]
            eye = np.r_[origin + (c[::-1] + 0.5) * res, lay.room.floor_z + 0.3]
            T = _look_at(eye, eye + [math.cos(2.1 * k), math.sin(2.1 * k), -0.05])
            rend.set_pose(T)
            depth, ids = rend.depth_m(), rend.instances()
            uv = np.c_[rng.integers(1, rend.width - 1, 300), rng.integers(1, rend.height - 1, 300)]
            d_ray, id_ray = rend.ray_cast(T, uv)
            d_img = depth[uv[:, 1], uv[:, 0]]
            ok = np.isfinite(d_ray) & np.isfinite(d_img)
            assert np.median(np.abs(d_img[ok] - d_ray[ok]) / d_ray[ok]) < 1e-4
            # off edges: the rendered id is the same over the pixel's 3×3 neighbourhood
            win = np.stack([ids[uv[:, 1] + dv, uv[:, 0] + du] for dv in (-1, 0, 1) for du in (-1, 0, 1)])
            interior = (win == win[4]).all(0)
            same = id_ray[interior] == ids[uv[interior, 1], uv[interior, 0]]
            assert same.mean() >= 0.97, same.mean()
            checked += ok.sum()
            hits += (id_ray > 0).sum()
    assert checked > 500 and hits > 20  # objects were hit, not only the room


def test_a_known_point_projects_within_a_third_of_a_pixel():
    import trimesh

    from sim_scenes.render_pyrender import MeshRenderer
    from sim_scenes.scanned import ScannedScene

    floor = trimesh.creation.box(extents=[8, 8, 0.1])
    floor.apply_translation([0, 0, -0.05])
    p = np.array([1.3, -0.4, 0.55])
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    ball.apply_translation(p)
    mesh = trimesh.util.concatenate([floor, ball])
    fi = np.r_[np.zeros(len(floor.faces), int), np.ones(len(ball.faces), int)]
    scene = ScannedScene("t", "gltf", "-", trimesh.Scene([floor, ball]), mesh, fi, [])
    T = _look_at(np.array([-0.5, 0.3, 0.4]), [1.0, 0.5, 0.3])
    with MeshRenderer(scene, 320, 240, 50.0) as r:
        r.set_pose(T)
        ids, d = r.instances(), r.depth_m()
    vs, us = np.nonzero(ids == 1)
    p_C = np.linalg.inv(T) @ np.r_[p, 1.0]
    u, v = (r.K @ p_C[:3])[:2] / p_C[2]
    assert abs(us.mean() - u) < 0.3 and abs(vs.mean() - v) < 0.3
    assert abs(u - 159.5) > 20 or abs(v - 119.5) > 20
    assert np.nanmin(d[ids == 1]) == pytest.approx(p_C[2] - 0.02, abs=0.005)


def test_amodal_mask_contains_the_visible_one(replica_dir):
    lay, rend = _renderer(replica_dir, "replica")
    xmin, xmax, ymin, ymax = lay.room.bounds
    views = (((xmin + 0.8, ymin + 0.8), (xmax, ymax)), ((xmax - 0.8, ymax - 0.8), (xmin, ymin)))
    with rend:
        assert amodal_covers_visible(rend, [_look_at(np.array([*eye, 0.35]), [*tgt, 0.3]) for eye, tgt in views]) >= 3


def test_free_floor_avoids_furniture_and_walls(replica_dir):
    """The mesh-derived free floor against the procedural room it was exported from: no free cell
    within the robot radius of a floor object's footprint, and most of the room's own free floor
    found again."""
    from sim_scenes.layout import make_layout

    lay, rend = _renderer(replica_dir, "replica")
    rend.close()
    free, origin, res = lay.occupancy()
    assert abs(lay.room.floor_z) < 0.01
    proc = make_layout(np.random.default_rng(3), "office")
    free_p, origin_p, res_p = proc.occupancy()
    rc = np.argwhere(free)
    xy = origin + (rc[:, ::-1] + 0.5) * res
    for o in proc.floor_objects():
        x0, x1, y0, y1 = o.footprint()
        inside = (xy[:, 0] > x0 + 0.05) & (xy[:, 0] < x1 - 0.05) & (xy[:, 1] > y0 + 0.05) & (xy[:, 1] < y1 - 0.05)
        low = o.obb()[0][2] - o.obb()[1][2] / 2 < 0.6  # something of it is in the obstacle slice
        assert not (inside.any() and low), (o.category, o.id)
    # cells free in the procedural room: most are free in the mesh-derived grid too
    rc_p = np.argwhere(free_p)
    xy_p = origin_p + (rc_p[:, ::-1] + 0.5) * res_p
    c = np.floor((xy_p - origin) / res).astype(int)
    ok = (c[:, 0] >= 0) & (c[:, 0] < free.shape[1]) & (c[:, 1] >= 0) & (c[:, 1] < free.shape[0])
    assert free[c[ok, 1], c[ok, 0]].mean() > 0.8


def _depth_consistency(sc, agent: str) -> float:
    """Median relative disagreement of frame k's depth, lifted with K and the poses, with frame
    k + 1's depth where it lands (the local poses: a rigid change of frame leaves it unchanged)."""
    from coquad.geometry import project_points

    K = np.asarray(sc.camera(agent).K)
    T = sc.poses(agent).matrices()
    errs = []
    for k in range(len(T) - 1):
        d0, d1 = sc.depth_m(agent, k), sc.depth_m(agent, k + 1)
        v, u = np.nonzero(np.isfinite(d0) & (d0 > 0))
        z = d0[v, u]
        p_C0 = np.c_[(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z]
        T_10 = np.linalg.inv(T[k + 1]) @ T[k]
        p_C1 = p_C0 @ T_10[:3, :3].T + T_10[:3, 3]
        front = p_C1[:, 2] > 0.1
        uv = np.round(project_points(K, p_C1[front])).astype(int)
        H, W = d1.shape
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        got = d1[uv[ok, 1], uv[ok, 0]]
        want = p_C1[front][ok, 2]
        m = np.isfinite(got) & (got > 0)
        errs.append(np.abs(got[m] - want[m]) / want[m])
    return float(np.median(np.concatenate(errs)))


def test_replica_and_hm3d_scenes_generate_check_and_score_100_percent(scanned_root, tmp_path):
    from coquad.evaluate import evaluate
    from coquad.io import rle_decode
    from coquad.sanity import reference_submission
    from sim_scenes.assets.registry import CATEGORIES

    rep = check_dataset(scanned_root)
    assert rep.ok, rep.problems[:5]
    ds = Dataset(scanned_root)
    assert set(ds.scene_keys) == {"scanned/R01", "scanned/H01"}
    for key in ds.scene_keys:
        sc, ann = ds.scene(key), ds.annotations(key)
        assert sc.info.extra["summary"]["world"] == "scanned"
        for a in ("A", "B"):
            # nearest-pixel rounding on slanted surfaces: a few mm at most
            assert _depth_consistency(sc, a) < 0.01
        instances = {i.id: i for i in ann.truth.instances}
        assert all(i.category != "wall" and i.category != "floor" for i in instances.values())
        assert all(i.category in CATEGORIES for i in instances.values())  # a procedural room: all mapped
        queries = sc.queries()
        assert queries, key
        for q in queries:
            qt = ann.truth.queries[q.query_id]
            ids = ann.query_view_instance_map(q.agent, q.view)
            masks = ann.query_masks_rle(q.query_id)
            vis, am = rle_decode(masks["visible"]), rle_decode(masks["amodal"])
            assert np.array_equal(vis, ids == qt.target_id)
            assert not (vis & ~am).any()
            assert qt.target_id in instances and (qt.landmark_id is None or qt.landmark_id in instances)
    res = evaluate(scanned_root, reference_submission(scanned_root, tmp_path / "o", "oracle"), tmp_path / "res")
    for key in ("scanned/R01", "scanned/H01"):
        reg = res["scenes"][key]["registration"]
        assert reg["rot_deg"] < 1e-5 and reg["tdir_deg"] < 1e-5 and reg["ate_rmse"] < 1e-6
        for setting in ("A", "B", "fused"):
            assert res["scenes"][key]["referring"][setting]["amodal"]["mIoU"] == 1.0


def test_simple_room_glb_through_the_cli(tmp_path):
    """habitat-sim's own MIT test scene: loaded with its stage config (z up) and our sidecar,
    generated by `coquad generate --split scanned`, checked, scored by an oracle."""
    out = tmp_path / "data"
    glb = DATA / "simple_room.glb"
    p = run_cli(
        "generate", "--split", "scanned", "--scene-dir", glb, "--format", "gltf", "--scene-name", "HS1",
        "--out", out, "--frames", "10", "--query-views", "3", "--resolution", "160x120", "--motion", "kinematic",
        "--quiet", timeout=600,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    assert check_dataset(out).ok
    info = json.loads((out / "scanned" / "HS1" / "scene.json").read_text())
    summary = info["extra"]["summary"]
    assert summary["floor_z_m"] == pytest.approx(0.15, abs=0.01)  # the slab's top, in the file's z-up frame
    assert summary["num_objects"] == 2 and sorted(summary["category_counts"]) == ["box", "table"]
    from coquad.evaluate import evaluate
    from coquad.sanity import reference_submission

    res = evaluate(out, reference_submission(out, tmp_path / "o", "oracle"), tmp_path / "res")
    reg = res["scenes"]["scanned/HS1"]["registration"]
    assert reg["rot_deg"] < 1e-5 and reg["ate_rmse"] < 1e-6


def test_scanned_cli_refusals_are_one_line(tmp_path, replica_dir):
    out = tmp_path / "out"
    gen = ["generate", "--out", out]
    assert_refused([*gen, "--split", "scanned"], tmp_path, names=["--scene-dir"])
    assert_refused([*gen, "--split", "sim", "--scene-dir", replica_dir], tmp_path, names=["--split scanned"])
    missing = tmp_path / "nope"
    assert_refused(
        [*gen, "--split", "scanned", "--scene-dir", missing, "--format", "replica"], tmp_path, names=[missing]
    )
    basis = tmp_path / "x" / "ABC.basis.glb"
    basis.parent.mkdir()
    shutil.copy(DATA / "simple_room.glb", basis)
    assert_refused(
        [*gen, "--split", "scanned", "--scene-dir", basis.parent, "--format", "hm3d"], tmp_path, names=["basis"]
    )
    lst = tmp_path / "list.json"
    lst.write_text('{"scenes": [{"name": "R01", "format": "replica"}]}')
    assert_refused([*gen, "--split", "scanned", "--scene-list", lst], tmp_path, names=["path"])
    assert_refused(
        [*gen, "--split", "scanned", "--scene-dir", replica_dir, "--format", "replica", "--up", "y"], tmp_path
    )


@pytest.mark.skipif(not is_available("torch"), reason="needs torch (the method extra)")
def test_corefgs_and_baselines_run_unchanged_on_a_scanned_scene(tmp_path_factory, replica_dir):
    """A Replica-layout scene (320×240, 40 frames, as the MuJoCo pipeline test's): CoRef-GS, ICP
    from its estimate and a referring baseline run, are scored, and CoRef-GS recovers the
    transform and beats a random in-view candidate on the fused map."""
    from coquad.dataset import write_manifest
    from coquad.geometry import Sim3, rotation_angle_deg

    root = tmp_path_factory.mktemp("scanned_tiny") / "data"
    cfg = GenerateConfig(frames=40, query_views=2, width=320, height=240, motion="kinematic", shadows=False)
    generate_scene(root, scanned_scene("R01", str(replica_dir), "replica"), cfg, progress=False)
    write_manifest(root)
    tmp = tmp_path_factory.mktemp("scanned_methods")
    out = tmp / "corefgs"
    p = run_cli("run", "corefgs", root, "--stage", "coarse", "--fast", "--quiet", "--out", out, timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    stats = json.loads((out / "corefgs_stats.json").read_text())["scanned/R01"]
    gt = Dataset(root).annotations("scanned/R01").truth.T_to_A("B")
    assert rotation_angle_deg(Sim3.from_json(stats["S_B_to_A"]).R, gt.R) < 3.0
    subs = {"corefgs": out}
    for name, extra in (("icp", ["--init", out]), ("random-candidate", ["--init", out, "--conf", "fast"])):
        subs[name] = tmp / name
        p = run_cli("run", "baseline", name, root, *extra, "--quiet", "--out", subs[name], timeout=900)
        assert p.returncode == 0, p.stderr[-2000:]
    res = {}
    for name, sub in subs.items():
        ev = run_cli("evaluate", "--data", root, "--submission", sub, "--out", tmp / f"res_{name}", "--quiet")
        assert ev.returncode == 0, ev.stderr
        res[name] = json.loads((tmp / f"res_{name}" / "results.json").read_text())["scenes"]["scanned/R01"]
    assert res["icp"]["registration"]["rot_deg"] < 3.0
    fused = res["corefgs"]["referring"]["fused"]["amodal"]["mIoU"]
    rand = res["random-candidate"]["referring"]["fused"]["amodal"]["mIoU"]
    print(
        f"scanned R01: CoRef-GS rotation {res['corefgs']['registration']['rot_deg']:.3f}°, fused mIoU {fused:.3f}, "
        f"random candidate {rand:.3f}; ICP rotation {res['icp']['registration']['rot_deg']:.3f}°"
    )
    assert fused > rand


def test_depth_of_another_camera_and_the_colour_camera_after_it(replica_dir):
    """The IR imager's depth (`--sensor d435i`: another size and field of view) is right, and the
    colour camera renders as before it."""
    from sim_scenes.render import intrinsics

    lay, rend = _renderer(replica_dir, "replica")
    free, origin, res = lay.occupancy()
    c = np.argwhere(free)[len(np.argwhere(free)) // 2]
    eye = np.r_[origin + (c[::-1] + 0.5) * res, 0.3]
    T = _look_at(eye, eye + [1.0, 0.3, -0.05])
    with rend:
        rend.set_pose(T)
        d0, ids0 = rend.depth_m(), rend.instances()
        T_ir = T.copy()
        T_ir[:3, 3] += T[:3, 0] * 0.05  # 5 cm to the right
        d_ir = rend.depth_m_of_camera(T_ir, 96, 72, 45.0)
        assert d_ir.shape == (72, 96)
        K_ir = intrinsics(96, 72, 45.0)
        rng = np.random.default_rng(1)
        uv = np.c_[rng.integers(0, 96, 200), rng.integers(0, 72, 200)]
        K_main, rend.K = rend.K, K_ir  # ray_cast unprojects with the renderer's K
        d_ray, _ = rend.ray_cast(T_ir, uv)
        rend.K = K_main
        got = d_ir[uv[:, 1], uv[:, 0]]
        ok = np.isfinite(d_ray) & np.isfinite(got)
        assert ok.sum() > 100 and np.median(np.abs(got[ok] - d_ray[ok]) / d_ray[ok]) < 1e-4
        rend.set_pose(T)
        assert np.array_equal(rend.instances(), ids0)
        np.testing.assert_array_equal(rend.depth_m(), d0)


def test_a_mujoco_renderer_still_works_after_a_pyrender_one_is_closed():
    """One process, both renderers, in both orders (a scanned and a procedural scene generated by
    one process): closing pyrender's renderer must not terminate the EGL display MuJoCo shares."""
    import trimesh

    from sim_scenes.render import SceneRenderer, mujoco_module
    from sim_scenes.render_pyrender import MeshRenderer
    from sim_scenes.scanned import ScannedScene

    mujoco = mujoco_module()
    floor = trimesh.creation.box(extents=[4, 4, 0.1])
    scene = ScannedScene("t", "gltf", "-", trimesh.Scene(floor), floor, np.zeros(len(floor.faces), int), [])
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="room/floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    spec.worldbody.add_camera(name="render_cam", fovy=50.0)
    model = spec.compile()
    T = _look_at(np.array([0.0, 0.0, 0.5]), [1.0, 0.0, 0.0])
    for _ in range(2):
        with MeshRenderer(scene, 64, 48, 50.0) as r:
            r.set_pose(T)
            d_pr = r.depth_m()
        with SceneRenderer(model, 64, 48, 50.0, np.array([0]), shadows=False) as r:
            r.set_pose(T)
            d_mj = r.depth_m()
        assert np.isfinite(d_pr).any() and np.isfinite(d_mj).any()
