"""Procedural asset library (sim_scenes.assets) and textures (sim_scenes.textures).

Checks the asset contract (frame, bounding box, materials, attributes, support surfaces), that
every category compiles in MuJoCo with geoms inside the stated box, determinism, and that the
room textures carry enough distinctive detail for feature-based registration. The gallery
render runs in a subprocess so the OpenGL backend (egl, else osmesa) is chosen before mujoco is
imported there.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
cv2 = pytest.importorskip("cv2")

from coquad.geometry import quat_multiply_wxyz  # noqa: E402
from sim_scenes import textures as tx  # noqa: E402
from sim_scenes.assets import (  # noqa: E402
    CATEGORIES,
    PLACEMENTS,
    Asset,
    add_asset_to_body,
    asset_bounds,
    lathe_mesh,
    make_asset,
    part_bounds,
    torus_mesh,
)

SEEDS = (0, 1, 2, 3)
PART_SIZE_LEN = {"box": 3, "cylinder": 2, "capsule": 2, "sphere": 1, "ellipsoid": 3, "mesh": 0}
TOL = 1e-6


def _assets(seed: int) -> dict[str, Asset]:
    rng = np.random.default_rng(seed)
    return {c: make_asset(c, rng) for c in CATEGORIES}


@pytest.fixture(scope="module")
def assets_by_seed() -> dict[int, dict[str, Asset]]:
    return {s: _assets(s) for s in SEEDS}


# --------------------------------------------------------------------------- contract
def test_category_list():
    assert len(CATEGORIES) >= 20
    assert len(set(CATEGORIES)) == len(CATEGORIES)
    required = {
        "table",
        "chair",
        "sofa",
        "bed",
        "cabinet",
        "shelf",
        "desk",
        "floor_lamp",
        "plant",
        "box",
        "monitor",
        "mug",
        "book",
        "vase",
        "bin",
        "stool",
        "rug",
        "picture",
        "clock",
        "pillow",
    }
    assert required <= set(CATEGORIES)


def test_the_registry_builds_the_benchmarks_categories_and_queries_name_them_alike():
    from coquad import categories
    from sim_scenes.language import CATEGORY_NAMES
    from sim_scenes.scanned.model import CATEGORY_MAP

    assert CATEGORIES == categories.CATEGORIES
    assert set(CATEGORY_NAMES) == set(CATEGORIES)
    assert all(CATEGORY_NAMES[c][0] == (categories.category_word(c),) for c in CATEGORIES)
    assert set(CATEGORY_MAP.values()) <= set(CATEGORIES)


def test_colour_names():
    names = tx.colour_names()
    for c in ("red", "green", "blue", "yellow", "white", "black", "grey", "brown", "orange", "purple", "pink", "beige"):
        assert c in names and len(names[c]) == 3


@pytest.mark.parametrize("seed", SEEDS)
def test_asset_contract(assets_by_seed, seed):
    colours = tx.colour_names()
    for cat, a in assets_by_seed[seed].items():
        assert a.category == cat
        assert a.placement in PLACEMENTS, cat
        assert a.attributes["colour"] in colours, cat
        assert a.attributes["size"] in ("small", "medium", "large"), cat
        assert isinstance(a.attributes["material"], str) and a.attributes["material"], cat
        assert all(v > 0 for v in a.size), cat
        assert len(a.parts) >= 1
        for p in a.parts:
            assert p.material in a.materials, (cat, p.material)
            assert len(p.size) == PART_SIZE_LEN[p.kind], (cat, p.kind)
            assert abs(np.linalg.norm(p.quat_wxyz) - 1) < 1e-9
            if p.kind == "mesh":
                assert p.mesh_vertices.ndim == 2 and p.mesh_vertices.shape[1] == 3
                assert p.mesh_faces.dtype == np.int32 and p.mesh_faces.shape[1] == 3
                assert len(p.mesh_faces) < 2000, cat
                assert p.mesh_faces.max() < len(p.mesh_vertices)
            else:
                assert all(s > 0 for s in p.size), (cat, p)
        for key, m in a.materials.items():
            assert m.name == key
            assert len(m.rgba) == 4 and all(0 <= v <= 1 for v in m.rgba)
            if m.texture is not None:
                assert m.texture.dtype == np.uint8 and m.texture.ndim == 3 and m.texture.shape[2] == 3
                h, w = m.texture.shape[:2]
                assert m.texture_kind == "cube", (cat, key)  # 2d textures only go on planes
                assert h == w or h == 6 * w, (cat, key, m.texture.shape)
        # the stated box is the tight box of the parts, in the asset frame
        lo, hi = asset_bounds(a.parts)
        sx, sy, sz = a.size
        np.testing.assert_allclose(lo, [-sx / 2, -sy / 2, 0.0], atol=TOL, err_msg=cat)
        np.testing.assert_allclose(hi, [sx / 2, sy / 2, sz], atol=TOL, err_msg=cat)
        if a.placement == "support":
            assert a.supported_by, cat
        if a.placement == "wall_hanging":
            assert sy < 0.1, cat
        if a.placement == "rug":
            assert sz <= 0.015, cat


def test_supported_by_refers_to_supports(assets_by_seed):
    assets = assets_by_seed[0]
    for cat, a in assets.items():
        for parent in a.supported_by:
            assert parent in CATEGORIES, (cat, parent)
            # every instance of the parent category offers support surfaces
            for s in SEEDS:
                assert assets_by_seed[s][parent].support_surfaces, (cat, parent, s)


def test_support_surfaces_are_part_tops(assets_by_seed):
    """Each surface lies inside the box, on the top faces of parts that cover its rectangle
    (up to the seams between cushions), with nothing intruding into the space above it (up to its
    clearance, at most 0.3 m)."""
    n_checked = 0
    for seed in SEEDS:
        for cat, a in assets_by_seed[seed].items():
            bounds = [part_bounds(p) for p in a.parts]
            sx, sy, sz = a.size
            for surf in a.support_surfaces:
                n_checked += 1
                (x0, x1), (y0, y1) = surf.x_range, surf.y_range
                assert x0 < x1 and y0 < y1, (cat, surf)
                assert -sx / 2 - TOL <= x0 and x1 <= sx / 2 + TOL and -sy / 2 - TOL <= y0 and y1 <= sy / 2 + TOL
                assert 0 < surf.z <= sz + TOL, (cat, surf)
                assert surf.clearance > 0
                tops = [(lo, hi) for (lo, hi), p in zip(bounds, a.parts) if abs(hi[2] - surf.z) < 1e-6]
                assert tops, (cat, surf.name, "no part top at the surface height")
                gap = 0.012  # seams between seat cushions (1 cm) may cross the rectangle
                for x in np.linspace(x0, x1, 7):
                    for y in np.linspace(y0, y1, 7):
                        assert any(
                            lo[0] - gap <= x <= hi[0] + gap and lo[1] - gap <= y <= hi[1] + gap for lo, hi in tops
                        ), (cat, surf.name, x, y)
                z_top = surf.z + min(surf.clearance, 0.3)
                for lo, hi in bounds:
                    overlap_xy = lo[0] < x1 - TOL and hi[0] > x0 + TOL and lo[1] < y1 - TOL and hi[1] > y0 + TOL
                    overlap_z = lo[2] < z_top - 1e-4 and hi[2] > surf.z + 1e-4
                    assert not (overlap_xy and overlap_z), (cat, surf.name, "part above the surface", lo, hi)
    assert n_checked > 20


def test_determinism():
    for cat in CATEGORIES:
        a = make_asset(cat, np.random.default_rng(11))
        b = make_asset(cat, np.random.default_rng(11))
        assert a.size == b.size and a.attributes == b.attributes and len(a.parts) == len(b.parts)
        assert a.support_surfaces == b.support_surfaces
        for p, q in zip(a.parts, b.parts):
            assert (p.kind, p.size, p.pos, p.quat_wxyz, p.material) == (q.kind, q.size, q.pos, q.quat_wxyz, q.material)
            if p.kind == "mesh":
                assert np.array_equal(p.mesh_vertices, q.mesh_vertices) and np.array_equal(p.mesh_faces, q.mesh_faces)
        assert a.materials.keys() == b.materials.keys()
        for k in a.materials:
            ta, tb = a.materials[k].texture, b.materials[k].texture
            assert (ta is None) == (tb is None)
            if ta is not None:
                assert np.array_equal(ta, tb), (cat, k)


def test_seeds_vary_sizes(assets_by_seed):
    for cat in CATEGORIES:
        sizes = {assets_by_seed[s][cat].size for s in SEEDS}
        assert len(sizes) == len(SEEDS), cat


def test_colour_argument_and_errors():
    for cat in CATEGORIES:
        for colour in ("red", "white"):
            a = make_asset(cat, np.random.default_rng(5), colour=colour)
            assert a.attributes["colour"] == colour
    with pytest.raises(ValueError):
        make_asset("table", np.random.default_rng(0), colour="turquoise-ish")
    with pytest.raises(ValueError):
        make_asset("spaceship", np.random.default_rng(0))


def test_size_classes_follow_dimensions():
    """Instances labelled large are, on average, bigger than those labelled small."""
    for cat in ("table", "sofa", "shelf", "plant", "mug", "rug"):
        rng = np.random.default_rng(3)
        vols: dict[str, list[float]] = {"small": [], "medium": [], "large": []}
        for _ in range(30):
            a = make_asset(cat, rng)
            vols[a.attributes["size"]].append(float(np.prod(a.size)))
        assert vols["small"] and vols["large"], cat
        assert np.mean(vols["large"]) > np.mean(vols["small"]), cat


# --------------------------------------------------------------------------- meshes
def _closed_manifold(faces: np.ndarray) -> bool:
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    directed = {tuple(e) for e in edges}
    return len(directed) == len(edges) and all((b, a) in directed for a, b in directed)


def _volume(v: np.ndarray, f: np.ndarray) -> float:
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6)


def test_lathe_and_torus_meshes_are_closed_and_outward():
    solid = lathe_mesh([(0, 0), (0.1, 0), (0.1, 0.2), (0.09, 0.2), (0.09, 0.01), (0, 0.01)], 24)
    ring = lathe_mesh([(0.2, 0), (0.15, 0.3), (0.146, 0.3), (0.196, 0)], 28)
    torus = torus_mesh(0.1, 0.01)
    arc = torus_mesh(0.03, 0.006, arc=math.pi)
    for v, f in (solid, ring, torus, arc):
        assert _closed_manifold(f)
        assert _volume(v, f) > 0
    np.testing.assert_allclose(
        _volume(*torus_mesh(0.1, 0.01, major_segments=96, minor_segments=32)), 2 * math.pi**2 * 0.1 * 0.01**2, rtol=0.02
    )


# --------------------------------------------------------------------------- MuJoCo
def _world_bounds(model, data, g: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact world AABB of compiled geom g from the model's own data (not the Part list)."""
    R = data.geom_xmat[g].reshape(3, 3)
    p = data.geom_xpos[g]
    s = model.geom_size[g]
    t = model.geom_type[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        adr, num = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        pts = model.mesh_vert[adr : adr + num] @ R.T + p
        return pts.min(0), pts.max(0)
    if t == G.mjGEOM_BOX:
        e = np.abs(R) @ s
    elif t == G.mjGEOM_SPHERE:
        e = np.full(3, s[0])
    elif t == G.mjGEOM_CYLINDER:
        a = R[:, 2]
        e = s[1] * np.abs(a) + s[0] * np.sqrt(np.clip(1 - a * a, 0, 1))
    elif t == G.mjGEOM_CAPSULE:
        e = s[1] * np.abs(R[:, 2]) + s[0]
    elif t == G.mjGEOM_ELLIPSOID:
        e = np.sqrt((R * s[None, :]) ** 2 @ np.ones(3))
    else:
        raise AssertionError(f"unexpected geom type {t}")
    return p - e, p + e


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_compiles_in_mujoco_with_geoms_inside_box(assets_by_seed, seed):
    assets = assets_by_seed[seed]
    spec = mujoco.MjSpec()
    offsets = {}
    names = {}
    for k, (cat, a) in enumerate(assets.items()):
        offsets[cat] = np.array([5.0 * k, 2.0, 0.3])
        body = spec.worldbody.add_body(name=f"body_{cat}", pos=offsets[cat].tolist())
        names[cat] = add_asset_to_body(spec, body, a, f"{cat}{seed}")
        assert names[cat] == [f"{cat}{seed}/{i}" for i in range(len(a.parts))]
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert model.ngeom == sum(len(a.parts) for a in assets.values())
    assert all(t == mujoco.mjtTexture.mjTEXTURE_CUBE for t in model.tex_type)
    for cat, a in assets.items():
        sx, sy, sz = a.size
        lo_all, hi_all = np.full(3, np.inf), np.full(3, -np.inf)
        for gname in names[cat]:
            g = model.geom(gname).id
            lo, hi = _world_bounds(model, data, g)
            lo, hi = lo - offsets[cat], hi - offsets[cat]
            assert np.all(lo >= np.array([-sx / 2, -sy / 2, 0]) - 1e-5), (cat, gname, lo)
            assert np.all(hi <= np.array([sx / 2, sy / 2, sz]) + 1e-5), (cat, gname, hi)
            lo_all, hi_all = np.minimum(lo_all, lo), np.maximum(hi_all, hi)
            mat = model.geom_matid[g]
            assert mat >= 0 and model.material(mat).name.startswith(f"{cat}{seed}/mat/")
        # and the box is tight in MuJoCo too (meshes are re-centred by the compiler)
        np.testing.assert_allclose(lo_all, [-sx / 2, -sy / 2, 0], atol=1e-5, err_msg=cat)
        np.testing.assert_allclose(hi_all, [sx / 2, sy / 2, sz], atol=1e-5, err_msg=cat)


def _room_spec(seed: int, n_assets: int = 30):
    """A room-like scene: floor and four textured wall planes plus n_assets assets."""
    rng = np.random.default_rng(seed)
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    walls = tx.distinct_wall_textures(rng, 4, (512, 1024), metres=(2.8, 5.6))
    for i, img in enumerate([tx.floor(rng, 1024)] + walls):
        t = spec.add_texture(
            name=f"room_tex{i}",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            width=img.shape[1],
            height=img.shape[0],
            nchannel=3,
        )
        t.data = img.tobytes()
        m = spec.add_material(name=f"room_mat{i}")
        m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"room_tex{i}"
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], material="room_mat0")
    for i, (x, y, qz) in enumerate(((0, 3, 0), (0, -3, math.pi), (3, 0, -math.pi / 2), (-3, 0, math.pi / 2))):
        q = [math.cos(qz / 2), 0, 0, math.sin(qz / 2)]
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            pos=[x, y, 1.4],
            size=[3, 1.4, 0.1],
            quat=quat_multiply_wxyz(q, [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]).tolist(),
            material=f"room_mat{i + 1}",
        )
    cats = [CATEGORIES[int(k)] for k in rng.integers(0, len(CATEGORIES), n_assets)]
    for k, cat in enumerate(cats):
        body = spec.worldbody.add_body(name=f"obj{k}", pos=[float(v) for v in rng.uniform(-2.5, 2.5, 2)] + [0.0])
        add_asset_to_body(spec, body, make_asset(cat, rng), f"obj{k}")
    return spec


