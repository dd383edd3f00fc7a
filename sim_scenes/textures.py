"""Procedural textures for the simulated split (numpy → uint8 RGB images, H×W×3).

Every generator takes a `numpy.random.Generator` (never the global RNG) and a size: an int for a
square image or `(height, width)`. The images are meant to give feature matchers (SIFT, XFeat)
something to hold on to: a blank wall defeats the registration between the two robots' views, so
even the plain-looking surfaces (painted plaster, plastic) carry stains, mottling and marks that
do not repeat.

How the images are used in MuJoCo (docs/GENERATION.md, "MuJoCo facts the code relies on"):

- walls, floor and ceiling are planes with `type="2d"` textures mapped once per plane; pass a
  non-square `(H, W)` with W/H equal to the surface's aspect and its size in metres (`metres=`)
  so bricks, tiles and planks come out at their real size and unstretched;
- everything else (boxes, cylinders, meshes) uses `type="cube"` textures. A square image is put
  on all six faces, each stretched over its face; `cube_faces()` stacks six square images into
  the 6W×W strip MuJoCo reads as one image per face, in the order +x, −x, +y, −y, +z, −z of the
  geom frame (so the −y image is an asset's front), each given as seen from outside and upright.
  `fit_square()` pre-squeezes an image drawn at a face's true aspect so that the stretch
  restores it.

Families: `wood_grain`, `fabric_weave`, `leather`, `poster`, `patterned_rug`, `wallpaper`
(damask, stripes, tiles, brick, plaster, floral, wainscot), `floor` (parquet, blocks, tiles,
marble, carpet, checker), `metal`, `plastic`, `ceramic`, `terracotta`, `soil`, `leaf`,
`marble`, `cardboard_faces`, `book_faces`, `screen`, `keyboard`, `clock_dial`, `label`.
Colours: `colour_names()` and `tint()`.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "WALLPAPER_FAMILIES",
    "FLOOR_FAMILIES",
    "FABRIC_WEAVES",
    "WOOD_SPECIES",
    "value_noise",
    "colour_names",
    "colour_rgb",
    "tint",
    "fit_square",
    "cube_faces",
    "wood_grain",
    "fabric_weave",
    "leather",
    "poster",
    "patterned_rug",
    "wallpaper",
    "distinct_wall_textures",
    "floor",
    "metal",
    "plastic",
    "ceramic",
    "terracotta",
    "soil",
    "leaf",
    "marble",
    "cardboard_faces",
    "book_faces",
    "screen",
    "keyboard",
    "clock_dial",
    "label",
]

WALLPAPER_FAMILIES = ("damask", "stripes", "tiles", "brick", "plaster", "floral", "wainscot")
FLOOR_FAMILIES = ("parquet", "blocks", "tiles", "marble", "carpet", "checker")
FABRIC_WEAVES = ("plain", "twill", "herringbone", "plaid", "melange", "printed")
# (light early-wood, dark late-wood) RGB
WOOD_SPECIES = {
    "oak": ((200, 160, 112), (134, 94, 56)),
    "walnut": ((128, 86, 54), (64, 40, 24)),
    "cherry": ((176, 100, 64), (108, 54, 32)),
    "pine": ((228, 194, 140), (176, 130, 78)),
    "ash": ((218, 200, 170), (154, 130, 98)),
    "mahogany": ((136, 64, 42), (74, 30, 20)),
}

_COLOURS = {
    "red": (180, 36, 36),
    "green": (50, 135, 70),
    "blue": (40, 82, 172),
    "yellow": (232, 198, 44),
    "white": (236, 234, 228),
    "black": (28, 28, 30),
    "grey": (128, 128, 128),
    "brown": (118, 74, 40),
    "orange": (230, 118, 30),
    "purple": (112, 52, 142),
    "pink": (232, 142, 172),
    "beige": (214, 194, 158),
}

_GLYPHS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"
_FONTS = (
    cv2.FONT_HERSHEY_SIMPLEX,
    cv2.FONT_HERSHEY_DUPLEX,
    cv2.FONT_HERSHEY_COMPLEX,
    cv2.FONT_HERSHEY_TRIPLEX,
    cv2.FONT_HERSHEY_PLAIN,
)


# --------------------------------------------------------------------------- helpers
def _hw(size) -> tuple[int, int]:
    """(height, width) from an int or a (height, width) pair."""
    if isinstance(size, (int, np.integer)):
        return int(size), int(size)
    h, w = size
    return int(h), int(w)


def _u8(img: np.ndarray) -> np.ndarray:
    """Float image in 0..255 → contiguous uint8."""
    return np.ascontiguousarray(np.clip(img, 0, 255).astype(np.uint8))


def _mix(c0, c1, t: np.ndarray) -> np.ndarray:
    """Per-pixel blend of two RGB colours by t ∈ [0, 1] (H, W) → float32 (H, W, 3)."""
    c0 = np.asarray(c0, np.float32)
    c1 = np.asarray(c1, np.float32)
    return c0 + (c1 - c0) * t[..., None].astype(np.float32)


def _jitter_colour(rng: np.random.Generator, rgb, amount: float = 0.08) -> np.ndarray:
    """An RGB colour scaled and shifted a little (float32)."""
    rgb = np.asarray(rgb, np.float32)
    return np.clip(rgb * rng.uniform(1 - amount, 1 + amount) + rng.normal(0, 255 * amount / 3, 3), 0, 255)


def _random_colour(rng: np.random.Generator, sat=(0.3, 0.9), val=(0.3, 0.95)) -> tuple[int, int, int]:
    """A random RGB colour with saturation and value drawn from the given ranges."""
    hsv = np.array([[[rng.uniform(0, 180), rng.uniform(*sat) * 255, rng.uniform(*val) * 255]]], np.float32)
    rgb = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0]
    return tuple(int(c) for c in rgb)


def _palette(rng: np.random.Generator, n: int) -> list[tuple[int, int, int]]:
    """n random colours with well-separated hues (for posters, rugs, plaids)."""
    h0 = rng.uniform(0, 180)
    out = []
    for i in range(n):
        hue = (h0 + i * 180 / n + rng.uniform(-12, 12)) % 180
        hsv = np.array([[[hue, rng.uniform(0.35, 0.95) * 255, rng.uniform(0.3, 0.97) * 255]]], np.float32)
        out.append(tuple(int(c) for c in cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0]))
    rng.shuffle(out)
    return out


def value_noise(
    rng: np.random.Generator, size, cells=4, octaves: int = 4, persistence: float = 0.5, lacunarity: float = 2.0
) -> np.ndarray:
    """Multi-octave value noise, float32 (H, W) rescaled to [0, 1].

    `cells` is the number of lattice cells of the first octave across the image, an int or
    (cells_y, cells_x) (anisotropic: many cells along y and few along x give streaks along x).
    Each further octave multiplies the cell count by `lacunarity` and the amplitude by
    `persistence`; lattice values are upsampled bicubically.
    """
    out_h, out_w = _hw(size)
    cy, cx = (cells, cells) if np.isscalar(cells) else cells
    # smooth noise is computed at a reduced resolution (≥ 4 px per finest cell) and upsampled
    finest = max(cy / out_h, cx / out_w) * lacunarity ** (octaves - 1)
    factor = max(1, int(1 / (4 * finest))) if finest > 0 else 1
    h, w = max(2, -(-out_h // factor)), max(2, -(-out_w // factor))
    total = np.zeros((h, w), np.float32)
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        gy = int(min(h, max(1, round(cy * lacunarity**o))))
        gx = int(min(w, max(1, round(cx * lacunarity**o))))
        grid = rng.random((gy + 1, gx + 1), dtype=np.float32)
        if gy + 1 >= h and gx + 1 >= w:
            layer = grid[:h, :w]
        else:
            layer = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        total += np.float32(amp) * layer
        norm += amp
        amp *= persistence
    if (h, w) != (out_h, out_w):
        total = cv2.resize(total, (out_w, out_h), interpolation=cv2.INTER_LINEAR)
    lo, hi = float(total.min()), float(total.max())
    return (total - lo) * np.float32(1.0 / max(hi - lo, 1e-6))


def _pixel_noise(rng: np.random.Generator, h: int, w: int, sigma: float) -> np.ndarray:
    """Per-pixel gaussian grain (float32, H×W×1) of standard deviation sigma (0..255 units)."""
    return rng.standard_normal((h, w, 1), dtype=np.float32) * np.float32(sigma)


def _weathering(rng: np.random.Generator, img: np.ndarray, strength: float = 0.08) -> np.ndarray:
    """Multiply an image by large-scale unevenness so that repeats are not identical."""
    h, w = img.shape[:2]
    n = value_noise(rng, (h, w), cells=(3, max(3, round(3 * w / h))), octaves=4, persistence=0.6)
    return img * (1 - strength + 2 * strength * n)[..., None]


def _random_text(rng: np.random.Generator, lo: int, hi: int, spaces: bool = True) -> str:
    """A random string of capitals and digits, optionally with word gaps."""
    n = int(rng.integers(lo, hi + 1))
    chars = [(" " if spaces and rng.random() < 0.18 else _GLYPHS[int(rng.integers(len(_GLYPHS)))]) for _ in range(n)]
    return "".join(chars).strip() or "A"


def _put_text_fit(
    img: np.ndarray, text: str, x: int, y: int, width: int, height: int, colour, font, thickness: int = 1
) -> None:
    """Draw text scaled to fit a width×height box whose top-left is (x, y)."""
    (tw, th), base = cv2.getTextSize(text, font, 1.0, thickness)
    scale = min(width / max(tw, 1), height / max(th + base, 1))
    if scale <= 0.05:
        return
    thick = max(1, int(round(thickness * scale)))
    cv2.putText(
        img, text, (int(x), int(y + th * scale)), font, scale, tuple(int(c) for c in colour), thick, cv2.LINE_AA
    )


def _glyph_rows(
    img: np.ndarray, rng: np.random.Generator, x0: int, y0: int, x1: int, y1: int, colour, rows: int | None = None
) -> None:
    """Fill a rectangle with rows of text-like glyphs (a title row, then smaller lines)."""
    bw, bh = x1 - x0, y1 - y0
    if bw < 8 or bh < 6:
        return
    rows = rows or int(rng.integers(2, 7))
    y = y0
    for r in range(rows):
        lh = bh / rows * (1.6 if r == 0 else 1.0) / (1 + 0.6 / rows)
        if y + lh > y1 + 1:
            break
        line_w = int(bw * (rng.uniform(0.55, 1.0) if r else rng.uniform(0.7, 1.0)))
        font = _FONTS[int(rng.integers(len(_FONTS)))]
        _put_text_fit(
            img, _random_text(rng, 4, 16), x0, int(y), line_w, int(lh * 0.8), colour, font, thickness=2 if r == 0 else 1
        )
        y += lh


def fit_square(img: np.ndarray, n: int | None = None) -> np.ndarray:
    """Resize an image drawn at a face's true aspect to n×n (default: its larger side).

    MuJoCo stretches a cube texture's square face image over the whole face, so an image drawn
    at the face's aspect and squeezed to a square here comes out undistorted on the geom.
    """
    h, w = img.shape[:2]
    n = int(n or max(h, w))
    return np.ascontiguousarray(cv2.resize(img, (n, n), interpolation=cv2.INTER_AREA))


def cube_faces(
    px: np.ndarray, nx: np.ndarray, py: np.ndarray, ny: np.ndarray, pz: np.ndarray, nz: np.ndarray
) -> np.ndarray:
    """Stack six face images into MuJoCo's 6W×W cube strip (faces +x, −x, +y, −y, +z, −z).

    Each image is given as it should be seen from outside the geom: the four side faces
    upright (image top toward the geom's +z), the top face seen from above with the image top
    toward +y (an asset's back), the bottom face seen from below with the image top toward −y.
    The rotations MuJoCo's cube mapping applies per face (measured with mujoco 4.0.1 on boxes
    and cylinders) are undone here; faces are resized to the first image's size.
    """
    n = px.shape[0]
    faces = [
        f if f.shape[:2] == (n, n) else cv2.resize(f, (n, n), interpolation=cv2.INTER_AREA)
        for f in (px, nx, py, ny, pz, nz)
    ]
    mapped = [
        np.rot90(faces[0], 1),
        np.rot90(faces[1], -1),
        np.rot90(faces[2], 2),
        faces[3],
        faces[4],
        np.rot90(faces[5], 2),
    ]
    return np.ascontiguousarray(np.concatenate(mapped, axis=0))


# --------------------------------------------------------------------------- colours
def colour_names() -> dict[str, tuple[int, int, int]]:
    """Colour vocabulary of the benchmark: name → representative RGB (0..255)."""
    return dict(_COLOURS)


def colour_rgb(name: str) -> tuple[int, int, int]:
    """RGB (0..255) of a colour name from `colour_names()`; ValueError for an unknown name."""
    try:
        return _COLOURS[name]
    except KeyError:
        raise ValueError(f"unknown colour {name!r}; known: {sorted(_COLOURS)}") from None


def tint(texture: np.ndarray, colour: str | tuple[int, int, int], strength: float = 1.0) -> np.ndarray:
    """Recolour a texture toward a named (or RGB) colour while keeping its pattern.

    The texture's luminance relative to its mean becomes a multiplicative pattern on the target
    colour (an albedo change, like stain or dye); black and white targets are pulled slightly
    toward grey so that the pattern stays visible. `strength` blends between the original (0)
    and the fully tinted (1) image.
    """
    rgb = np.asarray(colour_rgb(colour) if isinstance(colour, str) else colour, np.float32)
    img = texture.astype(np.float32)
    lum = img @ np.array([0.299, 0.587, 0.114], np.float32)
    ratio = lum / max(float(lum.mean()), 1.0)
    target = np.clip(rgb, 40, 222)
    # bright targets: scale the pattern's contrast down rather than clip its highlights
    headroom = 255.0 / float(target.max()) - 1.0
    peak = float(ratio.max()) - 1.0
    if peak > headroom > 0:
        ratio = 1.0 + (ratio - 1.0) * max(0.4, headroom / peak)
    tinted = target * ratio[..., None]
    if strength < 1.0:
        tinted = (1 - strength) * img + strength * tinted
    return _u8(tinted)


# --------------------------------------------------------------------------- wood, fabric, leather
def _grain_value(
    rng: np.random.Generator,
    h: int,
    w: int,
    along: str,
    ring_freq: float,
    phase: np.ndarray | float = 0.0,
    knots: int = 0,
) -> np.ndarray:
    """Wood ring profile in [0, 1] (H, W): rings run along the x (`along="x"`) or y axis."""
    if along == "x":
        across = np.linspace(0, 1, h, dtype=np.float32)[:, None]
        warp = value_noise(rng, (h, w), cells=(2, 3), octaves=3)
    else:
        across = np.linspace(0, 1, w, dtype=np.float32)[None, :]
        warp = value_noise(rng, (h, w), cells=(3, 2), octaves=3)
    v = across * ring_freq + (warp - 0.5) * rng.uniform(1.0, 2.5) + phase
    if knots:
        yy = np.linspace(0, 1, h, dtype=np.float32)[:, None]
        xx = np.linspace(0, 1, w, dtype=np.float32)[None, :]
        for _ in range(knots):
            ky, kx = rng.random(2)
            s_across = rng.uniform(0.015, 0.04)
            s_along = s_across * rng.uniform(2.0, 4.0)
            sy, sx = (s_across, s_along) if along == "x" else (s_along, s_across)
            v = v + rng.uniform(0.8, 2.0) * np.exp(-(((xx - kx) / sx) ** 2 + ((yy - ky) / sy) ** 2))
    ring = v - np.floor(v)
    return ring**2.5


def _fibre_noise(rng: np.random.Generator, h: int, w: int, along: str) -> np.ndarray:
    """Fine streaks running along the grain, [0, 1]."""
    if along == "x":
        return value_noise(rng, (h, w), cells=(max(4, h // 3), 3), octaves=2, persistence=0.5)
    return value_noise(rng, (h, w), cells=(3, max(4, w // 3)), octaves=2, persistence=0.5)


def wood_grain(
    rng: np.random.Generator, size=256, species: str | None = None, along: str = "x", planks: int = 0
) -> np.ndarray:
    """Wood: warped growth rings, fibres along the grain, a few knots; optional planks.

    `along` is the image axis the grain runs along ("x" = horizontal). With `planks > 0` the
    image is cut across the grain into that many boards, each with its own ring phase and tone
    and a dark seam between boards.
    """
    h, w = _hw(size)
    species = species or str(rng.choice(list(WOOD_SPECIES)))
    light, dark = (_jitter_colour(rng, c, 0.06) for c in WOOD_SPECIES[species])
    phase: np.ndarray | float = 0.0
    tone = None
    seams = None
    if planks > 0:
        n_across = h if along == "x" else w
        edges = np.sort(rng.uniform(0, 1, planks - 1)) if planks > 1 else np.zeros(0)
        edges = np.round(np.linspace(0, 1, planks + 1)[1:-1] * 0.6 * n_across + edges * 0.4 * n_across).astype(int)
        board = np.searchsorted(edges, np.arange(n_across), side="right")
        board_phase = rng.uniform(0, 10, planks).astype(np.float32)[board]
        board_tone = rng.uniform(0.85, 1.12, planks).astype(np.float32)[board]
        seam = np.zeros(n_across, np.float32)
        seam[np.clip(edges, 0, n_across - 1)] = 1.0
        if along == "x":
            phase, tone, seams = board_phase[:, None], board_tone[:, None], seam[:, None]
        else:
            phase, tone, seams = board_phase[None, :], board_tone[None, :], seam[None, :]
    ring_freq = rng.uniform(16, 32) * (2 if planks else 1)
    ring = _grain_value(rng, h, w, along, ring_freq, phase, knots=int(rng.integers(1, 4)))
    fibre = _fibre_noise(rng, h, w, along)
    low = value_noise(rng, (h, w), cells=3, octaves=2)
    t = np.clip(0.5 * ring + 0.32 * fibre + 0.18 * low, 0, 1)
    img = _mix(light, dark, t)
    if tone is not None:
        img = img * tone[..., None]
        img = img * (1 - 0.55 * seams)[..., None]
    img += _pixel_noise(rng, h, w, 3.0)
    return _u8(img)


def fabric_weave(rng: np.random.Generator, size=256, weave: str | None = None, colour=None) -> np.ndarray:
    """Woven fabric: threads over/under (plain, twill, herringbone), tartan plaids, heathered
    melange or a printed pattern, with thread-level slubs and low-frequency mottling."""
    h, w = _hw(size)
    weave = weave or str(rng.choice(FABRIC_WEAVES))
    base = np.asarray(colour if colour is not None else _random_colour(rng, (0.2, 0.7), (0.35, 0.85)), np.float32)
    p = int(rng.integers(2, 5))  # thread width in pixels
    x = np.arange(w)
    y = np.arange(h)
    tx, ty = x // p, y // p
    if weave == "twill":
        over = ((tx[None, :] + ty[:, None]) % 4) < 2
    elif weave == "herringbone":
        band = (tx // 6) % 2
        sgn = np.where(band == 0, 1, -1)
        over = ((tx[None, :] * sgn[None, :] + ty[:, None]) % 4) < 2
    else:
        over = ((tx[None, :] + ty[:, None]) % 2) == 0
    # thread cross-section shading along each thread
    prof_x = (0.75 + 0.25 * np.sin(np.pi * ((x % p) + 0.5) / p)).astype(np.float32)
    prof_y = (0.75 + 0.25 * np.sin(np.pi * ((y % p) + 0.5) / p)).astype(np.float32)
    slub_x = rng.normal(1.0, 0.05, tx.max() + 1).astype(np.float32)[tx]
    slub_y = rng.normal(1.0, 0.05, ty.max() + 1).astype(np.float32)[ty]
    warp_shade = prof_y[:, None] * slub_x[None, :]  # warp threads run along y
    weft_shade = prof_x[None, :] * slub_y[:, None]
    shade = np.where(over, warp_shade, weft_shade * 0.93)
    if weave == "plaid":
        cols = [base] + [np.asarray(c, np.float32) for c in _palette(rng, int(rng.integers(2, 4)))]
        widths = rng.integers(2, 14, int(rng.integers(4, 8))) * p
        seq = np.concatenate([widths, widths[::-1]])
        stripe_of = np.repeat(np.arange(len(seq)) % len(cols), seq)
        colour_ids = rng.permutation(len(cols))
        stripe_col = np.stack(cols)[colour_ids[stripe_of % len(cols)]]
        period = len(stripe_col)
        warp_col = stripe_col[x % period]  # (W, 3)
        weft_col = stripe_col[y % period]  # (H, 3)
        img = np.where(over[..., None], warp_col[None, :, :], weft_col[:, None, :]) * shade[..., None]
    elif weave == "melange":
        c2 = _jitter_colour(rng, base * rng.uniform(0.6, 1.3), 0.1)
        fleck = rng.random((h, w)) < 0.45
        img = np.where(fleck[..., None], c2, base) * shade[..., None]
        img = cv2.GaussianBlur(img, (0, 0), 0.6)
    else:
        img = base * shade[..., None]
    if weave == "printed":
        over_img = _u8(img)
        motif_col = _palette(rng, 2)
        n = int(h * w / rng.uniform(900, 2500))
        for _ in range(n):
            cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
            r = int(rng.integers(max(2, h // 60), max(3, h // 18)))
            kind = rng.integers(3)
            col = motif_col[int(rng.integers(2))]
            if kind == 0:
                cv2.circle(over_img, (cx, cy), r, col, -1, cv2.LINE_AA)
            elif kind == 1:
                for k in range(5):
                    a = 2 * np.pi * k / 5
                    cv2.circle(
                        over_img,
                        (int(cx + r * np.cos(a)), int(cy + r * np.sin(a))),
                        max(1, r // 2),
                        col,
                        -1,
                        cv2.LINE_AA,
                    )
            else:
                cv2.ellipse(
                    over_img, (cx, cy), (r, max(1, r // 3)), float(rng.uniform(0, 180)), 0, 360, col, -1, cv2.LINE_AA
                )
        img = over_img.astype(np.float32) * (0.85 + 0.15 * shade[..., None])
    mottle = value_noise(rng, (h, w), cells=6, octaves=3)
    img = img * (0.86 + 0.28 * mottle)[..., None] + _pixel_noise(rng, h, w, 4.0)
    return _u8(img)


def leather(rng: np.random.Generator, size=256, colour=None) -> np.ndarray:
    """Leather: pebbled grain (cellular wrinkles), creases and a soft sheen gradient."""
    h, w = _hw(size)
    base = np.asarray(colour if colour is not None else WOOD_SPECIES["walnut"][0], np.float32)
    pebble = value_noise(rng, (h, w), cells=max(8, h // 6), octaves=2)
    pebble = np.abs(pebble - 0.5) * 2
    crease = value_noise(rng, (h, w), cells=5, octaves=4)
    crease = np.clip(1 - np.abs(crease - 0.5) * 40, 0, 1)
    sheen = value_noise(rng, (h, w), cells=2, octaves=2)
    t = 0.82 + 0.16 * pebble - 0.08 * crease + 0.16 * (sheen - 0.5)
    return _u8(base * t[..., None] + _pixel_noise(rng, h, w, 2.0))


# --------------------------------------------------------------------------- posters, rugs
def poster(rng: np.random.Generator, size=256) -> np.ndarray:
    """A distinct poster / painting: a background gradient or landscape, then random shapes,
    stripes, blobs and rows of glyphs. No two seeds give the same picture."""
    h, w = _hw(size)
    cols = _palette(rng, 5)
    style = int(rng.integers(3))
    yy = np.linspace(0, 1, h, dtype=np.float32)[:, None]
    xx = np.linspace(0, 1, w, dtype=np.float32)[None, :]
    if style == 0:  # landscape: sky gradient, ridge lines, a sun
        sky = _mix(cols[0], cols[1], np.broadcast_to(yy, (h, w)))
        img = sky
        for k in range(int(rng.integers(2, 4))):
            ridge = value_noise(rng, (1, w), cells=(1, int(rng.integers(3, 9))), octaves=3)[0]
            level = 0.4 + 0.18 * k + 0.25 * (ridge - 0.5)
            col = _jitter_colour(rng, cols[2 + k % 3], 0.2) * (0.9 - 0.15 * k)
            img = np.where((yy > level[None, :])[..., None], col, img)
        img = _u8(img + _pixel_noise(rng, h, w, 3.0))
        cv2.circle(
            img,
            (int(rng.uniform(0.1, 0.9) * w), int(rng.uniform(0.1, 0.35) * h)),
            int(rng.uniform(0.05, 0.12) * min(h, w)),
            tuple(int(c) for c in cols[4]),
            -1,
            cv2.LINE_AA,
        )
    else:  # abstract: gradient + blobs
        ang = rng.uniform(0, 2 * np.pi)
        t = np.clip((xx * np.cos(ang) + yy * np.sin(ang)) * 0.7 + 0.15, 0, 1)
        img = _mix(cols[0], cols[1], t)
        blob = value_noise(rng, (h, w), cells=3, octaves=3)
        thr = rng.uniform(0.55, 0.7)
        img = np.where((blob > thr)[..., None], np.asarray(cols[2], np.float32), img)
        img = _u8(img + _pixel_noise(rng, h, w, 3.0))
    s = min(h, w)
    for _ in range(int(rng.integers(4, 12))):
        col = tuple(int(c) for c in cols[int(rng.integers(len(cols)))])
        kind = int(rng.integers(5))
        cx, cy = int(rng.uniform(0, w)), int(rng.uniform(0, h))
        r = int(rng.uniform(0.04, 0.22) * s)
        fill = -1 if rng.random() < 0.7 else max(1, s // 100)
        if kind == 0:
            cv2.circle(img, (cx, cy), r, col, fill, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(img, (cx - r, cy - r // 2), (cx + r, cy + r // 2), col, fill, cv2.LINE_AA)
        elif kind == 2:
            n = int(rng.integers(3, 7))
            ang0 = rng.uniform(0, 2 * np.pi)
            pts = np.array(
                [
                    [cx + r * np.cos(ang0 + 2 * np.pi * i / n), cy + r * np.sin(ang0 + 2 * np.pi * i / n)]
                    for i in range(n)
                ],
                np.int32,
            )
            if fill < 0:
                cv2.fillPoly(img, [pts], col, cv2.LINE_AA)
            else:
                cv2.polylines(img, [pts], True, col, fill, cv2.LINE_AA)
        elif kind == 3:  # band of stripes
            k = int(rng.integers(3, 8))
            bw = max(2, r // k)
            for i in range(k):
                x0 = cx - r + 2 * i * bw
                cv2.rectangle(img, (x0, cy - r), (x0 + bw, cy + r), col, -1)
        else:  # star
            n = int(rng.integers(5, 9))
            pts = []
            for i in range(2 * n):
                rr = r if i % 2 == 0 else r * 0.45
                a = np.pi * i / n
                pts.append([cx + rr * np.cos(a), cy + rr * np.sin(a)])
            cv2.fillPoly(img, [np.array(pts, np.int32)], col, cv2.LINE_AA)
    # glyph rows: a title block and maybe a caption
    ink = tuple(int(c) for c in (cols[3] if rng.random() < 0.5 else (20, 20, 20)))
    tx0, tx1 = int(rng.uniform(0.05, 0.2) * w), int(rng.uniform(0.75, 0.95) * w)
    if rng.random() < 0.5:
        ty0 = int(rng.uniform(0.04, 0.1) * h)
        ty1 = ty0 + int(rng.uniform(0.12, 0.25) * h)
    else:
        ty1 = int(rng.uniform(0.9, 0.96) * h)
        ty0 = ty1 - int(rng.uniform(0.12, 0.25) * h)
    _glyph_rows(img, rng, tx0, ty0, tx1, ty1, ink, rows=int(rng.integers(1, 4)))
    return img


def patterned_rug(rng: np.random.Generator, size=256) -> np.ndarray:
    """A rug: nested borders with repeating motifs, a field pattern (medallion, lattice, kilim
    stripes or dots), wear and pile noise. Draw at the rug's aspect (H = depth, W = width)."""
    h, w = _hw(size)
    cols = [np.asarray(c, np.float32) for c in _palette(rng, 5)]
    field, border, acc1, acc2, light = cols
    if rng.random() < 0.5:  # classic deep field
        field = field * 0.55
    light = 0.5 * light + 0.5 * np.array([235, 225, 200], np.float32)
    u = (np.arange(w, dtype=np.float32)[None, :] + 0.5) / w
    v = (np.arange(h, dtype=np.float32)[:, None] + 0.5) / h
    # distances to the edges in a common unit (fraction of the shorter side)
    s = min(h, w)
    du = np.minimum(u, 1 - u) * w / s
    dv = np.minimum(v, 1 - v) * h / s
    d_edge = np.minimum(du, dv)
    along = np.where(du < dv, v * h / s, u * w / s)
    b0 = rng.uniform(0.06, 0.1)
    b1 = b0 + rng.uniform(0.015, 0.03)
    b2 = b1 + rng.uniform(0.04, 0.08)
    img = np.empty((h, w, 3), np.float32)
    img[:] = field
    # field pattern
    fu, fv = u * w / s, v * h / s
    family = int(rng.integers(4))
    if family == 0:  # medallion + corner quarters
        for cx, cy, scale in [(w / s / 2, h / s / 2, 1.0)]:
            r = np.sqrt((fu - cx) ** 2 + (fv - cy) ** 2)
            th = np.arctan2(fv - cy, fu - cx)
            k = int(rng.integers(6, 13))
            R = rng.uniform(0.18, 0.3) * scale
            star = r < R * (0.75 + 0.25 * np.cos(k * th))
            img[star] = acc1
            img[r < R * 0.55] = light
            img[r < R * 0.35 * (0.8 + 0.2 * np.cos(k * th + np.pi))] = acc2
            img[r < R * 0.12] = border
        lat = (np.abs(((fu * 6) % 1) - 0.5) + np.abs(((fv * 6) % 1) - 0.5)) < 0.12
        img[lat & (img == field).all(-1)] = 0.7 * field + 0.3 * acc2
    elif family == 1:  # diamond lattice
        n = rng.uniform(4, 9)
        a = np.abs(((fu * n) % 1) - 0.5) + np.abs(((fv * n) % 1) - 0.5)
        img[(a > 0.42) & (a < 0.5)] = acc1
        img[a < 0.18] = acc2
        img[a < 0.07] = light
    elif family == 2:  # kilim bands with triangles
        n = int(rng.integers(5, 12))
        band = np.floor(fv * n)
        frac = (fv * n) % 1
        tri = np.abs(((fu * n * 1.5) % 1) - 0.5) * 2 < frac
        bc = [acc1, acc2, light, border]
        for i in range(n + 1):
            m = (band == i) & tri
            img[m] = bc[i % 4]
    else:  # scattered dots / rosettes
        n = rng.uniform(7, 14)
        cu, cv_ = (fu * n) % 1 - 0.5, (fv * n) % 1 - 0.5
        offset = (np.floor(fv * n) % 2) * 0.5
        cu = (fu * n + offset) % 1 - 0.5
        rr = np.sqrt(cu**2 + cv_**2)
        img[rr < 0.22] = acc1
        img[rr < 0.1] = light
    # borders (drawn over the field)
    outer = d_edge < b0
    img[outer] = border
    motif = (np.abs(((along / b0 * 0.8) % 1) - 0.5) * 2 + np.abs(d_edge / b0 - 0.5) * 2) < 0.8
    img[outer & motif] = acc1
    img[outer & motif & ((np.abs(((along / b0 * 0.8) % 1) - 0.5) * 2 + np.abs(d_edge / b0 - 0.5) * 2) < 0.35)] = light
    img[(d_edge >= b0) & (d_edge < b1)] = light
    inner = (d_edge >= b1) & (d_edge < b2)
    img[inner] = acc2
    zig = np.abs(((along / (b2 - b1)) % 1) - 0.5) * 2
    img[inner & (np.abs((d_edge - b1) / (b2 - b1) - zig) < 0.18)] = border
    img[(d_edge >= b2) & (d_edge < b2 + 0.008)] = light
    img[d_edge < 0.012] = border * 0.7
    wear = value_noise(rng, (h, w), cells=4, octaves=4)
    img = img * (0.85 + 0.25 * wear)[..., None] + _pixel_noise(rng, h, w, 7.0)
    return _u8(img)


# --------------------------------------------------------------------------- walls
def _scale_px(h: int, w: int, metres) -> float:
    """Pixels per metre for an image spanning `metres` = (height_m, width_m) (default 2.8 m tall)."""
    if metres is None:
        return h / 2.8
    mh, mw = metres
    return 0.5 * (h / mh + w / mw)


def _stains_and_marks(rng: np.random.Generator, img: np.ndarray, amount: float = 1.0) -> np.ndarray:
    """Unique, non-repeating detail for walls: faint stains, scuffs and hairline cracks."""
    h, w = img.shape[:2]
    stain = value_noise(rng, (h, w), cells=(4, max(4, round(4 * w / h))), octaves=4, persistence=0.55)
    thr = rng.uniform(0.68, 0.78)
    m = np.clip((stain - thr) * np.float32(0.28 * amount / (1 - thr)), 0, None)[..., None]
    tone = np.asarray(_jitter_colour(rng, (150, 130, 95), 0.1), np.float32) * 0.5
    img = img - (img - tone) * m
    out = _u8(img)
    s = min(h, w)
    for _ in range(int(rng.integers(3, 9) * amount)):  # scuffs
        x, y = rng.uniform(0, w), rng.uniform(0.55, 1.0) * h
        L = rng.uniform(0.01, 0.05) * s
        a = rng.uniform(-0.5, 0.5)
        col = tuple(int(c) for c in (np.asarray(out[int(min(y, h - 1)), int(min(x, w - 1))], np.float32) * 0.7))
        cv2.line(
            out, (int(x), int(y)), (int(x + L * np.cos(a)), int(y + L * np.sin(a))), col, max(1, s // 400), cv2.LINE_AA
        )
    for _ in range(int(rng.integers(1, 4) * amount)):  # hairline cracks: random walks
        p = np.array([rng.uniform(0, w), rng.uniform(0, h)])
        ang = rng.uniform(0, 2 * np.pi)
        pts = [p.copy()]
        for _ in range(int(rng.integers(6, 20))):
            ang += rng.normal(0, 0.6)
            p = p + rng.uniform(0.005, 0.02) * s * np.array([np.cos(ang), np.sin(ang)])
            pts.append(p.copy())
        cv2.polylines(out, [np.array(pts, np.int32)], False, (70, 66, 60), 1, cv2.LINE_AA)
    return out


def _paper(rng: np.random.Generator, h: int, w: int, colour) -> np.ndarray:
    """Flat paint/paper colour with low-frequency unevenness and grain (float32)."""
    n = value_noise(rng, (h, w), cells=(3, max(3, round(3 * w / h))), octaves=5, persistence=0.55)
    return np.asarray(colour, np.float32) * (0.93 + 0.14 * n)[..., None] + _pixel_noise(rng, h, w, 2.5)


def _sponge(rng: np.random.Generator, h: int, w: int, ppm: float, contrast: float) -> np.ndarray:
    """Sponged / limewashed paint: a (H, W) multiplier of crisp-edged, non-repeating patches a
    few centimetres across (what lets a feature matcher lock on to a "plain" painted wall)."""
    cell_m = rng.uniform(0.06, 0.12)
    cy, cx = max(4, round(h / (cell_m * ppm))), max(4, round(w / (cell_m * ppm)))
    n = value_noise(rng, (h, w), cells=(cy, cx), octaves=3, persistence=0.6)
    return 1 + np.clip((n - 0.5) * 5, -1, 1) * np.float32(contrast)


def _sprigs(rng: np.random.Generator, img: np.ndarray, ppm: float, spacing_m: float, colours) -> np.ndarray:
    """Scatter small printed motifs (tiny flowers, leaves, dots, diamonds) at random over a
    uint8 image, in place; the layout never repeats."""
    h, w = img.shape[:2]
    spacing = max(4.0, spacing_m * ppm)
    kind = int(rng.integers(4))
    for _ in range(int(h * w / spacing**2)):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = max(1.5, rng.uniform(0.12, 0.22) * spacing)
        col = tuple(int(c) for c in colours[int(rng.integers(len(colours)))])
        a = rng.uniform(0, np.pi)
        if kind == 0:
            for k in range(5):
                t = a + 2 * np.pi * k / 5
                cv2.circle(
                    img, (int(cx + r * np.cos(t)), int(cy + r * np.sin(t))), max(1, int(r * 0.55)), col, -1, cv2.LINE_AA
                )
        elif kind == 1:
            cv2.ellipse(
                img,
                (int(cx), int(cy)),
                (max(1, int(r * 1.4)), max(1, int(r * 0.5))),
                float(np.degrees(a)),
                0,
                360,
                col,
                -1,
                cv2.LINE_AA,
            )
        elif kind == 2:
            cv2.circle(img, (int(cx), int(cy)), max(1, int(r)), col, -1, cv2.LINE_AA)
        else:
            pts = np.array([[cx, cy - 1.3 * r], [cx + r, cy], [cx, cy + 1.3 * r], [cx - r, cy]], np.int32)
            cv2.fillPoly(img, [pts], col, cv2.LINE_AA)
    return img


def _spots(rng: np.random.Generator, img: np.ndarray, ppm: float, count: int) -> np.ndarray:
    """Random small marks on a uint8 wall image, in place: nail holes, paint dabs, smudges."""
    h, w = img.shape[:2]
    for _ in range(count):
        x, y = int(rng.uniform(0, w)), int(rng.uniform(0, h))
        r = max(1, int(rng.uniform(0.004, 0.02) * ppm))
        base = img[min(y, h - 1), min(x, w - 1)].astype(np.float32)
        col = tuple(int(c) for c in np.clip(base * rng.choice([0.55, 0.7, 1.25]), 0, 255))
        if rng.random() < 0.6:
            cv2.circle(img, (x, y), r, col, -1, cv2.LINE_AA)
        else:
            cv2.ellipse(img, (x, y), (r * 2, r), float(rng.uniform(0, 180)), 0, 360, col, -1, cv2.LINE_AA)
    return img


def _wall_colour(rng: np.random.Generator) -> np.ndarray:
    """A plausible wall paint: mostly light, sometimes a saturated feature wall."""
    if rng.random() < 0.75:
        return np.asarray(_random_colour(rng, (0.05, 0.35), (0.72, 0.95)), np.float32)
    return np.asarray(_random_colour(rng, (0.3, 0.7), (0.4, 0.8)), np.float32)


def _damask_motif(rng: np.random.Generator, th: int, tw: int) -> np.ndarray:
    """One ornamental motif in [0, 1] (th × tw), mirror-symmetric about the vertical axis: a
    lobed outline from a random cosine series in the angle from vertical, an inner cut-out,
    a finial above and paired dots at the sides."""
    yy = np.linspace(-1, 1, th, dtype=np.float32)[:, None]
    xx = np.linspace(-1, 1, tw, dtype=np.float32)[None, :]
    r = np.sqrt(xx**2 + yy**2)
    ang = np.arctan2(np.abs(xx), -yy)  # 0 at the top, symmetric in x

    def lobes(scale: float) -> np.ndarray:
        radius = np.full_like(ang, 1.0)
        for k in range(1, 7):
            radius = radius + rng.uniform(-0.18, 0.18) / k**0.3 * np.cos(k * ang)
        return scale * radius

    outer = r < lobes(rng.uniform(0.5, 0.62))
    inner = r < lobes(rng.uniform(0.2, 0.32))
    ring_band = np.abs(r - rng.uniform(0.36, 0.44)) < 0.03
    motif = (outer & ~inner) | (inner & (r < 0.1)) | (ring_band & outer)
    finial = (np.abs(xx) * 3 + (yy + 0.82) ** 2 * 8) < 0.25
    side = ((np.abs(xx) - 0.8) ** 2 + (yy - 0.55) ** 2) < 0.012
    return (motif | finial | side).astype(np.float32)


def _wall_damask(rng, h, w, ppm):
    """Half-drop repeat of a mirror-symmetric motif on a two-tone ground."""
    ground = _wall_colour(rng)
    ink = ground * rng.uniform(0.6, 0.8) if rng.random() < 0.6 else np.asarray(_random_colour(rng), np.float32)
    T = max(16, int(rng.uniform(0.3, 0.55) * ppm))
    tw = T * 2 // 3
    # a main motif and two rarer variants, drawn at random per cell (the repeat never aligns
    # with itself exactly), each cell's ink a little different
    motifs = [_damask_motif(rng, T, tw) for _ in range(3)]
    reps_y, reps_x = h // T + 3, w // tw + 2
    sheet = np.zeros((reps_y * T + T, reps_x * tw), np.float32)
    inkmap = np.ones((reps_y * T + T, reps_x * tw), np.float32)
    for i in range(reps_x):
        off = (T // 2) * (i % 2)
        for j in range(reps_y):
            k = int(rng.choice(3, p=[0.6, 0.2, 0.2]))
            y0 = j * T + off
            sheet[y0 : y0 + T, i * tw : (i + 1) * tw] = motifs[k]
            inkmap[y0 : y0 + T, i * tw : (i + 1) * tw] = rng.uniform(0.8, 1.2)
    t = sheet[T // 2 : T // 2 + h, :w]
    ink_px = ink[None, None, :] * inkmap[T // 2 : T // 2 + h, :w, None]
    img = _paper(rng, h, w, ground) * (1 - t[..., None]) + ink_px * t[..., None]
    img = img * _sponge(rng, h, w, ppm, 0.03)[..., None]
    return _weathering(rng, img, 0.07)


def _wall_stripes(rng, h, w, ppm):
    """Vertical stripes (repeating sequence of widths and colours) with pinstripes."""
    base = _wall_colour(rng)
    cols = [base, base * rng.uniform(0.75, 0.9), np.asarray(_random_colour(rng, (0.2, 0.6), (0.5, 0.9)), np.float32)]
    widths = (rng.uniform(0.02, 0.14, int(rng.integers(3, 7))) * ppm).astype(int) + 2
    stripe_cols = np.stack([cols[int(rng.integers(len(cols)))] for _ in widths])
    seq = np.repeat(np.arange(len(widths)), widths)
    idx = seq[np.arange(w) % len(seq)]
    img = np.broadcast_to(stripe_cols[idx][None, :, :], (h, w, 3)).astype(np.float32)
    bounds = np.flatnonzero(np.diff(idx) != 0)
    pin = np.asarray(_random_colour(rng, (0.3, 0.8), (0.3, 0.7)), np.float32)
    img = img.copy()
    img[:, bounds] = pin
    paper = value_noise(rng, (h, w), cells=(3, max(3, round(3 * w / h))), octaves=5, persistence=0.55)
    img = img * ((0.93 + 0.14 * paper) * _sponge(rng, h, w, ppm, 0.05))[..., None] + _pixel_noise(rng, h, w, 2.5)
    out = _u8(_weathering(rng, img, 0.08))
    if rng.random() < 0.65:
        _sprigs(rng, out, ppm, rng.uniform(0.08, 0.16), [pin, cols[2] * 0.7, base * 0.6])
    else:
        _spots(rng, out, ppm, int(rng.integers(40, 120)))
    return out.astype(np.float32)


def _grid_cells(rng, h, w, cell_h, cell_w, gap, offset_rows: bool):
    """Cell ids and grout mask for a grid of (cell_h × cell_w) px cells, optionally running bond."""
    y = np.arange(h)[:, None]
    x = np.arange(w)[None, :]
    row = y // cell_h
    shift = np.where(row % 2 == 1, cell_w // 2, 0) if offset_rows else 0
    xs = x + shift + int(rng.integers(0, cell_w))
    col = xs // cell_w
    grout = ((y % cell_h) < gap) | ((xs % cell_w) < gap)
    ids = row * (w // cell_w + 3) + col
    return ids, grout, np.broadcast_to(xs % cell_w, (h, w)), np.broadcast_to(y % cell_h, (h, w))


def _wall_tiles(rng, h, w, ppm):
    """Ceramic wall tiles: grout, per-tile glaze variation and a few decorated tiles."""
    size_px = max(8, int(rng.uniform(0.1, 0.25) * ppm))
    gap = max(1, size_px // 18)
    base = np.asarray(_random_colour(rng, (0.05, 0.6), (0.55, 0.95)), np.float32)
    ids, grout, cell_x, cell_y = _grid_cells(rng, h, w, size_px, size_px, gap, offset_rows=False)
    n_ids = int(ids.max()) + 1
    tone = rng.uniform(0.8, 1.12, n_ids).astype(np.float32)
    img = base * tone[ids][..., None]
    glaze = value_noise(rng, (h, w), cells=max(4, w // size_px), octaves=2)
    img = img * (0.95 + 0.1 * glaze)[..., None]
    deco_col = np.asarray(_random_colour(rng, (0.5, 0.9), (0.3, 0.8)), np.float32)
    deco_ids = rng.random(n_ids) < rng.uniform(0.05, 0.2)
    ly = cell_y / size_px - 0.5
    lx = cell_x / size_px - 0.5
    shape = (np.abs(lx) + np.abs(ly)) < 0.3 if rng.random() < 0.5 else (lx**2 + ly**2) < 0.08
    m = deco_ids[ids] & shape
    img[m] = deco_col
    grout_col = base * 0.62 if base.mean() > 110 else np.minimum(base * 1.6 + 40, 255)
    img[grout] = grout_col
    img += _pixel_noise(rng, h, w, 2.5)
    return _weathering(rng, img, 0.05)


def _wall_brick(rng, h, w, ppm):
    """Running-bond brick with mortar, per-brick colour and surface noise."""
    bh = max(4, int(0.075 * ppm))
    bw = max(8, int(0.225 * ppm))
    gap = max(1, int(0.01 * ppm))
    ids, mortar, _, _ = _grid_cells(rng, h, w, bh, bw, gap, offset_rows=True)
    n_ids = int(ids.max()) + 1
    if rng.random() < 0.25:  # painted brick
        base = _wall_colour(rng)
        cols = base[None, :] * rng.uniform(0.92, 1.05, (n_ids, 1))
    else:
        base = np.asarray(_jitter_colour(rng, (150, 72, 50), 0.12), np.float32)
        cols = base[None, :] * rng.uniform(0.7, 1.2, (n_ids, 1)) + rng.normal(0, 8, (n_ids, 3))
    img = cols[ids].astype(np.float32)
    grain = value_noise(rng, (h, w), cells=max(8, h // 4), octaves=2)
    img = img * (0.85 + 0.3 * grain)[..., None]
    img[mortar] = np.asarray((185, 180, 170), np.float32) * (0.85 + 0.15 * grain[mortar])[:, None]
    return _weathering(rng, img, 0.08)


def _wall_plaster(rng, h, w, ppm):
    """Painted plaster: trowel marks, uneven paint, stains (added by the caller) and patches."""
    base = _wall_colour(rng)
    img = _paper(rng, h, w, base)
    trowel = value_noise(rng, (h, w), cells=(max(4, h // 24), max(4, w // 60)), octaves=3)
    img = img * ((0.96 + 0.08 * trowel) * _sponge(rng, h, w, ppm, rng.uniform(0.08, 0.13)))[..., None]
    out = _spots(rng, _u8(img), ppm, int(rng.integers(50, 110)))
    for _ in range(int(rng.integers(2, 6))):  # repainted patches
        x0, y0 = int(rng.uniform(0, w)), int(rng.uniform(0, h))
        pw, ph = int(rng.uniform(0.1, 0.5) * ppm), int(rng.uniform(0.1, 0.4) * ppm)
        patch = out[y0 : y0 + ph, x0 : x0 + pw].astype(np.float32) * rng.uniform(0.93, 1.06)
        out[y0 : y0 + ph, x0 : x0 + pw] = _u8(patch)
    return out.astype(np.float32)


def _wall_floral(rng, h, w, ppm):
    """Scattered (non-periodic) flowers and leaves on a paper ground."""
    ground = _wall_colour(rng)
    img = _u8(_paper(rng, h, w, ground))
    cols = _palette(rng, 3)
    leaf_col = tuple(int(c) for c in _jitter_colour(rng, (70, 120, 60), 0.2))
    spacing = rng.uniform(0.08, 0.18) * ppm
    n = int(h * w / spacing**2)
    for _ in range(n):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(0.2, 0.4) * spacing
        a0 = rng.uniform(0, 2 * np.pi)
        for k in range(2):
            a = a0 + np.pi * k + rng.normal(0, 0.3)
            cv2.ellipse(
                img,
                (int(cx + 1.3 * r * np.cos(a)), int(cy + 1.3 * r * np.sin(a))),
                (max(1, int(r * 0.7)), max(1, int(r * 0.25))),
                float(np.degrees(a)),
                0,
                360,
                leaf_col,
                -1,
                cv2.LINE_AA,
            )
        col = cols[int(rng.integers(3))]
        petals = int(rng.integers(4, 8))
        for k in range(petals):
            a = a0 + 2 * np.pi * k / petals
            cv2.circle(
                img,
                (int(cx + 0.6 * r * np.cos(a)), int(cy + 0.6 * r * np.sin(a))),
                max(1, int(r * 0.45)),
                col,
                -1,
                cv2.LINE_AA,
            )
        cv2.circle(img, (int(cx), int(cy)), max(1, int(r * 0.3)), (230, 200, 80), -1, cv2.LINE_AA)
    return _weathering(rng, img.astype(np.float32), 0.06)


def _wall_wainscot(rng, h, w, ppm):
    """Panelled dado (lower ~1 m) with a rail, plain or striped paint above."""
    upper = _wall_plaster(rng, h, w, ppm) if rng.random() < 0.6 else _wall_stripes(rng, h, w, ppm)
    img = upper.copy()
    dado_px = int(rng.uniform(0.8, 1.1) * ppm)
    top = max(1, h - dado_px)
    panel_col = _wall_colour(rng) * rng.uniform(0.75, 0.95)
    dado = _paper(rng, h - top, w, panel_col)
    pw = max(8, int(rng.uniform(0.4, 0.8) * ppm))
    margin = max(2, int(0.08 * ppm))
    x = np.arange(w)[None, :] % pw
    y = np.arange(h - top)[:, None]
    inside = (x > margin) & (x < pw - margin) & (y > margin) & (y < (h - top) - margin)
    bevel_dark = inside & ((x - margin) < 3) | inside & ((y - margin) < 3)
    bevel_light = inside & ((pw - margin - x) < 3) | inside & (((h - top) - margin - y) < 3)
    panel_tone = rng.uniform(0.88, 1.04, w // pw + 2).astype(np.float32)[np.arange(w) // pw][None, :]
    dado = dado * np.where(inside, 0.95 * panel_tone, 1.0)[..., None] * _sponge(rng, h - top, w, ppm, 0.04)[..., None]
    dado[bevel_dark] *= 0.7
    dado[bevel_light] = np.minimum(dado[bevel_light] * 1.2, 255)
    img[top:] = dado
    rail = max(2, int(0.04 * ppm))
    img[max(0, top - rail) : top] = panel_col * 0.85
    img[max(0, top - rail)] = panel_col * 1.15
    return img


_WALL_BUILDERS = {
    "damask": _wall_damask,
    "stripes": _wall_stripes,
    "tiles": _wall_tiles,
    "brick": _wall_brick,
    "plaster": _wall_plaster,
    "floral": _wall_floral,
    "wainscot": _wall_wainscot,
}


def wallpaper(rng: np.random.Generator, size=1024, family: str | None = None, metres=None) -> np.ndarray:
    """A wall surface from one of `WALLPAPER_FAMILIES` (random when not given), with unique stains,
    scuffs and cracks on top so that no two walls (and no two places on one wall) look alike.

    `metres` = (height_m, width_m) the image spans, so bricks and tiles get their real size;
    without it the image is taken to be 2.8 m tall.
    """
    h, w = _hw(size)
    family = family or str(rng.choice(WALLPAPER_FAMILIES))
    if family not in _WALL_BUILDERS:
        raise ValueError(f"unknown wallpaper family {family!r}; known: {WALLPAPER_FAMILIES}")
    ppm = _scale_px(h, w, metres)
    img = _WALL_BUILDERS[family](rng, h, w, ppm)
    return _stains_and_marks(rng, img, amount=1.0 if family in ("plaster", "wainscot") else 0.6)


def distinct_wall_textures(rng: np.random.Generator, count: int, size=1024, metres=None) -> list[np.ndarray]:
    """`count` wall textures from distinct families (cycling through a shuffled family order
    when count exceeds the number of families; repeats then differ in colour and layout).
    `size` and `metres` may be single values or one per wall."""
    order = list(rng.permutation(WALLPAPER_FAMILIES))
    sizes = size if isinstance(size, list) else [size] * count
    ms = metres if isinstance(metres, list) else [metres] * count
    return [wallpaper(rng, sizes[i], family=str(order[i % len(order)]), metres=ms[i]) for i in range(count)]


# --------------------------------------------------------------------------- floors
def marble(rng: np.random.Generator, size=256, colour=None) -> np.ndarray:
    """Marble: turbulent veins on a pale (or dark) stone ground."""
    h, w = _hw(size)
    base = np.asarray(colour if colour is not None else _jitter_colour(rng, (225, 222, 215), 0.05), np.float32)
    vein_col = np.asarray(_jitter_colour(rng, (110, 105, 100), 0.2), np.float32)
    turb = value_noise(rng, (h, w), cells=3, octaves=5, persistence=0.55)
    yy = np.linspace(0, 1, h, dtype=np.float32)[:, None]
    xx = np.linspace(0, 1, w, dtype=np.float32)[None, :]
    a = rng.uniform(0, np.pi)
    f = rng.uniform(3, 7)
    v = np.abs(np.sin((xx * np.cos(a) + yy * np.sin(a)) * f * np.pi + turb * rng.uniform(5, 9)))
    vein = np.clip(1 - v * 6, 0, 1)
    vein = vein * np.sqrt(vein)
    cloud = value_noise(rng, (h, w), cells=5, octaves=3)
    img = base * (0.92 + 0.1 * cloud)[..., None]
    img += (vein_col - img) * vein[..., None]
    img += _pixel_noise(rng, h, w, 2.0)
    return _u8(img)


def _knots(rng: np.random.Generator, img: np.ndarray, ppm: float, dark) -> np.ndarray:
    """Dark knots and mineral streaks scattered over a wood floor (float image, returned)."""
    h, w = img.shape[:2]
    out = _u8(img)
    col = tuple(int(c) for c in np.asarray(dark, np.float32) * 0.6)
    for _ in range(int(h * w / (0.25 * ppm) ** 2 * rng.uniform(0.3, 0.8))):
        x, y = int(rng.uniform(0, w)), int(rng.uniform(0, h))
        r = max(1, int(rng.uniform(0.006, 0.015) * ppm))
        cv2.ellipse(out, (x, y), (int(r * rng.uniform(1.5, 3)), r), 0.0, 0, 360, col, -1, cv2.LINE_AA)
    return out.astype(np.float32)


def _floor_parquet(rng, h, w, ppm):
    """Strip parquet: planks along x, staggered joints, one grain field per plank."""
    species = str(rng.choice(list(WOOD_SPECIES)))
    light, dark = (_jitter_colour(rng, c, 0.05) for c in WOOD_SPECIES[species])
    pw = max(4, int(rng.uniform(0.09, 0.2) * ppm))
    pl = max(pw * 3, int(rng.uniform(0.6, 1.4) * ppm))
    row = np.arange(h)[:, None] // pw
    n_rows = int(row.max()) + 1
    row_shift = rng.integers(0, pl, n_rows)
    xs = np.arange(w)[None, :] + row_shift[row]
    plank = row * (w // pl + 3) + xs // pl
    n_pl = int(plank.max()) + 1
    phase = rng.uniform(0, 20, n_pl).astype(np.float32)[plank]
    tone = rng.uniform(0.72, 1.2, n_pl).astype(np.float32)[plank]
    across = (np.arange(h, dtype=np.float32)[:, None] % pw) / pw
    warp = value_noise(rng, (h, w), cells=(max(2, h // pw), max(3, w // pl * 2)), octaves=3)
    v = across * rng.uniform(2, 5) + warp * 3 + phase
    ring = (v - np.floor(v)) ** 2.5
    fibre = _fibre_noise(rng, h, w, "x")
    t = np.clip(0.5 * ring + 0.35 * fibre + 0.15 * warp, 0, 1)
    img = _mix(light, dark, t) * tone[..., None]
    seam = ((np.arange(h)[:, None] % pw) == 0) | ((xs % pl) == 0)
    img[np.broadcast_to(seam, (h, w))] *= 0.45
    return _knots(rng, img, ppm, dark)


def _floor_blocks(rng, h, w, ppm):
    """Basket-weave block parquet: square blocks of strips alternating direction."""
    species = str(rng.choice(list(WOOD_SPECIES)))
    light, dark = (_jitter_colour(rng, c, 0.05) for c in WOOD_SPECIES[species])
    n_strips = int(rng.integers(3, 6))
    sw = max(3, int(rng.uniform(0.05, 0.09) * ppm))
    B = sw * n_strips
    y = np.arange(h)[:, None]
    x = np.arange(w)[None, :]
    by, bx = y // B, x // B
    horizontal = ((by + bx) % 2) == 0
    strip = np.where(horizontal, (y % B) // sw, (x % B) // sw)
    ids = (by * (w // B + 2) + bx) * n_strips + strip
    n_ids = int(ids.max()) + 1
    phase = rng.uniform(0, 20, n_ids).astype(np.float32)[ids]
    tone = rng.uniform(0.75, 1.18, n_ids).astype(np.float32)[ids]
    across = np.where(horizontal, (y % sw) / sw, (x % sw) / sw).astype(np.float32)
    warp = value_noise(rng, (h, w), cells=max(4, h // B), octaves=3)
    v = across * rng.uniform(2, 4) + warp * 2.5 + phase
    ring = (v - np.floor(v)) ** 2.5
    fib = np.where(horizontal, _fibre_noise(rng, h, w, "x"), _fibre_noise(rng, h, w, "y"))
    img = _mix(light, dark, np.clip(0.5 * ring + 0.35 * fib + 0.15 * warp, 0, 1)) * tone[..., None]
    seam = np.where(horizontal, (y % sw) == 0, (x % sw) == 0) | ((y % B) == 0) | ((x % B) == 0)
    img[seam] *= 0.5
    return _knots(rng, img, ppm, dark)


def _floor_tiles(rng, h, w, ppm):
    """Large stone / ceramic floor tiles, some marbled, with grout."""
    size_px = max(8, int(rng.uniform(0.3, 0.6) * ppm))
    gap = max(1, size_px // 40)
    ids, grout, _, _ = _grid_cells(rng, h, w, size_px, size_px, gap, offset_rows=rng.random() < 0.3)
    n_ids = int(ids.max()) + 1
    stone = marble(rng, (h, w)).astype(np.float32) if rng.random() < 0.5 else None
    base = np.asarray(_random_colour(rng, (0.02, 0.3), (0.4, 0.9)), np.float32)
    tone = rng.uniform(0.88, 1.1, n_ids).astype(np.float32)[ids]
    speck = value_noise(rng, (h, w), cells=max(8, h // 6), octaves=2)
    img = (stone if stone is not None else base * (0.9 + 0.2 * speck)[..., None]) * tone[..., None]
    img[grout] = np.asarray((120, 115, 108), np.float32)
    return img + _pixel_noise(rng, h, w, 2.0)


def _floor_carpet(rng, h, w, ppm):
    """Wall-to-wall carpet: pile noise over a small geometric repeat, with traffic wear."""
    base = np.asarray(_random_colour(rng, (0.1, 0.6), (0.25, 0.7)), np.float32)
    acc = base * rng.uniform(0.65, 0.85)
    rep = max(6, int(rng.uniform(0.08, 0.2) * ppm))
    y = np.arange(h)[:, None] % rep / rep - 0.5
    x = np.arange(w)[None, :] % rep / rep - 0.5
    pat = (np.abs(x) + np.abs(y)) < rng.uniform(0.2, 0.4)
    img = np.where(pat[..., None], acc, base)
    pile = rng.random((h, w)).astype(np.float32)
    img = img * ((0.85 + 0.3 * cv2.GaussianBlur(pile, (0, 0), 0.7)) * _sponge(rng, h, w, ppm, 0.08))[..., None]
    out = _u8(_weathering(rng, img, 0.12))
    fleck_cols = [np.clip(base * 1.5 + 30, 0, 255), base * 0.45, np.asarray(_random_colour(rng), np.float32)]
    _sprigs(rng, out, ppm, rng.uniform(0.08, 0.14), fleck_cols)  # tweed flecks / printed dots
    return out.astype(np.float32)


def _floor_checker(rng, h, w, ppm):
    """Vinyl checkerboard with wear."""
    c0 = np.asarray(_random_colour(rng, (0.0, 0.3), (0.8, 0.95)), np.float32)
    c1 = np.asarray(_random_colour(rng, (0.0, 0.7), (0.1, 0.45)), np.float32)
    s = max(6, int(rng.uniform(0.25, 0.4) * ppm))
    ty, tx_ = np.arange(h)[:, None] // s, np.arange(w)[None, :] // s
    chk = ((ty + tx_) % 2).astype(np.float32)
    tone = rng.uniform(0.85, 1.1, (int(ty.max()) + 1, int(tx_.max()) + 1)).astype(np.float32)[ty, tx_]
    img = _mix(c0, c1, chk) * (tone * _sponge(rng, h, w, ppm, 0.06))[..., None]
    out = _spots(rng, _u8(_weathering(rng, img + _pixel_noise(rng, h, w, 3.0), 0.1)), ppm, int(rng.integers(40, 100)))
    return out.astype(np.float32)


_FLOOR_BUILDERS = {
    "parquet": _floor_parquet,
    "blocks": _floor_blocks,
    "tiles": _floor_tiles,
    "marble": lambda rng, h, w, ppm: marble(rng, (h, w)).astype(np.float32),
    "carpet": _floor_carpet,
    "checker": _floor_checker,
}


def floor(rng: np.random.Generator, size=1024, family: str | None = None, metres=None) -> np.ndarray:
    """A floor from one of `FLOOR_FAMILIES` (random when not given) with scuffs and stains.
    `metres` = (depth_m, width_m) the image spans; default 6 m along the image height."""
    h, w = _hw(size)
    family = family or str(rng.choice(FLOOR_FAMILIES))
    if family not in _FLOOR_BUILDERS:
        raise ValueError(f"unknown floor family {family!r}; known: {FLOOR_FAMILIES}")
    ppm = h / 6.0 if metres is None else _scale_px(h, w, metres)
    img = _FLOOR_BUILDERS[family](rng, h, w, ppm)
    return _stains_and_marks(rng, img, amount=0.5)


# --------------------------------------------------------------------------- materials for objects
def metal(rng: np.random.Generator, size=256, colour=None, brushed: bool = True) -> np.ndarray:
    """Metal: brushed streaks (or a mottled painted finish) with a few scratches."""
    h, w = _hw(size)
    base = np.asarray(colour if colour is not None else _jitter_colour(rng, (170, 172, 176), 0.08), np.float32)
    if brushed:
        streak = value_noise(rng, (h, w), cells=(max(4, h // 2), 2), octaves=2)
        img = base * (0.88 + 0.2 * streak)[..., None]
    else:
        img = base * (0.94 + 0.1 * value_noise(rng, (h, w), cells=6, octaves=3))[..., None]
    out = _u8(img + _pixel_noise(rng, h, w, 2.0))
    for _ in range(int(rng.integers(2, 8))):
        p = rng.uniform(0, 1, 2) * (w, h)
        a = rng.uniform(0, np.pi)
        L = rng.uniform(0.05, 0.3) * min(h, w)
        col = tuple(int(c) for c in np.clip(base * rng.choice([0.7, 1.25]), 0, 255))
        cv2.line(
            out, (int(p[0]), int(p[1])), (int(p[0] + L * np.cos(a)), int(p[1] + L * np.sin(a))), col, 1, cv2.LINE_AA
        )
    return out


def plastic(rng: np.random.Generator, size=256, colour=None) -> np.ndarray:
    """Moulded plastic: a flat colour with subtle mottling and speckle."""
    h, w = _hw(size)
    base = np.asarray(colour if colour is not None else _random_colour(rng, (0.0, 0.6), (0.3, 0.9)), np.float32)
    n = value_noise(rng, (h, w), cells=5, octaves=3)
    return _u8(base * (0.95 + 0.08 * n)[..., None] + _pixel_noise(rng, h, w, 2.5))


def ceramic(rng: np.random.Generator, size=256, colour=None, decorated: bool | None = None) -> np.ndarray:
    """Glazed ceramic: a glaze with pooling; optionally painted bands, dots or a wavy line
    (horizontal designs survive cube mapping onto round objects as rings)."""
    h, w = _hw(size)
    base = np.asarray(colour if colour is not None else _random_colour(rng, (0.1, 0.7), (0.5, 0.95)), np.float32)
    pool = value_noise(rng, (h, w), cells=4, octaves=4)
    img = _u8(base * (0.9 + 0.16 * pool)[..., None] + _pixel_noise(rng, h, w, 1.5))
    decorated = rng.random() < 0.6 if decorated is None else decorated
    if decorated:
        ink = _random_colour(rng, (0.4, 0.9), (0.2, 0.8))
        kind = int(rng.integers(3))
        if kind == 0:
            for _ in range(int(rng.integers(1, 4))):
                y0 = int(rng.uniform(0.1, 0.85) * h)
                cv2.rectangle(img, (0, y0), (w, y0 + max(1, int(rng.uniform(0.02, 0.08) * h))), ink, -1)
        elif kind == 1:
            step = max(4, int(rng.uniform(0.08, 0.16) * min(h, w)))
            for yy in range(step // 2, h, step):
                for xx in range((yy // step % 2) * step // 2, w, step):
                    cv2.circle(img, (xx, yy), max(1, step // 5), ink, -1, cv2.LINE_AA)
        else:
            xs = np.arange(w)
            for _k in range(int(rng.integers(1, 3))):
                yc = rng.uniform(0.3, 0.7) * h
                ys = yc + 0.06 * h * np.sin(xs / w * 2 * np.pi * int(rng.integers(2, 6)) + rng.uniform(0, 6))
                cv2.polylines(img, [np.stack([xs, ys], 1).astype(np.int32)], False, ink, max(1, h // 60), cv2.LINE_AA)
    return img


def terracotta(rng: np.random.Generator, size=256) -> np.ndarray:
    """Unglazed terracotta: orange-brown clay with mineral specks and a few throwing rings."""
    h, w = _hw(size)
    base = np.asarray(_jitter_colour(rng, (176, 94, 60), 0.08), np.float32)
    n = value_noise(rng, (h, w), cells=6, octaves=4)
    rings = 1 + 0.04 * np.sin(np.arange(h, dtype=np.float32)[:, None] / h * np.pi * rng.uniform(8, 20))
    img = base * (0.88 + 0.22 * n)[..., None] * rings[..., None]
    speck = rng.random((h, w)) < 0.01
    img[speck] *= 0.7
    return _u8(img + _pixel_noise(rng, h, w, 3.0))


def soil(rng: np.random.Generator, size=128) -> np.ndarray:
    """Potting soil: dark crumbly noise with pale grit."""
    h, w = _hw(size)
    n = value_noise(rng, (h, w), cells=max(6, h // 4), octaves=3)
    img = np.asarray((70, 50, 34), np.float32) * (0.6 + 0.7 * n)[..., None]
    grit = rng.random((h, w)) < 0.02
    img[grit] = (160, 150, 130)
    return _u8(img)


def leaf(rng: np.random.Generator, size=256, colour=None) -> np.ndarray:
    """Foliage: mottled green with a midrib and lateral veins, lighter edges, some variegation."""
    h, w = _hw(size)
    base = np.asarray(colour if colour is not None else _jitter_colour(rng, (58, 120, 48), 0.15), np.float32)
    yy = np.linspace(-1, 1, h, dtype=np.float32)[:, None]
    xx = np.linspace(-1, 1, w, dtype=np.float32)[None, :]
    mott = value_noise(rng, (h, w), cells=5, octaves=4)
    img = base * (0.75 + 0.45 * mott)[..., None]
    mid = np.exp(-((xx / 0.03) ** 2))
    k = rng.uniform(5, 10)
    lateral = np.abs(np.sin((yy - np.abs(xx) * rng.uniform(0.6, 1.2)) * k * np.pi))
    veins = np.clip(1 - lateral * 8, 0, 1) * (np.abs(xx) < 0.95)
    light = np.clip(base * 1.45 + 20, 0, 255)
    img = img * (1 - 0.6 * mid[..., None]) + light * 0.6 * mid[..., None]
    img = img * (1 - 0.35 * veins[..., None]) + light * 0.35 * veins[..., None]
    if rng.random() < 0.3:  # variegated
        vari = value_noise(rng, (h, w), cells=3, octaves=3) > 0.7
        img[vari] = img[vari] * 0.5 + np.asarray((220, 220, 150), np.float32) * 0.5
    return _u8(img + _pixel_noise(rng, h, w, 3.0))


def cardboard_faces(rng: np.random.Generator, face: int = 128, aspect_xyz=(1.0, 1.0, 1.0)) -> np.ndarray:
    """A cardboard box as a 6-face cube strip: kraft board with fibres, packing tape over the top
    and bottom, printed arrows, symbols and glyph rows on the sides.

    `aspect_xyz` are the box's full extents; faces are drawn at their true aspect and squeezed
    (`fit_square`) so that MuJoCo's stretch gives undistorted prints.
    """
    ex, ey, ez = (float(a) for a in aspect_xyz)
    kraft = np.asarray(_jitter_colour(rng, (186, 142, 96), 0.07), np.float32)
    tape = np.asarray(_jitter_colour(rng, (200, 170, 120), 0.05) if rng.random() < 0.6 else (225, 220, 205), np.float32)
    ink = _random_colour(rng, (0.5, 1.0), (0.15, 0.5)) if rng.random() < 0.5 else (40, 36, 32)

    def board(fw: float, fh: float, taped: bool, printed: bool) -> np.ndarray:
        scale = face / max(fw, fh)
        W, H = max(8, int(fw * scale)), max(8, int(fh * scale))
        fib = value_noise(rng, (H, W), cells=(max(4, H // 2), 4), octaves=2)
        img = kraft * (0.9 + 0.14 * fib)[..., None] + _pixel_noise(rng, H, W, 3.0)
        if taped:
            tw = max(2, int(0.05 * H / max(fh, 1e-3)))
            c = H // 2
            img[c - tw // 2 : c + tw // 2] = tape * (0.97 + 0.06 * fib[c - tw // 2 : c + tw // 2, :, None])
        out = _u8(img)
        if printed:
            s = min(W, H)
            kind = int(rng.integers(3))
            if kind == 0:  # "this side up" arrows
                for k in range(2):
                    x = int(W * (0.3 + 0.4 * k))
                    y0, y1 = int(H * 0.65), int(H * 0.25)
                    cv2.arrowedLine(out, (x, y0), (x, y1), ink, max(1, s // 30), cv2.LINE_AA, tipLength=0.35)
            elif kind == 1:  # circular symbol
                cv2.circle(out, (int(W * 0.5), int(H * 0.45)), int(s * 0.18), ink, max(1, s // 40), cv2.LINE_AA)
                cv2.circle(out, (int(W * 0.5), int(H * 0.45)), int(s * 0.06), ink, -1, cv2.LINE_AA)
            else:  # label block
                x0, y0 = int(W * rng.uniform(0.1, 0.4)), int(H * rng.uniform(0.15, 0.4))
                cv2.rectangle(out, (x0, y0), (x0 + int(W * 0.45), y0 + int(H * 0.3)), (235, 232, 225), -1)
                _glyph_rows(out, rng, x0 + 2, y0 + 2, x0 + int(W * 0.45) - 2, y0 + int(H * 0.3) - 2, (30, 30, 30))
            _glyph_rows(out, rng, int(W * 0.08), int(H * 0.78), int(W * 0.9), int(H * 0.94), ink, rows=1)
        return fit_square(out, face)

    return cube_faces(
        board(ey, ez, False, rng.random() < 0.6),
        board(ey, ez, False, True),
        board(ex, ez, False, rng.random() < 0.5),
        board(ex, ez, False, True),
        board(ex, ey, True, False),
        board(ex, ey, True, False),
    )


def book_faces(rng: np.random.Generator, face: int = 128, cover=None, extents_xyz=(0.03, 0.16, 0.23)) -> np.ndarray:
    """A standing book as a 6-face cube strip: the spine (−y, facing out of a shelf) with a
    vertical title and bands, covers on ±x, page edges on +y, +z and −z."""
    ex, ey, ez = (float(a) for a in extents_xyz)
    cover = np.asarray(cover if cover is not None else _random_colour(rng), np.float32)
    ink = tuple(int(c) for c in ((235, 225, 190) if cover.mean() < 120 else (25, 25, 30)))
    accent = _random_colour(rng, (0.4, 0.9), (0.4, 0.9))

    def cloth(W: int, H: int) -> np.ndarray:
        n = value_noise(rng, (H, W), cells=4, octaves=3)
        return _u8(cover * (0.9 + 0.15 * n)[..., None] + _pixel_noise(rng, H, W, 3.0))

    def pages(W: int, H: int, lines_along_x: bool) -> np.ndarray:
        base = np.asarray(_jitter_colour(rng, (232, 224, 200), 0.04), np.float32)
        idx = np.arange(H if lines_along_x else W)
        stripes = (0.92 + 0.08 * (rng.random(len(idx)) > 0.5)).astype(np.float32)
        st = stripes[:, None] if lines_along_x else stripes[None, :]
        return _u8(base * np.broadcast_to(st, (H, W))[..., None])

    scale = face / max(ez, ey, ex)
    # spine: width ex (x), height ez; title runs along the height, drawn rotated
    sw, sh = max(8, int(ex * scale)), max(8, int(ez * scale))
    spine = cloth(sw, sh)
    rot = np.ascontiguousarray(np.rot90(spine, 1))  # title space: height sh → width
    _glyph_rows(
        rot,
        rng,
        int(rot.shape[1] * 0.12),
        int(rot.shape[0] * 0.15),
        int(rot.shape[1] * 0.85),
        int(rot.shape[0] * 0.85),
        ink,
        rows=1,
    )
    spine = np.ascontiguousarray(np.rot90(rot, -1))
    band = max(1, sh // 25)
    for y0 in (int(sh * 0.06), int(sh * 0.9)):
        spine[y0 : y0 + band] = accent
    cw, ch = max(8, int(ey * scale)), max(8, int(ez * scale))
    front_cover = cloth(cw, ch)
    _glyph_rows(front_cover, rng, int(cw * 0.12), int(ch * 0.1), int(cw * 0.88), int(ch * 0.4), ink, rows=2)
    back_cover = cloth(cw, ch)
    return cube_faces(
        fit_square(front_cover, face),
        fit_square(back_cover, face),
        fit_square(pages(sw, sh, False), face),
        fit_square(spine, face),
        fit_square(pages(sw, cw, False), face),
        fit_square(pages(sw, cw, False), face),
    )


def screen(rng: np.random.Generator, size=(144, 256), mode: str | None = None) -> np.ndarray:
    """What a switched-on screen shows: a desktop (wallpaper, windows with title bars, glyph
    rows, icons) or a video frame (a poster-like picture with a progress bar)."""
    h, w = _hw(size)
    mode = mode or ("desktop" if rng.random() < 0.6 else "video")
    if mode == "video":
        img = poster(rng, (h, w))
        img = _u8(img.astype(np.float32) * 0.85)
        cv2.rectangle(img, (int(w * 0.05), int(h * 0.92)), (int(w * 0.95), int(h * 0.94)), (90, 90, 90), -1)
        cv2.rectangle(
            img, (int(w * 0.05), int(h * 0.92)), (int(w * rng.uniform(0.1, 0.9)), int(h * 0.94)), (220, 40, 40), -1
        )
        return img
    c0, c1 = _palette(rng, 2)
    yy = np.linspace(0, 1, h, dtype=np.float32)[:, None]
    img = _u8(_mix(c0, c1, np.broadcast_to(yy, (h, w))) * 0.8)
    s = min(h, w)
    for _ in range(int(rng.integers(4, 10))):  # icons
        x, y = int(rng.uniform(0.02, 0.12) * w), int(rng.uniform(0.05, 0.9) * h)
        cv2.rectangle(img, (x, y), (x + s // 14, y + s // 14), _random_colour(rng), -1)
    for _ in range(int(rng.integers(1, 4))):  # windows
        x0, y0 = int(rng.uniform(0.12, 0.5) * w), int(rng.uniform(0.05, 0.4) * h)
        x1, y1 = min(w - 2, x0 + int(rng.uniform(0.3, 0.6) * w)), min(h - 2, y0 + int(rng.uniform(0.3, 0.6) * h))
        bg = (245, 245, 245) if rng.random() < 0.6 else (40, 42, 48)
        fg = (30, 30, 30) if bg[0] > 128 else (200, 220, 200)
        cv2.rectangle(img, (x0, y0), (x1, y1), bg, -1)
        bar = max(3, (y1 - y0) // 9)
        cv2.rectangle(img, (x0, y0), (x1, y0 + bar), _random_colour(rng, (0.3, 0.7), (0.4, 0.8)), -1)
        _glyph_rows(img, rng, x0 + 3, y0 + bar + 3, x1 - 3, y1 - 3, fg, rows=int(rng.integers(3, 8)))
    cv2.rectangle(img, (0, h - max(3, h // 18)), (w, h), (30, 30, 36), -1)  # task bar
    return img


def keyboard(rng: np.random.Generator, size=(96, 160), colour=None) -> np.ndarray:
    """A laptop deck seen from above: keys in rows (upper 60%) and a touchpad."""
    h, w = _hw(size)
    base = np.asarray(colour if colour is not None else (60, 62, 66), np.float32)
    img = _u8(base * (0.95 + 0.1 * value_noise(rng, (h, w), cells=3, octaves=2))[..., None])
    key_col = tuple(int(c) for c in np.clip(base * 0.45, 0, 255))
    rows, cols = 5, 14
    kx0, kx1, ky0, ky1 = 0.05 * w, 0.95 * w, 0.06 * h, 0.6 * h
    kw, kh = (kx1 - kx0) / cols, (ky1 - ky0) / rows
    for r in range(rows):
        off = (r % 3) * kw * 0.25
        for c in range(cols):
            x, y = kx0 + c * kw + off, ky0 + r * kh
            if x + kw * 0.85 > kx1:
                continue
            cv2.rectangle(img, (int(x), int(y)), (int(x + kw * 0.85), int(y + kh * 0.8)), key_col, -1)
    cv2.rectangle(
        img,
        (int(0.35 * w), int(0.67 * h)),
        (int(0.65 * w), int(0.95 * h)),
        tuple(int(c) for c in np.clip(base * 1.15, 0, 255)),
        -1,
    )
    return img


def clock_dial(rng: np.random.Generator, size=256) -> np.ndarray:
    """A clock face, upright as seen from the front: a disc (white, cream, black or pastel)
    with 60 minute ticks, 12 bolder hour ticks, numerals (all twelve, the quarters only, or
    none) and a maker's glyph row above the centre; outside the disc the rim's shade."""
    n = _hw(size)[0]
    style = int(rng.integers(4))
    face = [(242, 240, 232), (236, 226, 196), (30, 30, 34), _random_colour(rng, (0.15, 0.35), (0.8, 0.95))][style]
    ink = (25, 25, 28) if np.mean(face) > 128 else (235, 235, 230)
    img = np.zeros((n, n, 3), np.uint8)
    img[:] = tuple(int(c * 0.6) for c in face)
    c = n / 2
    R = n * 0.48
    cv2.circle(img, (int(c), int(c)), int(R), face, -1, cv2.LINE_AA)
    hour_len = rng.uniform(0.08, 0.16)
    for k in range(60):
        a = 2 * np.pi * k / 60
        if k % 15 == 0:
            r0, thick = 0.97 - hour_len * 1.3, max(2, n // 40)
        elif k % 5 == 0:
            r0, thick = 0.97 - hour_len, max(2, n // 70)
        else:
            r0, thick = 0.92, max(1, n // 200)
        p0 = (int(c + R * r0 * np.sin(a)), int(c - R * r0 * np.cos(a)))
        p1 = (int(c + R * 0.97 * np.sin(a)), int(c - R * 0.97 * np.cos(a)))
        cv2.line(img, p0, p1, ink, thick, cv2.LINE_AA)
    numerals = int(rng.integers(3))  # 0 none, 1 quarters, 2 all
    font = _FONTS[int(rng.integers(len(_FONTS) - 1))]
    for hour in range(1, 13):
        if numerals == 0 or (numerals == 1 and hour % 3):
            continue
        a = 2 * np.pi * hour / 12
        text = str(hour)
        scale = n / 330
        (tw, th), _ = cv2.getTextSize(text, font, scale, max(1, n // 160))
        rr = R * (0.97 - hour_len * 1.3 - 0.14)
        x, y = c + rr * np.sin(a) - tw / 2, c - rr * np.cos(a) + th / 2
        cv2.putText(img, text, (int(x), int(y)), font, scale, ink, max(1, n // 160), cv2.LINE_AA)
    _put_text_fit(
        img,
        _random_text(rng, 4, 8, spaces=False),
        int(c - R * 0.22),
        int(c - R * 0.42),
        int(R * 0.44),
        int(R * 0.12),
        ink,
        font,
    )
    return img


def label(rng: np.random.Generator, size=(64, 256)) -> np.ndarray:
    """A product label band (bottles, jars): a colour field, a logo shape and glyph rows."""
    h, w = _hw(size)
    c0, c1, c2 = _palette(rng, 3)
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = c0
    cv2.rectangle(img, (0, int(h * 0.7)), (w, h), c1, -1)
    cv2.circle(img, (int(w * rng.uniform(0.15, 0.85)), int(h * 0.38)), int(h * 0.25), c2, -1, cv2.LINE_AA)
    ink = (20, 20, 20) if np.mean(c0) > 120 else (240, 240, 240)
    _glyph_rows(img, rng, int(w * 0.05), int(h * 0.08), int(w * 0.6), int(h * 0.65), ink, rows=2)
    return img
