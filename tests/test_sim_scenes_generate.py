"""The simulated split: rendering truth, frames, layouts, paths, determinism (small and fast)."""

import json
import math

import numpy as np
import pytest
from conftest import SMALL_SIM, amodal_covers_visible
from conftest import look_at as _look_at

from coquad.dataset import Dataset, check_dataset
from sim_scenes.generate import GenerateConfig, generate_scene, stage_rngs
from sim_scenes.layout import CORRIDOR_M, MAX_INSTANCES, MIN_INSTANCES, ROOM_TYPES, WALL_NEIGHBOUR_GAP_M, make_layout
from sim_scenes.splits import SPLITS, SceneDef


def _renderer_for(room_type="office", seed=3, W=160, H=120):
    from sim_scenes.build import build_scene
    from sim_scenes.render import SceneRenderer

    rng = np.random.default_rng(seed)
    lay = make_layout(rng, room_type)
    built = build_scene(lay, rng, W, H)
    return lay, built, SceneRenderer(built.model, W, H, 58.0, built.instance_of_geom, shadows=False)


def test_depth_and_instances_agree_with_an_independent_ray_cast():
    lay, built, rend = _renderer_for()
    rng = np.random.default_rng(0)
    with rend:
        xmin, xmax, ymin, ymax = lay.room.bounds
        checked = hits = 0
        for k in range(3):
            eye = np.array([xmin + 0.8 + k * 0.5, ymin + 0.8, 0.3])
            T = _look_at(eye, [xmax - 1, ymax - 1, 0.5])
            rend.set_pose(T)
            depth, ids = rend.depth_m(), rend.instances()
            uv = np.c_[rng.integers(0, rend.width, 300), rng.integers(0, rend.height, 300)]
            d_ray, id_ray = rend.ray_cast(T, uv)
            d_img = depth[uv[:, 1], uv[:, 0]]
            ok = np.isfinite(d_ray) & np.isfinite(d_img)
            assert np.median(np.abs(d_img[ok] - d_ray[ok]) / d_ray[ok]) < 1e-4
            assert np.mean(np.abs(d_img[ok] - d_ray[ok]) < 0.005) > 0.97  # edges may differ by a pixel
            same = id_ray == ids[uv[:, 1], uv[:, 0]]
            assert same.mean() > 0.97
            checked += ok.sum()
            hits += (id_ray > 0).sum()
        assert checked > 500 and hits > 20  # real objects were hit, not only walls


def test_a_known_point_projects_where_K_and_the_pose_say():
    """A small sphere at a known world point: its segmented pixels centre on K · T_C_W · p."""
    from sim_scenes.render import SceneRenderer, mujoco_module

    mujoco = mujoco_module()
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="room/floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    p = np.array([1.3, -0.4, 0.55])
    spec.worldbody.add_geom(name="obj1/0", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], pos=p.tolist())
    spec.worldbody.add_camera(name="render_cam", fovy=50.0)
    model = spec.compile()
    inst = np.array([0, 1])
    T = _look_at(np.array([-0.5, 0.3, 0.4]), [1.0, 0.5, 0.3])  # p is off-centre in the view
    with SceneRenderer(model, 320, 240, 50.0, inst, shadows=False) as r:
        r.set_pose(T)
        ids = r.instances()
        d = r.depth_m()
    vs, us = np.nonzero(ids == 1)
    p_C = np.linalg.inv(T) @ np.r_[p, 1.0]
    uvw = r.K @ p_C[:3]
    u, v = uvw[:2] / uvw[2]
    assert abs(us.mean() - u) < 0.3 and abs(vs.mean() - v) < 0.3
    assert abs(u - 160) > 20 or abs(v - 120) > 20
    # the sphere's nearest point is at z-depth ≈ its centre's minus the radius
    assert np.nanmin(d[ids == 1]) == pytest.approx(p_C[2] - 0.02, abs=0.01)


