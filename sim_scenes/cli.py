"""`coquad generate`: the simulated split, written as dataset format 1 (docs/GENERATION.md).

Only the argument table and the command body live here; the work is `sim_scenes.generate`
(imported when the command runs, so `coquad --help` stays fast).
"""

from __future__ import annotations

import argparse
import sys

from coquad.clikit import (
    EXIT_TASKS_FAILED,
    Command,
    UsageError,
    add_quiet_argument,
    parse_resolution,
    resolve_scenes,
)
from coquad.executor import add_executor_arguments

SPLIT_CHOICES = ("sim", "train", "scanned")
FORMAT_CHOICES = ("replica", "hm3d", "gltf")  # sim_scenes.scanned.FORMATS (a test keeps them equal)
SENSOR_CHOICES = ("ideal", "d435i")  # sim_scenes.sensors.SENSOR_NAMES (a test keeps them equal)


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--split",
        required=True,
        choices=list(SPLIT_CHOICES),
        help="sim (S1–S7, test), train (T01–T13), or scanned (your Replica / HM3D / glTF scenes: "
        "--scene-dir and --format, or --scene-list)",
    )
    p.add_argument("--out", required=True, help="dataset root to write (created if needed)")
    p.add_argument("--scenes", help="comma-separated scenes, e.g. S1,sim/S3 (default: the whole split)")
    sc = p.add_argument_group("scanned scenes (--split scanned; docs/GENERATION.md)")
    sc.add_argument("--scene-dir", help="a scanned scene: its folder (Replica, HM3D) or file (glTF / GLB / OBJ / PLY)")
    sc.add_argument("--format", choices=list(FORMAT_CHOICES), help="the layout of --scene-dir")
    sc.add_argument("--scene-name", help="the scene's name in the dataset, e.g. R01 (default: from --scene-dir)")
    sc.add_argument(
        "--up",
        choices=["y", "z"],
        help="glTF / OBJ / PLY only: the file's up axis (default: its stage config, else y for glTF, z for OBJ / PLY)",
    )
    sc.add_argument("--scene-list", help='a JSON file {"scenes": [{"name", "format", "path"}, ...]} of many scenes')
    p.add_argument(
        "--agents",
        type=int,
        default=2,
        help="robots per scene, 2–8, named A, B, C, … (A is the reference frame); more than two split the "
        "floor into overlapping regions (docs/GENERATION.md, 'More than two robots'; default: 2)",
    )
    p.add_argument("--frames", type=int, default=200, help="mapping frames per agent (default: 200)")
    p.add_argument(
        "--query-views",
        type=int,
        default=10,
        help="held-out query views per agent, at most --frames − 1 (default: 10)",
    )
    p.add_argument("--resolution", default="640x480", help="WIDTHxHEIGHT (default: 640x480)")
    p.add_argument(
        "--workers",
        type=int,
        help="--executor local: scenes in parallel processes (default: 1; llvmpipe already uses 2 cores)",
    )
    p.add_argument(
        "--shard",
        help="i/n: generate every n-th scene starting at i (one job of a scheduler's array; docs/SCALING.md)",
    )
    done = p.add_mutually_exclusive_group()
    done.add_argument("--resume", action="store_true", help="skip scenes that are already finished")
    done.add_argument(
        "--overwrite",
        action="store_true",
        help="regenerate scenes that are already finished (without it or --resume, they are an error)",
    )
    p.add_argument("--seed", type=int, default=0, help="global seed mixed into every scene's seed (default: 0)")
    p.add_argument(
        "--motion",
        choices=["physics", "kinematic"],
        default="physics",
        help="physics: trot controller in MuJoCo (default); kinematic: faster path + gait motion",
    )
    p.add_argument(
        "--sensor",
        choices=list(SENSOR_CHOICES),
        default="ideal",
        help="camera model: ideal (exact renders, the paper protocol; default) or d435i (a RealSense "
        "D435i: stereo depth noise and holes, registration, motion blur, noise, auto exposure; "
        "docs/GENERATION.md)",
    )
    p.add_argument(
        "--sensor-set",
        action="append",
        metavar="KEY=VALUE",
        help="override one parameter of the sensor model (repeatable), e.g. subpixel_rms_px=0.05",
    )
    from sim_scenes.generate import TASK_CPUS

    add_executor_arguments(p, TASK_CPUS, "1 GiB; a scanned scene adds 12× its files' size")
    add_quiet_argument(p)


