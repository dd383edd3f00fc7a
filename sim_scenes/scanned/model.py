"""The scanned-scene data model: `ScannedScene`, `ScannedInstance`, the category table and box helpers
(the package `sim_scenes.scanned` re-exports all of it; its docstring says what each part is)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from coquad.errors import CoquadError

FORMATS = ("replica", "hm3d", "gltf")

#: Dataset category names (lower case, '-', '_' and spaces alike) → the benchmark's category
#: (sim_scenes.assets.registry.CATEGORIES). The table is documented in docs/GENERATION.md.
CATEGORY_MAP = {
    "table": "table",
    "dining table": "table",
    "coffee table": "table",
    "side table": "table",
    "end table": "table",
    "kitchen table": "table",
    "chair": "chair",
    "office chair": "chair",
    "dining chair": "chair",
    "armchair": "armchair",
    "arm chair": "armchair",
    "sofa": "sofa",
    "couch": "sofa",
    "sofa chair": "armchair",
    "bed": "bed",
    "cabinet": "cabinet",
    "base cabinet": "cabinet",
    "wall cabinet": "cabinet",
    "kitchen cabinet": "cabinet",
    "cupboard": "cabinet",
    "chest of drawers": "cabinet",
    "dresser": "cabinet",
    "nightstand": "nightstand",
    "night stand": "nightstand",
    "bedside table": "nightstand",
    "wardrobe": "wardrobe",
    "closet": "wardrobe",
    "shelf": "shelf",
    "shelves": "shelf",
    "bookshelf": "shelf",
    "bookcase": "shelf",
    "desk": "desk",
    "tv stand": "tv_stand",
    "tv cabinet": "tv_stand",
    "floor lamp": "floor_lamp",
    "table lamp": "table_lamp",
    "desk lamp": "table_lamp",
    "lamp": "table_lamp",
    "plant": "plant",
    "indoor plant": "plant",
    "potted plant": "plant",
    "flowerpot": "plant_small",
    "box": "box",
    "cardboard box": "box",
    "bin": "bin",
    "trash can": "bin",
    "wastebin": "bin",
    "garbage can": "bin",
    "stool": "stool",
    "rug": "rug",
    "mat": "rug",
    "floor mat": "rug",
    "carpet": "rug",
    "picture": "picture",
    "painting": "picture",
    "poster": "picture",
    "frame": "picture",
    "picture frame": "picture",
    "clock": "clock",
    "monitor": "monitor",
    "computer monitor": "monitor",
    "laptop": "laptop",
    "tv": "tv",
    "tv screen": "tv",
    "tv monitor": "tv",
    "television": "tv",
    "mug": "mug",
    "cup": "mug",
    "book": "book",
    "books": "book",
    "vase": "vase",
    "bottle": "bottle",
    "bowl": "bowl",
    "pillow": "pillow",
    "cushion": "pillow",
}
#: Categories that are the room itself: kept as instances (they occlude, they are in the maps)
#: but never a query's target or landmark.
STRUCTURAL = frozenset(
    {"wall", "floor", "ceiling", "stairs", "stair", "beam", "pillar", "column", "roof", "wall panel"}
    | {"unknown", "misc", "other", "objects", "void", "unlabeled", "unlabelled", "structure", "stage"}
)


class ScannedSceneError(CoquadError):
    """A scanned scene that cannot be read: missing files, an unknown layout, undecodable data."""


def normalise_category(name: str) -> str:
    """Lower case, '-', '_' and runs of spaces as one space, no trailing digits ("Chair_02" → "chair")."""
    s = re.sub(r"[\s_\-]+", " ", str(name).strip().lower())
    return re.sub(r"[\s.]*\d+$", "", s).strip()


def map_category(name: str) -> tuple[str, bool]:
    """(the benchmark's category, or the dataset's name with '_' for spaces; whether structural)."""
    n = normalise_category(name)
    if n in CATEGORY_MAP:
        return CATEGORY_MAP[n], False
    return n.replace(" ", "_") or "unknown", n in STRUCTURAL or not n


@dataclass
class ScannedInstance:
    """One labelled object: its id (the dataset's own, > 0), category and box in the world frame.

    `size` is the full extent along the box axes and `yaw` the box's rotation about world z
    (docs/FORMAT.md §9.1, like a procedural room's objects)."""

    id: int
    category: str
    source_category: str
    center: np.ndarray
    size: np.ndarray
    yaw: float
    structural: bool = False
    attributes: dict = field(default_factory=dict)
    parent: int | None = None

    def obb(self) -> tuple[np.ndarray, np.ndarray, float]:
        return np.asarray(self.center, float), np.asarray(self.size, float), float(self.yaw)

    def to_json(self) -> dict:
        return {
            "id": int(self.id),
            "category": self.category,
            "source_category": self.source_category,
            "attributes": dict(self.attributes),
            "structural": bool(self.structural),
            "obb_center": np.asarray(self.center, float).tolist(),
            "obb_size": np.asarray(self.size, float).tolist(),
            "yaw_rad": float(self.yaw),
            "parent": self.parent,
        }


@dataclass
class ScannedScene:
    """A loaded scanned scene (see the module docstring). `lit`: whether the appearance needs
    lights (glTF PBR materials) or has its lighting baked in (Replica's vertex colours, HM3D's
    textures), rendered unlit."""

    name: str
    format: str
    source: str
    visual: object  # trimesh.Scene
    semantic: object  # trimesh.Trimesh
    face_instance: np.ndarray  # (F,) int64 instance id per semantic face, 0 = unlabelled
    instances: list[ScannedInstance]
    lit: bool = False
    #: what the loader converted: the rotation applied to the dataset's coordinates (3×3, row-major)
    R_world_from_file: np.ndarray = field(default_factory=lambda: np.eye(3))

    def by_id(self, i: int) -> ScannedInstance:
        return next(o for o in self.instances if o.id == i)

    def summary(self) -> dict:
        return {
            "format": self.format,
            "source": self.source,
            "instances": len(self.instances),
            "structural": sum(o.structural for o in self.instances),
            "semantic_faces": int(len(self.face_instance)),
            "lit": self.lit,
            "R_world_from_file": np.asarray(self.R_world_from_file).tolist(),
        }


#: Rotation taking a y-up file (glTF's convention, Habitat's world: y up, −z forward) to z up:
#: (x, y, z) → (x, −z, y).
R_ZUP_FROM_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def canonical_yaw(yaw: float) -> float:
    """The same box's yaw in (−π/2, π/2] (a half turn maps a box onto itself)."""
    while yaw > math.pi / 2:
        yaw -= math.pi
    while yaw <= -math.pi / 2:
        yaw += math.pi
    return yaw


def yaw_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The smallest box about world z around `points` (N×3): (centre, full size, yaw).

    The footprint is OpenCV's minimum-area rectangle of the xy points; the z range is the
    points' own."""
    import cv2

    p = np.asarray(points, float)
    if len(p) == 0:
        raise ScannedSceneError("an instance without geometry")
    (cx, cy), (w, h), ang = cv2.minAreaRect(p[:, :2].astype(np.float32))
    z0, z1 = float(p[:, 2].min()), float(p[:, 2].max())
    # one canonical yaw in (−π/2, π/2]: w along the yaw direction
    yaw = canonical_yaw(math.radians(ang))
    return np.array([cx, cy, (z0 + z1) / 2]), np.array([max(w, 1e-3), max(h, 1e-3), max(z1 - z0, 1e-3)]), yaw


def instances_from_faces(
    semantic, face_instance: np.ndarray, categories: dict[int, str], skip_ids=(0,)
) -> list[ScannedInstance]:
    """One ScannedInstance per id present in `face_instance` with a category (`categories`: id →
    the dataset's name), its box `yaw_box` of its faces' vertices."""
    V = np.asarray(semantic.vertices)
    F = np.asarray(semantic.faces)
    out = []
    for i in np.unique(face_instance):
        i = int(i)
        if i in skip_ids or i not in categories:
            continue
        pts = V[np.unique(F[face_instance == i])]
        c, s, yaw = yaw_box(pts)
        cat, structural = map_category(categories[i])
        out.append(ScannedInstance(i, cat, categories[i], c, s, yaw, structural))
    return out