def test_amodal_mask_contains_the_visible_one():
    lay, built, rend = _renderer_for("living", 5)
    with rend:
        xmin, xmax, ymin, ymax = lay.room.bounds
        views = (
            ((xmin + 0.7, ymin + 0.7), (xmax, ymax)),
            ((xmax - 0.7, ymax - 0.7), (xmin, ymin)),
            ((xmin + 0.7, ymax - 0.7), (xmax, ymin)),
            ((xmax - 0.7, ymin + 0.7), (xmin, ymax)),
        )
        poses = [_look_at(np.array([*eye, 0.3]), [*tgt, 0.3]) for eye, tgt in views]
        rend.set_pose(poses[-1])
        ids = rend.instances()
        assert amodal_covers_visible(rend, poses) >= 3
        # the renderer restores the groups: after the amodal passes the instance map is as before
        assert np.array_equal(rend.instances(), ids)


def test_generated_scene_is_valid_and_frames_are_consistent(sim_root):
    rep = check_dataset(sim_root)
    assert rep.ok, rep.problems
    ds = Dataset(sim_root)
    sc = ds.scene("sim/S1")
    ann = ds.annotations("sim/S1")
    info = json.loads((sim_root / "sim/S1/scene.json").read_text())
    summ = info["extra"]["summary"]
    for a in sc.agents:
        S = ann.truth.S_W_L[a]
        loc, wor = sc.poses(a), ann.world_poses(a)
        for i in range(len(loc)):
            assert np.allclose(S.apply_to_pose(loc.pose(i)).matrix(), wor.pose(i).matrix(), atol=1e-9)
        # the local frame is far from the world frame
        assert np.linalg.norm(S.t) > 1.0
        # camera ~0.3 m above the floor, as on a Go2
        assert 0.22 < np.mean(wor.positions[:, 2]) < 0.4
        # query views are not mapping frames
        qv = sc.query_view_poses(a)
        assert not np.isin(qv.stamps, loc.stamps).any()
        # masks2d: the instance regions with ids shuffled
        m2, inst = sc.masks2d(a, 2), ann.instance_map(a, 2)
        assert np.array_equal(m2 > 0, inst > 0)
        for s in np.unique(m2[m2 > 0]):
            assert len(np.unique(inst[m2 == s])) == 1
    # back-projected depth lands inside the instance's oriented box (frames, K and depth agree)
    cam = sc.camera("A")
    boxes = {i.id: i for i in ann.truth.instances}
    T_W_C = ann.world_poses("A").pose(3)
    d, ids = sc.depth_m("A", 3), ann.instance_map("A", 3)
    vs, us = np.nonzero((ids > 0) & np.isfinite(d))
    inside = []
    for v, u in list(zip(vs, us))[::7]:
        z = float(d[v, u])
        pw = T_W_C.apply(z * (np.linalg.inv(cam.K) @ np.array([u, v, 1.0])))
        b = boxes[int(ids[v, u])]
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        pl = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ (pw - np.asarray(b.center))
        inside.append(np.all(np.abs(pl) <= np.asarray(b.size) / 2 + 0.01))
    assert len(inside) > 20 and np.mean(inside) > 0.98
    # paired paths: overlap band and view directions
    assert 0.2 <= summ["overlap_fraction"] <= 0.4


