"""Furniture builders: tables, chairs, armchairs, sofas, beds, cabinets, nightstands, wardrobes,
shelves, desks, TV stands."""

from __future__ import annotations

from sim_scenes import textures as tx
from sim_scenes.assets.draft import Draft, attrs, leg_material, lerp, near, pick_colour, size_draw


def _table(rng, colour):
    c = pick_colour(rng, colour, ("brown", "beige", "black", "white", "grey"))
    u, label = size_draw(rng)
    W, D = lerp(0.8, 1.8, near(rng, u)), lerp(0.6, 1.0, near(rng, u))
    H = rng.uniform(0.70, 0.80)
    top_t = rng.uniform(0.03, 0.05)
    style = str(rng.choice(["square_legs", "round_metal_legs", "trestle"]))
    d = Draft(rng)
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
                d.cylinder(
                    (sx * (W / 2 - inset - r), sy * (D / 2 - inset - r), (H - top_t) / 2), r, (H - top_t) / 2, "legs"
                )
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
    return d.finish("table", "middle", attrs(c, "wood", label, "top", style=style))


def _chair(rng, colour):
    c = pick_colour(rng, colour, ("brown", "beige", "black", "white", "red", "blue", "green", "grey"))
    u, label = size_draw(rng)
    W, D = lerp(0.40, 0.50, near(rng, u)), lerp(0.40, 0.50, near(rng, u))
    seat_top = rng.uniform(0.42, 0.48)
    back_h = lerp(0.35, 0.50, near(rng, u))
    s = rng.uniform(0.03, 0.045)
    style = str(rng.choice(["wooden", "upholstered"]))
    d = Draft(rng)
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
    return d.finish(
        "chair", "floor", attrs(c, material, label, "frame" if style == "wooden" else "upholstery", style=style)
    )


def _upholstery(d: Draft, rng, c: str, px: int = 256) -> str:
    """Fabric (or for some colours sometimes leather) main material; returns its material name."""
    if c in ("brown", "black", "beige", "red") and rng.random() < 0.35:
        d.textured("main", tx.tint(tx.leather(rng, px), c, 0.9), specular=0.4, shininess=0.5)
        return "leather"
    d.fabric("main", c, px=px)
    return "fabric"


def _short_legs(d: Draft, rng, W: float, D: float, leg_h: float, inset: float, key: str) -> None:
    r = rng.uniform(0.018, 0.03)
    for sx in (-1, 1):
        for sy in (-1, 1):
            d.cylinder((sx * (W / 2 - inset), sy * (D / 2 - inset), leg_h / 2), r, leg_h / 2, key)


def _armchair(rng, colour):
    c = pick_colour(
        rng, colour, ("grey", "blue", "green", "red", "beige", "brown", "black", "purple", "yellow", "orange", "pink")
    )
    u, label = size_draw(rng)
    W, D = lerp(0.70, 0.95, near(rng, u)), lerp(0.72, 0.90, near(rng, u))
    H = lerp(0.75, 1.0, near(rng, u))
    seat = rng.uniform(0.40, 0.46)
    leg_h = rng.uniform(0.05, 0.12)
    arm_w, arm_h = rng.uniform(0.10, 0.17), rng.uniform(0.56, 0.66)
    back_t = rng.uniform(0.15, 0.22)
    cush_t = rng.uniform(0.1, 0.14)
    d = Draft(rng)
    material = _upholstery(d, rng, c)
    legs = leg_material(d, rng)
    _short_legs(d, rng, W, D, leg_h, 0.06, legs)
    d.box((-W / 2 + arm_w, -D / 2 + 0.02, leg_h), (W / 2 - arm_w, D / 2 - back_t, seat - cush_t))
    d.box((-W / 2 + arm_w + 0.005, -D / 2, seat - cush_t), (W / 2 - arm_w - 0.005, D / 2 - back_t, seat))
    d.box((-W / 2, D / 2 - back_t, leg_h), (W / 2, D / 2, H - back_t / 2))
    d.between(
        "capsule",
        (-W / 2 + back_t / 2, D / 2 - back_t / 2, H - back_t / 2),
        (W / 2 - back_t / 2, D / 2 - back_t / 2, H - back_t / 2),
        back_t / 2,
    )
    for sx in (-1, 1):
        x0, x1 = sorted((sx * W / 2, sx * (W / 2 - arm_w)))
        d.box((x0, -D / 2 + 0.01, leg_h), (x1, D / 2 - back_t, arm_h - arm_w / 2))
        xc = (x0 + x1) / 2
        d.between(
            "capsule",
            (xc, -D / 2 + 0.01 + arm_w / 2, arm_h - arm_w / 2),
            (xc, D / 2 - back_t, arm_h - arm_w / 2),
            arm_w / 2,
        )
    m = 0.04
    d.surface(
        seat,
        (-W / 2 + arm_w + m, W / 2 - arm_w - m),
        (-D / 2 + m, D / 2 - back_t - m),
        clearance=arm_h - seat + 0.3,
        name="seat",
    )
    return d.finish("armchair", "corner", attrs(c, material, label, "upholstery"))