def test_room_scene_compiles_quickly():
    spec = _room_spec(0)
    t = time.perf_counter()
    model = spec.compile()
    dt = time.perf_counter() - t
    assert model.nbody == 31
    assert dt < 10.0, f"30-asset room compiled in {dt:.2f} s"


# --------------------------------------------------------------------------- textures
def _sift_register(img: np.ndarray, rng: np.random.Generator) -> tuple[int, float]:
    """Warp an image by a random homography and recover it with SIFT + RANSAC: (inliers,
    max corner error in px)."""
    h, w = img.shape[:2]
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    dst = src + rng.uniform(-0.1, 0.1, (4, 2)).astype(np.float32) * np.float32([w, h])
    H = cv2.getPerspectiveTransform(src, dst)
    g1 = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    g2 = cv2.warpPerspective(g1, H, (w, h))
    sift = cv2.SIFT_create(nfeatures=2000)
    k1, d1 = sift.detectAndCompute(g1, None)
    k2, d2 = sift.detectAndCompute(g2, None)
    if d1 is None or d2 is None or len(k1) < 8 or len(k2) < 8:
        return 0, math.inf
    pairs = cv2.BFMatcher().knnMatch(d1, d2, k=2)
    good = [m for m, n in (p for p in pairs if len(p) == 2) if m.distance < 0.8 * n.distance]
    if len(good) < 8:
        return len(good), math.inf
    p1 = np.float32([k1[m.queryIdx].pt for m in good])
    p2 = np.float32([k2[m.trainIdx].pt for m in good])
    H_est, mask = cv2.findHomography(p1, p2, cv2.RANSAC, 3.0)
    if H_est is None:
        return 0, math.inf
    err = float(np.abs(cv2.perspectiveTransform(src[None], H_est)[0] - dst).max())
    return int(mask.sum()), err


