"""What the category builders share: size and colour draws, materials, and `Draft`, which collects
one asset's parts in a working frame and moves them into the asset frame.

Textures go on as `type="cube"` textures (docs/GENERATION.md, "MuJoCo facts the code relies
on"): a square image on every face of a box, cylinder or mesh, or a 6W×W strip of per-face
images built by `textures.cube_faces`; "2d" textures are only for planes (the room, built in
sim_scenes.build).
"""

from __future__ import annotations

import math

import numpy as np

from coquad.geometry import axis_angle_to_quat_wxyz, matrix_to_quat_wxyz, quats_wxyz_z_to
from sim_scenes import textures as tx
from sim_scenes.assets.model import IDENTITY_QUAT, Asset, Material, Part, SupportSurface, asset_bounds


# --------------------------------------------------------------------------- orientations (w, x, y, z)
def _quat(q) -> tuple[float, float, float, float]:
    """A part's orientation as it is stored: a tuple of four floats (a unit quaternion)."""
    return tuple(float(v) for v in q)  # type: ignore[return-value]


def quat_z_to(direction) -> tuple[float, float, float, float]:
    """The shortest rotation turning the local +z axis onto `direction` (cylinders, capsules)."""
    d = np.asarray(direction, dtype=np.float64)
    return _quat(quats_wxyz_z_to((d / np.linalg.norm(d))[None])[0])


def quat_frame(x_axis, z_hint) -> tuple[float, float, float, float]:
    """The frame whose x axis is `x_axis` and whose z axis is as close to `z_hint` as
    orthogonality allows (leaves, clock hands)."""
    x = np.asarray(x_axis, dtype=np.float64)
    x = x / np.linalg.norm(x)
    z = np.asarray(z_hint, dtype=np.float64)
    z = z - x * (z @ x)
    if np.linalg.norm(z) < 1e-9:
        z = np.cross(x, [1.0, 0.0, 0.0]) if abs(x[0]) < 0.9 else np.cross(x, [0.0, 1.0, 0.0])
    z = z / np.linalg.norm(z)
    y = np.cross(z, x)
    return _quat(matrix_to_quat_wxyz(np.stack([x, y, z], axis=1)))


#: Local +z → −y: a disc facing the front.
ROT_X_90 = _quat(axis_angle_to_quat_wxyz((1.0, 0.0, 0.0), math.pi / 2))


# --------------------------------------------------------------------------- building helpers
def lerp(lo: float, hi: float, t: float) -> float:
    return float(lo + (hi - lo) * t)


def size_draw(rng: np.random.Generator) -> tuple[float, str]:
    """Overall size parameter u ∈ [0, 1] of an instance and its class (thirds of the range)."""
    u = float(rng.random())
    return u, ("small" if u < 1 / 3 else "medium" if u < 2 / 3 else "large")


def near(rng: np.random.Generator, u: float, spread: float = 0.15) -> float:
    """A dimension parameter correlated with the overall size parameter u."""
    return float(np.clip(u + rng.uniform(-spread, spread), 0.0, 1.0))


def pick_colour(rng: np.random.Generator, colour: str | None, choices) -> str:
    """The requested colour (validated) or a random plausible one for the category."""
    if colour is None:
        return str(choices[int(rng.integers(len(choices)))])
    tx.colour_rgb(colour)
    return colour


def colour_rgba(colour, alpha: float = 1.0) -> tuple[float, float, float, float]:
    rgb = tx.colour_rgb(colour) if isinstance(colour, str) else colour
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0, float(alpha))


_NATURAL_WOOD = {"brown": ("walnut", "cherry", "mahogany", "oak"), "beige": ("pine", "ash", "oak")}