def _sofa(rng, colour):
    c = pick_colour(
        rng,
        colour,
        ("grey", "blue", "green", "red", "beige", "brown", "black", "purple", "yellow", "orange", "pink", "white"),
    )
    u, label = size_draw(rng)
    W, D = lerp(1.6, 2.4, near(rng, u)), lerp(0.80, 1.0, near(rng, u))
    H = lerp(0.75, 0.95, near(rng, u))
    seat = rng.uniform(0.42, 0.48)
    leg_h = rng.uniform(0.04, 0.12)
    arm_w, arm_h = rng.uniform(0.12, 0.24), rng.uniform(0.56, 0.70)
    back_t = rng.uniform(0.16, 0.24)
    cush_t = rng.uniform(0.12, 0.16)
    back_cush = rng.uniform(0.12, 0.18)
    n_seats = 2 if W < 1.9 else 3
    d = Draft(rng)
    material = _upholstery(d, rng, c)
    legs = leg_material(d, rng)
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
    d.between(
        "capsule",
        (-W / 2 + back_t / 2, D / 2 - back_t / 2, H - back_t / 2),
        (W / 2 - back_t / 2, D / 2 - back_t / 2, H - back_t / 2),
        back_t / 2,
    )
    for sx in (-1, 1):
        x0, x1 = sorted((sx * W / 2, sx * inner_x))
        d.box((x0, -D / 2 + 0.01, leg_h), (x1, D / 2 - back_t, arm_h - arm_w / 2))
        xc = (x0 + x1) / 2
        d.between(
            "capsule",
            (xc, -D / 2 + 0.01 + arm_w / 2, arm_h - arm_w / 2),
            (xc, D / 2 - back_t, arm_h - arm_w / 2),
            arm_w / 2,
        )
    m = 0.05
    d.surface(seat, (-inner_x + m, inner_x - m), (-D / 2 + m, front_of_back - m), clearance=H - seat, name="seat")
    return d.finish("sofa", "wall", attrs(c, material, label, "upholstery", seats=n_seats))


def _bed(rng, colour):
    c = pick_colour(rng, colour, ("white", "blue", "grey", "beige", "pink", "green", "purple", "red", "yellow"))
    u, label = size_draw(rng)
    W, L = lerp(0.9, 1.8, near(rng, u, 0.1)), lerp(1.95, 2.15, near(rng, u))
    frame_h, mat_t = rng.uniform(0.22, 0.32), rng.uniform(0.18, 0.25)
    head_h, head_t = rng.uniform(0.9, 1.25), rng.uniform(0.05, 0.09)
    leg_h = rng.uniform(0.05, 0.12)
    d = Draft(rng)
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
    return d.finish("bed", "wall", attrs(c, "fabric", label, "bedding", width="double" if W > 1.3 else "single"))


