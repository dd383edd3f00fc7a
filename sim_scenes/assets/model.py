"""The asset data model: materials, parts, support surfaces, assets, and their exact bounds.

Asset frame: the origin is the centre of the bounding box's bottom face, so the asset occupies
z ∈ [0, size[2]], x ∈ [−size[0]/2, size[0]/2], y ∈ [−size[1]/2, size[1]/2]. The front faces −y
and the back is the face y = +size[1]/2 (a "wall" asset goes with its back to the wall). Wall
hangings (picture, clock) are thin in y with the back at +y and z from 0 to their height; the
layout chooses the mounting height. Quaternions are w, x, y, z (MuJoCo's order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coquad.geometry import quats_wxyz_to_matrices

PLACEMENTS = ("wall", "corner", "middle", "floor", "support", "wall_hanging", "rug")
IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)


# --------------------------------------------------------------------------- data model
# Material, Part and Asset hold numpy arrays, so they compare (and hash) by identity (eq=False):
# a field-wise == would be ambiguous on arrays; compare fields explicitly where needed.
@dataclass(frozen=True, eq=False)
class Material:
    """A render material: base colour (multiplies the texture) and an optional texture."""

    name: str
    rgba: tuple[float, float, float, float]
    texture: np.ndarray | None = None  # uint8 H×W×3, or None for flat colour
    texture_kind: str = "cube"  # "cube" for box/cylinder/mesh parts, "2d" only for planes
    texrepeat: tuple[float, float] = (1.0, 1.0)
    specular: float = 0.3
    shininess: float = 0.3


@dataclass(frozen=True, eq=False)
class Part:
    """One MuJoCo geom of an asset, posed in the asset frame."""

    kind: str  # "box" | "cylinder" | "sphere" | "capsule" | "ellipsoid" | "mesh"
    size: tuple[float, ...]  # MuJoCo geom size (box: half-extents; cylinder: r, half-length); mesh: ()
    pos: tuple[float, float, float]  # centre in the asset frame (metres)
    quat_wxyz: tuple[float, float, float, float] = IDENTITY_QUAT  # a unit quaternion, w x y z
    material: str = "main"  # key into Asset.materials
    mesh_vertices: np.ndarray | None = None  # (V, 3) float64 in the part frame, for kind == "mesh"
    mesh_faces: np.ndarray | None = None  # (F, 3) int32


@dataclass(frozen=True)
class SupportSurface:
    """A horizontal rectangle (already inset by a margin) where small objects may stand.

    `clearance` is the free height above it (the next shelf board; inf when open above) and
    `name` tells the levels apart ("top", "seat", "mattress", "level_0", ...).
    """

    z: float
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    clearance: float = math.inf
    name: str = "top"


@dataclass(frozen=True, eq=False)
class Asset:
    """A procedurally generated object instance in its own frame (see the module docstring)."""

    category: str
    parts: tuple[Part, ...]
    materials: dict[str, Material]
    size: tuple[float, float, float]  # full bounding-box extents: x width, y depth, z height
    placement: str  # one of PLACEMENTS
    attributes: dict  # colour, material, size (+ colour_part, style)
    support_surfaces: tuple[SupportSurface, ...] = ()
    supported_by: tuple[str, ...] = ()


# --------------------------------------------------------------------------- bounds
def part_bounds(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned bounds (lo, hi) of a part in the asset frame."""
    R = quats_wxyz_to_matrices(part.quat_wxyz)
    p = np.asarray(part.pos, float)
    if part.kind == "mesh":
        pts = np.asarray(part.mesh_vertices, float) @ R.T + p
        return pts.min(0), pts.max(0)
    return p - _half_extent(part.kind, part.size, R), p + _half_extent(part.kind, part.size, R)


def _half_extent(kind: str, size, R: np.ndarray) -> np.ndarray:
    """Half extents of a posed primitive's axis-aligned box, from its size and rotation matrix."""
    s = np.asarray(size, float)
    if kind == "box":
        return np.abs(R) @ s[:3]
    if kind == "sphere":
        return np.full(3, s[0])
    if kind in ("cylinder", "capsule"):
        a = R[:, 2]
        if kind == "capsule":
            return s[1] * np.abs(a) + s[0]
        return s[1] * np.abs(a) + s[0] * np.sqrt(np.clip(1 - a * a, 0, 1))
    if kind == "ellipsoid":
        return np.sqrt((R * s[None, :3]) ** 2 @ np.ones(3))
    raise ValueError(f"unknown part kind {kind!r}")


def asset_bounds(parts) -> tuple[np.ndarray, np.ndarray]:
    """Union of the parts' bounds (lo, hi)."""
    los, his = zip(*(part_bounds(p) for p in parts))
    return np.min(los, 0), np.max(his, 0)
