"""The benchmark's 30 object categories and the word a query uses for each (docs/GENERATION.md).

The simulator's asset registry builds exactly these (tests check it), scanned scenes map their
labels onto them, and a method may know them: they are the benchmark's vocabulary, not truth.
"""

from __future__ import annotations

#: The category ids, in the asset registry's order.
CATEGORIES: tuple[str, ...] = tuple(
    "table chair armchair sofa bed cabinet nightstand wardrobe shelf desk tv_stand floor_lamp "
    "table_lamp plant plant_small box bin stool rug picture clock monitor laptop tv mug book vase "
    "bottle bowl pillow".split()
)


def category_word(cat: str) -> str:
    """The word a query uses for a category id: "floor_lamp" → "floor lamp", "plant_small" →
    "small plant"; any other id with "_" read as a space."""
    return "small plant" if cat == "plant_small" else cat.replace("_", " ")
