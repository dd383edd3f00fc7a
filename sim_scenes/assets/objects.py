"""Electronics (monitors, laptops, TVs) and small objects (mugs, books, vases, bottles, bowls,
pillows)."""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import PchipInterpolator

from coquad.geometry import axis_angle_to_quat_wxyz
from sim_scenes import textures as tx
from sim_scenes.assets.draft import ROT_X_90, Draft, attrs, lerp, near, pick_colour, size_draw
from sim_scenes.assets.meshes import lathe_mesh, torus_mesh


# --------------------------------------------------------------------------- electronics
def _screen_material(d: Draft, rng, aspect_hw: float, mode: str | None = None) -> str:
    img = tx.screen(rng, (max(32, int(256 * aspect_hw)), 256), mode=mode)
    return d.textured("screen", tx.fit_square(img, 256), specular=0.5, shininess=0.8)


def _monitor(rng, colour):
    c = pick_colour(rng, colour, ("black", "black", "grey", "white"))
    u, label = size_draw(rng)
    sw = lerp(0.5, 0.7, near(rng, u))
    shh = sw * 9 / 16
    bezel, hd = rng.uniform(0.008, 0.02), rng.uniform(0.02, 0.04)
    elev = rng.uniform(0.08, 0.15)
    d = Draft(rng)
    d.textured("main", tx.plastic(rng, 64, colour=tx.colour_rgb(c)), specular=0.5, shininess=0.6)
    _screen_material(d, rng, 9 / 16, mode="desktop")
    bw, bd = rng.uniform(0.2, 0.26), rng.uniform(0.15, 0.2)
    d.box((-bw / 2, -bd / 2, 0), (bw / 2, bd / 2, 0.012))
    nw, nd = rng.uniform(0.04, 0.06), rng.uniform(0.02, 0.03)
    hy1 = 0.02 + hd / 2  # housing back (the neck sits behind it)
    d.box((-nw / 2, hy1 - 0.005, 0.012), (nw / 2, hy1 - 0.005 + nd, elev + shh * 0.6))
    d.box((-sw / 2 - bezel, hy1 - hd, elev), (sw / 2 + bezel, hy1, elev + shh + 2 * bezel))
    d.box((-sw / 2, hy1 - hd - 0.002, elev + bezel), (sw / 2, hy1 - hd, elev + bezel + shh), "screen")
    return d.finish("monitor", "support", attrs(c, "plastic", label, "housing"), supported_by=("desk", "table"))


def _laptop(rng, colour):
    c = pick_colour(rng, colour, ("grey", "black", "white", "grey", "blue"))
    u, label = size_draw(rng)
    W, D = lerp(0.3, 0.38, near(rng, u)), lerp(0.21, 0.26, near(rng, u))
    base_t, lid_t = rng.uniform(0.014, 0.02), rng.uniform(0.005, 0.008)
    open_deg = rng.uniform(100, 120)
    d = Draft(rng)
    shell = tx.metal(rng, 64, colour=tx.colour_rgb(c), brushed=c in ("grey", "white"))
    deck = tx.fit_square(
        tx.keyboard(rng, (int(160 * D / W), 160), colour=tuple(int(v) for v in shell.mean((0, 1)) * 0.8)), 128
    )
    shell_sq = tx.fit_square(shell, 128)
    d.textured(
        "main", tx.cube_faces(shell_sq, shell_sq, shell_sq, shell_sq, deck, shell_sq), specular=0.6, shininess=0.6
    )
    d.textured("lid", shell, specular=0.6, shininess=0.6)
    _screen_material(d, rng, D / W)
    d.box((-W / 2, -D / 2, 0), (W / 2, D / 2, base_t))
    beta = math.radians(open_deg - 90.0)  # lean back from vertical
    q = axis_angle_to_quat_wxyz((1.0, 0.0, 0.0), -beta)
    up = np.array([0.0, math.sin(beta), math.cos(beta)])
    normal = np.array([0.0, -math.cos(beta), math.sin(beta)])  # toward the user
    hinge = np.array([0.0, D / 2 - 0.005, base_t])
    d.box_at(hinge + up * D / 2 - normal * lid_t / 2, (W / 2, lid_t / 2, D / 2), "lid", q)
    d.box_at(hinge + up * D / 2 + normal * 0.0008, (W / 2 - 0.012, 0.0008, D / 2 - 0.015), "screen", q)
    return d.finish("laptop", "support", attrs(c, "metal", label, "shell"), supported_by=("desk", "table"))


