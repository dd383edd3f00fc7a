"""Adding an asset to a `mujoco.MjSpec` body: its textures, materials, meshes and geoms."""

from __future__ import annotations

import numpy as np

from sim_scenes.assets.model import Asset

_GEOM_TYPES = {
    "box": "mjGEOM_BOX",
    "cylinder": "mjGEOM_CYLINDER",
    "sphere": "mjGEOM_SPHERE",
    "capsule": "mjGEOM_CAPSULE",
    "ellipsoid": "mjGEOM_ELLIPSOID",
    "mesh": "mjGEOM_MESH",
}


def add_asset_to_body(spec, body, asset: Asset, prefix: str, *, group: int | None = None) -> list[str]:
    """Add an asset's textures, materials, meshes and geoms to `body` of a `mujoco.MjSpec`.

    Names: geoms `f"{prefix}/{i}"` (i = part index), materials `f"{prefix}/mat/{key}"`,
    textures `f"{prefix}/tex/{key}"`, meshes `f"{prefix}/mesh/{i}"`. The body frame is the
    asset frame. `group` optionally sets the geoms' visualisation group. Returns the geom names
    in part order.
    """
    import mujoco

    for key, m in asset.materials.items():
        tex_name = None
        if m.texture is not None:
            img = np.ascontiguousarray(m.texture, dtype=np.uint8)
            tex_name = f"{prefix}/tex/{key}"
            kind = mujoco.mjtTexture.mjTEXTURE_CUBE if m.texture_kind == "cube" else mujoco.mjtTexture.mjTEXTURE_2D
            tex = spec.add_texture(
                name=tex_name, type=kind, width=int(img.shape[1]), height=int(img.shape[0]), nchannel=3
            )
            tex.data = img.tobytes()
        mat = spec.add_material(
            name=f"{prefix}/mat/{key}", rgba=list(m.rgba), specular=float(m.specular), shininess=float(m.shininess)
        )
        mat.texrepeat = list(m.texrepeat)
        if tex_name is not None:
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex_name
    names = []
    for i, p in enumerate(asset.parts):
        gname = f"{prefix}/{i}"
        kw = dict(
            name=gname,
            type=getattr(mujoco.mjtGeom, _GEOM_TYPES[p.kind]),
            pos=list(p.pos),
            quat=list(p.quat_wxyz),
            material=f"{prefix}/mat/{p.material}",
        )
        if p.kind == "mesh":
            mesh_name = f"{prefix}/mesh/{i}"
            spec.add_mesh(
                name=mesh_name,
                uservert=np.asarray(p.mesh_vertices, float).ravel().tolist(),
                userface=np.asarray(p.mesh_faces, np.int32).ravel().tolist(),
            )
            kw["meshname"] = mesh_name
        else:
            kw["size"] = list(p.size) + [0.0] * (3 - len(p.size))
        g = body.add_geom(**kw)
        if group is not None:
            g.group = int(group)
        names.append(gname)
    return names