@pytest.mark.skipif(not hasattr(cv2, "SIFT_create"), reason="OpenCV without SIFT")
@pytest.mark.parametrize("family", tx.WALLPAPER_FAMILIES + tuple("floor:" + f for f in tx.FLOOR_FAMILIES))
def test_room_textures_register_with_sift(family):
    """A blank wall defeats registration: every wall and floor family must be recoverable
    under a viewpoint-like homography."""
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        if family.startswith("floor:"):
            img = tx.floor(rng, 512, family=family.split(":")[1])
        else:
            img = tx.wallpaper(rng, 512, family=family)
        inliers, err = _sift_register(img, rng)
        assert inliers >= 25 and err < 3.0, (family, seed, inliers, err)


def test_texture_shapes_determinism_and_variety():
    gens = {
        "wood_grain": lambda r: tx.wood_grain(r, 256),
        "fabric_weave": lambda r: tx.fabric_weave(r, 256),
        "leather": lambda r: tx.leather(r, 256),
        "poster": lambda r: tx.poster(r, (180, 256)),
        "patterned_rug": lambda r: tx.patterned_rug(r, (200, 256)),
        "metal": lambda r: tx.metal(r, 256),
        "plastic": lambda r: tx.plastic(r, 256),
        "ceramic": lambda r: tx.ceramic(r, 256),
        "terracotta": lambda r: tx.terracotta(r, 256),
        "leaf": lambda r: tx.leaf(r, 256),
        "marble": lambda r: tx.marble(r, 256),
        "screen": lambda r: tx.screen(r, (144, 256)),
        "keyboard": lambda r: tx.keyboard(r),
        "clock_dial": lambda r: tx.clock_dial(r, 256),
        "label": lambda r: tx.label(r),
        "cardboard": lambda r: tx.cardboard_faces(r, 64, (0.5, 0.4, 0.3)),
        "book": lambda r: tx.book_faces(r, 64),
        "wallpaper": lambda r: tx.wallpaper(r, (256, 384)),
        "floor": lambda r: tx.floor(r, (256, 320)),
    }
    for name, g in gens.items():
        a = g(np.random.default_rng(4))
        b = g(np.random.default_rng(4))
        c = g(np.random.default_rng(5))
        assert a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3, name
        assert np.array_equal(a, b), name
        assert a.shape != c.shape or not np.array_equal(a, c), name
        assert a.std() > 1.0, name  # never a flat fill
    assert tx.cardboard_faces(np.random.default_rng(0), 64).shape == (384, 64, 3)
    assert tx.wallpaper(np.random.default_rng(0), (200, 300)).shape == (200, 300, 3)


