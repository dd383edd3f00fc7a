"""`coquad export` and `coquad adapt`: the commands of interop (arguments apart from the body)."""

from __future__ import annotations

import argparse
import os

from coquad.clikit import EXIT_BAD_INPUT, Command, Parser, UsageError, resolve_scenes


def _one_scene(dataset: str | os.PathLike, spec: str | None) -> str:
    """The scene key `--scene` names (`S1` or `sim/S1`); left out: the dataset's only scene."""
    from coquad.dataset import Dataset

    ds = Dataset(dataset)
    keys = ds.scene_keys
    if spec is None:
        if len(keys) != 1:
            raise UsageError(
                f"--scene is needed: {ds.root} has {len(keys)} scenes "
                f"({', '.join(keys[:6])}{' …' if len(keys) > 6 else ''})"
            )
        return keys[0]
    hits = resolve_scenes(keys, spec, str(ds.root), option="--scene")
    if len(hits) != 1:
        raise UsageError(f"--scene {spec}: names {len(hits)} scenes ({', '.join(hits)}); give one, as split/scene")
    return hits[0]


# --------------------------------------------------------------------------- export


def _export_arguments(p: argparse.ArgumentParser) -> None:
    from interop.export import FORMATS

    p.add_argument("dataset", help="dataset root")
    p.add_argument("--scene", required=True, help="split/scene, e.g. sim/S1 (or S1)")
    p.add_argument("--agent", required=True, help="agent letter, e.g. A")
    p.add_argument("--format", required=True, choices=list(FORMATS))
    p.add_argument("--out", required=True, help="output folder (must not exist or be empty)")
    p.add_argument(
        "--query-views",
        action="store_true",
        help="also write the evaluation cameras of the query views answered with this agent's map "
        "(query_views/: frame_<n:05d> images, query_views.json, view_order.txt; COLMAP: "
        "query_views/sparse/0, nerfstudio: the val/test split of transforms.json)",
    )
    p.add_argument(
        "--transform",
        metavar="SUBMISSION",
        help="with --query-views: a coquad submission (rgbd-posed) whose T_<X>_to_A place the other "
        "agents' query views in this agent's frame (export A with it for the fused setting too)",
    )


def _export(args: argparse.Namespace) -> int:
    from interop.export import check_output, main

    check_output(args.dataset, args.out, args.transform)  # before anything is read
    key = _one_scene(args.dataset, args.scene)
    res = main(
        args.dataset, key, args.agent, args.format, args.out, query_views=args.query_views, transform=args.transform
    )
    print(res.summary())
    return 0


export = Command(
    "export one agent of a scene for 3DGS tools (COLMAP or nerfstudio)",
    _export_arguments,
    _export,
    description="Write one agent's public images, depth and local poses as a COLMAP text model (sparse/0) or a "
    "nerfstudio transforms.json, in the agent's local frame.",
)

# --------------------------------------------------------------------------- adapt


def _common_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset root (public part read)")
    p.add_argument("--out", required=True, help="submission folder to write")
    p.add_argument(
        "--scene", help="split/scene the output belongs to, e.g. sim/S1 or S1 (default: the dataset's only scene)"
    )
    p.add_argument(
        "--merge",
        action="store_true",
        help="add to an existing submission in --out (e.g. RegGS's transform + LangSplat's masks)",
    )


def _adapt_arguments(p: argparse.ArgumentParser) -> None:
    from interop.adapters import ADAPTERS

    p.set_defaults(print_usage_help=p.print_help)
    sub = p.add_subparsers(dest="method", metavar="METHOD", parser_class=Parser)
    for key, ad in ADAPTERS.items():
        m = sub.add_parser(key, help=ad.help)
        ad.add_arguments(m)
        _common_arguments(m)


def _adapt(args: argparse.Namespace) -> int:
    from interop.adapters import ADAPTERS, adapt, check_output

    if not getattr(args, "method", None):
        args.print_usage_help()
        return EXIT_BAD_INPUT
    options = {o: getattr(args, o) for o in ADAPTERS[args.method].options}
    check_output(args.method, args.native, args.data, args.out, args.merge, **options)  # before anything is read
    key = _one_scene(args.data, args.scene)
    res = adapt(args.method, args.native, args.data, args.out, key, merge=args.merge, **options)
    for ln in res.lines:
        print(ln)
    print(f"wrote {args.out}/submission.json")
    return 0


adapt = Command(
    "turn a published method's native output into a submission",
    _adapt_arguments,
    _adapt,
    description="Turn a published method's native output into a coquad submission "
    "(one scene per call; --merge to collect scenes and parts).",
)
