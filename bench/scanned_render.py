"""Rendering speed, scanned-scene renderer (pyrender) against MuJoCo's, on the same room.

A procedural room (sim/S1's layout by default) is built into MuJoCo and, as a mesh with vertex
colours and per-face instance ids (`sim_scenes.scanned.export.room_mesh`), into the pyrender
renderer; both render the same camera poses (RGB + z-depth + instance ids, as the generator asks
per mapping frame) and the bench prints each one's time per view and their ratio. Both run in one
process on the same GL backend; MuJoCo is timed with its key light's shadows off (pyrender's baked
scenes have none) and on (what a procedural scene is generated with).

Run:  python bench/scanned_render.py [--room-type living] [--seed 1000] [--views 60] [--resolution 640x480]
                                    [--cell-m 0.015]
Target: none fixed; the figure says what a scanned split costs against a procedural one.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def _poses(layout, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Head-camera poses (0.3 m) on the room's free floor, looking level in random directions."""
    free, origin, res = layout.occupancy()
    cells = np.argwhere(free)
    out = []
    for k in rng.choice(len(cells), size=n, replace=len(cells) < n):
        xy = origin + (cells[k][::-1] + 0.5) * res
        a = rng.uniform(0, 2 * math.pi)
        f = np.array([math.cos(a), math.sin(a), -0.08])
        f /= np.linalg.norm(f)
        r = np.cross(f, [0, 0, 1.0])
        r /= np.linalg.norm(r)
        T = np.eye(4)
        T[:3, :3] = np.stack([r, np.cross(f, r), f], axis=1)
        T[:3, 3] = [xy[0], xy[1], 0.3]
        out.append(T)
    return out


def _time(rend, poses) -> float:
    rend.set_pose(poses[0])
    rend.rgb(), rend.depth_m(), rend.instances()  # warm-up: shaders, buffers
    t0 = time.perf_counter()
    for T in poses:
        rend.set_pose(T)
        rend.rgb()
        rend.depth_m()
        rend.instances()
    return (time.perf_counter() - t0) / len(poses)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--room-type", default="living")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--views", type=int, default=60)
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument(
        "--cell-m",
        type=float,
        default=None,
        help="room-surface subdivision (default: export's CELL_M; 0.015 ≈ Replica's size)",
    )
    args = ap.parse_args()
    W, H = (int(v) for v in args.resolution.split("x"))

    import trimesh

    from sim_scenes.build import build_scene
    from sim_scenes.layout import make_layout
    from sim_scenes.render import SceneRenderer, mujoco_module
    from sim_scenes.render_pyrender import MeshRenderer
    from sim_scenes.scanned import ScannedScene, instances_from_faces
    from sim_scenes.scanned.export import room_mesh

    mujoco_module()
    rng = np.random.default_rng(args.seed)
    layout = make_layout(rng, args.room_type)
    built = build_scene(layout, rng, W, H)
    kw = {} if args.cell_m is None else {"cell_m": args.cell_m}
    mesh, face_instance, categories = room_mesh(layout, np.random.default_rng(args.seed + 1), **kw)
    scene = ScannedScene(
        "bench",
        "gltf",
        "procedural",
        trimesh.Scene(mesh),
        mesh,
        face_instance,
        instances_from_faces(mesh, face_instance, categories),
    )
    keep = np.isin(face_instance, [o.id for o in layout.objects])
    poses = _poses(layout, args.views, np.random.default_rng(0))
    with SceneRenderer(built.model, W, H, 58.0, built.instance_of_geom, shadows=False) as r:
        t_mj = _time(r, poses)
    with SceneRenderer(built.model, W, H, 58.0, built.instance_of_geom, shadows=True) as r:
        t_mj_shadows = _time(r, poses)
    with MeshRenderer(scene, W, H, 58.0, np.where(keep, face_instance, 0)) as r:
        t_pr = _time(r, poses)
    print(
        f"{args.room_type} room (seed {args.seed}): {len(layout.objects)} objects, {len(mesh.faces)} mesh faces; "
        f"{args.views} views at {W}×{H}, RGB + depth + instance ids per view"
    )
    print(
        f"  MuJoCo   {1000 * t_mj:7.1f} ms/view (shadows off; {1000 * t_mj_shadows:.1f} with the key light's shadows)"
    )
    print(f"  pyrender {1000 * t_pr:7.1f} ms/view")
    print(f"  ratio pyrender / MuJoCo: {t_pr / t_mj:.2f}× ({t_pr / t_mj_shadows:.2f}× against MuJoCo with shadows)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
