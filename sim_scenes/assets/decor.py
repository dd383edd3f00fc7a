"""Lamps, plants and floor objects (boxes, bins, stools, rugs), and wall hangings (pictures, clocks)."""

from __future__ import annotations

import math

import numpy as np

from sim_scenes import textures as tx
from sim_scenes.assets.draft import ROT_X_90, Draft, attrs, leg_material, lerp, near, pick_colour, quat_frame, size_draw
from sim_scenes.assets.meshes import lathe_mesh, torus_mesh


def _shade_ring(r_bottom: float, r_top: float, height: float, z0: float, wall: float = 0.004):
    """A lampshade wall (frustum ring, open at both ends) as a lathe mesh."""
    prof = [(r_bottom, z0), (r_top, z0 + height), (r_top - wall, z0 + height), (r_bottom - wall, z0)]
    return lathe_mesh(prof, 28)


def _lamp_colours():
    return ("white", "beige", "black", "red", "yellow", "grey", "blue", "green", "orange")


def _floor_lamp(rng, colour):
    c = pick_colour(rng, colour, _lamp_colours())
    u, label = size_draw(rng)
    H = lerp(1.4, 1.8, near(rng, u))
    base_r, pole_r = rng.uniform(0.12, 0.18), rng.uniform(0.01, 0.018)
    rb, rt = rng.uniform(0.18, 0.25), rng.uniform(0.11, 0.17)
    sh = rng.uniform(0.25, 0.35)
    d = Draft(rng)
    d.fabric("main", c, px=128, weave="plain")
    d.flat("metal", str(rng.choice(["black", "grey", "yellow"])), specular=0.8, shininess=0.8)
    d.flat("bulb", (255, 250, 230), specular=0.1)
    d.cylinder((0, 0, 0.0125), base_r, 0.0125, "metal")
    d.cylinder((0, 0, 0.025 + (H - 0.025 - sh * 0.4) / 2), pole_r, (H - 0.025 - sh * 0.4) / 2, "metal")
    V, F = _shade_ring(rb, rt, sh, 0.0)
    d.mesh(V, F, (0, 0, H - sh), "main")
    d.sphere((0, 0, H - sh * 0.45), min(0.05, rt * 0.5), "bulb")
    return d.finish("floor_lamp", "corner", attrs(c, "fabric", label, "shade"))


def _table_lamp(rng, colour):
    c = pick_colour(rng, colour, _lamp_colours())
    u, label = size_draw(rng)
    H = lerp(0.35, 0.6, near(rng, u))
    rb, rt = H * rng.uniform(0.28, 0.36), H * rng.uniform(0.18, 0.25)
    sh = H * rng.uniform(0.35, 0.45)
    d = Draft(rng)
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
    return d.finish(
        "table_lamp",
        "support",
        attrs(c, "fabric", label, "shade"),
        supported_by=("desk", "nightstand", "cabinet", "table", "tv_stand"),
    )


def _pot(d: Draft, rng, c: str, pot_h: float, r_top: float) -> tuple[float, str]:
    """A plant pot (solid with a recessed soil surface); returns (soil height, pot material)."""
    if c in ("orange", "brown") and rng.random() < 0.7:
        d.textured("main", tx.tint(tx.terracotta(rng, 128), c, 0.5), specular=0.1, shininess=0.1)
        material = "terracotta"
    else:
        d.textured(
            "main", tx.tint(tx.ceramic(rng, 128, decorated=rng.random() < 0.4), c, 0.85), specular=0.5, shininess=0.5
        )
        material = "ceramic"
    d.textured("soil", tx.soil(rng, 64), specular=0.0, shininess=0.0)
    r_bot = r_top * rng.uniform(0.68, 0.85)
    lip = r_top * rng.uniform(0.04, 0.09)
    soil_z = pot_h * 0.86
    prof = [
        (0, 0),
        (r_bot, 0),
        (r_top, pot_h * 0.9),
        (r_top + lip, pot_h * 0.9),
        (r_top + lip, pot_h),
        (r_top * 0.95, pot_h),
        (r_top * 0.95, soil_z),
        (0, soil_z),
    ]
    V, F = lathe_mesh(prof, 28)
    d.mesh(V, F, (0, 0, 0), "main")
    d.cylinder((0, 0, soil_z + 0.004), r_top * 0.94, 0.004, "soil")
    return soil_z + 0.008, material


