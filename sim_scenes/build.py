"""Build a layout into a MuJoCo model in memory (`mujoco.MjSpec`), with a geom → instance table.

The room is planes (floor, one textured plane per wall, ceiling) so 2-D textures map once per
wall (a 2-D texture on a box is stretched: docs/GENERATION.md, "MuJoCo facts the code relies
on"). Each wall gets a texture of its own so the two robots' views of different walls cannot be
confused. Objects are one body each,
their geoms named `obj<id>/<k>`. The render camera is a free-standing worldbody camera that
`SceneRenderer.set_pose` moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coquad.geometry import axis_angle_to_quat_wxyz, matrix_to_quat_wxyz
from sim_scenes.layout import Layout
from sim_scenes.render import mujoco_module

#: Room textures: pixels per metre, and the cap on an image side (memory and build time).
TEXTURE_PX_PER_M = 180
MAX_TEXTURE_PX = 2048
#: Near and far clip planes in metres (MuJoCo scales both by the model extent, which we fix).
ZNEAR_M, ZFAR_M, EXTENT_M = 0.05, 40.0, 10.0


@dataclass
class BuiltScene:
    model: object  # mujoco.MjModel
    instance_of_geom: np.ndarray  # (ngeom,) global instance id, 0 = structure
    spec: object


def _quat_of_axes(x, y, z) -> list[float]:
    """w, x, y, z of the frame whose axes (in the world) are x, y, z."""
    return matrix_to_quat_wxyz(np.stack([x, y, z], axis=1)).tolist()


def _add_texture(spec, name: str, img: np.ndarray, kind: str = "2d"):
    mujoco = mujoco_module()
    t = spec.add_texture(
        name=name,
        type=mujoco.mjtTexture.mjTEXTURE_2D if kind == "2d" else mujoco.mjtTexture.mjTEXTURE_CUBE,
        width=int(img.shape[1]),
        height=int(img.shape[0]),
        nchannel=3,
    )
    t.data = np.ascontiguousarray(img, dtype=np.uint8).tobytes()
    return t


def _add_material(spec, name: str, texture: str | None, rgba=(1, 1, 1, 1), texrepeat=(1, 1), specular=0.1):
    mujoco = mujoco_module()
    m = spec.add_material(name=name, rgba=list(rgba), specular=specular, shininess=0.1)
    m.texrepeat = list(texrepeat)
    if texture is not None:
        m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
    return m


def build_scene(layout: Layout, rng: np.random.Generator, width: int = 640, height: int = 480) -> BuiltScene:
    """Compile the layout; textures and lights are drawn from `rng` (the materials stream)."""
    mujoco = mujoco_module()
    from sim_scenes import textures
    from sim_scenes.assets import add_asset_to_body

    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.stat.extent = EXTENT_M
    spec.visual.map.znear = ZNEAR_M / EXTENT_M
    spec.visual.map.zfar = ZFAR_M / EXTENT_M
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    spec.visual.quality.shadowsize = 2048
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.05, 0.05, 0.05]

    room = layout.room
    xmin, xmax, ymin, ymax = room.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    wb = spec.worldbody
    # floor and ceiling
    # one unrepeated image per surface, at its real size: a tiled texture repeats its content,
    # which makes different places look alike to a registration method (docs/GENERATION.md)
    fw, fd = xmax - xmin, ymax - ymin
    ppm = min(TEXTURE_PX_PER_M, MAX_TEXTURE_PX / max(fw, fd))
    _add_texture(spec, "floor_tex", textures.floor(rng, (round(fd * ppm), round(fw * ppm)), metres=(fd, fw)))
    _add_material(spec, "floor_mat", "floor_tex")
    wb.add_geom(
        name="room/floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        pos=[cx, cy, 0],
        size=[(xmax - xmin) / 2, (ymax - ymin) / 2, 0.1],
        material="floor_mat",
    )
    _add_texture(spec, "ceiling_tex", textures.wallpaper(rng, 512, family="plaster"))
    _add_material(spec, "ceiling_mat", "ceiling_tex", rgba=(0.95, 0.95, 0.95, 1), texrepeat=(2, 2))
    wb.add_geom(
        name="room/ceiling",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        pos=[cx, cy, room.height],
        size=[(xmax - xmin) / 2, (ymax - ymin) / 2, 0.1],
        material="ceiling_mat",
        quat=_quat_of_axes([1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]),
    )
    # walls: plane normal (local z) = inward normal, local x = −(wall direction), local y = up
    walls = room.walls()
    lengths = [float(np.linalg.norm(b - a)) for a, b, _ in walls]
    sizes, metres = [], []
    for L in lengths:
        ppm = min(TEXTURE_PX_PER_M, MAX_TEXTURE_PX / max(L, room.height))
        sizes.append((round(room.height * ppm), round(L * ppm)))
        metres.append((room.height, L))
    wall_images = textures.distinct_wall_textures(rng, len(walls), sizes, metres)  # a different family per wall
    for i, (a, b, n) in enumerate(walls):
        L = lengths[i]
        d = np.r_[(b - a) / L, 0.0]
        _add_texture(spec, f"wall{i}_tex", wall_images[i])
        _add_material(spec, f"wall{i}_mat", f"wall{i}_tex")
        mid = (a + b) / 2
        wb.add_geom(
            name=f"room/wall{i}",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            pos=[mid[0], mid[1], room.height / 2],
            size=[L / 2, room.height / 2, 0.1],
            material=f"wall{i}_mat",
            quat=_quat_of_axes(-d, [0, 0, 1.0], np.r_[n, 0.0]),
        )
    # partition walls: thin boxes with a wallpaper of their own (a cube texture: a 2-D one on a
    # box would be stretched into stripes)
    for k, (x0, x1, y0, y1, h) in enumerate(room.partitions):
        _add_texture(spec, f"partition{k}_tex", textures.wallpaper(rng, 512), kind="cube")
        _add_material(spec, f"partition{k}_mat", f"partition{k}_tex")
        wb.add_geom(
            name=f"room/partition{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[(x0 + x1) / 2, (y0 + y1) / 2, h / 2],
            size=[(x1 - x0) / 2, (y1 - y0) / 2, h / 2],
            material=f"partition{k}_mat",
        )
    # lights: one shadow-casting key light, two fill lights
    wb.add_light(
        name="key",
        pos=[cx, cy, room.height - 0.1],
        dir=[0.2, 0.1, -1],
        castshadow=True,
        diffuse=[0.55, 0.55, 0.5],
        specular=[0.1, 0.1, 0.1],
        cutoff=80,
        exponent=2,
    )
    for k, (fx, fy) in enumerate(((0.25, 0.25), (0.75, 0.75))):
        wb.add_light(
            name=f"fill{k}",
            pos=[xmin + fx * (xmax - xmin), ymin + fy * (ymax - ymin), room.height - 0.2],
            dir=[0, 0, -1],
            castshadow=False,
            diffuse=[0.25, 0.25, 0.25],
            specular=[0, 0, 0],
            cutoff=90,
        )
    # objects
    names_to_instance: dict[str, int] = {}
    for o in layout.objects:
        body = wb.add_body(
            name=f"obj{o.id}", pos=o.pos.tolist(), quat=axis_angle_to_quat_wxyz([0.0, 0.0, 1.0], o.yaw).tolist()
        )
        for gname in add_asset_to_body(spec, body, o.asset, f"obj{o.id}"):
            names_to_instance[gname] = o.id
    wb.add_camera(name="render_cam", pos=[cx, cy, 0.3], fovy=60.0)
    model = spec.compile()
    inst = np.zeros(model.ngeom, dtype=np.int64)
    for g in range(model.ngeom):
        inst[g] = names_to_instance.get(model.geom(g).name, 0)
    return BuiltScene(model, inst, spec)
