"""Procedural library of indoor object categories for the simulated split.

`make_asset(category, rng, colour=None)` returns an `Asset`: MuJoCo-ready parts (mostly
primitives, a few small meshes), materials with procedural textures (`sim_scenes.textures`),
the axis-aligned bounding box, how the layout should place it and its referring attributes
(colour, material, size class).

Asset frame: the origin is the centre of the bounding box's bottom face, so the asset occupies
z ∈ [0, size[2]], x ∈ [−size[0]/2, size[0]/2], y ∈ [−size[1]/2, size[1]/2]. The front faces −y
and the back is the face y = +size[1]/2 (a "wall" asset goes with its back to the wall). Wall
hangings (picture, clock) are thin in y with the back at +y and z from 0 to their height; the
layout chooses the mounting height.

Textures follow feasibility.md §1: boxes, cylinders and meshes use `type="cube"` textures
(a square image on every face, or a 6W×W strip of per-face images built by
`textures.cube_faces`); "2d" textures are only for planes (the room, built elsewhere).

`add_asset_to_body(spec, body, asset, prefix)` adds an asset's geoms, materials, textures and
meshes to a `mujoco.MjSpec` body; geoms are named `f"{prefix}/{i}"` (part order).

Run `python -m sim_scenes.assets --gallery out.png` to render every category (MUJOCO_GL must be
set before mujoco is imported: egl or osmesa).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.interpolate import PchipInterpolator

from sim_scenes import textures as tx

__all__ = [
    "Material", "Part", "SupportSurface", "Asset", "CATEGORIES", "PLACEMENTS", "make_asset",
    "add_asset_to_body", "part_bounds", "asset_bounds", "lathe_mesh", "torus_mesh", "render_gallery",
]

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
    texture: np.ndarray | None = None        # uint8 H×W×3, or None for flat colour
    texture_kind: str = "cube"               # "cube" for box/cylinder/mesh parts, "2d" only for planes
    texrepeat: tuple[float, float] = (1.0, 1.0)
    specular: float = 0.3
    shininess: float = 0.3


@dataclass(frozen=True, eq=False)
class Part:
    """One MuJoCo geom of an asset, posed in the asset frame."""
    kind: str                                # "box" | "cylinder" | "sphere" | "capsule" | "ellipsoid" | "mesh"
    size: tuple[float, ...]                  # MuJoCo geom size (box half-extents, cylinder (r, half-length), ...); mesh: ()
    pos: tuple[float, float, float]          # centre in the asset frame (metres)
    quat_wxyz: tuple[float, float, float, float] = IDENTITY_QUAT
    material: str = "main"                   # key into Asset.materials
    mesh_vertices: np.ndarray | None = None  # (V, 3) float64 in the part frame, for kind == "mesh"
    mesh_faces: np.ndarray | None = None     # (F, 3) int32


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
    size: tuple[float, float, float]         # full bounding-box extents: x width, y depth, z height
    placement: str                           # one of PLACEMENTS
    attributes: dict                         # colour, material, size (+ colour_part, style)
    support_surfaces: tuple[SupportSurface, ...] = ()
    supported_by: tuple[str, ...] = ()


# --------------------------------------------------------------------------- rotations
def _qnorm(q) -> tuple[float, float, float, float]:
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return tuple(float(v) for v in q)


def quat_axis_angle(axis, angle: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) for a rotation by `angle` radians about `axis`."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    s = math.sin(angle / 2)
    return _qnorm((math.cos(angle / 2), a[0] * s, a[1] * s, a[2] * s))


def quat_mul(q1, q2) -> tuple[float, float, float, float]:
    """Hamilton product q1 ⊗ q2 (apply q2 first, then q1)."""
    w1, x1, y1, z1 = q1
    w2, x2, y2, z2 = q2
    return _qnorm((w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                   w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2))


def quat_to_matrix(q) -> np.ndarray:
    """3×3 rotation matrix of a (w, x, y, z) quaternion."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _quat_from_matrix(m: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = np.trace(m)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = ((m[k, j] - m[j, k]) / s, *v)
    return _qnorm(q)


def quat_z_to(direction) -> tuple[float, float, float, float]:
    """A quaternion turning the local +z axis onto `direction` (for cylinders and capsules)."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    c = float(np.clip(d[2], -1.0, 1.0))
    axis = np.cross([0.0, 0.0, 1.0], d)
    if np.linalg.norm(axis) < 1e-9:
        return IDENTITY_QUAT if c > 0 else (0.0, 1.0, 0.0, 0.0)
    return quat_axis_angle(axis, math.acos(c))


def quat_frame(x_axis, z_hint) -> tuple[float, float, float, float]:
    """Quaternion of the frame whose x axis is `x_axis` and whose z axis is as close to
    `z_hint` as orthogonality allows."""
    x = np.asarray(x_axis, float)
    x = x / np.linalg.norm(x)
    z = np.asarray(z_hint, float)
    z = z - x * (z @ x)
    if np.linalg.norm(z) < 1e-9:
        z = np.cross(x, [1.0, 0.0, 0.0]) if abs(x[0]) < 0.9 else np.cross(x, [0.0, 1.0, 0.0])
    z = z / np.linalg.norm(z)
    y = np.cross(z, x)
    return _quat_from_matrix(np.stack([x, y, z], axis=1))


# --------------------------------------------------------------------------- meshes
def _orient_outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip all faces if the mesh's signed volume is negative (faces built consistently)."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    vol = np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() / 6.0
    return faces if vol > 0 else faces[:, ::-1].copy()


def lathe_mesh(profile, segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Closed surface of revolution about the z axis from a (r, z) profile.

    If the profile starts and ends on the axis (r = 0) it is an open polyline closed by the two
    poles (a solid such as a pot with a recessed top); otherwise it is a closed loop (a ring
    such as a lampshade wall). Returns (vertices (V, 3) float64, faces (F, 3) int32) with
    outward normals.
    """
    prof = np.asarray(profile, float)
    on_axis = prof[:, 0] <= 1e-9
    closed_loop = not (on_axis[0] and on_axis[-1])
    ang = 2 * np.pi * np.arange(segments) / segments
    ca, sa = np.cos(ang), np.sin(ang)
    verts: list[np.ndarray] = []
    index_of: list[int | np.ndarray] = []
    n = 0
    for (r, z), pole in zip(prof, on_axis):
        if pole:
            verts.append(np.array([[0.0, 0.0, z]]))
            index_of.append(n)
            n += 1
        else:
            verts.append(np.stack([r * ca, r * sa, np.full(segments, z)], axis=1))
            index_of.append(np.arange(n, n + segments))
            n += segments
    pairs = [(i, i + 1) for i in range(len(prof) - 1)]
    if closed_loop:
        pairs.append((len(prof) - 1, 0))
    k = np.arange(segments)
    k2 = (k + 1) % segments
    faces = []
    for a, b in pairs:
        A, B = index_of[a], index_of[b]
        if isinstance(A, np.ndarray) and isinstance(B, np.ndarray):
            faces.append(np.stack([A[k], B[k], B[k2]], 1))
            faces.append(np.stack([A[k], B[k2], A[k2]], 1))
        elif isinstance(B, np.ndarray):  # pole → ring
            faces.append(np.stack([np.full(segments, A), B[k], B[k2]], 1))
        elif isinstance(A, np.ndarray):  # ring → pole
            faces.append(np.stack([A[k], np.full(segments, B), A[k2]], 1))
    V = np.concatenate(verts, 0)
    F = np.concatenate(faces, 0).astype(np.int32)
    return V, _orient_outward(V, F).astype(np.int32)


def torus_mesh(major_radius: float, minor_radius: float, arc: float = 2 * np.pi, major_segments: int = 24,
               minor_segments: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A torus (or an arc of one, capped at both ends) around the local z axis, the arc
    starting at angle −arc/2 from +x. Returns (vertices, faces) with outward normals."""
    full = arc >= 2 * np.pi - 1e-9
    n_rings = major_segments if full else major_segments + 1
    th = (np.arange(n_rings) / major_segments) * arc - (0 if full else arc / 2)
    ph = 2 * np.pi * np.arange(minor_segments) / minor_segments
    radial = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], 1)  # (R, 3)
    ring_c = major_radius * radial
    V = (ring_c[:, None, :] + minor_radius * (np.cos(ph)[None, :, None] * radial[:, None, :]
                                              + np.sin(ph)[None, :, None] * np.array([0, 0, 1.0])))
    V = V.reshape(-1, 3)
    idx = np.arange(n_rings * minor_segments).reshape(n_rings, minor_segments)
    j = np.arange(minor_segments)
    j2 = (j + 1) % minor_segments
    faces = []
    ring_pairs = [(i, (i + 1) % n_rings) for i in range(n_rings if full else n_rings - 1)]
    for a, b in ring_pairs:
        faces.append(np.stack([idx[a, j], idx[b, j], idx[b, j2]], 1))
        faces.append(np.stack([idx[a, j], idx[b, j2], idx[a, j2]], 1))
    if not full:
        centres = np.stack([ring_c[0], ring_c[-1]])
        c0, c1 = len(V), len(V) + 1
        V = np.concatenate([V, centres], 0)
        faces.append(np.stack([np.full(minor_segments, c0), idx[0, j], idx[0, j2]], 1))
        faces.append(np.stack([np.full(minor_segments, c1), idx[-1, j2], idx[-1, j]], 1))
    F = np.concatenate(faces, 0).astype(np.int32)
    return V, _orient_outward(V, F).astype(np.int32)


# --------------------------------------------------------------------------- bounds
def part_bounds(part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned bounds (lo, hi) of a part in the asset frame."""
    R = quat_to_matrix(part.quat_wxyz)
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


# --------------------------------------------------------------------------- building helpers
def _lerp(lo: float, hi: float, t: float) -> float:
    return float(lo + (hi - lo) * t)


def _size_draw(rng: np.random.Generator) -> tuple[float, str]:
    """Overall size parameter u ∈ [0, 1] of an instance and its class (thirds of the range)."""
    u = float(rng.random())
    return u, ("small" if u < 1 / 3 else "medium" if u < 2 / 3 else "large")


def _near(rng: np.random.Generator, u: float, spread: float = 0.15) -> float:
    """A dimension parameter correlated with the overall size parameter u."""
    return float(np.clip(u + rng.uniform(-spread, spread), 0.0, 1.0))


def _pick_colour(rng: np.random.Generator, colour: str | None, choices) -> str:
    """The requested colour (validated) or a random plausible one for the category."""
    if colour is None:
        return str(choices[int(rng.integers(len(choices)))])
    tx.colour_rgb(colour)
    return colour


def _rgba(colour, alpha: float = 1.0) -> tuple[float, float, float, float]:
    rgb = tx.colour_rgb(colour) if isinstance(colour, str) else colour
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0, float(alpha))