def _tv(rng, colour):
    c = pick_colour(rng, colour, ("black", "black", "grey"))
    u, label = size_draw(rng)
    sw = lerp(0.9, 1.45, near(rng, u))
    shh = sw * 9 / 16
    bezel, depth = rng.uniform(0.008, 0.02), rng.uniform(0.035, 0.06)
    elev = rng.uniform(0.05, 0.1)
    d = Draft(rng)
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
    return d.finish("tv", "support", attrs(c, "plastic", label, "housing"), supported_by=("tv_stand", "cabinet"))


# --------------------------------------------------------------------------- small objects
_SMALL_SUPPORTS = ("table", "desk", "cabinet", "shelf", "nightstand", "tv_stand")


def _mug(rng, colour):
    c = pick_colour(
        rng, colour, ("white", "red", "blue", "yellow", "green", "black", "orange", "pink", "purple", "grey")
    )
    u, label = size_draw(rng)
    r, H = lerp(0.035, 0.045, near(rng, u)), lerp(0.08, 0.11, near(rng, u))
    th = 0.005
    d = Draft(rng)
    d.textured("main", tx.tint(tx.ceramic(rng, 128), c, 0.85), specular=0.6, shininess=0.7)
    prof = [(0, 0), (r * 0.9, 0), (r, 0.008), (r, H), (r - th, H), (r - th, 0.012), (0, 0.012)]
    V, F = lathe_mesh(prof, 28)
    d.mesh(V, F, (0, 0, 0))
    if rng.random() < 0.5:
        d.flat("coffee", (60, 36, 20), specular=0.6, shininess=0.8)
        d.cylinder((0, 0, H * 0.72), r - th - 0.0005, 0.002, "coffee")
    Rh, rh = H * rng.uniform(0.25, 0.32), rng.uniform(0.005, 0.008)
    V, F = torus_mesh(Rh, rh, arc=math.pi * 1.15, major_segments=16, minor_segments=8)
    d.mesh(V, F, (r - 0.004, 0, H * 0.52), "main", ROT_X_90)
    return d.finish("mug", "support", attrs(c, "ceramic", label, "body"), supported_by=_SMALL_SUPPORTS)


def _book(rng, colour):
    c = pick_colour(rng, colour, tuple(tx.colour_names()))
    u, label = size_draw(rng)
    T, D, H = lerp(0.015, 0.06, rng.random()), lerp(0.13, 0.22, near(rng, u)), lerp(0.18, 0.30, near(rng, u))
    d = Draft(rng)
    cover = np.clip(np.asarray(tx.colour_rgb(c), float) * rng.uniform(0.85, 1.1), 0, 255)
    d.textured("main", tx.book_faces(rng, 128, cover=cover, extents_xyz=(T, D, H)), specular=0.2, shininess=0.2)
    d.box((-T / 2, -D / 2, 0), (T / 2, D / 2, H))
    return d.finish(
        "book",
        "support",
        attrs(c, "paper", label, "cover"),
        supported_by=("shelf", "table", "desk", "nightstand", "cabinet"),
    )


_VASE_SHAPES = {
    "cylinder": [(0.0, 0.85), (0.08, 1.0), (0.9, 1.0), (1.0, 1.1)],
    "bulb": [(0.0, 0.6), (0.3, 1.0), (0.6, 0.8), (0.82, 0.35), (1.0, 0.45)],
    "amphora": [(0.0, 0.45), (0.2, 0.8), (0.45, 1.0), (0.75, 0.6), (0.9, 0.4), (1.0, 0.55)],
    "cone": [(0.0, 0.5), (1.0, 1.0)],
}


def _vase(rng, colour):
    c = pick_colour(
        rng, colour, ("white", "blue", "green", "red", "yellow", "black", "purple", "orange", "pink", "grey")
    )
    u, label = size_draw(rng)
    H = lerp(0.2, 0.45, near(rng, u))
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
    d = Draft(rng)
    d.textured("main", tx.tint(tx.ceramic(rng, 128), c, 0.85), specular=0.7, shininess=0.7)
    d.mesh(V, F, (0, 0, 0))
    return d.finish("vase", "support", attrs(c, "ceramic", label, "body", style=shape), supported_by=_SMALL_SUPPORTS)


