"""Scanned scenes (Replica, HM3D-Semantics, any glTF / OBJ / PLY room) loaded without Habitat.

Every loader returns one `ScannedScene`: in **world metres, z up** (each dataset's axis
convention converted once, at load: docs/GENERATION.md, "Scanned scenes"), with

- `visual`: a `trimesh.Scene`, what the colour camera sees (vertex colours, textures, PBR);
- `semantic`: one `trimesh.Trimesh` and `face_instance` (F,), the instance id of each face (0:
  unlabelled or structure), the geometry instance ids and amodal masks are rendered from (the
  dataset's semantic mesh; the visual mesh itself where the format has no separate one);
- `instances`: one `ScannedInstance` per labelled object, its category mapped to the benchmark's
  vocabulary by `CATEGORY_MAP` where one fits (kept under its own name otherwise), structure
  (`STRUCTURAL`) flagged and never a query target.

The loaders are `sim_scenes.scanned.replica`, `.hm3d` and `.gltf`; `load_scanned` picks one.
"""

from __future__ import annotations

from pathlib import Path

from sim_scenes.scanned.model import (
    CATEGORY_MAP,
    FORMATS,
    R_ZUP_FROM_YUP,
    STRUCTURAL,
    ScannedInstance,
    ScannedScene,
    ScannedSceneError,
    instances_from_faces,
    map_category,
    normalise_category,
    yaw_box,
)

__all__ = [
    "CATEGORY_MAP",
    "FORMATS",
    "R_ZUP_FROM_YUP",
    "STRUCTURAL",
    "ScannedInstance",
    "ScannedScene",
    "ScannedSceneError",
    "check_files",
    "instances_from_faces",
    "load_scanned",
    "map_category",
    "normalise_category",
    "yaw_box",
]


def load_scanned(path: str | Path, fmt: str, name: str | None = None, up: str | None = None) -> ScannedScene:
    """Load a scanned scene of format `fmt` (FORMATS) from `path` (a scene folder, or a file).
    `up` ("y" | "z"): a glTF / OBJ / PLY file's up axis (`sim_scenes.scanned.gltf`'s rule)."""
    p = Path(path)
    if not p.exists():
        raise ScannedSceneError(f"{p}: no such file or folder")
    if fmt not in FORMATS:
        raise ScannedSceneError(f"unknown scanned-scene format {fmt!r} (formats: {', '.join(FORMATS)})")
    if fmt == "gltf":
        from sim_scenes.scanned.gltf import load_gltf

        return load_gltf(p, name, up=up)
    if up is not None:
        raise ScannedSceneError(f"{p}: up={up!r} applies to gltf scenes only ({fmt} has its own axes)")
    if fmt == "replica":
        from sim_scenes.scanned.replica import load_replica

        return load_replica(p, name)
    from sim_scenes.scanned.hm3d import load_hm3d

    return load_hm3d(p, name)


def check_files(path: str | Path, fmt: str) -> None:
    """Refuse, without reading any mesh, a scene whose files are not all there (a missing file, a
    Basis-compressed HM3D download): a ScannedSceneError before `coquad generate` starts."""
    p = Path(path)
    if not p.exists():
        raise ScannedSceneError(f"{p}: no such file or folder")
    if fmt == "replica":
        from sim_scenes.scanned.replica import _scene_dir

        d = _scene_dir(p)
        need = [d / "mesh.ply", d / "habitat" / "mesh_semantic.ply", d / "habitat" / "info_semantic.json"]
    elif fmt == "hm3d":
        from sim_scenes.scanned.hm3d import _scene_files

        d, sid = _scene_files(p)
        need = [d / f"{sid}.glb", d / f"{sid}.semantic.glb", d / f"{sid}.semantic.txt"]
    elif fmt == "gltf":
        from sim_scenes.scanned.gltf import _resolve

        need = [_resolve(p)]
    else:
        raise ScannedSceneError(f"unknown scanned-scene format {fmt!r} (formats: {', '.join(FORMATS)})")
    for f in need:
        if not f.is_file():
            raise ScannedSceneError(f"{f}: file not found (a {fmt} scene needs {', '.join(x.name for x in need)})")