_NATURAL_WOOD = {"brown": ("walnut", "cherry", "mahogany", "oak"), "beige": ("pine", "ash", "oak")}


class _Draft:
    """Collects parts, materials and support surfaces of one asset in a working frame (z up,
    floor at z = 0, front −y), then moves everything into the asset frame in `finish`."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.parts: list[Part] = []
        self.materials: dict[str, Material] = {}
        self.surfaces: list[SupportSurface] = []

    # materials --------------------------------------------------------------------------
    def material(self, key: str, rgba=(1.0, 1.0, 1.0, 1.0), texture: np.ndarray | None = None,
                 specular: float = 0.3, shininess: float = 0.3) -> str:
        self.materials[key] = Material(name=key, rgba=tuple(float(v) for v in rgba), texture=texture,
                                       texture_kind="cube", specular=specular, shininess=shininess)
        return key

    def flat(self, key: str, colour, specular: float = 0.3, shininess: float = 0.3) -> str:
        return self.material(key, _rgba(colour), None, specular, shininess)

    def wood(self, key: str, colour: str, px: int = 256, vertical_key: str | None = None) -> str:
        """Wood grain tinted toward `colour` (natural species for brown and beige); with
        `vertical_key`, a second material with the grain running vertically (legs, sides)."""
        rng = self.rng
        if colour in _NATURAL_WOOD:
            species = str(rng.choice(_NATURAL_WOOD[colour]))
            strength = 0.35
        else:
            species, strength = "ash", 0.9
        grain = tx.tint(tx.wood_grain(rng, px, species=species, along="x"), colour, strength)
        self.material(key, texture=grain, specular=0.25, shininess=0.35)
        if vertical_key:
            grain_v = tx.tint(tx.wood_grain(rng, px, species=species, along="y"), colour, strength)
            self.material(vertical_key, texture=grain_v, specular=0.25, shininess=0.35)
        return key

    def fabric(self, key: str, colour: str, px: int = 256, weave: str | None = None) -> str:
        tex = tx.tint(tx.fabric_weave(self.rng, px, weave=weave, colour=tx.colour_rgb(colour)), colour, 0.9)
        return self.material(key, texture=tex, specular=0.05, shininess=0.05)

    def textured(self, key: str, texture: np.ndarray, specular: float = 0.3, shininess: float = 0.3) -> str:
        return self.material(key, texture=texture, specular=specular, shininess=shininess)

    # parts ------------------------------------------------------------------------------
    def _add(self, part: Part) -> int:
        if part.material not in self.materials:
            raise KeyError(f"material {part.material!r} not defined")
        self.parts.append(part)
        return len(self.parts) - 1

    def box(self, lo, hi, material: str = "main") -> int:
        """An axis-aligned box from its corners."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        half = (hi - lo) / 2
        if np.any(half <= 0):
            raise ValueError(f"degenerate box {lo} {hi}")
        return self._add(Part("box", tuple(map(float, half)), tuple(map(float, (lo + hi) / 2)), IDENTITY_QUAT,
                              material))

    def box_at(self, centre, half, material: str = "main", quat=IDENTITY_QUAT) -> int:
        return self._add(Part("box", tuple(map(float, half)), tuple(map(float, centre)), _qnorm(quat), material))

    def cylinder(self, centre, radius: float, half_length: float, material: str = "main",
                 quat=IDENTITY_QUAT) -> int:
        return self._add(Part("cylinder", (float(radius), float(half_length)), tuple(map(float, centre)),
                              _qnorm(quat), material))

    def between(self, kind: str, p0, p1, radius: float, material: str = "main") -> int:
        """A cylinder or capsule whose axis runs from p0 to p1."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        d = p1 - p0
        return self._add(Part(kind, (float(radius), float(np.linalg.norm(d) / 2)), tuple(map(float, (p0 + p1) / 2)),
                              quat_z_to(d), material))

    def sphere(self, centre, radius: float, material: str = "main") -> int:
        return self._add(Part("sphere", (float(radius),), tuple(map(float, centre)), IDENTITY_QUAT, material))

    def ellipsoid(self, centre, radii, material: str = "main", quat=IDENTITY_QUAT) -> int:
        return self._add(Part("ellipsoid", tuple(map(float, radii)), tuple(map(float, centre)), _qnorm(quat),
                              material))

    def mesh(self, vertices: np.ndarray, faces: np.ndarray, pos=(0.0, 0.0, 0.0), material: str = "main",
             quat=IDENTITY_QUAT) -> int:
        if len(faces) >= 2000:
            raise ValueError(f"mesh with {len(faces)} faces; keep meshes under 2000")
        return self._add(Part("mesh", (), tuple(map(float, pos)), _qnorm(quat), material,
                              np.asarray(vertices, np.float64), np.asarray(faces, np.int32)))

    def surface(self, z: float, x_range, y_range, clearance: float = math.inf, name: str = "top") -> None:
        self.surfaces.append(SupportSurface(float(z), (float(x_range[0]), float(x_range[1])),
                                            (float(y_range[0]), float(y_range[1])), float(clearance), name))

    # result ------------------------------------------------------------------------------
    def finish(self, category: str, placement: str, attributes: dict, supported_by=()) -> Asset:
        """Translate into the asset frame (bounding box bottom centre at the origin)."""
        lo, hi = asset_bounds(self.parts)
        shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
        parts = tuple(Part(p.kind, p.size, tuple(float(v) for v in np.asarray(p.pos) + shift), p.quat_wxyz,
                           p.material, p.mesh_vertices, p.mesh_faces) for p in self.parts)
        surfaces = tuple(SupportSurface(s.z + float(shift[2]), (s.x_range[0] + float(shift[0]), s.x_range[1] + float(shift[0])),
                                        (s.y_range[0] + float(shift[1]), s.y_range[1] + float(shift[1])), s.clearance, s.name)
                         for s in self.surfaces)
        size = tuple(float(v) for v in hi - lo)
        return Asset(category, parts, dict(self.materials), size, placement, dict(attributes), surfaces,
                     tuple(supported_by))


def _attrs(colour: str, material: str, size: str, colour_part: str, **extra) -> dict:
    return {"colour": colour, "material": material, "size": size, "colour_part": colour_part, **extra}


_ROT_X_90 = quat_axis_angle((1, 0, 0), math.pi / 2)  # local +z → −y (a disc facing the front)


# --------------------------------------------------------------------------- furniture
def _table(rng, colour):
    c = _pick_colour(rng, colour, ("brown", "beige", "black", "white", "grey"))
    u, label = _size_draw(rng)
    W, D = _lerp(0.8, 1.8, _near(rng, u)), _lerp(0.6, 1.0, _near(rng, u))
    H = rng.uniform(0.70, 0.80)
    top_t = rng.uniform(0.03, 0.05)
    style = str(rng.choice(["square_legs", "round_metal_legs", "trestle"]))
    d = _Draft(rng)
    d.wood("main", c, vertical_key="main_v")
    d.box((-W / 2, -D / 2, H - top_t), (W / 2, D / 2, H))
    inset = rng.uniform(0.03, 0.08)
    if style == "square_legs":
        s = rng.uniform(0.045, 0.07)
        apron_h = rng.uniform(0.07, 0.1)
        for sx in (-1, 1):
            for sy in (-1, 1):
                cx, cy = sx * (W / 2 - inset - s / 2), sy * (D / 2 - inset - s / 2)
                d.box((cx - s / 2, cy - s / 2, 0), (cx + s / 2, cy + s / 2, H - top_t), "main_v")
        ax, ay = W / 2 - inset - s / 2, D / 2 - inset - s / 2
        for sy in (-1, 1):
            d.box((-ax, sy * ay - 0.01, H - top_t - apron_h), (ax, sy * ay + 0.01, H - top_t))
        for sx in (-1, 1):
            d.box((sx * ax - 0.01, -ay, H - top_t - apron_h), (sx * ax + 0.01, ay, H - top_t))
    elif style == "round_metal_legs":
        d.flat("legs", str(rng.choice(["black", "grey", "white"])), specular=0.6, shininess=0.6)
        r = rng.uniform(0.018, 0.03)
        for sx in (-1, 1):
            for sy in (-1, 1):
                d.cylinder((sx * (W / 2 - inset - r), sy * (D / 2 - inset - r), (H - top_t) / 2), r, (H - top_t) / 2,
                           "legs")
    else:  # trestle: two end frames and a stretcher
        s = rng.uniform(0.05, 0.08)
        for sx in (-1, 1):
            x = sx * (W / 2 - inset - s / 2)
            d.box((x - s / 2, -D / 2 + inset, 0), (x + s / 2, D / 2 - inset, 0.05), "main")
            d.box((x - s / 2, -s / 2, 0.05), (x + s / 2, s / 2, H - top_t), "main_v")
            d.box((x - s / 2, -D / 2 + inset, H - top_t - 0.05), (x + s / 2, D / 2 - inset, H - top_t), "main")
        d.box((-(W / 2 - inset - s), -0.02, 0.25), (W / 2 - inset - s, 0.02, 0.32))
    m = 0.03
    d.surface(H, (-W / 2 + m, W / 2 - m), (-D / 2 + m, D / 2 - m))
    return d.finish("table", "middle", _attrs(c, "wood", label, "top", style=style))


def _chair(rng, colour):
    c = _pick_colour(rng, colour, ("brown", "beige", "black", "white", "red", "blue", "green", "grey"))
    u, label = _size_draw(rng)
    W, D = _lerp(0.40, 0.50, _near(rng, u)), _lerp(0.40, 0.50, _near(rng, u))
    seat_top = rng.uniform(0.42, 0.48)
    back_h = _lerp(0.35, 0.50, _near(rng, u))
    s = rng.uniform(0.03, 0.045)
    style = str(rng.choice(["wooden", "upholstered"]))
    d = _Draft(rng)
    if style == "wooden":
        d.wood("main", c, px=128, vertical_key="main_v")
        frame, frame_v = "main", "main_v"
        cushion_t = rng.uniform(0.03, 0.05) if rng.random() < 0.5 else 0.0
        seat_t = rng.uniform(0.025, 0.04)
        material = "wood"
    else:
        d.fabric("main", c, px=128)
        leg_colour = str(rng.choice(["brown", "black", "grey"]))
        if leg_colour == "brown":
            d.wood("legs", "brown", px=64, vertical_key="legs_v")
            frame, frame_v = "legs", "legs_v"
        else:
            d.flat("legs", leg_colour, specular=0.6, shininess=0.6)
            frame = frame_v = "legs"
        cushion_t = 0.0
        seat_t = rng.uniform(0.06, 0.09)
        material = "fabric"
    board_top = seat_top - cushion_t
    seat_mat = "main" if style == "upholstered" else frame
    d.box((-W / 2, -D / 2, board_top - seat_t), (W / 2, D / 2, board_top), seat_mat)
    if cushion_t > 0:
        d.fabric("cushion", str(rng.choice(["red", "blue", "green", "beige", "grey"])), px=64)
        d.box((-W / 2 + 0.015, -D / 2 + 0.015, board_top), (W / 2 - 0.015, D / 2 - 0.015, seat_top), "cushion")
    leg_top = board_top - seat_t
    for sx in (-1, 1):
        x = sx * (W / 2 - s / 2)
        d.box((x - s / 2, -D / 2, 0), (x + s / 2, -D / 2 + s, leg_top), frame_v)  # front leg
        d.box((x - s / 2, D / 2 - s, 0), (x + s / 2, D / 2, seat_top + back_h), frame_v)  # back leg + post
    if style == "wooden":
        rail_h = rng.uniform(0.07, 0.14)
        top = seat_top + back_h
        d.box((-W / 2 + s, D / 2 - s * 0.8, top - rail_h), (W / 2 - s, D / 2 - s * 0.2, top), frame)
        n_slats = int(rng.integers(0, 4))
        for i in range(n_slats):
            x = (i + 1) / (n_slats + 1) * (W - 2 * s) - (W / 2 - s)
            d.box((x - 0.012, D / 2 - s * 0.7, seat_top + 0.03), (x + 0.012, D / 2 - s * 0.3, top - rail_h), frame_v)
        if n_slats == 0:
            d.box((-W / 2 + s, D / 2 - s * 0.7, seat_top + 0.05), (W / 2 - s, D / 2 - s * 0.3, seat_top + 0.1), frame)
        if rng.random() < 0.6:  # stretchers
            for sx in (-1, 1):
                x = sx * (W / 2 - s / 2)
                d.box((x - s / 3, -D / 2 + s, 0.14), (x + s / 3, D / 2 - s, 0.17), frame)
    else:
        pad_t = rng.uniform(0.04, 0.07)
        d.box((-W / 2, D / 2 - s - pad_t, seat_top), (W / 2, D / 2 - s * 0.3, seat_top + back_h), "main")
    return d.finish("chair", "floor", _attrs(c, material, label, "frame" if style == "wooden" else "upholstery",
                                              style=style))


def _upholstery(d: _Draft, rng, c: str, px: int = 256) -> str:
    """Fabric (or for some colours sometimes leather) main material; returns its material name."""
    if c in ("brown", "black", "beige", "red") and rng.random() < 0.35:
        d.textured("main", tx.tint(tx.leather(rng, px), c, 0.9), specular=0.4, shininess=0.5)
        return "leather"
    d.fabric("main", c, px=px)
    return "fabric"


def _short_legs(d: _Draft, rng, W: float, D: float, leg_h: float, inset: float, key: str) -> None:
    r = rng.uniform(0.018, 0.03)
    for sx in (-1, 1):
        for sy in (-1, 1):
            d.cylinder((sx * (W / 2 - inset), sy * (D / 2 - inset), leg_h / 2), r, leg_h / 2, key)


def _leg_material(d: _Draft, rng) -> str:
    if rng.random() < 0.6:
        d.wood("legs", str(rng.choice(["brown", "black"])), px=64)
    else:
        d.flat("legs", str(rng.choice(["grey", "black"])), specular=0.7, shininess=0.7)
    return "legs"


def _armchair(rng, colour):
    c = _pick_colour(rng, colour, ("grey", "blue", "green", "red", "beige", "brown", "black", "purple", "yellow",
                                   "orange", "pink"))
    u, label = _size_draw(rng)
    W, D = _lerp(0.70, 0.95, _near(rng, u)), _lerp(0.72, 0.90, _near(rng, u))
    H = _lerp(0.75, 1.0, _near(rng, u))
    seat = rng.uniform(0.40, 0.46)
    leg_h = rng.uniform(0.05, 0.12)
    arm_w, arm_h = rng.uniform(0.10, 0.17), rng.uniform(0.56, 0.66)
    back_t = rng.uniform(0.15, 0.22)
    cush_t = rng.uniform(0.1, 0.14)
    d = _Draft(rng)
    material = _upholstery(d, rng, c)
    legs = _leg_material(d, rng)
    _short_legs(d, rng, W, D, leg_h, 0.06, legs)
    d.box((-W / 2 + arm_w, -D / 2 + 0.02, leg_h), (W / 2 - arm_w, D / 2 - back_t, seat - cush_t))
    d.box((-W / 2 + arm_w + 0.005, -D / 2, seat - cush_t), (W / 2 - arm_w - 0.005, D / 2 - back_t, seat))
    d.box((-W / 2, D / 2 - back_t, leg_h), (W / 2, D / 2, H - back_t / 2))
    d.between("capsule", (-W / 2 + back_t / 2, D / 2 - back_t / 2, H - back_t / 2),
              (W / 2 - back_t / 2, D / 2 - back_t / 2, H - back_t / 2), back_t / 2)
    for sx in (-1, 1):
        x0, x1 = sorted((sx * W / 2, sx * (W / 2 - arm_w)))
        d.box((x0, -D / 2 + 0.01, leg_h), (x1, D / 2 - back_t, arm_h - arm_w / 2))
        xc = (x0 + x1) / 2
        d.between("capsule", (xc, -D / 2 + 0.01 + arm_w / 2, arm_h - arm_w / 2),
                  (xc, D / 2 - back_t, arm_h - arm_w / 2), arm_w / 2)
    m = 0.04
    d.surface(seat, (-W / 2 + arm_w + m, W / 2 - arm_w - m), (-D / 2 + m, D / 2 - back_t - m),
              clearance=arm_h - seat + 0.3, name="seat")
    return d.finish("armchair", "corner", _attrs(c, material, label, "upholstery"))


def _sofa(rng, colour):
    c = _pick_colour(rng, colour, ("grey", "blue", "green", "red", "beige", "brown", "black", "purple", "yellow",
                                   "orange", "pink", "white"))
    u, label = _size_draw(rng)
    W, D = _lerp(1.6, 2.4, _near(rng, u)), _lerp(0.80, 1.0, _near(rng, u))
    H = _lerp(0.75, 0.95, _near(rng, u))
    seat = rng.uniform(0.42, 0.48)
    leg_h = rng.uniform(0.04, 0.12)
    arm_w, arm_h = rng.uniform(0.12, 0.24), rng.uniform(0.56, 0.70)
    back_t = rng.uniform(0.16, 0.24)
    cush_t = rng.uniform(0.12, 0.16)
    back_cush = rng.uniform(0.12, 0.18)
    n_seats = 2 if W < 1.9 else 3
    d = _Draft(rng)
    material = _upholstery(d, rng, c)
    legs = _leg_material(d, rng)
    _short_legs(d, rng, W, D, leg_h, 0.07, legs)
    inner_x = W / 2 - arm_w
    d.box((-inner_x, -D / 2 + 0.02, leg_h), (inner_x, D / 2 - back_t, seat - cush_t))
    cw = (2 * inner_x - 0.01 * (n_seats - 1)) / n_seats
    front_of_back = D / 2 - back_t - back_cush
    for i in range(n_seats):
        x0 = -inner_x + i * (cw + 0.01)
        d.box((x0, -D / 2, seat - cush_t), (x0 + cw, front_of_back, seat))
        d.box((x0 + 0.01, front_of_back, seat), (x0 + cw - 0.01, D / 2 - back_t, H - 0.1))
    d.box((-W / 2, D / 2 - back_t, leg_h), (W / 2, D / 2, H - back_t / 2))
    d.between("capsule", (-W / 2 + back_t / 2, D / 2 - back_t / 2, H - back_t / 2),
              (W / 2 - back_t / 2, D / 2 - back_t / 2, H - back_t / 2), back_t / 2)
    for sx in (-1, 1):
        x0, x1 = sorted((sx * W / 2, sx * inner_x))
        d.box((x0, -D / 2 + 0.01, leg_h), (x1, D / 2 - back_t, arm_h - arm_w / 2))
        xc = (x0 + x1) / 2
        d.between("capsule", (xc, -D / 2 + 0.01 + arm_w / 2, arm_h - arm_w / 2), (xc, D / 2 - back_t, arm_h - arm_w / 2),
                  arm_w / 2)
    m = 0.05
    d.surface(seat, (-inner_x + m, inner_x - m), (-D / 2 + m, front_of_back - m), clearance=H - seat, name="seat")
    return d.finish("sofa", "wall", _attrs(c, material, label, "upholstery", seats=n_seats))


def _bed(rng, colour):
    c = _pick_colour(rng, colour, ("white", "blue", "grey", "beige", "pink", "green", "purple", "red", "yellow"))
    u, label = _size_draw(rng)
    W, L = _lerp(0.9, 1.8, _near(rng, u, 0.1)), _lerp(1.95, 2.15, _near(rng, u))
    frame_h, mat_t = rng.uniform(0.22, 0.32), rng.uniform(0.18, 0.25)
    head_h, head_t = rng.uniform(0.9, 1.25), rng.uniform(0.05, 0.09)
    leg_h = rng.uniform(0.05, 0.12)
    d = _Draft(rng)
    d.fabric("main", c)
    d.wood("frame", str(rng.choice(["brown", "beige", "white", "black", "grey"])), vertical_key="frame_v")
    d.textured("sheet", tx.fabric_weave(rng, 128, weave="plain", colour=(236, 234, 226)), specular=0.05, shininess=0.05)
    foot = rng.uniform(0.03, 0.05) if rng.random() < 0.4 else 0.0
    y0 = -L / 2 + foot
    y_head = L / 2 - head_t
    leg_r = rng.uniform(0.02, 0.03)
    for x in (-W / 2 + 0.06, W / 2 - 0.06):
        for y in (y0 + 0.06, y_head - 0.06):
            d.cylinder((x, y, leg_h / 2), leg_r, leg_h / 2, "frame")
    d.box((-W / 2, y0, leg_h), (W / 2, y_head, frame_h), "frame")
    d.box((-W / 2, y_head, 0), (W / 2, L / 2, head_h), "frame_v")
    if foot:
        d.box((-W / 2, -L / 2, 0), (W / 2, y0, frame_h + rng.uniform(0.1, 0.25)), "frame_v")
    mat_top = frame_h + mat_t
    d.box((-W / 2 + 0.015, y0 + 0.01, frame_h), (W / 2 - 0.015, y_head - 0.005, mat_top), "sheet")
    blanket_end = y0 + (y_head - y0) * rng.uniform(0.62, 0.72)
    d.box((-W / 2 + 0.005, y0 + 0.005, frame_h + mat_t * 0.35), (W / 2 - 0.005, blanket_end, mat_top + 0.03), "main")
    m = 0.05
    d.surface(mat_top, (-W / 2 + m, W / 2 - m), (blanket_end + 0.03, y_head - m), name="mattress")
    return d.finish("bed", "wall", _attrs(c, "fabric", label, "bedding", width="double" if W > 1.3 else "single"))


def _handle(d: _Draft, x: float, z: float, y_front: float, vertical: bool, length: float, key: str = "handle") -> None:
    """A bar handle on a front face at y_front (protruding toward −y)."""
    t = 0.012
    if vertical:
        d.box((x - t / 2, y_front - 0.025, z - length / 2), (x + t / 2, y_front, z + length / 2), key)
    else:
        d.box((x - length / 2, y_front - 0.025, z - t / 2), (x + length / 2, y_front, z + t / 2), key)


def _handle_material(d: _Draft, rng) -> str:
    return d.flat("handle", str(rng.choice(["grey", "black", "yellow"])), specular=0.8, shininess=0.8)


def _fronts(d: _Draft, rng, x0: float, x1: float, z0: float, z1: float, y_front: float, layout: str, n: int,
            key: str = "main_v") -> None:
    """Doors (layout "doors", n side by side) or drawers (layout "drawers", n stacked) with
    handles, as 18 mm panels in front of a carcass face at y_front."""
    gap, t = 0.004, 0.018
    if layout == "doors":
        w = (x1 - x0) / n
        for i in range(n):
            a, b = x0 + i * w + gap / 2, x0 + (i + 1) * w - gap / 2
            d.box((a, y_front - t, z0 + gap), (b, y_front, z1 - gap), key)
            # handle on the edge nearer the middle of the front (the right edge of a single door)
            hx = b - 0.04 if n == 1 or (a + b) / 2 < (x0 + x1) / 2 else a + 0.04
            _handle(d, hx, z0 + (z1 - z0) * 0.6 if z1 - z0 > 1.0 else (z0 + z1) / 2, y_front - t, True,
                    min(0.25, (z1 - z0) * 0.3))
    else:
        h = (z1 - z0) / n
        for i in range(n):
            a, b = z0 + i * h + gap / 2, z0 + (i + 1) * h - gap / 2
            d.box((x0 + gap, y_front - t, a), (x1 - gap, y_front, b), key)
            _handle(d, (x0 + x1) / 2, (a + b) / 2 + h * 0.15, y_front - t, False, min(0.3, (x1 - x0) * 0.35))


def _case_colour(rng, colour):
    return _pick_colour(rng, colour, ("brown", "beige", "white", "black", "grey", "brown", "beige", "blue", "green"))


def _cabinet(rng, colour):
    c = _case_colour(rng, colour)
    u, label = _size_draw(rng)
    W, D = _lerp(0.6, 1.2, _near(rng, u)), _lerp(0.35, 0.55, _near(rng, u))
    H = _lerp(0.7, 1.1, _near(rng, u))
    plinth, top_t = rng.uniform(0.05, 0.1), rng.uniform(0.02, 0.035)
    d = _Draft(rng)
    d.wood("main", c, vertical_key="main_v")
    d.flat("plinth", (50, 45, 40))
    _handle_material(d, rng)
    ft = 0.018
    d.box((-W / 2 + 0.03, -D / 2 + ft + 0.04, 0), (W / 2 - 0.03, D / 2 - 0.02, plinth), "plinth")
    d.box((-W / 2, -D / 2 + ft, plinth), (W / 2, D / 2, H - top_t), "main_v")
    d.box((-W / 2 - 0.01, -D / 2 - 0.005, H - top_t), (W / 2 + 0.01, D / 2, H), "main")
    n_doors = 1 if W < 0.7 else int(rng.choice([2, 2, 3])) if W > 1.0 else 2
    z_doors = H - top_t
    if rng.random() < 0.5:
        dh = rng.uniform(0.12, 0.16)
        w = W / n_doors
        for i in range(n_doors):
            _fronts(d, rng, -W / 2 + i * w, -W / 2 + (i + 1) * w, H - top_t - dh, H - top_t, -D / 2 + ft, "drawers", 1)
        z_doors = H - top_t - dh
    _fronts(d, rng, -W / 2, W / 2, plinth, z_doors, -D / 2 + ft, "doors", n_doors)
    m = 0.03
    d.surface(H, (-W / 2 + m, W / 2 - m), (-D / 2 + m, D / 2 - m))
    return d.finish("cabinet", "wall", _attrs(c, "wood", label, "body", doors=n_doors))


def _nightstand(rng, colour):
    c = _case_colour(rng, colour)
    u, label = _size_draw(rng)
    W, D = _lerp(0.4, 0.55, _near(rng, u)), _lerp(0.35, 0.45, _near(rng, u))
    H = _lerp(0.45, 0.65, _near(rng, u))
    leg_h = rng.uniform(0.08, 0.15) if rng.random() < 0.6 else 0.0
    d = _Draft(rng)
    d.wood("main", c, px=128, vertical_key="main_v")
    _handle_material(d, rng)
    ft = 0.018
    if leg_h:
        for sx in (-1, 1):
            for sy in (-1, 1):
                d.box((sx * (W / 2 - 0.02) - 0.015, sy * (D / 2 - 0.02) - 0.015, 0),
                      (sx * (W / 2 - 0.02) + 0.015, sy * (D / 2 - 0.02) + 0.015, leg_h), "main_v")
    d.box((-W / 2, -D / 2 + ft, leg_h), (W / 2, D / 2, H), "main_v")
    n = int(rng.integers(2, 4))
    if rng.random() < 0.4:  # one drawer above an open niche
        niche_top = H - (H - leg_h) * 0.4
        d.flat("niche", (40, 36, 32))
        d.box((-W / 2 + 0.02, -D / 2 + ft - 0.001, leg_h + 0.02), (W / 2 - 0.02, -D / 2 + ft + 0.002, niche_top - 0.02),
              "niche")
        _fronts(d, rng, -W / 2, W / 2, niche_top, H - 0.005, -D / 2 + ft, "drawers", 1)
    else:
        _fronts(d, rng, -W / 2, W / 2, leg_h + 0.01, H - 0.005, -D / 2 + ft, "drawers", n)
    m = 0.025
    d.surface(H, (-W / 2 + m, W / 2 - m), (-D / 2 + m, D / 2 - m))
    return d.finish("nightstand", "wall", _attrs(c, "wood", label, "body"))


def _wardrobe(rng, colour):
    c = _case_colour(rng, colour)
    u, label = _size_draw(rng)
    W, D = _lerp(0.8, 1.6, _near(rng, u)), _lerp(0.5, 0.62, _near(rng, u))
    H = _lerp(1.8, 2.2, _near(rng, u))
    plinth = rng.uniform(0.06, 0.1)
    d = _Draft(rng)
    d.wood("main", c, vertical_key="main_v")
    d.flat("plinth", (50, 45, 40))
    _handle_material(d, rng)
    ft = 0.018
    d.box((-W / 2 + 0.02, -D / 2 + ft + 0.03, 0), (W / 2 - 0.02, D / 2 - 0.02, plinth), "plinth")
    d.box((-W / 2, -D / 2 + ft, plinth), (W / 2, D / 2, H - 0.04), "main_v")
    d.box((-W / 2 - 0.015, -D / 2 - 0.01, H - 0.04), (W / 2 + 0.015, D / 2, H), "main")
    n_doors = 2 if W < 1.2 else 3
    z_doors = H - 0.04
    if rng.random() < 0.4:
        _fronts(d, rng, -W / 2, W / 2, plinth, plinth + 0.22, -D / 2 + ft, "drawers", 1)
        _fronts(d, rng, -W / 2, W / 2, plinth + 0.22, z_doors, -D / 2 + ft, "doors", n_doors)
    else:
        _fronts(d, rng, -W / 2, W / 2, plinth, z_doors, -D / 2 + ft, "doors", n_doors)
    return d.finish("wardrobe", "wall", _attrs(c, "wood", label, "body", doors=n_doors))


def _shelf(rng, colour):
    c = _case_colour(rng, colour)
    u, label = _size_draw(rng)
    W, D = _lerp(0.6, 1.2, _near(rng, u)), _lerp(0.25, 0.40, _near(rng, u))
    H = _lerp(1.0, 2.0, _near(rng, u, 0.1))
    t, back_t, kick = rng.uniform(0.018, 0.025), 0.008, rng.uniform(0.04, 0.07)
    d = _Draft(rng)
    d.wood("main", c, vertical_key="main_v")
    d.wood("back", c, px=128)
    for sx in (-1, 1):
        x0, x1 = sorted((sx * W / 2, sx * (W / 2 - t)))
        d.box((x0, -D / 2, 0), (x1, D / 2, H), "main_v")
    d.box((-W / 2 + t, D / 2 - back_t, 0), (W / 2 - t, D / 2, H), "back")
    d.box((-W / 2 + t, -D / 2, 0), (W / 2 - t, -D / 2 + t, kick), "main")
    n_levels = max(2, int(round((H - kick) / rng.uniform(0.3, 0.38))))
    boards = [kick + (H - t - kick) * i / n_levels for i in range(n_levels + 1)]  # board bottoms; last is the top
    m = 0.015
    x_range = (-W / 2 + t + m, W / 2 - t - m)
    y_range = (-D / 2 + m, D / 2 - back_t - m)
    for i, zb in enumerate(boards):
        if i == len(boards) - 1:
            d.box((-W / 2, -D / 2, zb), (W / 2, D / 2, zb + t), "main")
            d.surface(zb + t, (-W / 2 + m, W / 2 - m), (-D / 2 + m, D / 2 - m), name="top")
        else:
            d.box((-W / 2 + t, -D / 2, zb), (W / 2 - t, D / 2 - back_t, zb + t), "main")
            d.surface(zb + t, x_range, y_range, clearance=boards[i + 1] - (zb + t), name=f"level_{i}")
    return d.finish("shelf", "wall", _attrs(c, "wood", label, "body", levels=n_levels))


def _desk(rng, colour):
    c = _case_colour(rng, colour)
    u, label = _size_draw(rng)
    W, D = _lerp(1.0, 1.6, _near(rng, u)), _lerp(0.55, 0.8, _near(rng, u))
    H = rng.uniform(0.72, 0.78)
    top_t = rng.uniform(0.025, 0.035)
    style = str(rng.choice(["pedestal", "legs"]))
    d = _Draft(rng)
    d.wood("main", c, vertical_key="main_v")
    _handle_material(d, rng)
    d.box((-W / 2, -D / 2, H - top_t), (W / 2, D / 2, H))
    zt = H - top_t
    if style == "pedestal":
        pw = rng.uniform(0.38, 0.45)
        side = 1 if rng.random() < 0.5 else -1
        x0, x1 = sorted((side * W / 2, side * (W / 2 - pw)))
        ft = 0.018
        d.box((x0, -D / 2 + 0.03 + ft, 0), (x1, D / 2 - 0.03, zt), "main_v")
        _fronts(d, rng, x0, x1, 0.02, zt - 0.005, -D / 2 + 0.03 + ft, "drawers", int(rng.integers(2, 4)))
        ox0, ox1 = sorted((-side * W / 2, -side * (W / 2 - 0.025)))
        d.box((ox0, -D / 2 + 0.03, 0), (ox1, D / 2 - 0.03, zt), "main_v")
        inner0, inner1 = sorted((side * (W / 2 - pw), -side * (W / 2 - 0.025)))
        d.box((inner0, D / 2 - 0.05, zt - 0.35), (inner1, D / 2 - 0.032, zt), "main")
    else:
        leg_kind = str(rng.choice(["wood", "metal"]))
        if leg_kind == "metal":
            d.flat("legs", str(rng.choice(["black", "grey", "white"])), specular=0.6, shininess=0.6)
        s = rng.uniform(0.04, 0.06)
        for sx in (-1, 1):
            for sy in (-1, 1):
                cx, cy = sx * (W / 2 - 0.04 - s / 2), sy * (D / 2 - 0.04 - s / 2)
                d.box((cx - s / 2, cy - s / 2, 0), (cx + s / 2, cy + s / 2, zt), "main_v" if leg_kind == "wood" else "legs")
        d.box((-W / 2 + 0.06, -D / 2 + 0.04, zt - 0.12), (W / 2 - 0.06, -D / 2 + 0.06, zt))  # front apron / drawer
        _handle(d, 0.0, zt - 0.06, -D / 2 + 0.04, False, 0.2)
        d.box((-W / 2 + 0.06, D / 2 - 0.06, zt - 0.3), (W / 2 - 0.06, D / 2 - 0.04, zt))
    m = 0.03
    d.surface(H, (-W / 2 + m, W / 2 - m), (-D / 2 + m, D / 2 - m))
    return d.finish("desk", "wall", _attrs(c, "wood", label, "top", style=style))


def _tv_stand(rng, colour):
    c = _case_colour(rng, colour)
    u, label = _size_draw(rng)
    W, D = _lerp(1.0, 1.8, _near(rng, u)), _lerp(0.35, 0.5, _near(rng, u))
    H = _lerp(0.4, 0.6, _near(rng, u))
    t = 0.02
    leg_h = rng.uniform(0.05, 0.12)
    d = _Draft(rng)
    d.wood("main", c, vertical_key="main_v")
    d.flat("inside", (45, 40, 36))
    _handle_material(d, rng)
    legs = _leg_material(d, rng)
    _short_legs(d, rng, W, D, leg_h, 0.06, legs)
    d.box((-W / 2, -D / 2, leg_h), (W / 2, D / 2, leg_h + t))  # bottom
    d.box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H))  # top
    for sx in (-1, 1):
        x0, x1 = sorted((sx * W / 2, sx * (W / 2 - t)))
        d.box((x0, -D / 2, leg_h + t), (x1, D / 2, H - t), "main_v")
    d.box((-W / 2 + t, D / 2 - 0.01, leg_h + t), (W / 2 - t, D / 2, H - t), "inside")
    # three bays: doors | open | doors (or drawers)
    bay = (W - 2 * t) / 3
    xs = [-W / 2 + t + i * bay for i in range(4)]
    for i in (1, 2):
        d.box((xs[i] - t / 2, -D / 2, leg_h + t), (xs[i] + t / 2, D / 2 - 0.01, H - t), "main_v")
    lay = str(rng.choice(["doors", "drawers"]))
    _fronts(d, rng, xs[0], xs[1] - t / 2, leg_h + t, H - t, -D / 2, lay, 1 if lay == "doors" else 2)
    _fronts(d, rng, xs[2] + t / 2, xs[3], leg_h + t, H - t, -D / 2, lay, 1 if lay == "doors" else 2)
    m = 0.03
    d.surface(H, (-W / 2 + m, W / 2 - m), (-D / 2 + m, D / 2 - m))
    d.surface(leg_h + t, (xs[1] + t / 2 + 0.01, xs[2] - t / 2 - 0.01), (-D / 2 + m, D / 2 - 0.01 - m),
              clearance=H - 2 * t - leg_h, name="level_0")
    return d.finish("tv_stand", "wall", _attrs(c, "wood", label, "body"))


# --------------------------------------------------------------------------- lamps, plants, floor objects
def _shade_ring(r_bottom: float, r_top: float, height: float, z0: float, wall: float = 0.004):
    """A lampshade wall (frustum ring, open at both ends) as a lathe mesh."""
    prof = [(r_bottom, z0), (r_top, z0 + height), (r_top - wall, z0 + height), (r_bottom - wall, z0)]
    return lathe_mesh(prof, 28)


def _lamp_colours():
    return ("white", "beige", "black", "red", "yellow", "grey", "blue", "green", "orange")


def _floor_lamp(rng, colour):
    c = _pick_colour(rng, colour, _lamp_colours())
    u, label = _size_draw(rng)
    H = _lerp(1.4, 1.8, _near(rng, u))
    base_r, pole_r = rng.uniform(0.12, 0.18), rng.uniform(0.01, 0.018)
    rb, rt = rng.uniform(0.18, 0.25), rng.uniform(0.11, 0.17)
    sh = rng.uniform(0.25, 0.35)
    d = _Draft(rng)
    d.fabric("main", c, px=128, weave="plain")
    d.flat("metal", str(rng.choice(["black", "grey", "yellow"])), specular=0.8, shininess=0.8)
    d.flat("bulb", (255, 250, 230), specular=0.1)
    d.cylinder((0, 0, 0.0125), base_r, 0.0125, "metal")
    d.cylinder((0, 0, 0.025 + (H - 0.025 - sh * 0.4) / 2), pole_r, (H - 0.025 - sh * 0.4) / 2, "metal")
    V, F = _shade_ring(rb, rt, sh, 0.0)
    d.mesh(V, F, (0, 0, H - sh), "main")
    d.sphere((0, 0, H - sh * 0.45), min(0.05, rt * 0.5), "bulb")
    return d.finish("floor_lamp", "corner", _attrs(c, "fabric", label, "shade"))


def _table_lamp(rng, colour):
    c = _pick_colour(rng, colour, _lamp_colours())
    u, label = _size_draw(rng)
    H = _lerp(0.35, 0.6, _near(rng, u))
    rb, rt = H * rng.uniform(0.28, 0.36), H * rng.uniform(0.18, 0.25)
    sh = H * rng.uniform(0.35, 0.45)
    d = _Draft(rng)
    d.fabric("main", c, px=128, weave="plain")
    base_col = str(rng.choice(["white", "black", "grey", "blue", "green", "beige"]))
    d.textured("base", tx.ceramic(rng, 128, colour=tx.colour_rgb(base_col)), specular=0.6, shininess=0.6)
    d.flat("metal", "grey", specular=0.8, shininess=0.8)
    base_h = (H - sh) * rng.uniform(0.45, 0.75)
    br = rb * rng.uniform(0.35, 0.55)
    prof = [(0, 0), (br * 0.8, 0), (br, base_h * 0.35), (br * 0.9, base_h * 0.75), (br * 0.35, base_h), (0, base_h)]
    V, F = lathe_mesh(prof, 24)
    d.mesh(V, F, (0, 0, 0), "base")
    stem_top = H - sh * 0.4
    d.cylinder((0, 0, (base_h + stem_top) / 2), 0.008, (stem_top - base_h) / 2, "metal")
    V, F = _shade_ring(rb, rt, sh, 0.0, 0.003)
    d.mesh(V, F, (0, 0, H - sh), "main")
    return d.finish("table_lamp", "support", _attrs(c, "fabric", label, "shade"),
                    supported_by=("desk", "nightstand", "cabinet", "table", "tv_stand"))


def _pot(d: _Draft, rng, c: str, pot_h: float, r_top: float) -> tuple[float, str]:
    """A plant pot (solid with a recessed soil surface); returns (soil height, pot material)."""
    if c in ("orange", "brown") and rng.random() < 0.7:
        d.textured("main", tx.tint(tx.terracotta(rng, 128), c, 0.5), specular=0.1, shininess=0.1)
        material = "terracotta"
    else:
        d.textured("main", tx.tint(tx.ceramic(rng, 128, decorated=rng.random() < 0.4), c, 0.85), specular=0.5,
                   shininess=0.5)
        material = "ceramic"
    d.textured("soil", tx.soil(rng, 64), specular=0.0, shininess=0.0)
    r_bot = r_top * rng.uniform(0.68, 0.85)
    lip = r_top * rng.uniform(0.04, 0.09)
    soil_z = pot_h * 0.86
    prof = [(0, 0), (r_bot, 0), (r_top, pot_h * 0.9), (r_top + lip, pot_h * 0.9), (r_top + lip, pot_h),
            (r_top * 0.95, pot_h), (r_top * 0.95, soil_z), (0, soil_z)]
    V, F = lathe_mesh(prof, 28)
    d.mesh(V, F, (0, 0, 0), "main")
    d.cylinder((0, 0, soil_z + 0.004), r_top * 0.94, 0.004, "soil")
    return soil_z + 0.008, material


def _foliage(d: _Draft, rng, soil_z: float, top_z: float, spread: float, kind: str) -> None:
    """Leaves above a pot: ellipsoid clusters, stems with leaves, upright blades or a small tree."""
    d.textured("leaf", tx.leaf(rng, 128), specular=0.2, shininess=0.3)
    d.textured("leaf2", tx.leaf(rng, 128, colour=tuple(int(v) for v in rng.uniform([30, 80, 25], [90, 150, 70]))),
               specular=0.2, shininess=0.3)
    fh = top_z - soil_z
    if kind == "bush" or kind == "tree":
        if kind == "tree":
            trunk_top = soil_z + fh * 0.55
            d.flat("bark", (96, 70, 48))
            d.between("capsule", (0, 0, soil_z), (0, 0, trunk_top), max(0.01, spread * 0.08), "bark")
            cz, rz, rxy = trunk_top + (top_z - trunk_top) * 0.45, (top_z - trunk_top) * 0.35, spread * 1.1
        else:
            cz, rz, rxy = soil_z + fh * 0.5, fh * 0.32, spread
        n = int(rng.integers(10, 18))
        size = max(rz, rxy * 0.6)
        for i in range(n):
            off = np.clip(rng.normal(0, 1, 3), -2, 2) * np.array([rxy * 0.45, rxy * 0.45, rz * 0.5])
            radii = np.array([rng.uniform(0.35, 0.55), rng.uniform(0.25, 0.4), rng.uniform(0.15, 0.25)]) * size
            q = quat_frame(rng.normal(0, 1, 3), rng.normal(0, 1, 3))
            centre = np.array([off[0], off[1], cz + off[2]])
            d.ellipsoid(centre, radii, "leaf" if i % 2 else "leaf2", q)
            if kind == "bush" and i < 5:  # stems from the soil into the crown
                d.between("capsule", (0.0, 0.0, soil_z), centre, max(0.004, fh * 0.01), "leaf2")
    elif kind == "leafy":
        n = int(rng.integers(6, 11))
        for i in range(n):
            az = 2 * np.pi * (i + rng.uniform(-0.3, 0.3)) / n
            tilt = rng.uniform(0.15, 0.7)
            L = fh * rng.uniform(0.45, 0.75)
            dirv = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
            p0 = np.array([0, 0, soil_z])
            p1 = p0 + dirv * L
            d.between("capsule", p0, p1, max(0.003, fh * 0.008), "leaf2")
            leaf_len = fh * rng.uniform(0.25, 0.4)
            droop = np.array([dirv[0] * 1.6, dirv[1] * 1.6, dirv[2] * 0.4])
            droop /= np.linalg.norm(droop)
            centre = p1 + droop * leaf_len * 0.45
            q = quat_frame(droop, (0, 0, 1))
            d.ellipsoid(centre, (leaf_len / 2, leaf_len * rng.uniform(0.18, 0.28), max(0.004, leaf_len * 0.03)),
                        "leaf", q)
    else:  # spiky: upright blades (snake plant)
        n = int(rng.integers(6, 12))
        for i in range(n):
            h = fh * rng.uniform(0.6, 1.0)
            az = rng.uniform(0, 2 * np.pi)
            r0 = spread * rng.uniform(0, 0.5)
            tilt = rng.uniform(0, 0.25)
            up = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
            base = np.array([r0 * math.cos(az), r0 * math.sin(az), soil_z])
            width_dir = np.array([-math.sin(az + 1.0), math.cos(az + 1.0), 0.0])
            q = quat_frame(width_dir, up)  # x: blade width, z: blade length
            d.ellipsoid(base + up * h / 2, (max(0.01, h * rng.uniform(0.06, 0.1)), max(0.003, h * 0.012), h / 2),
                        "leaf" if i % 2 else "leaf2", q)


def _plant_common(rng, colour, small: bool):
    c = _pick_colour(rng, colour, ("white", "grey", "black", "orange", "brown", "blue", "yellow", "red", "beige",
                                   "green"))
    u, label = _size_draw(rng)
    H = _lerp(0.2, 0.45, u) if small else _lerp(0.6, 1.6, u)
    pot_h = H * (rng.uniform(0.32, 0.45) if small else rng.uniform(0.22, 0.32))
    r_top = pot_h * rng.uniform(0.45, 0.7) if not small else pot_h * rng.uniform(0.5, 0.8)
    kinds = ("bush", "leafy", "spiky") if small else ("bush", "leafy", "spiky", "tree")
    kind = str(rng.choice(kinds))
    d = _Draft(rng)
    soil_z, pot_material = _pot(d, rng, c, pot_h, r_top)
    _foliage(d, rng, soil_z, H, spread=max(r_top * 1.6, H * 0.22), kind=kind)
    return d, c, label, kind, pot_material


def _plant(rng, colour):
    d, c, label, kind, pot_material = _plant_common(rng, colour, small=False)
    return d.finish("plant", "corner", _attrs(c, pot_material, label, "pot", style=kind))


def _plant_small(rng, colour):
    d, c, label, kind, pot_material = _plant_common(rng, colour, small=True)
    return d.finish("plant_small", "support", _attrs(c, pot_material, label, "pot", style=kind),
                    supported_by=("table", "desk", "shelf", "cabinet", "nightstand", "tv_stand"))


def _box(rng, colour):
    c = _pick_colour(rng, colour, ("brown", "brown", "beige"))
    u, label = _size_draw(rng)
    W, D, H = _lerp(0.3, 0.7, _near(rng, u)), _lerp(0.25, 0.5, _near(rng, u)), _lerp(0.2, 0.5, _near(rng, u))
    d = _Draft(rng)
    faces = tx.cardboard_faces(rng, 128, (W, D, H))
    d.textured("main", faces if c == "brown" else tx.tint(faces, c, 0.6), specular=0.05, shininess=0.05)
    d.box((-W / 2, -D / 2, 0), (W / 2, D / 2, H))
    return d.finish("box", "floor", _attrs(c, "cardboard", label, "box"))


def _bin(rng, colour):
    c = _pick_colour(rng, colour, ("grey", "black", "white", "blue", "green", "red"))
    u, label = _size_draw(rng)
    H, rt = _lerp(0.28, 0.45, _near(rng, u)), _lerp(0.11, 0.17, _near(rng, u))
    rb = rt * rng.uniform(0.75, 0.92)
    style = str(rng.choice(["open", "pedal"]))
    d = _Draft(rng)
    if style == "pedal":
        d.textured("main", tx.metal(rng, 128, colour=tx.colour_rgb(c), brushed=c == "grey"), specular=0.8,
                   shininess=0.7)
        rb = rt
        material = "metal"
    else:
        d.textured("main", tx.plastic(rng, 128, colour=tx.colour_rgb(c)), specular=0.4, shininess=0.4)
        material = "plastic"
    th = 0.006
    prof = [(0, 0), (rb, 0), (rt, H), (rt - th, H), (rb - th, th), (0, th)]
    V, F = lathe_mesh(prof, 28)
    d.mesh(V, F, (0, 0, 0))
    if style == "pedal":
        d.flat("lid", "black" if c != "black" else "grey", specular=0.6, shininess=0.6)
        d.cylinder((0, 0, H + 0.012), rt + 0.004, 0.012, "lid")
        d.box((-0.04, -rt - 0.05, 0.0), (0.04, -rt + 0.01, 0.02), "lid")
    return d.finish("bin", "floor", _attrs(c, material, label, "body", style=style))


def _stool(rng, colour):
    c = _pick_colour(rng, colour, ("brown", "black", "white", "red", "grey", "beige", "blue"))
    u, label = _size_draw(rng)
    H = _lerp(0.45, 0.75, _near(rng, u))
    r = _lerp(0.15, 0.2, _near(rng, u))
    seat_t = rng.uniform(0.03, 0.05)
    n_legs = int(rng.choice([3, 4]))
    d = _Draft(rng)
    if rng.random() < 0.5:
        d.wood("main", c, px=128)
        material = "wood"
    else:
        d.fabric("main", c, px=128)
        material = "fabric"
    legs = _leg_material(d, rng)
    d.cylinder((0, 0, H - seat_t / 2), r, seat_t / 2)
    leg_r = rng.uniform(0.012, 0.02)
    top_r, foot_r = r * 0.65, r * rng.uniform(0.95, 1.15)
    for i in range(n_legs):
        a = 2 * np.pi * i / n_legs + np.pi / 4
        p_top = (top_r * math.cos(a), top_r * math.sin(a), H - seat_t)
        p_foot = (foot_r * math.cos(a), foot_r * math.sin(a), leg_r)
        d.between("cylinder", p_foot, p_top, leg_r, legs)
    ring_z = H * rng.uniform(0.28, 0.38)
    t_ring = (ring_z - leg_r) / (H - seat_t - leg_r)
    ring_R = foot_r + (top_r - foot_r) * t_ring
    V, F = torus_mesh(ring_R, leg_r * 0.7, major_segments=32, minor_segments=8)
    d.mesh(V, F, (0, 0, ring_z), legs)
    return d.finish("stool", "floor", _attrs(c, material, label, "seat", legs=n_legs))


def _rug(rng, colour):
    c = _pick_colour(rng, colour, ("red", "blue", "beige", "grey", "green", "purple", "orange", "brown"))
    u, label = _size_draw(rng)
    W = _lerp(1.2, 3.0, _near(rng, u))
    D = min(W, _lerp(0.8, 2.0, _near(rng, u)))
    H = rng.uniform(0.008, 0.015)
    d = _Draft(rng)
    px = 256
    img = tx.patterned_rug(rng, (max(32, int(px * D / W)), px))
    d.textured("main", tx.fit_square(tx.tint(img, c, 0.55), px), specular=0.02, shininess=0.02)
    d.box((-W / 2, -D / 2, 0), (W / 2, D / 2, H))
    return d.finish("rug", "rug", _attrs(c, "fabric", label, "field"))


def _picture(rng, colour):
    c = _pick_colour(rng, colour, ("black", "white", "brown", "yellow", "grey", "beige"))
    u, label = _size_draw(rng)
    W = _lerp(0.3, 1.0, _near(rng, u))
    H = float(np.clip(W * rng.uniform(0.6, 1.4), 0.25, 0.9))
    fw, depth = rng.uniform(0.02, 0.06) * (0.6 + W), rng.uniform(0.02, 0.04)
    d = _Draft(rng)
    if c in ("yellow", "grey") and rng.random() < 0.6:
        d.textured("main", tx.metal(rng, 64, colour=tx.colour_rgb(c)), specular=0.8, shininess=0.8)
        material = "metal"
    else:
        d.wood("main", c, px=128)
        material = "wood"
    mat_w = fw * rng.uniform(0.5, 1.2) if rng.random() < 0.4 else 0.0
    cw, ch = W - 2 * fw - 2 * mat_w, H - 2 * fw - 2 * mat_w
    aspect = ch / cw
    poster = tx.poster(rng, (max(32, int(256 * aspect)), 256) if aspect < 1 else (256, max(32, int(256 / aspect))))
    d.textured("canvas", tx.fit_square(poster, 256), specular=0.1, shininess=0.2)
    y0, y1 = -depth / 2, depth / 2
    d.box((-W / 2, y0, H - fw), (W / 2, y1, H))
    d.box((-W / 2, y0, 0), (W / 2, y1, fw))
    d.box((-W / 2, y0, fw), (-W / 2 + fw, y1, H - fw))
    d.box((W / 2 - fw, y0, fw), (W / 2, y1, H - fw))
    if mat_w:
        d.flat("mat", (238, 236, 228), specular=0.05)
        d.box((-W / 2 + fw, y0 + 0.006, fw), (W / 2 - fw, y1, H - fw), "mat")
        d.box((-cw / 2, y0 + 0.004, fw + mat_w), (cw / 2, y1, H - fw - mat_w), "canvas")
    else:
        d.box((-cw / 2, y0 + 0.006, fw), (cw / 2, y1, H - fw), "canvas")
    return d.finish("picture", "wall_hanging", _attrs(c, material, label, "frame"))


def _clock(rng, colour):
    c = _pick_colour(rng, colour, ("black", "white", "brown", "red", "blue", "grey", "yellow"))
    u, label = _size_draw(rng)
    R = _lerp(0.25, 0.4, _near(rng, u)) / 2
    depth = rng.uniform(0.035, 0.06)
    d = _Draft(rng)
    if c == "brown":
        d.wood("main", c, px=64)
        material = "wood"
    else:
        d.textured("main", tx.plastic(rng, 64, colour=tx.colour_rgb(c)), specular=0.5, shininess=0.5)
        material = "plastic"
    d.textured("dial", tx.clock_dial(rng, 256), specular=0.2, shininess=0.3)
    hand_col = (20, 20, 22) if d.materials["dial"].texture[128, 128].mean() > 128 else (235, 235, 230)
    d.flat("hands", hand_col, specular=0.3)
    d.flat("second", (200, 30, 30), specular=0.3)
    d.cylinder((0, 0, R), R, depth / 2, "main", _ROT_X_90)
    dial_y = -depth / 2 - 0.002
    d.cylinder((0, dial_y, R), R * 0.88, 0.002, "dial", _ROT_X_90)
    hour, minute = rng.uniform(0, 12), rng.uniform(0, 60)
    for length, width, ang, key, dy in ((0.5 * R, 0.05 * R, hour / 12 * 2 * np.pi, "hands", 0.004),
                                        (0.78 * R, 0.035 * R, minute / 60 * 2 * np.pi, "hands", 0.006),
                                        (0.82 * R, 0.012 * R, rng.uniform(0, 2 * np.pi), "second", 0.008)):
        # clockwise from 12 o'clock as seen from the front (−y): direction (sin a, 0, cos a)
        dirv = np.array([math.sin(ang), 0.0, math.cos(ang)])
        centre = np.array([0.0, dial_y - 0.002 - dy, R]) + dirv * length * 0.4
        q = quat_frame(dirv, (0, -1, 0))
        d.box_at(centre, (length / 2, width / 2, 0.0015), key, q)
    d.cylinder((0, dial_y - 0.012, R), 0.04 * R + 0.004, 0.0035, "hands", _ROT_X_90)
    return d.finish("clock", "wall_hanging", _attrs(c, material, label, "rim"))


# --------------------------------------------------------------------------- electronics
def _screen_material(d: _Draft, rng, aspect_hw: float, mode: str | None = None) -> str:
    img = tx.screen(rng, (max(32, int(256 * aspect_hw)), 256), mode=mode)
    return d.textured("screen", tx.fit_square(img, 256), specular=0.5, shininess=0.8)


def _monitor(rng, colour):
    c = _pick_colour(rng, colour, ("black", "black", "grey", "white"))
    u, label = _size_draw(rng)
    sw = _lerp(0.5, 0.7, _near(rng, u))
    shh = sw * 9 / 16
    bezel, hd = rng.uniform(0.008, 0.02), rng.uniform(0.02, 0.04)
    elev = rng.uniform(0.08, 0.15)
    d = _Draft(rng)
    d.textured("main", tx.plastic(rng, 64, colour=tx.colour_rgb(c)), specular=0.5, shininess=0.6)
    _screen_material(d, rng, 9 / 16, mode="desktop")
    bw, bd = rng.uniform(0.2, 0.26), rng.uniform(0.15, 0.2)
    d.box((-bw / 2, -bd / 2, 0), (bw / 2, bd / 2, 0.012))
    nw, nd = rng.uniform(0.04, 0.06), rng.uniform(0.02, 0.03)
    hy1 = 0.02 + hd / 2  # housing back (the neck sits behind it)
    d.box((-nw / 2, hy1 - 0.005, 0.012), (nw / 2, hy1 - 0.005 + nd, elev + shh * 0.6))
    d.box((-sw / 2 - bezel, hy1 - hd, elev), (sw / 2 + bezel, hy1, elev + shh + 2 * bezel))
    d.box((-sw / 2, hy1 - hd - 0.002, elev + bezel), (sw / 2, hy1 - hd, elev + bezel + shh), "screen")
    return d.finish("monitor", "support", _attrs(c, "plastic", label, "housing"), supported_by=("desk", "table"))


def _laptop(rng, colour):
    c = _pick_colour(rng, colour, ("grey", "black", "white", "grey", "blue"))
    u, label = _size_draw(rng)
    W, D = _lerp(0.3, 0.38, _near(rng, u)), _lerp(0.21, 0.26, _near(rng, u))
    base_t, lid_t = rng.uniform(0.014, 0.02), rng.uniform(0.005, 0.008)
    open_deg = rng.uniform(100, 120)
    d = _Draft(rng)
    shell = tx.metal(rng, 64, colour=tx.colour_rgb(c), brushed=c in ("grey", "white"))
    deck = tx.fit_square(tx.keyboard(rng, (int(160 * D / W), 160), colour=tuple(int(v) for v in shell.mean((0, 1)) * 0.8)), 128)
    shell_sq = tx.fit_square(shell, 128)
    d.textured("main", tx.cube_faces(shell_sq, shell_sq, shell_sq, shell_sq, deck, shell_sq), specular=0.6,
               shininess=0.6)
    d.textured("lid", shell, specular=0.6, shininess=0.6)
    _screen_material(d, rng, D / W)
    d.box((-W / 2, -D / 2, 0), (W / 2, D / 2, base_t))
    beta = math.radians(open_deg - 90.0)  # lean back from vertical
    q = quat_axis_angle((1, 0, 0), -beta)
    up = np.array([0.0, math.sin(beta), math.cos(beta)])
    normal = np.array([0.0, -math.cos(beta), math.sin(beta)])  # toward the user
    hinge = np.array([0.0, D / 2 - 0.005, base_t])
    d.box_at(hinge + up * D / 2 - normal * lid_t / 2, (W / 2, lid_t / 2, D / 2), "lid", q)
    d.box_at(hinge + up * D / 2 + normal * 0.0008, (W / 2 - 0.012, 0.0008, D / 2 - 0.015), "screen", q)
    return d.finish("laptop", "support", _attrs(c, "metal", label, "shell"), supported_by=("desk", "table"))


def _tv(rng, colour):
    c = _pick_colour(rng, colour, ("black", "black", "grey"))
    u, label = _size_draw(rng)
    sw = _lerp(0.9, 1.45, _near(rng, u))
    shh = sw * 9 / 16
    bezel, depth = rng.uniform(0.008, 0.02), rng.uniform(0.035, 0.06)
    elev = rng.uniform(0.05, 0.1)
    d = _Draft(rng)
    d.textured("main", tx.plastic(rng, 64, colour=tx.colour_rgb(c)), specular=0.6, shininess=0.7)
    _screen_material(d, rng, 9 / 16, mode="video")
    foot_d = rng.uniform(0.18, 0.26)
    if rng.random() < 0.5:  # two feet
        for sx in (-1, 1):
            x = sx * sw * rng.uniform(0.3, 0.4)
            d.box((x - 0.03, -foot_d / 2, 0), (x + 0.03, foot_d / 2, 0.015))
            d.box((x - 0.015, -0.01, 0.015), (x + 0.015, 0.01, elev + 0.05))
    else:  # pedestal
        d.box((-0.18, -foot_d / 2, 0), (0.18, foot_d / 2, 0.015))
        d.box((-0.04, 0.0, 0.015), (0.04, 0.03, elev + 0.1))
    d.box((-sw / 2 - bezel, -depth / 2, elev), (sw / 2 + bezel, depth / 2, elev + shh + 2 * bezel))
    d.box((-sw / 2, -depth / 2 - 0.002, elev + bezel), (sw / 2, -depth / 2, elev + bezel + shh), "screen")
    return d.finish("tv", "support", _attrs(c, "plastic", label, "housing"), supported_by=("tv_stand", "cabinet"))


# --------------------------------------------------------------------------- small objects
_SMALL_SUPPORTS = ("table", "desk", "cabinet", "shelf", "nightstand", "tv_stand")


def _mug(rng, colour):
    c = _pick_colour(rng, colour, ("white", "red", "blue", "yellow", "green", "black", "orange", "pink", "purple",
                                   "grey"))
    u, label = _size_draw(rng)
    r, H = _lerp(0.035, 0.045, _near(rng, u)), _lerp(0.08, 0.11, _near(rng, u))
    th = 0.005
    d = _Draft(rng)
    d.textured("main", tx.tint(tx.ceramic(rng, 128), c, 0.85), specular=0.6, shininess=0.7)
    prof = [(0, 0), (r * 0.9, 0), (r, 0.008), (r, H), (r - th, H), (r - th, 0.012), (0, 0.012)]
    V, F = lathe_mesh(prof, 28)
    d.mesh(V, F, (0, 0, 0))
    if rng.random() < 0.5:
        d.flat("coffee", (60, 36, 20), specular=0.6, shininess=0.8)
        d.cylinder((0, 0, H * 0.72), r - th - 0.0005, 0.002, "coffee")
    Rh, rh = H * rng.uniform(0.25, 0.32), rng.uniform(0.005, 0.008)
    V, F = torus_mesh(Rh, rh, arc=math.pi * 1.15, major_segments=16, minor_segments=8)
    d.mesh(V, F, (r - 0.004, 0, H * 0.52), "main", _ROT_X_90)
    return d.finish("mug", "support", _attrs(c, "ceramic", label, "body"), supported_by=_SMALL_SUPPORTS)


def _book(rng, colour):
    c = _pick_colour(rng, colour, tuple(tx.colour_names()))
    u, label = _size_draw(rng)
    T, D, H = _lerp(0.015, 0.06, rng.random()), _lerp(0.13, 0.22, _near(rng, u)), _lerp(0.18, 0.30, _near(rng, u))
    d = _Draft(rng)
    cover = np.clip(np.asarray(tx.colour_rgb(c), float) * rng.uniform(0.85, 1.1), 0, 255)
    d.textured("main", tx.book_faces(rng, 128, cover=cover, extents_xyz=(T, D, H)), specular=0.2, shininess=0.2)
    d.box((-T / 2, -D / 2, 0), (T / 2, D / 2, H))
    return d.finish("book", "support", _attrs(c, "paper", label, "cover"),
                    supported_by=("shelf", "table", "desk", "nightstand", "cabinet"))


_VASE_SHAPES = {
    "cylinder": [(0.0, 0.85), (0.08, 1.0), (0.9, 1.0), (1.0, 1.1)],
    "bulb": [(0.0, 0.6), (0.3, 1.0), (0.6, 0.8), (0.82, 0.35), (1.0, 0.45)],
    "amphora": [(0.0, 0.45), (0.2, 0.8), (0.45, 1.0), (0.75, 0.6), (0.9, 0.4), (1.0, 0.55)],
    "cone": [(0.0, 0.5), (1.0, 1.0)],
}


def _vase(rng, colour):
    c = _pick_colour(rng, colour, ("white", "blue", "green", "red", "yellow", "black", "purple", "orange", "pink",
                                   "grey"))
    u, label = _size_draw(rng)
    H = _lerp(0.2, 0.45, _near(rng, u))
    R = H * rng.uniform(0.18, 0.3)
    shape = str(rng.choice(list(_VASE_SHAPES)))
    ctrl = np.array(_VASE_SHAPES[shape])
    ctrl[:, 1] *= rng.uniform(0.9, 1.1, len(ctrl))
    ts = np.linspace(0, 1, 13)
    radius = PchipInterpolator(ctrl[:, 0], ctrl[:, 1])(ts) * R
    th = min(0.005, R * 0.08)
    outer = [(float(rr), float(t * H)) for rr, t in zip(radius, ts)]
    floor_z = 0.012
    inner = [(float(max(rr - th, th)), float(t * H)) for rr, t in zip(radius[::-1], ts[::-1]) if t * H > floor_z]
    prof = [(0.0, 0.0)] + outer + inner + [(float(max(radius[1] - th, th)), floor_z), (0.0, floor_z)]
    V, F = lathe_mesh(prof, 24)
    d = _Draft(rng)
    d.textured("main", tx.tint(tx.ceramic(rng, 128), c, 0.85), specular=0.7, shininess=0.7)
    d.mesh(V, F, (0, 0, 0))
    return d.finish("vase", "support", _attrs(c, "ceramic", label, "body", style=shape), supported_by=_SMALL_SUPPORTS)


def _bottle(rng, colour):
    c = _pick_colour(rng, colour, ("green", "brown", "blue", "white", "red", "orange"))
    u, label = _size_draw(rng)
    H = _lerp(0.2, 0.32, _near(rng, u))
    rb = H * rng.uniform(0.13, 0.18)
    rn = rb * rng.uniform(0.3, 0.42)
    shoulder = H * rng.uniform(0.55, 0.68)
    neck = H * rng.uniform(0.8, 0.88)
    d = _Draft(rng)
    glass = rng.random() < 0.6
    d.textured("main", tx.plastic(rng, 64, colour=tx.colour_rgb(c)), specular=0.9 if glass else 0.5,
               shininess=0.9 if glass else 0.5)
    d.flat("cap", str(rng.choice(["white", "black", "red", "yellow", "grey"])), specular=0.4)
    d.textured("label", tx.fit_square(tx.label(rng, (64, 256)), 128), specular=0.2)
    prof = [(0, 0), (rb * 0.95, 0), (rb, 0.006), (rb, shoulder), (rb * 0.75, (shoulder + neck) / 2 - H * 0.03),
            (rn, neck), (rn, H - 0.02), (0, H - 0.02)]
    V, F = lathe_mesh(prof, 24)
    d.mesh(V, F, (0, 0, 0))
    d.cylinder((0, 0, H - 0.01), rn * 1.15, 0.01, "cap")
    d.cylinder((0, 0, shoulder * 0.5), rb * 1.01, shoulder * 0.25, "label")
    return d.finish("bottle", "support", _attrs(c, "glass" if glass else "plastic", label, "body"),
                    supported_by=("table", "desk", "cabinet", "shelf", "nightstand"))


def _bowl(rng, colour):
    c = _pick_colour(rng, colour, ("white", "blue", "red", "green", "yellow", "beige", "grey", "black"))
    u, label = _size_draw(rng)
    R = _lerp(0.07, 0.14, _near(rng, u))
    H = R * rng.uniform(0.5, 0.75)
    foot, th = R * rng.uniform(0.35, 0.5), min(0.006, R * 0.06)
    ts = np.linspace(0, 1, 8)
    outer = [(float(foot + (R - foot) * math.sin(t * math.pi / 2)), float(t * H)) for t in ts]
    inner = [(float(max(rr - th, th)), z) for rr, z in outer[::-1] if z > th]
    prof = [(0.0, 0.0)] + outer + inner + [(0.0, th)]
    V, F = lathe_mesh(prof, 28)
    d = _Draft(rng)
    d.textured("main", tx.tint(tx.ceramic(rng, 128), c, 0.85), specular=0.6, shininess=0.6)
    d.mesh(V, F, (0, 0, 0))
    if rng.random() < 0.45:  # fruit
        fruit_cols = [(230, 120, 30), (190, 30, 30), (230, 200, 40), (110, 170, 50)]
        for i in range(int(rng.integers(2, 5))):
            fr = R * rng.uniform(0.25, 0.35)
            key = f"fruit{i}"
            d.flat(key, fruit_cols[int(rng.integers(len(fruit_cols)))], specular=0.5, shininess=0.6)
            a = 2 * np.pi * i / 4 + rng.uniform(-0.3, 0.3)
            rr = (R - fr) * 0.5 if i else 0.0
            d.sphere((rr * math.cos(a), rr * math.sin(a), th + fr + (H * 0.15 if i else 0.0)), fr, key)
    return d.finish("bowl", "support", _attrs(c, "ceramic", label, "body"), supported_by=("table", "desk", "cabinet",
                                                                                          "shelf"))


def _pillow(rng, colour):
    c = _pick_colour(rng, colour, tuple(tx.colour_names()))
    u, label = _size_draw(rng)
    W, D = _lerp(0.4, 0.65, _near(rng, u)), _lerp(0.3, 0.45, _near(rng, u))
    T = _lerp(0.1, 0.18, _near(rng, u))
    d = _Draft(rng)
    d.fabric("main", c, px=128)
    re = T * 0.25  # seam: a rounded-rectangle ring of capsules
    d.ellipsoid((0, 0, T / 2), (W / 2 - re * 0.5, D / 2 - re * 0.5, T / 2))  # plump centre
    for sy in (-1, 1):
        d.between("capsule", (-(W / 2 - re), sy * (D / 2 - re), T / 2), (W / 2 - re, sy * (D / 2 - re), T / 2), re)
    for sx in (-1, 1):
        d.between("capsule", (sx * (W / 2 - re), -(D / 2 - re), T / 2), (sx * (W / 2 - re), D / 2 - re, T / 2), re)
    return d.finish("pillow", "support", _attrs(c, "fabric", label, "cover"), supported_by=("sofa", "bed", "armchair"))


# --------------------------------------------------------------------------- registry
_BUILDERS: dict[str, Callable[[np.random.Generator, str | None], Asset]] = {
    "table": _table, "chair": _chair, "armchair": _armchair, "sofa": _sofa, "bed": _bed, "cabinet": _cabinet,
    "nightstand": _nightstand, "wardrobe": _wardrobe, "shelf": _shelf, "desk": _desk, "tv_stand": _tv_stand,
    "floor_lamp": _floor_lamp, "table_lamp": _table_lamp, "plant": _plant, "plant_small": _plant_small,
    "box": _box, "bin": _bin, "stool": _stool, "rug": _rug, "picture": _picture, "clock": _clock,
    "monitor": _monitor, "laptop": _laptop, "tv": _tv, "mug": _mug, "book": _book, "vase": _vase,
    "bottle": _bottle, "bowl": _bowl, "pillow": _pillow,
}
CATEGORIES: tuple[str, ...] = tuple(_BUILDERS)


def make_asset(category: str, rng: np.random.Generator, colour: str | None = None) -> Asset:
    """A new instance of `category` drawn from `rng` (sizes, style, textures); `colour` (a name
    from `textures.colour_names()`) tints the main material, otherwise a plausible colour for the
    category is drawn. The result's attributes record colour, material and size class."""
    try:
        builder = _BUILDERS[category]
    except KeyError:
        raise ValueError(f"unknown category {category!r}; known: {CATEGORIES}") from None
    return builder(rng, colour)