def _handle(d: Draft, x: float, z: float, y_front: float, vertical: bool, length: float, key: str = "handle") -> None:
    """A bar handle on a front face at y_front (protruding toward −y)."""
    t = 0.012
    if vertical:
        d.box((x - t / 2, y_front - 0.025, z - length / 2), (x + t / 2, y_front, z + length / 2), key)
    else:
        d.box((x - length / 2, y_front - 0.025, z - t / 2), (x + length / 2, y_front, z + t / 2), key)


def _handle_material(d: Draft, rng) -> str:
    return d.flat("handle", str(rng.choice(["grey", "black", "yellow"])), specular=0.8, shininess=0.8)


def _fronts(
    d: Draft, rng, x0: float, x1: float, z0: float, z1: float, y_front: float, layout: str, n: int, key: str = "main_v"
) -> None:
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
            _handle(
                d,
                hx,
                z0 + (z1 - z0) * 0.6 if z1 - z0 > 1.0 else (z0 + z1) / 2,
                y_front - t,
                True,
                min(0.25, (z1 - z0) * 0.3),
            )
    else:
        h = (z1 - z0) / n
        for i in range(n):
            a, b = z0 + i * h + gap / 2, z0 + (i + 1) * h - gap / 2
            d.box((x0 + gap, y_front - t, a), (x1 - gap, y_front, b), key)
            _handle(d, (x0 + x1) / 2, (a + b) / 2 + h * 0.15, y_front - t, False, min(0.3, (x1 - x0) * 0.35))


def _case_colour(rng, colour):
    return pick_colour(rng, colour, ("brown", "beige", "white", "black", "grey", "brown", "beige", "blue", "green"))


def _cabinet(rng, colour):
    c = _case_colour(rng, colour)
    u, label = size_draw(rng)
    W, D = lerp(0.6, 1.2, near(rng, u)), lerp(0.35, 0.55, near(rng, u))
    H = lerp(0.7, 1.1, near(rng, u))
    plinth, top_t = rng.uniform(0.05, 0.1), rng.uniform(0.02, 0.035)
    d = Draft(rng)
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
    return d.finish("cabinet", "wall", attrs(c, "wood", label, "body", doors=n_doors))


def _nightstand(rng, colour):
    c = _case_colour(rng, colour)
    u, label = size_draw(rng)
    W, D = lerp(0.4, 0.55, near(rng, u)), lerp(0.35, 0.45, near(rng, u))
    H = lerp(0.45, 0.65, near(rng, u))
    leg_h = rng.uniform(0.08, 0.15) if rng.random() < 0.6 else 0.0
    d = Draft(rng)
    d.wood("main", c, px=128, vertical_key="main_v")
    _handle_material(d, rng)
    ft = 0.018
    if leg_h:
        for sx in (-1, 1):
            for sy in (-1, 1):
                d.box(
                    (sx * (W / 2 - 0.02) - 0.015, sy * (D / 2 - 0.02) - 0.015, 0),
                    (sx * (W / 2 - 0.02) + 0.015, sy * (D / 2 - 0.02) + 0.015, leg_h),
                    "main_v",
                )
    d.box((-W / 2, -D / 2 + ft, leg_h), (W / 2, D / 2, H), "main_v")
    n = int(rng.integers(2, 4))
    if rng.random() < 0.4:  # one drawer above an open niche
        niche_top = H - (H - leg_h) * 0.4
        d.flat("niche", (40, 36, 32))
        d.box(
            (-W / 2 + 0.02, -D / 2 + ft - 0.001, leg_h + 0.02),
            (W / 2 - 0.02, -D / 2 + ft + 0.002, niche_top - 0.02),
            "niche",
        )
        _fronts(d, rng, -W / 2, W / 2, niche_top, H - 0.005, -D / 2 + ft, "drawers", 1)
    else:
        _fronts(d, rng, -W / 2, W / 2, leg_h + 0.01, H - 0.005, -D / 2 + ft, "drawers", n)
    m = 0.025
    d.surface(H, (-W / 2 + m, W / 2 - m), (-D / 2 + m, D / 2 - m))
    return d.finish("nightstand", "wall", attrs(c, "wood", label, "body"))