def _foliage(d: Draft, rng, soil_z: float, top_z: float, spread: float, kind: str) -> None:
    """Leaves above a pot: ellipsoid clusters, stems with leaves, upright blades or a small tree."""
    d.textured("leaf", tx.leaf(rng, 128), specular=0.2, shininess=0.3)
    d.textured(
        "leaf2",
        tx.leaf(rng, 128, colour=tuple(int(v) for v in rng.uniform([30, 80, 25], [90, 150, 70]))),
        specular=0.2,
        shininess=0.3,
    )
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
            d.ellipsoid(
                centre, (leaf_len / 2, leaf_len * rng.uniform(0.18, 0.28), max(0.004, leaf_len * 0.03)), "leaf", q
            )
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
            d.ellipsoid(
                base + up * h / 2,
                (max(0.01, h * rng.uniform(0.06, 0.1)), max(0.003, h * 0.012), h / 2),
                "leaf" if i % 2 else "leaf2",
                q,
            )


def _plant_common(rng, colour, small: bool):
    c = pick_colour(
        rng, colour, ("white", "grey", "black", "orange", "brown", "blue", "yellow", "red", "beige", "green")
    )
    u, label = size_draw(rng)
    H = lerp(0.2, 0.45, u) if small else lerp(0.6, 1.6, u)
    pot_h = H * (rng.uniform(0.32, 0.45) if small else rng.uniform(0.22, 0.32))
    r_top = pot_h * rng.uniform(0.45, 0.7) if not small else pot_h * rng.uniform(0.5, 0.8)
    kinds = ("bush", "leafy", "spiky") if small else ("bush", "leafy", "spiky", "tree")
    kind = str(rng.choice(kinds))
    d = Draft(rng)
    soil_z, pot_material = _pot(d, rng, c, pot_h, r_top)
    _foliage(d, rng, soil_z, H, spread=max(r_top * 1.6, H * 0.22), kind=kind)
    return d, c, label, kind, pot_material


def _plant(rng, colour):
    d, c, label, kind, pot_material = _plant_common(rng, colour, small=False)
    return d.finish("plant", "corner", attrs(c, pot_material, label, "pot", style=kind))


def _plant_small(rng, colour):
    d, c, label, kind, pot_material = _plant_common(rng, colour, small=True)
    return d.finish(
        "plant_small",
        "support",
        attrs(c, pot_material, label, "pot", style=kind),
        supported_by=("table", "desk", "shelf", "cabinet", "nightstand", "tv_stand"),
    )


def _box(rng, colour):
    c = pick_colour(rng, colour, ("brown", "brown", "beige"))
    u, label = size_draw(rng)
    W, D, H = lerp(0.3, 0.7, near(rng, u)), lerp(0.25, 0.5, near(rng, u)), lerp(0.2, 0.5, near(rng, u))
    d = Draft(rng)
    faces = tx.cardboard_faces(rng, 128, (W, D, H))
    d.textured("main", faces if c == "brown" else tx.tint(faces, c, 0.6), specular=0.05, shininess=0.05)
    d.box((-W / 2, -D / 2, 0), (W / 2, D / 2, H))
    return d.finish("box", "floor", attrs(c, "cardboard", label, "box"))


def _bin(rng, colour):
    c = pick_colour(rng, colour, ("grey", "black", "white", "blue", "green", "red"))
    u, label = size_draw(rng)
    H, rt = lerp(0.28, 0.45, near(rng, u)), lerp(0.11, 0.17, near(rng, u))
    rb = rt * rng.uniform(0.75, 0.92)
    style = str(rng.choice(["open", "pedal"]))
    d = Draft(rng)
    if style == "pedal":
        d.textured(
            "main", tx.metal(rng, 128, colour=tx.colour_rgb(c), brushed=c == "grey"), specular=0.8, shininess=0.7
        )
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
    return d.finish("bin", "floor", attrs(c, material, label, "body", style=style))