# --------------------------------------------------------------------------- MuJoCo
_GEOM_TYPES = {"box": "mjGEOM_BOX", "cylinder": "mjGEOM_CYLINDER", "sphere": "mjGEOM_SPHERE",
               "capsule": "mjGEOM_CAPSULE", "ellipsoid": "mjGEOM_ELLIPSOID", "mesh": "mjGEOM_MESH"}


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
            tex = spec.add_texture(name=tex_name, type=kind, width=int(img.shape[1]), height=int(img.shape[0]),
                                   nchannel=3)
            tex.data = img.tobytes()
        mat = spec.add_material(name=f"{prefix}/mat/{key}", rgba=list(m.rgba), specular=float(m.specular),
                                shininess=float(m.shininess))
        mat.texrepeat = list(m.texrepeat)
        if tex_name is not None:
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex_name
    names = []
    for i, p in enumerate(asset.parts):
        gname = f"{prefix}/{i}"
        kw = dict(name=gname, type=getattr(mujoco.mjtGeom, _GEOM_TYPES[p.kind]), pos=list(p.pos),
                  quat=list(p.quat_wxyz), material=f"{prefix}/mat/{p.material}")
        if p.kind == "mesh":
            mesh_name = f"{prefix}/mesh/{i}"
            spec.add_mesh(name=mesh_name, uservert=np.asarray(p.mesh_vertices, float).ravel().tolist(),
                          userface=np.asarray(p.mesh_faces, np.int32).ravel().tolist())
            kw["meshname"] = mesh_name
        else:
            kw["size"] = list(p.size) + [0.0] * (3 - len(p.size))
        g = body.add_geom(**kw)
        if group is not None:
            g.group = int(group)
        names.append(gname)
    return names