def _wardrobe(rng, colour):
    c = _case_colour(rng, colour)
    u, label = size_draw(rng)
    W, D = lerp(0.8, 1.6, near(rng, u)), lerp(0.5, 0.62, near(rng, u))
    H = lerp(1.8, 2.2, near(rng, u))
    plinth = rng.uniform(0.06, 0.1)
    d = Draft(rng)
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
    return d.finish("wardrobe", "wall", attrs(c, "wood", label, "body", doors=n_doors))


def _shelf(rng, colour):
    c = _case_colour(rng, colour)
    u, label = size_draw(rng)
    W, D = lerp(0.6, 1.2, near(rng, u)), lerp(0.25, 0.40, near(rng, u))
    H = lerp(1.0, 2.0, near(rng, u, 0.1))
    t, back_t, kick = rng.uniform(0.018, 0.025), 0.008, rng.uniform(0.04, 0.07)
    d = Draft(rng)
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
    return d.finish("shelf", "wall", attrs(c, "wood", label, "body", levels=n_levels))


def _desk(rng, colour):
    c = _case_colour(rng, colour)
    u, label = size_draw(rng)
    W, D = lerp(1.0, 1.6, near(rng, u)), lerp(0.55, 0.8, near(rng, u))
    H = rng.uniform(0.72, 0.78)
    top_t = rng.uniform(0.025, 0.035)
    style = str(rng.choice(["pedestal", "legs"]))
    d = Draft(rng)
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
                d.box(
                    (cx - s / 2, cy - s / 2, 0),
                    (cx + s / 2, cy + s / 2, zt),
                    "main_v" if leg_kind == "wood" else "legs",
                )
        d.box((-W / 2 + 0.06, -D / 2 + 0.04, zt - 0.12), (W / 2 - 0.06, -D / 2 + 0.06, zt))  # front apron / drawer
        _handle(d, 0.0, zt - 0.06, -D / 2 + 0.04, False, 0.2)
        d.box((-W / 2 + 0.06, D / 2 - 0.06, zt - 0.3), (W / 2 - 0.06, D / 2 - 0.04, zt))
    m = 0.03
    d.surface(H, (-W / 2 + m, W / 2 - m), (-D / 2 + m, D / 2 - m))
    return d.finish("desk", "wall", attrs(c, "wood", label, "top", style=style))


def _tv_stand(rng, colour):
    c = _case_colour(rng, colour)
    u, label = size_draw(rng)
    W, D = lerp(1.0, 1.8, near(rng, u)), lerp(0.35, 0.5, near(rng, u))
    H = lerp(0.4, 0.6, near(rng, u))
    t = 0.02
    leg_h = rng.uniform(0.05, 0.12)
    d = Draft(rng)
    d.wood("main", c, vertical_key="main_v")
    d.flat("inside", (45, 40, 36))
    _handle_material(d, rng)
    legs = leg_material(d, rng)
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
    d.surface(
        leg_h + t,
        (xs[1] + t / 2 + 0.01, xs[2] - t / 2 - 0.01),
        (-D / 2 + m, D / 2 - 0.01 - m),
        clearance=H - 2 * t - leg_h,
        name="level_0",
    )
    return d.finish("tv_stand", "wall", attrs(c, "wood", label, "body"))


#: The categories built here, in the registry's order.
BUILDERS = {
    "table": _table,
    "chair": _chair,
    "armchair": _armchair,
    "sofa": _sofa,
    "bed": _bed,
    "cabinet": _cabinet,
    "nightstand": _nightstand,
    "wardrobe": _wardrobe,
    "shelf": _shelf,
    "desk": _desk,
    "tv_stand": _tv_stand,
}
