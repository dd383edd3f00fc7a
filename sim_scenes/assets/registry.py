"""The category registry: `make_asset(category, rng, colour=None)` and `CATEGORIES`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim_scenes.assets import decor, furniture, objects
from sim_scenes.assets.model import Asset

_BUILDERS: dict[str, Callable[[np.random.Generator, str | None], Asset]] = {
    **furniture.BUILDERS,
    **decor.BUILDERS,
    **objects.BUILDERS,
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