def render_gallery(path: str, seed: int = 0, tile: int = 320, columns: int = 6, categories=None) -> np.ndarray:
    """Render one tile per category (each framed on its own bounding box) into a grid image
    written to `path` (PNG); returns the RGB image. Needs an OpenGL backend (MUJOCO_GL)."""
    import cv2
    import mujoco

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
    floor_tex = spec.add_texture(name="floor_tex", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                 builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                                 rgb1=[0.55, 0.55, 0.55], rgb2=[0.62, 0.62, 0.62])
    del floor_tex
    fm = spec.add_material(name="floor_mat", texrepeat=[40, 40])
    fm.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    spacing = 8.0
    n = len(categories)
    half = spacing * (n + 1)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half, half, 0.1], material="floor_mat")
    spec.worldbody.add_light(pos=[0, 0, 10], dir=[0.3, 0.5, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                             castshadow=True, diffuse=[0.55, 0.55, 0.55])
    cams = []
    for k, cat in enumerate(categories):
        asset = make_asset(cat, rng)
        ox, oy = (k % columns) * spacing, (k // columns) * spacing
        z0 = 1.4 if asset.placement == "wall_hanging" else 0.0
        body = spec.worldbody.add_body(name=f"a{k}", pos=[ox, oy, z0])
        add_asset_to_body(spec, body, asset, f"a{k}")
        if asset.placement in ("wall_hanging",):
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[ox, oy + asset.size[1] / 2 + 0.01, 1.5],
                                    size=[1.0, 0.01, 1.5], rgba=[0.85, 0.83, 0.8, 1])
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
    grid = np.concatenate([np.concatenate(tiles[i:i + columns], 1) for i in range(0, len(tiles), columns)], 0)
    cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    return grid


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="Render a gallery of all asset categories.")
    ap.add_argument("--gallery", default="/tmp/assets_gallery.png", help="output PNG")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tile", type=int, default=320)
    args = ap.parse_args(argv)
    render_gallery(args.gallery, seed=args.seed, tile=args.tile)
    print(args.gallery)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
