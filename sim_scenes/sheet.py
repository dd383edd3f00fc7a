"""A contact sheet of one scene: each robot's frames, depth and instance maps (three rows per
robot), plus a top view of the room with every robot's path in its own colour (and, for more than
two robots, each robot's region and the overlap graph). For docs and for a first look at generated
data."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coquad.dataset import Dataset
from coquad.relations import Box


def _colour_ids(ids: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(7)
    lut = rng.integers(40, 255, (int(ids.max()) + 1 if ids.size else 1, 3)).astype(np.uint8)
    lut[0] = 0
    return lut[ids]


def _colour_depth(d: np.ndarray, far: float = 8.0) -> np.ndarray:
    import matplotlib

    x = np.clip(np.nan_to_num(d, nan=far) / far, 0, 1)
    rgb = (matplotlib.colormaps["turbo"](1 - x)[..., :3] * 255).astype(np.uint8)
    rgb[~np.isfinite(d)] = 0
    return rgb


#: one colour per robot, A first (two robots: red and blue, as the sheets always had)
AGENT_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:olive", "tab:cyan")


def _draw_regions(ax, paths: dict, agents: list[str], colours: dict) -> None:
    """Each robot's region (scene.json `extra.paths.regions`, N > 2) as a tint and an outline."""
    from matplotlib.colors import ListedColormap

    from coquad.io import rle_decode

    res, (x0, y0) = paths["grid_res_m"], paths["grid_origin_xy"]
    for a in agents:
        if a not in paths["regions"]:
            continue
        m = rle_decode(paths["regions"][a], f"extra.paths.regions.{a}")
        ext = (x0, x0 + m.shape[1] * res, y0, y0 + m.shape[0] * res)
        tint = np.ma.masked_where(~m, np.ones(m.shape))
        ax.imshow(tint, origin="lower", extent=ext, cmap=ListedColormap([colours[a]]), alpha=0.13, zorder=0)
        ax.contour(m.astype(float), levels=[0.5], origin="lower", extent=ext, colors=[colours[a]], linewidths=0.7)


def contact_sheet(data: str | Path, scene_key: str, out: str | Path, per_agent: int = 4) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = Dataset(data)
    sc, ann = ds.scene(scene_key), ds.annotations(scene_key)
    agents = sc.agents
    colours = dict(zip(agents, AGENT_COLOURS))
    wide = min(len(agents) - 2, 2)  # a taller sheet gets a wider map (two robots: as it always was)
    fig = plt.figure(figsize=(3.2 * (per_agent + wide) + 4.5, 2.5 * 3 * len(agents)))
    gs = fig.add_gridspec(3 * len(agents), per_agent + 2 + wide)
    for ai, a in enumerate(agents):
        n = sc.info.agents[a].num_frames
        for k, i in enumerate(np.linspace(0, n - 1, per_agent).astype(int)):
            for row, img in enumerate(
                (sc.rgb(a, i), _colour_depth(sc.depth_m(a, i)), _colour_ids(ann.instance_map(a, i)))
            ):
                ax = fig.add_subplot(gs[3 * ai + row, k])
                ax.imshow(img)
                ax.set_xticks([])
                ax.set_yticks([])
                if k == 0:
                    ax.set_ylabel(f"{a}: " + ("RGB", "depth", "instances")[row])
                if row == 0:
                    ax.set_title(f"robot {a}, frame {i}", fontsize=9)
    ax = fig.add_subplot(gs[:, per_agent:])
    extra = sc.info.extra
    room_info = extra["summary"]["room"]
    if "outline" in room_info:
        room = np.array(room_info["outline"])
        ax.plot(*np.r_[room, room[:1]].T, "k-")
    else:  # a scanned scene: its mesh's bounds (the walls are in the mesh, not an outline)
        x0, x1, y0, y1 = room_info["bounds"]
        ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "k--", lw=0.8)
    for x0, x1, y0, y1, _h in room_info.get("partitions", []):
        ax.fill([x0, x1, x1, x0], [y0, y0, y1, y1], color="k")
    floor_z = extra["summary"].get("floor_z_m", 0.0)
    for o in extra["layout"]:
        c = np.array(o["obb_center"])
        # a scanned object has no anchor: one whose box starts well above the floor stands on something
        anchor = o.get("anchor") or ("support" if c[2] - o["obb_size"][2] / 2 > floor_z + 0.3 else "floor")
        fp = Box(o["id"], o["category"], c, o["obb_size"], o["yaw_rad"]).footprint
        ax.fill(
            *np.r_[fp, fp[:1]].T,
            alpha=0.25 if anchor != "support" else 0.6,
            color={"support": "tab:orange", "wall_hanging": "tab:purple", "rug": "pink"}.get(anchor, "grey"),
        )
        if anchor not in ("support",):
            ax.text(c[0], c[1], o["category"], fontsize=6, ha="center", va="center")
    paths = extra.get("paths", {})
    if "regions" in paths:
        _draw_regions(ax, paths, agents, colours)
    for a in agents:
        P = ann.world_poses(a).positions
        ax.plot(P[:, 0], P[:, 1], "-", color=colours[a], lw=1.5, label=f"robot {a}")
        ax.plot(P[0, 0], P[0, 1], "o", color=colours[a])
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    title = (
        f"{scene_key}: {extra['summary']['room_type']} room, "
        f"{extra['summary']['num_objects']} objects, overlap {extra['summary']['overlap_fraction']:.0%}"
    )
    graph = sc.info.overlap_graph
    if graph:
        title += f"\n{len(agents)} robots, overlap graph: " + ", ".join(
            f"{x}–{y} {f:.0%}" for x, y, f in graph["edges"]
        )
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=70)
    plt.close(fig)
    return out


def sensor_sheet(ideal: str | Path, other: str | Path, scene_key: str, out: str | Path, frames: int = 3) -> Path:
    """Ideal vs another sensor condition of the same scene, frame for frame: RGB (with a zoomed
    crop, where blur and noise show) and depth (black: no depth) of robot A."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    si, so = Dataset(ideal).scene(scene_key), Dataset(other).scene(scene_key)
    conds = (si.info.sensor.condition, so.info.sensor.condition)
    n = si.info.agents["A"].num_frames
    picks = np.linspace(n // 6, n - 1 - n // 6, frames).astype(int)
    fig, axes = plt.subplots(frames, 6, figsize=(20, 2.6 * frames))
    axes = np.atleast_2d(axes)
    for r, i in enumerate(picks):
        for c, (sc, cond) in enumerate(((si, conds[0]), (so, conds[1]))):
            rgb, d = sc.rgb("A", i), sc.depth_m("A", i)
            h, w = rgb.shape[:2]
            crop = rgb[h // 3 : h // 3 + h // 4, w // 3 : w // 3 + w // 4]
            fill = np.isfinite(d).mean()
            for k, (img, title) in enumerate(
                (
                    (rgb, f"{cond}: RGB"),
                    (crop, f"{cond}: RGB, zoom ×4"),
                    (_colour_depth(d), f"{cond}: depth ({fill:.0%} valid)"),
                )
            ):
                ax = axes[r, 3 * c + k]
                ax.imshow(img, interpolation="nearest")
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_title(f"frame {i}, {title}", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out
