"""Procedural library of indoor object categories for the simulated split.

`make_asset(category, rng, colour=None)` returns an `Asset`: MuJoCo-ready parts (mostly
primitives, a few small meshes), materials with procedural textures (`sim_scenes.textures`),
the axis-aligned bounding box, how the layout should place it and its referring attributes
(colour, material, size class). `add_asset_to_body(spec, body, asset, prefix)` adds an asset to
a `mujoco.MjSpec` body; `python -m sim_scenes.assets --gallery out.png` renders every category.

Modules: `model` (the data model and bounds), `meshes`, `draft` (what builders share),
`furniture`, `decor` and `objects` (the builders), `registry`, `to_mujoco`, `gallery`.
"""

from sim_scenes.assets.gallery import render_gallery
from sim_scenes.assets.meshes import lathe_mesh, torus_mesh
from sim_scenes.assets.model import PLACEMENTS, Asset, Material, Part, SupportSurface, asset_bounds, part_bounds
from sim_scenes.assets.registry import CATEGORIES, make_asset
from sim_scenes.assets.to_mujoco import add_asset_to_body

__all__ = [
    "Material",
    "Part",
    "SupportSurface",
    "Asset",
    "CATEGORIES",
    "PLACEMENTS",
    "make_asset",
    "add_asset_to_body",
    "part_bounds",
    "asset_bounds",
    "lathe_mesh",
    "torus_mesh",
    "render_gallery",
]