def _bottle(rng, colour):
    c = pick_colour(rng, colour, ("green", "brown", "blue", "white", "red", "orange"))
    u, label = size_draw(rng)
    H = lerp(0.2, 0.32, near(rng, u))
    rb = H * rng.uniform(0.13, 0.18)
    rn = rb * rng.uniform(0.3, 0.42)
    shoulder = H * rng.uniform(0.55, 0.68)
    neck = H * rng.uniform(0.8, 0.88)
    d = Draft(rng)
    glass = rng.random() < 0.6
    d.textured(
        "main",
        tx.plastic(rng, 64, colour=tx.colour_rgb(c)),
        specular=0.9 if glass else 0.5,
        shininess=0.9 if glass else 0.5,
    )
    d.flat("cap", str(rng.choice(["white", "black", "red", "yellow", "grey"])), specular=0.4)
    d.textured("label", tx.fit_square(tx.label(rng, (64, 256)), 128), specular=0.2)
    prof = [
        (0, 0),
        (rb * 0.95, 0),
        (rb, 0.006),
        (rb, shoulder),
        (rb * 0.75, (shoulder + neck) / 2 - H * 0.03),
        (rn, neck),
        (rn, H - 0.02),
        (0, H - 0.02),
    ]
    V, F = lathe_mesh(prof, 24)
    d.mesh(V, F, (0, 0, 0))
    d.cylinder((0, 0, H - 0.01), rn * 1.15, 0.01, "cap")
    d.cylinder((0, 0, shoulder * 0.5), rb * 1.01, shoulder * 0.25, "label")
    return d.finish(
        "bottle",
        "support",
        attrs(c, "glass" if glass else "plastic", label, "body"),
        supported_by=("table", "desk", "cabinet", "shelf", "nightstand"),
    )


def _bowl(rng, colour):
    c = pick_colour(rng, colour, ("white", "blue", "red", "green", "yellow", "beige", "grey", "black"))
    u, label = size_draw(rng)
    R = lerp(0.07, 0.14, near(rng, u))
    H = R * rng.uniform(0.5, 0.75)
    foot, th = R * rng.uniform(0.35, 0.5), min(0.006, R * 0.06)
    ts = np.linspace(0, 1, 8)
    outer = [(float(foot + (R - foot) * math.sin(t * math.pi / 2)), float(t * H)) for t in ts]
    inner = [(float(max(rr - th, th)), z) for rr, z in outer[::-1] if z > th]
    prof = [(0.0, 0.0)] + outer + inner + [(0.0, th)]
    V, F = lathe_mesh(prof, 28)
    d = Draft(rng)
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
    return d.finish(
        "bowl", "support", attrs(c, "ceramic", label, "body"), supported_by=("table", "desk", "cabinet", "shelf")
    )


def _pillow(rng, colour):
    c = pick_colour(rng, colour, tuple(tx.colour_names()))
    u, label = size_draw(rng)
    W, D = lerp(0.4, 0.65, near(rng, u)), lerp(0.3, 0.45, near(rng, u))
    T = lerp(0.1, 0.18, near(rng, u))
    d = Draft(rng)
    d.fabric("main", c, px=128)
    re = T * 0.25  # seam: a rounded-rectangle ring of capsules
    d.ellipsoid((0, 0, T / 2), (W / 2 - re * 0.5, D / 2 - re * 0.5, T / 2))  # plump centre
    for sy in (-1, 1):
        d.between("capsule", (-(W / 2 - re), sy * (D / 2 - re), T / 2), (W / 2 - re, sy * (D / 2 - re), T / 2), re)
    for sx in (-1, 1):
        d.between("capsule", (sx * (W / 2 - re), -(D / 2 - re), T / 2), (sx * (W / 2 - re), D / 2 - re, T / 2), re)
    return d.finish("pillow", "support", attrs(c, "fabric", label, "cover"), supported_by=("sofa", "bed", "armchair"))


#: The categories built here, in the registry's order.
BUILDERS = {
    "monitor": _monitor,
    "laptop": _laptop,
    "tv": _tv,
    "mug": _mug,
    "book": _book,
    "vase": _vase,
    "bottle": _bottle,
    "bowl": _bowl,
    "pillow": _pillow,
}