def test_view_angle_rule_recomputed_from_the_files(sim_root):
    """Shared objects (in both robots' maps) and their widest A/B view angle, re-derived from the
    written instance maps, world poses and instance boxes; the rule's count must hold."""
    from sim_scenes.generate import MIN_WIDE_SHARED, SEEN_MIN_FRAME_FRACTION, SEEN_MIN_PX

    ds = Dataset(sim_root)
    sc, ann = ds.scene("sim/S1"), ds.annotations("sim/S1")
    summ = json.loads((sim_root / "sim/S1/scene.json").read_text())["extra"]["summary"]
    W, H = sc.info.width, sc.info.height
    n = sc.info.agents["A"].num_frames
    min_px, min_frames = SEEN_MIN_PX * W * H / (640 * 480), math.ceil(SEEN_MIN_FRAME_FRACTION * n)
    frames_with, seen = {}, {}
    for a in ("A", "B"):
        counts = [dict(zip(*np.unique(ann.instance_map(a, k), return_counts=True))) for k in range(n)]
        ids = {int(i) for c in counts for i in c if i > 0}
        frames_with[a] = {i: [k for k in range(n) if counts[k].get(i, 0) > 0] for i in ids}
        seen[a] = {i for i in ids if sum(counts[k].get(i, 0) >= min_px for k in range(n)) >= min_frames}
    shared = sorted(seen["A"] & seen["B"])
    stored = {int(k): v for k, v in summ["shared_view_angle_deg"]["widest_pair_by_instance"].items()}
    assert sorted(stored) == shared
    centres = {i.id: np.asarray(i.center) for i in ann.truth.instances}
    wide = 0
    for i in shared:
        best = 0.0
        for ka in frames_with["A"][i]:
            for kb in frames_with["B"][i]:
                va = centres[i][:2] - ann.world_poses("A").pose(ka).t[:2]
                vb = centres[i][:2] - ann.world_poses("B").pose(kb).t[:2]
                best = max(best, math.degrees(math.atan2(abs(va[0] * vb[1] - va[1] * vb[0]), float(va @ vb))))
        assert abs(best - stored[i]) < 1e-6, (i, best, stored[i])
        wide += best >= 90
    assert wide == summ["shared_view_angle_deg"]["count_widest_pair_ge_90"]
    assert wide >= MIN_WIDE_SHARED
    assert 1 <= summ["path_attempts"] <= 4


def test_a_scene_missing_the_view_angle_rule_is_replanned_then_refused(tmp_path, monkeypatch):
    import sim_scenes.generate as gen

    monkeypatch.setattr(gen, "MIN_WIDE_SHARED", 10_000)
    monkeypatch.setattr(gen, "MAX_PATH_ATTEMPTS", 2)
    cfg = GenerateConfig(frames=4, query_views=2, width=64, height=48, motion="kinematic", shadows=False)
    with pytest.raises(gen.GenerateError, match="view-angle rule failed on every path plan.*attempt 1"):
        gen.generate_scene(tmp_path, SceneDef("sim", "S1", "living", 1000), cfg, progress=False)
    assert not any(tmp_path.rglob("scene.json"))
    # a re-planning attempt keeps the layout stream and redraws the paths
    r0, r1 = (
        stage_rngs(SceneDef("sim", "S1", "living", 1000), 0),
        stage_rngs(SceneDef("sim", "S1", "living", 1000), 0, 1),
    )
    assert r0["layout"].random() == r1["layout"].random() and r0["paths"].random() != r1["paths"].random()


