"""A gallery of every asset category, one tile each: `python -m sim_scenes.assets --gallery out.png`."""

from __future__ import annotations

import math

import numpy as np

from sim_scenes.assets.registry import CATEGORIES, make_asset
from sim_scenes.assets.to_mujoco import add_asset_to_body


def render_gallery(path: str, seed: int = 0, tile: int = 320, columns: int = 6, categories=None) -> np.ndarray:
    """Render one tile per category (each framed on its own bounding box) into a grid image
    written to `path` (PNG); returns the RGB image. Needs a headless OpenGL backend (EGL or OSMesa,
    chosen by `sim_scenes.render.select_gl_backend`, or MUJOCO_GL)."""
    import cv2

    from sim_scenes.render import mujoco_module

    mujoco = mujoco_module()  # the headless GL backend is chosen before mujoco is imported

    categories = tuple(categories or CATEGORIES)
    rng = np.random.default_rng(seed)
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.visual.global_.offwidth = tile
    spec.visual.global_.offheight = tile
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.quality.shadowsize = 2048
    spec.visual.map.znear = 0.0005  # × extent (~40 m here): 2 cm, close enough for a mug
    floor_tex = spec.add_texture(
        name="floor_tex",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=256,
        height=256,
        rgb1=[0.55, 0.55, 0.55],
        rgb2=[0.62, 0.62, 0.62],
    )
    del floor_tex
    fm = spec.add_material(name="floor_mat", texrepeat=[40, 40])
    fm.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    spacing = 8.0
    n = len(categories)
    half = spacing * (n + 1)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half, half, 0.1], material="floor_mat")
    spec.worldbody.add_light(
        pos=[0, 0, 10],
        dir=[0.3, 0.5, -1],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        castshadow=True,
        diffuse=[0.55, 0.55, 0.55],
    )
    cams = []
    for k, cat in enumerate(categories):
        asset = make_asset(cat, rng)
        ox, oy = (k % columns) * spacing, (k // columns) * spacing
        z0 = 1.4 if asset.placement == "wall_hanging" else 0.0
        body = spec.worldbody.add_body(name=f"a{k}", pos=[ox, oy, z0])
        add_asset_to_body(spec, body, asset, f"a{k}")
        if asset.placement in ("wall_hanging",):
            spec.worldbody.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[ox, oy + asset.size[1] / 2 + 0.01, 1.5],
                size=[1.0, 0.01, 1.5],
                rgba=[0.85, 0.83, 0.8, 1],
            )
        centre = np.array([ox, oy, z0 + asset.size[2] / 2])
        radius = 0.5 * float(np.linalg.norm(asset.size))
        view = np.array([-0.55, -1.0, 0.5 if asset.placement != "rug" else 1.4])
        view = view / np.linalg.norm(view)
        fovy = 40.0
        dist = radius / math.tan(math.radians(fovy / 2)) * 1.05
        pos = centre + view * dist
        fwd = -view
        right = np.cross(fwd, [0, 0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        spec.worldbody.add_camera(name=f"cam{k}", pos=pos.tolist(), xyaxes=[*right, *up], fovy=fovy)
        cams.append((f"cam{k}", f"{cat} ({asset.attributes['colour']}, {asset.attributes['size']})", ox, oy))
    model = spec.compile()
    data = mujoco.MjData(model)
    # the directional light's shadow map covers ±shadowclip·extent around the light: keep it to
    # one tile and move the light over each tile in turn (sharp shadows despite the wide scene)
    model.vis.map.shadowclip = 0.6 * spacing / model.stat.extent
    renderer = mujoco.Renderer(model, tile, tile)
    tiles = []
    try:
        for cam, text, ox, oy in cams:
            model.light_pos[0] = [ox, oy, 4.0]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            img = np.ascontiguousarray(renderer.render())
            cv2.putText(img, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(img)
    finally:
        renderer.close()
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    grid = np.concatenate([np.concatenate(tiles[i : i + columns], 1) for i in range(0, len(tiles), columns)], 0)
    cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    return grid


def main(argv=None) -> int:
    """`python -m sim_scenes.assets --gallery out.png [--seed N] [--tile PX]`."""
    import argparse

    ap = argparse.ArgumentParser(description="Render a gallery of all asset categories.")
    ap.add_argument("--gallery", default="/tmp/assets_gallery.png", help="output PNG")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tile", type=int, default=320)
    args = ap.parse_args(argv)
    render_gallery(args.gallery, seed=args.seed, tile=args.tile)
    print(args.gallery)
    return 0