def _run(args: argparse.Namespace) -> int:
    from coquad.executor import executor_from_args, task_resources
    from sim_scenes.generate import (
        MAX_AGENTS,
        MIN_AGENTS,
        TASK_CPUS,
        GenerateConfig,
        max_query_views,
        parse_shard,
        plan,
        run,
    )
    from sim_scenes.splits import SPLITS

    if not MIN_AGENTS <= args.agents <= MAX_AGENTS:
        raise UsageError(f"--agents must be {MIN_AGENTS}–{MAX_AGENTS} (robots A, B, C, …), got {args.agents}")
    w, h = parse_resolution(args.resolution)
    if args.frames < 2 or args.query_views < 1:
        raise UsageError("--frames must be ≥ 2 and --query-views ≥ 1")
    most = max_query_views(args.frames)
    if args.query_views > most:
        # said in the options' terms here; GenerateConfig refuses the same for library callers
        raise UsageError(
            f"--frames {args.frames} leaves room for at most {most} query views (one between each two "
            f"mapping frames): use --query-views {most} or fewer, or --frames {args.query_views + 1} or more"
        )
    defs = _scanned_defs(args)
    all_keys = [d.key for d in defs] if defs is not None else [d.key for d in SPLITS[args.split]]
    keys = resolve_scenes(all_keys, args.scenes, f"split {args.split}")
    from sim_scenes.sensors import parse_overrides

    cfg = GenerateConfig(
        frames=args.frames,
        query_views=args.query_views,
        width=w,
        height=h,
        motion=args.motion,
        seed=args.seed,
        sensor=args.sensor,
        sensor_set=tuple(sorted(parse_overrides(args.sensor_set).items())),
        agents=args.agents,
    )
    cpus, memory = task_resources(args, TASK_CPUS, None)
    with executor_from_args(args, args.workers) as ex:  # Ray starts while the scenes are planned
        p = plan(
            args.split,
            args.out,
            keys if args.scenes else None,
            parse_shard(args.shard),
            args.resume,
            args.overwrite,
            cfg.sensor_model().condition,
            defs,
        )
        print(p.describe(cfg) + ("" if args.executor == "local" else f"; executor {args.executor}"), flush=True)
        result = run(
            p,
            cfg,
            progress=not args.quiet,
            executor=ex,
            task_cpus=cpus,
            task_memory_bytes=memory,
        )
        # said before the executor closes: stopping a Ray instance takes a second or more
        for line in result.summary_lines():
            print(line, flush=True)
        print(f"done in {result.seconds:.0f} s; manifest {result.manifest}", flush=True)
    if result.failed:
        print(f"coquad generate: error: {result.failure_message()}", file=sys.stderr)
        return EXIT_TASKS_FAILED
    return 0


def _scanned_defs(args: argparse.Namespace):
    """The scanned split's scenes from the options (None for the fixed splits)."""
    from pathlib import Path

    from sim_scenes.splits import read_scene_list, scanned_scene

    given = [o for o in ("scene_dir", "format", "scene_name", "scene_list", "up") if getattr(args, o)]
    if args.split != "scanned":
        if given:
            raise UsageError(f"--{given[0].replace('_', '-')} is for --split scanned")
        return None
    if args.scene_list:
        if args.scene_dir or args.format or args.scene_name:
            raise UsageError("--scene-list or --scene-dir/--format/--scene-name, not both")
        return read_scene_list(args.scene_list)
    if not (args.scene_dir and args.format):
        raise UsageError("--split scanned needs --scene-dir and --format (or --scene-list)")
    if args.up and args.format != "gltf":
        raise UsageError("--up is for --format gltf (Replica and HM3D have documented axes)")
    src = Path(args.scene_dir)
    name = args.scene_name or "".join(c if c.isascii() and (c.isalnum() or c in "_-") else "_" for c in src.stem)[:64]
    return [scanned_scene(name, str(src), args.format, args.up)]


generate = Command(
    "generate the simulated split (MuJoCo rooms, or scanned Replica / HM3D / glTF scenes; two quadrupeds, or up to 8)",
    _arguments,
    _run,
    description="Procedural rooms (MuJoCo) or scanned scenes (Replica, HM3D-Semantics, glTF; loaded with trimesh, "
    "rendered with pyrender), two Go2-sized robots (or up to eight: --agents) walking complementary paths, "
    "RGB / depth / instances / poses, "
    "written as dataset format 1 with its manifest.",
    needs=("mujoco",),
)


# --------------------------------------------------------------------------- corrupt


def _corrupt_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", help="an ideal simulated dataset (format 1)")
    p.add_argument("--out", required=True, help="dataset folder to write (new, or an earlier one with --overwrite)")
    p.add_argument(
        "--sensor",
        choices=[s for s in SENSOR_CHOICES if s != "ideal"],
        default="d435i",
        help="camera model (default: d435i)",
    )
    p.add_argument("--sensor-set", action="append", metavar="KEY=VALUE", help="override one parameter (repeatable)")
    p.add_argument("--scenes", help="comma-separated scenes, e.g. sim/S1,S2 (default: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default: 0)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier dataset at --out")
    add_quiet_argument(p)


def _corrupt(args: argparse.Namespace) -> int:
    from coquad.dataset import Dataset
    from sim_scenes.corrupt import main
    from sim_scenes.sensors import parse_overrides

    keys = resolve_scenes(Dataset(args.dataset).scene_keys, args.scenes, args.dataset) if args.scenes else None
    r = main(
        args.dataset,
        args.out,
        args.sensor,
        parse_overrides(args.sensor_set),
        keys,
        args.seed,
        args.overwrite,
        progress=not args.quiet,
    )
    print(f"wrote {len(r.scenes)} scene(s) under sensor {r.condition} into {r.root} in {r.seconds:.0f} s")
    return 0


corrupt = Command(
    "a sensor condition for an ideal dataset, derived from its frames",
    _corrupt_arguments,
    _corrupt,
    description="Copy an ideal simulated dataset with every image as a camera model delivers it (d435i: stereo "
    "depth noise, quantisation, occlusion bands, flying pixels, dropouts; shot/read noise, auto exposure and white "
    "balance; stamp jitter). Motion blur, the rolling shutter and the depth registration need the true motion and "
    "the IR viewpoint: `coquad generate --sensor d435i` renders those (docs/GENERATION.md).",
)