def _stool(rng, colour):
    c = pick_colour(rng, colour, ("brown", "black", "white", "red", "grey", "beige", "blue"))
    u, label = size_draw(rng)
    H = lerp(0.45, 0.75, near(rng, u))
    r = lerp(0.15, 0.2, near(rng, u))
    seat_t = rng.uniform(0.03, 0.05)
    n_legs = int(rng.choice([3, 4]))
    d = Draft(rng)
    if rng.random() < 0.5:
        d.wood("main", c, px=128)
        material = "wood"
    else:
        d.fabric("main", c, px=128)
        material = "fabric"
    legs = leg_material(d, rng)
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
    return d.finish("stool", "floor", attrs(c, material, label, "seat", legs=n_legs))


def _rug(rng, colour):
    c = pick_colour(rng, colour, ("red", "blue", "beige", "grey", "green", "purple", "orange", "brown"))
    u, label = size_draw(rng)
    W = lerp(1.2, 3.0, near(rng, u))
    D = min(W, lerp(0.8, 2.0, near(rng, u)))
    H = rng.uniform(0.008, 0.015)
    d = Draft(rng)
    px = 256
    img = tx.patterned_rug(rng, (max(32, int(px * D / W)), px))
    d.textured("main", tx.fit_square(tx.tint(img, c, 0.55), px), specular=0.02, shininess=0.02)
    d.box((-W / 2, -D / 2, 0), (W / 2, D / 2, H))
    return d.finish("rug", "rug", attrs(c, "fabric", label, "field"))


def _picture(rng, colour):
    c = pick_colour(rng, colour, ("black", "white", "brown", "yellow", "grey", "beige"))
    u, label = size_draw(rng)
    W = lerp(0.3, 1.0, near(rng, u))
    H = float(np.clip(W * rng.uniform(0.6, 1.4), 0.25, 0.9))
    fw, depth = rng.uniform(0.02, 0.06) * (0.6 + W), rng.uniform(0.02, 0.04)
    d = Draft(rng)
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
    return d.finish("picture", "wall_hanging", attrs(c, material, label, "frame"))


def _clock(rng, colour):
    c = pick_colour(rng, colour, ("black", "white", "brown", "red", "blue", "grey", "yellow"))
    u, label = size_draw(rng)
    R = lerp(0.25, 0.4, near(rng, u)) / 2
    depth = rng.uniform(0.035, 0.06)
    d = Draft(rng)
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
    d.cylinder((0, 0, R), R, depth / 2, "main", ROT_X_90)
    dial_y = -depth / 2 - 0.002
    d.cylinder((0, dial_y, R), R * 0.88, 0.002, "dial", ROT_X_90)
    hour, minute = rng.uniform(0, 12), rng.uniform(0, 60)
    for length, width, ang, key, dy in (
        (0.5 * R, 0.05 * R, hour / 12 * 2 * np.pi, "hands", 0.004),
        (0.78 * R, 0.035 * R, minute / 60 * 2 * np.pi, "hands", 0.006),
        (0.82 * R, 0.012 * R, rng.uniform(0, 2 * np.pi), "second", 0.008),
    ):
        # clockwise from 12 o'clock as seen from the front (−y): direction (sin a, 0, cos a)
        dirv = np.array([math.sin(ang), 0.0, math.cos(ang)])
        centre = np.array([0.0, dial_y - 0.002 - dy, R]) + dirv * length * 0.4
        q = quat_frame(dirv, (0, -1, 0))
        d.box_at(centre, (length / 2, width / 2, 0.0015), key, q)
    d.cylinder((0, dial_y - 0.012, R), 0.04 * R + 0.004, 0.0035, "hands", ROT_X_90)
    return d.finish("clock", "wall_hanging", attrs(c, material, label, "rim"))


#: The categories built here, in the registry's order.
BUILDERS = {
    "floor_lamp": _floor_lamp,
    "table_lamp": _table_lamp,
    "plant": _plant,
    "plant_small": _plant_small,
    "box": _box,
    "bin": _bin,
    "stool": _stool,
    "rug": _rug,
    "picture": _picture,
    "clock": _clock,
}