class Draft:
    """Collects parts, materials and support surfaces of one asset in a working frame (z up,
    floor at z = 0, front −y), then moves everything into the asset frame in `finish`."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.parts: list[Part] = []
        self.materials: dict[str, Material] = {}
        self.surfaces: list[SupportSurface] = []

    # materials --------------------------------------------------------------------------
    def material(
        self,
        key: str,
        rgba=(1.0, 1.0, 1.0, 1.0),
        texture: np.ndarray | None = None,
        specular: float = 0.3,
        shininess: float = 0.3,
    ) -> str:
        self.materials[key] = Material(
            name=key,
            rgba=tuple(float(v) for v in rgba),
            texture=texture,
            texture_kind="cube",
            specular=specular,
            shininess=shininess,
        )
        return key

    def flat(self, key: str, colour, specular: float = 0.3, shininess: float = 0.3) -> str:
        return self.material(key, colour_rgba(colour), None, specular, shininess)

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
        return self._add(
            Part("box", tuple(map(float, half)), tuple(map(float, (lo + hi) / 2)), IDENTITY_QUAT, material)
        )

    def box_at(self, centre, half, material: str = "main", quat=IDENTITY_QUAT) -> int:
        return self._add(Part("box", tuple(map(float, half)), tuple(map(float, centre)), _quat(quat), material))

    def cylinder(self, centre, radius: float, half_length: float, material: str = "main", quat=IDENTITY_QUAT) -> int:
        return self._add(
            Part("cylinder", (float(radius), float(half_length)), tuple(map(float, centre)), _quat(quat), material)
        )

    def between(self, kind: str, p0, p1, radius: float, material: str = "main") -> int:
        """A cylinder or capsule whose axis runs from p0 to p1."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        d = p1 - p0
        return self._add(
            Part(
                kind,
                (float(radius), float(np.linalg.norm(d) / 2)),
                tuple(map(float, (p0 + p1) / 2)),
                quat_z_to(d),
                material,
            )
        )

    def sphere(self, centre, radius: float, material: str = "main") -> int:
        return self._add(Part("sphere", (float(radius),), tuple(map(float, centre)), IDENTITY_QUAT, material))

    def ellipsoid(self, centre, radii, material: str = "main", quat=IDENTITY_QUAT) -> int:
        return self._add(Part("ellipsoid", tuple(map(float, radii)), tuple(map(float, centre)), _quat(quat), material))

    def mesh(
        self, vertices: np.ndarray, faces: np.ndarray, pos=(0.0, 0.0, 0.0), material: str = "main", quat=IDENTITY_QUAT
    ) -> int:
        if len(faces) >= 2000:
            raise ValueError(f"mesh with {len(faces)} faces; keep meshes under 2000")
        return self._add(
            Part(
                "mesh",
                (),
                tuple(map(float, pos)),
                _quat(quat),
                material,
                np.asarray(vertices, np.float64),
                np.asarray(faces, np.int32),
            )
        )

    def surface(self, z: float, x_range, y_range, clearance: float = math.inf, name: str = "top") -> None:
        self.surfaces.append(
            SupportSurface(
                float(z),
                (float(x_range[0]), float(x_range[1])),
                (float(y_range[0]), float(y_range[1])),
                float(clearance),
                name,
            )
        )

    # result ------------------------------------------------------------------------------
    def finish(self, category: str, placement: str, attributes: dict, supported_by=()) -> Asset:
        """Translate into the asset frame (bounding box bottom centre at the origin)."""
        lo, hi = asset_bounds(self.parts)
        shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
        parts = tuple(
            Part(
                p.kind,
                p.size,
                tuple(float(v) for v in np.asarray(p.pos) + shift),
                p.quat_wxyz,
                p.material,
                p.mesh_vertices,
                p.mesh_faces,
            )
            for p in self.parts
        )
        surfaces = tuple(
            SupportSurface(
                s.z + float(shift[2]),
                (s.x_range[0] + float(shift[0]), s.x_range[1] + float(shift[0])),
                (s.y_range[0] + float(shift[1]), s.y_range[1] + float(shift[1])),
                s.clearance,
                s.name,
            )
            for s in self.surfaces
        )
        size = tuple(float(v) for v in hi - lo)
        return Asset(
            category, parts, dict(self.materials), size, placement, dict(attributes), surfaces, tuple(supported_by)
        )


def attrs(colour: str, material: str, size: str, colour_part: str, **extra) -> dict:
    return {"colour": colour, "material": material, "size": size, "colour_part": colour_part, **extra}


def leg_material(d: Draft, rng) -> str:
    """Wooden or metal legs (material "legs"), for furniture and stools."""
    if rng.random() < 0.6:
        d.wood("legs", str(rng.choice(["brown", "black"])), px=64)
    else:
        d.flat("legs", str(rng.choice(["grey", "black"])), specular=0.7, shininess=0.7)
    return "legs"
