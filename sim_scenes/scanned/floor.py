"""The free floor of a scanned scene, and the scene as the generator's layout.

`ScannedLayout` gives the paired-path planner and the query generator what a procedural
`sim_scenes.layout.Layout` gives them (`objects`, `room`, `occupancy()`, `by_id`,
`category_counts`), computed from the mesh (docs/GENERATION.md, "Scanned scenes"):

1. **Floor height**: the area of up-facing faces (normal z > 0.9) binned by height (2 cm); the
   floor is the lowest bin holding at least 30 % of the largest bin's area (the lowest storey of
   a house, not a large table top).
2. **Walkable cells**: the grid cells (5 cm) that up-facing faces within ±4 cm of the floor
   cover, small holes of the scan closed.
3. **Obstacles**: every surface between 8 cm above the floor and the robot's body height + a
   margin (0.7 m): legs, walls, furniture sides; a table top above it is not one.
4. **Free** = walkable, not an obstacle, and farther than the robot radius (0.3 m) from both.
   The planner keeps the largest connected part, as in a procedural room.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from sim_scenes.layout import GRID_M, ROBOT_RADIUS_M, category_counts
from sim_scenes.scanned.model import ScannedInstance, ScannedScene, ScannedSceneError

FLOOR_NORMAL_Z = 0.9
FLOOR_BIN_M = 0.02
FLOOR_MIN_SHARE = 0.3
FLOOR_BAND_M = 0.04
#: The height slice, above the floor, in which any surface blocks the robot.
OBSTACLE_SLICE_M = (0.08, 0.7)


def _sample_faces(mesh, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points on the given faces, about `spacing` apart (vertices and centroids included, so that
    small faces are never missed)."""
    import trimesh

    if len(faces) == 0:
        return np.zeros((0, 3))
    sub = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)[faces], process=False)
    n = int(min(4_000_000, np.ceil(sub.area / spacing**2)))
    rng = np.random.default_rng(0)  # sampling only fills the grid: a fixed seed keeps it exact run to run
    pts = [sub.vertices, sub.triangles_center]
    if n > 0:
        pts.append(trimesh.sample.sample_surface(sub, n, seed=rng)[0])
    return np.concatenate(pts)


def floor_height(mesh) -> float:
    """The floor's z (step 1 of the module docstring)."""
    n = np.asarray(mesh.face_normals)
    up = n[:, 2] > FLOOR_NORMAL_Z
    if not up.any():
        raise ScannedSceneError("no up-facing surface in the scene: no floor to walk on (is the up axis right?)")
    z = np.asarray(mesh.triangles_center)[up, 2]
    a = np.asarray(mesh.area_faces)[up]
    lo = z.min()
    bins = np.floor((z - lo) / FLOOR_BIN_M).astype(int)
    area = np.bincount(bins, weights=a)
    k = int(np.nonzero(area >= FLOOR_MIN_SHARE * area.max())[0][0])
    sel = bins == k
    return float(np.average(z[sel], weights=a[sel]))


def free_floor(mesh, floor_z: float, res: float = GRID_M, inflate: float = ROBOT_RADIUS_M):
    """(free bool grid (H, W), origin xy of cell (0, 0)'s corner, res, walkable grid)."""
    V = np.asarray(mesh.vertices)
    F = np.asarray(mesh.faces)
    lo, hi = V[:, :2].min(0) - 2 * res, V[:, :2].max(0) + 2 * res
    shape = tuple(np.ceil((hi - lo)[::-1] / res).astype(int))  # rows: y, columns: x

    def mark(pts: np.ndarray) -> np.ndarray:
        g = np.zeros(shape, bool)
        if len(pts):
            c = np.floor((pts[:, :2] - lo) / res).astype(int)
            ok = (c[:, 0] >= 0) & (c[:, 0] < shape[1]) & (c[:, 1] >= 0) & (c[:, 1] < shape[0])
            g[c[ok, 1], c[ok, 0]] = True
        return g

    tri_z = V[F][:, :, 2]
    n = np.asarray(mesh.face_normals)
    c_z = tri_z.mean(1)
    floor_faces = np.nonzero((n[:, 2] > FLOOR_NORMAL_Z) & (np.abs(c_z - floor_z) <= FLOOR_BAND_M))[0]
    walk = mark(_sample_faces(mesh, floor_faces, res / 2))
    walk = ndimage.binary_closing(walk, iterations=2) & ndimage.binary_dilation(walk, iterations=2)
    z0, z1 = floor_z + OBSTACLE_SLICE_M[0], floor_z + OBSTACLE_SLICE_M[1]
    slab = np.nonzero((tri_z.max(1) >= z0) & (tri_z.min(1) <= z1))[0]
    pts = _sample_faces(mesh, slab, res / 2)
    pts = pts[(pts[:, 2] >= z0) & (pts[:, 2] <= z1)]
    blocked = mark(pts)
    ok = walk & ~blocked
    free = ndimage.distance_transform_edt(np.pad(ok, 1))[1:-1, 1:-1] * res > inflate
    return free, lo.astype(float), float(res), walk


@dataclass
class ScannedRoom:
    """What the planner and the summary read of a room (`sim_scenes.layout.Room`'s fields used)."""

    kind: str
    floor_z: float
    bounds: tuple[float, float, float, float]
    height: float
    split_axis: np.ndarray | None = None

    def to_json(self) -> dict:
        return {"kind": self.kind, "floor_z": self.floor_z, "bounds": list(self.bounds), "height": self.height}


@dataclass
class ScannedLayout:
    """A scanned scene as the generator's layout: the non-structural instances are the objects."""

    scene: ScannedScene
    room: ScannedRoom
    objects: list[ScannedInstance] = field(default_factory=list)
    room_type: str = "scanned"
    _grid: tuple | None = None

    @staticmethod
    def from_scene(scene: ScannedScene) -> ScannedLayout:
        mesh = scene.semantic
        fz = floor_height(mesh)
        (x0, y0, _), (x1, y1, z1) = np.asarray(mesh.bounds)
        room = ScannedRoom(f"scanned:{scene.format}", fz, (float(x0), float(x1), float(y0), float(y1)), float(z1 - fz))
        objs = [o for o in scene.instances if not o.structural]
        return ScannedLayout(scene, room, objs, f"scanned:{scene.format}")

    def instance_of_face(self) -> np.ndarray:
        """The semantic faces' instance ids with structure and unlabelled faces as 0 (the room,
        as in a procedural scene's instance maps)."""
        keep = np.array(sorted(o.id for o in self.objects), dtype=np.int64)
        fi = np.asarray(self.scene.face_instance, dtype=np.int64)
        return np.where(np.isin(fi, keep), fi, 0)

    def by_id(self, i: int) -> ScannedInstance:
        return next(o for o in self.objects if o.id == i)

    def category_counts(self) -> dict[str, int]:
        return category_counts(self.objects)

    def occupancy(self, inflate: float = ROBOT_RADIUS_M, res: float = GRID_M):
        """Free-floor grid for a robot: (free bool (H, W), origin xy, res), as `Layout.occupancy`."""
        if self._grid is None or self._grid[0] != (inflate, res):
            free, origin, r, _ = free_floor(self.scene.semantic, self.room.floor_z, res, inflate)
            self._grid = ((inflate, res), (free, origin, r))
        return self._grid[1]