def test_distinct_wall_textures():
    walls = tx.distinct_wall_textures(np.random.default_rng(2), 4, 256)
    assert len(walls) == 4
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.abs(walls[i].astype(int) - walls[j].astype(int)).mean() > 5


def test_tint_keeps_pattern_and_moves_colour():
    rng = np.random.default_rng(0)
    img = tx.fabric_weave(rng, 128, weave="plaid")
    lum = img.astype(float) @ [0.299, 0.587, 0.114]
    for name, rgb in tx.colour_names().items():
        t = tx.tint(img, name)
        assert t.shape == img.shape and t.dtype == np.uint8
        tl = t.astype(float) @ [0.299, 0.587, 0.114]
        assert np.corrcoef(lum.ravel(), tl.ravel())[0, 1] > 0.9, name
        mean = t.reshape(-1, 3).mean(0)
        target = np.clip(np.asarray(rgb, float), 40, 222)
        assert np.abs(mean - target).max() < 30, (name, mean, rgb)


def test_texture_speed():
    rng = np.random.default_rng(0)
    tx.wallpaper(rng, 256)  # warm-up
    worst_wall = 0.0
    for fam in tx.WALLPAPER_FAMILIES:
        t = time.perf_counter()
        tx.wallpaper(rng, 1024, family=fam)
        worst_wall = max(worst_wall, time.perf_counter() - t)
    worst_obj = 0.0
    for g in (tx.wood_grain, tx.fabric_weave, tx.poster, tx.patterned_rug, tx.leaf, tx.metal, tx.plastic):
        t = time.perf_counter()
        g(rng, 256)
        worst_obj = max(worst_obj, time.perf_counter() - t)
    # targets are 0.3 s and 20 ms; the bounds leave room for a loaded test machine
    assert worst_wall < 1.0, worst_wall
    assert worst_obj < 0.08, worst_obj


# --------------------------------------------------------------------------- rendering
def _render_gallery(out: Path) -> subprocess.CompletedProcess | None:
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        res = subprocess.run(
            [sys.executable, "-m", "sim_scenes.assets", "--gallery", str(out), "--seed", "0", "--tile", "160"],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
            cwd=Path(__file__).resolve().parents[1],
        )
        if res.returncode == 0 and out.exists():
            return res
    return None


def test_gallery_renders(tmp_path):
    out = tmp_path / "gallery.png"
    if _render_gallery(out) is None:
        pytest.skip("no working OpenGL backend (egl / osmesa) for mujoco.Renderer")
    img = cv2.imread(str(out))
    cols = 6
    rows = -(-len(CATEGORIES) // cols)
    assert img.shape[:2] == (rows * 160, cols * 160)
    for k, cat in enumerate(CATEGORIES):
        r, c = divmod(k, cols)
        tile = img[r * 160 + 30 : (r + 1) * 160, c * 160 : (c + 1) * 160].astype(float)
        assert tile.std() > 12, (cat, "tile looks empty")