@pytest.mark.parametrize("room_type", sorted(ROOM_TYPES))
def test_layout_rules(room_type):
    for seed in range(2):
        lay = make_layout(np.random.default_rng(seed), room_type)
        assert 20 <= len(lay.objects) <= 40
        counts = lay.category_counts()
        for c in ROOM_TYPES[room_type].queryable:
            assert MIN_INSTANCES <= counts[c] <= MAX_INSTANCES, (c, counts)
        floor = lay.floor_objects()
        for i, a in enumerate(floor):
            fa = a.footprint()
            assert lay.room.contains(np.array([[(fa[0] + fa[1]) / 2, (fa[2] + fa[3]) / 2]]))[0]
            for b in floor[i + 1 :]:
                fb = b.footprint()
                overlap = fa[0] < fb[1] and fb[0] < fa[1] and fa[2] < fb[3] and fb[2] < fa[3]
                assert not overlap, (a.category, b.category)
                gap = math.hypot(max(fa[0] - fb[1], fb[0] - fa[1], 0), max(fa[2] - fb[3], fb[2] - fa[3], 0))
                same_group = a.group is not None and a.group == b.group
                same_wall = a.wall is not None and a.wall == b.wall
                assert gap >= CORRIDOR_M - 1e-9 or same_group or (same_wall and gap >= WALL_NEIGHBOUR_GAP_M - 1e-9)
        for o in lay.objects:
            if o.anchor == "support":
                p = lay.by_id(o.parent)
                tops = [p.pos[2] + s.z for s in p.asset.support_surfaces]
                assert min(abs(o.pos[2] - t) for t in tops) < 1e-9  # rests exactly on a surface
                fo, fp = o.footprint(), p.footprint()
                assert (
                    fp[0] - 1e-6 <= fo[0] and fo[1] <= fp[1] + 1e-6 and fp[2] - 1e-6 <= fo[2] and fo[3] <= fp[3] + 1e-6
                )
                assert o.category not in ("table", "sofa", "bed")
        free, _, _ = lay.occupancy()
        from scipy import ndimage

        lab, n = ndimage.label(free)
        sizes = np.bincount(lab.ravel())[1:]
        assert sizes.max() >= 0.97 * sizes.sum()  # one walkable region


def test_paths_overlap_band_and_collision_free():
    from sim_scenes.paths import plan_paired_paths

    for seed, rt in ((0, "living"), (1, "dining"), (2, "lounge")):
        lay = make_layout(np.random.default_rng(seed), rt)
        plan = plan_paired_paths(lay, np.random.default_rng(seed))
        assert 0.2 <= plan.overlap_fraction <= 0.4
        both = plan.region["A"] & plan.region["B"]
        assert abs(both.sum() / plan.free.sum() - plan.overlap_fraction) < 0.02
        for _a, w in plan.waypoints.items():
            # densely sampled segments stay in the robot-free floor
            for p, q in zip(w[:-1], w[1:]):
                for t in np.linspace(0, 1, 30):
                    rc = plan.xy_cell((1 - t) * p + t * q)[0]
                    assert plan.free[rc[0], rc[1]]


def test_same_seed_same_scene_and_different_seed_different_layout(tmp_path):
    scene = SceneDef("sim", "S3", "office", 1002)
    for k in (1, 2):
        generate_scene(tmp_path / f"r{k}", scene, SMALL_SIM, progress=False)
    a, b = tmp_path / "r1/sim/S3", tmp_path / "r2/sim/S3"
    assert (a / "scene.json").read_bytes() == (b / "scene.json").read_bytes()
    for rel in ("agent_A/poses.txt", "agent_B/query_views/poses.txt", "agent_B/masks2d/000004.png"):
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    ann = tmp_path / "r1/annotations/sim/S3", tmp_path / "r2/annotations/sim/S3"
    for rel in ("gt.json", "agent_A/instance/000005.png", "agent_A/poses_world.txt"):
        assert (ann[0] / rel).read_bytes() == (ann[1] / rel).read_bytes(), rel
    # images: equal within a tolerance (drivers may differ; on one machine they are identical)
    from coquad.io import read_png

    ia, ib = read_png(a / "agent_A/rgb/000003.png"), read_png(b / "agent_A/rgb/000003.png")
    assert np.mean(np.abs(ia.astype(int) - ib.astype(int))) < 1.0
    la = make_layout(stage_rngs(scene, 0)["layout"], "office")
    lb = make_layout(stage_rngs(scene, 1)["layout"], "office")
    assert [o.pos.tolist() for o in la.objects] != [o.pos.tolist() for o in lb.objects]


def test_splits_are_scene_disjoint_and_cover_seven_room_types():
    sim, train = SPLITS["sim"], SPLITS["train"]
    assert [d.name for d in sim] == [f"S{i}" for i in range(1, 8)]
    assert len({d.room_type for d in sim}) == 7
    assert len(train) == 13 and not ({d.seed for d in sim} & {d.seed for d in train})
