"""The `coquad` command line. Subcommands import their stage lazily, so `coquad evaluate` starts
fast; bad input gives one line on standard error and exit code 2, never a traceback."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coquad import __version__
from coquad.errors import CoquadError

EXIT_BAD_INPUT = 2
EXIT_CHECK_FAILED = 1


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (plus the hint to --help) and exit code 2.

    Used by every `coquad` command, the stage packages' forwarded ones included."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _scenes_arg(s: str | None) -> list[str] | None:
    return [x.strip() for x in s.split(",") if x.strip()] if s else None


# --------------------------------------------------------------------------- commands


def cmd_check(args: argparse.Namespace) -> int:
    from coquad.dataset import check_dataset

    rep = check_dataset(args.dataset, progress=not args.quiet)
    print(rep.summary())
    return 0 if rep.ok else EXIT_CHECK_FAILED


def cmd_validate(args: argparse.Namespace) -> int:
    from coquad.dataset import Dataset
    from coquad.submission import load_submission, validate_submission

    ds = Dataset(args.data)
    with load_submission(args.submission) as sub:
        rep = validate_submission(sub, ds, _resolve_scenes(ds, args.scenes))
        for p in rep.problems:
            print(p)
        miss = sum(rep.missing_predictions.values())
        if rep.ok:
            print(f"OK: {args.submission}: method {sub.method.name!r}, track {sub.method.track}, "
                  f"{len(sub.scenes)} scene(s), {rep.num_masks} mask(s) valid"
                  + (f"; {miss} prediction(s) and {len(rep.missing_transforms)} transform(s) missing "
                     "(they will score zero / as identity)" if miss or rep.missing_transforms else ""))
            return 0
        print(f"FAILED: {len(rep.problems)} problem(s)", file=sys.stderr)
        return EXIT_BAD_INPUT


def _resolve_scenes(ds, scenes: str | None) -> list[str] | None:
    """`--scenes S1,sim/S3`: names with or without the split."""
    names = _scenes_arg(scenes)
    if names is None:
        return None
    out = []
    from coquad.evaluate import EvaluationError

    for n in names:
        if "/" in n:
            hits = [k for k in ds.scene_keys if k == n]
        else:
            hits = [k for k in ds.scene_keys if k.split("/")[1] == n]
        if not hits:
            raise EvaluationError(f"--scenes: no scene {n!r} in {ds.root} (scenes: {', '.join(ds.scene_keys)})")
        out.extend(hits)
    return out


def cmd_evaluate(args: argparse.Namespace) -> int:
    from coquad.dataset import Dataset
    from coquad.evaluate import Evaluator
    from coquad.submission import load_submission

    ds = Dataset(args.data)
    with load_submission(args.submission) as sub:
        ev = Evaluator(ds, sub, _resolve_scenes(ds, args.scenes), progress=not args.quiet)
        ev.load().evaluate()
        ev.accumulate()
        if not args.quiet:
            print(ev.summarize())
        out = ev.write(args.out)
    print(f"wrote {out / 'results.json'} and {out / 'per_query.csv'}")
    return 0


def cmd_toy(args: argparse.Namespace) -> int:
    from coquad.toyscene import ToyConfig, make_toy_dataset

    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        raise CoquadError(f"{out}: exists and is not empty (pass --overwrite)")
    names = tuple(_scenes_arg(args.scenes) or ["T0", "T1"])
    make_toy_dataset(out, names, seed=args.seed, config=ToyConfig(frames=args.frames))
    print(f"wrote toy dataset {out} ({len(names)} scene(s))")
    return 0


def cmd_reference_submission(args: argparse.Namespace) -> int:
    from coquad.sanity import reference_submission

    out = reference_submission(args.data, args.out, args.kind, seed=args.seed)
    print(f"wrote {out / 'submission.json'}")
    return 0


def _resolution(s: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in s.lower().split("x"))
    except ValueError:
        raise CoquadError(f"--resolution must be WIDTHxHEIGHT, e.g. 640x480, got {s!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise CoquadError(f"--resolution {s}: each side must be 16–4096 pixels")
    return w, h


def cmd_generate(args: argparse.Namespace) -> int:
    from sim_scenes.generate import GenerateConfig, main as generate_main

    w, h = _resolution(args.resolution)
    if args.frames < 2 or args.query_views < 1:
        raise CoquadError("--frames must be ≥ 2 and --query-views ≥ 1")
    cfg = GenerateConfig(frames=args.frames, query_views=args.query_views, width=w, height=h,
                         motion=args.motion, seed=args.seed)
    return generate_main(args.split, args.out, _scenes_arg(args.scenes), cfg, workers=args.workers,
                         shard=args.shard, resume=args.resume, progress=not args.quiet)


def cmd_export(args: argparse.Namespace) -> int:
    from baselines.export import main as export_main

    return export_main(args.dataset, args.scene, args.agent, args.format, args.out,
                       query_views=args.query_views, transform=args.transform)


def cmd_show(args: argparse.Namespace) -> int:
    from coquad.show import show

    out = show(args.dataset, args.scene, args.out, args.query)
    print(f"wrote {out}")
    return 0


def cmd_leaderboard(args: argparse.Namespace) -> int:
    from leaderboard.cli import main as leaderboard_main

    return leaderboard_main(args.results, args.reported, args.format, args.out, args.plots)


def cmd_demo(args: argparse.Namespace) -> int:
    from coquad.demo import run_demo

    return run_demo(args.out, fast=args.fast)


# Commands owned by a stage package: `coquad NAME ARGS...` hands ARGS to that package's own argparse
# (imported only when the command runs, so the core never imports a stage to start). Each entry:
# name -> (help, {first word or None: (module, function)}).
FORWARDED: dict[str, tuple[str, dict[str | None, tuple[str, str]]]] = {
    "calibrate": ("calibrate a real capture: extrinsic | sync | poses | simulate",
                  {None: ("calibration.cli", "calibrate_main")}),
    "import": ("turn a recorded capture or drawn query masks into dataset format 1: capture | annotations",
               {None: ("calibration.cli", "import_main")}),
    "run": ("run a method on a dataset and write a submission: corefgs | baseline NAME",
            {"corefgs": ("methods.corefgs.cli", "run_main"), "baseline": ("baselines.cli", "run_main")}),
    "train": ("train a method's learned parts on the train split: corefgs",
              {"corefgs": ("methods.corefgs.cli", "train_main")}),
    "adapt": ("turn a published method's native output into a submission",
              {None: ("baselines.cli", "adapt_main")}),
}


def _forward(command: str, rest: list[str]) -> int:
    import importlib

    help_text, table = FORWARDED[command]
    if None in table:
        module, func, argv = *table[None], rest
    elif rest and rest[0] in table:
        module, func, argv = *table[rest[0]], rest[1:]
    else:
        choices = " | ".join(k for k in table if k)
        if rest and rest[0] in ("-h", "--help"):
            print(f"usage: coquad {command} {{{choices}}} ...\n\n{help_text}")
            return 0
        got = f"'{rest[0]}'" if rest else "nothing"
        print(f"coquad {command}: error: expected one of {choices}, got {got} (see coquad {command} --help)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        entry = getattr(importlib.import_module(module), func)
    except (ImportError, AttributeError) as e:
        print(f"coquad {command}: error: this stage is not installed ({module}.{func}: {e})", file=sys.stderr)
        return EXIT_BAD_INPUT
    return _guarded(command, lambda: entry(argv))


def _guarded(command: str, call) -> int:
    """Run a command: bad input (CoquadError) is one line and exit 2, Ctrl-C exit 130."""
    try:
        return int(call() or 0)
    except CoquadError as e:
        print(f"coquad {command}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"coquad {command}: interrupted", file=sys.stderr)
        return 130


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="coquad", description="CoQuad-Ref: cooperative referring scene understanding benchmark toolkit.")
    p.add_argument("--version", action="version", version=f"coquad {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)

    d = sub.add_parser("demo", help="run the whole benchmark on a small built-in scene and print the tables",
                       description="Generate a small scene, run the methods that exist, evaluate them and print "
                                   "the tables; says which stages are still to come.")
    d.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    d.add_argument("--fast", action="store_true", help="smallest settings (for a quick look)")
    d.set_defaults(func=cmd_demo)

    g = sub.add_parser("generate", help="generate the simulated split (MuJoCo scenes, two quadrupeds)",
                       description="Procedural rooms, two Go2-sized robots walking complementary paths, "
                                   "RGB / depth / instances / poses, written as dataset format 1 with its manifest.")
    g.add_argument("--split", required=True, choices=["sim", "train"], help="sim (S1–S7, test) or train (T01–T13)")
    g.add_argument("--out", required=True, help="dataset root to write (created if needed)")
    g.add_argument("--scenes", help="comma-separated scene names (default: the whole split)")
    g.add_argument("--frames", type=int, default=200, help="mapping frames per agent (default: 200)")
    g.add_argument("--query-views", type=int, default=10, help="held-out query views per agent (default: 10)")
    g.add_argument("--resolution", default="640x480", help="WIDTHxHEIGHT (default: 640x480)")
    g.add_argument("--workers", type=int, default=1, help="scenes in parallel (default: 1; llvmpipe already uses 2 cores)")
    g.add_argument("--shard", help="i/n: generate every n-th scene starting at i (for cluster schedulers)")
    g.add_argument("--resume", action="store_true", help="skip scenes that are already finished")
    g.add_argument("--seed", type=int, default=0, help="global seed mixed into every scene's seed (default: 0)")
    g.add_argument("--motion", choices=["physics", "kinematic"], default="physics",
                   help="physics: trot controller in MuJoCo (default); kinematic: faster path + gait motion")
    g.add_argument("--quiet", action="store_true", help="no progress bars")
    g.set_defaults(func=cmd_generate)

    x = sub.add_parser("export", help="export one agent of a scene for 3DGS tools (COLMAP or nerfstudio)",
                       description="Write one agent's public images, depth and local poses as a COLMAP text "
                                   "model (sparse/0) or a nerfstudio transforms.json, in the agent's local frame.")
    x.add_argument("dataset", help="dataset root")
    x.add_argument("--scene", required=True, help="split/scene, e.g. sim/S1")
    x.add_argument("--agent", required=True, help="agent letter, e.g. A")
    x.add_argument("--format", required=True, choices=["colmap", "nerfstudio"])
    x.add_argument("--out", required=True, help="output folder (must not exist or be empty)")
    x.add_argument("--query-views", action="store_true",
                   help="also write the evaluation cameras of the query views answered with this agent's map "
                        "(query_views/: frame_<n:05d> images, query_views.json, view_order.txt; COLMAP: "
                        "query_views/sparse/0, nerfstudio: the val/test split of transforms.json)")
    x.add_argument("--transform", metavar="SUBMISSION",
                   help="with --query-views: a coquad submission (rgbd-posed) whose T_<X>_to_A place the other "
                        "agents' query views in this agent's frame (export A with it for the fused setting too)")
    x.set_defaults(func=cmd_export)

    lb = sub.add_parser("leaderboard", help="the paper's tables from results.json files and the published numbers",
                        description="Tables like the CoRef-GS paper's (registration, referring per scene, local vs "
                                    "fused, breakdowns) from results.json files, beside the published numbers "
                                    "(--reported), in Markdown, LaTeX (booktabs), tidy CSV or a standalone HTML page.")
    lb.add_argument("results", nargs="*", help="results.json files (or folders holding one) from coquad evaluate")
    lb.add_argument("--reported", action="store_true", help="include the numbers published in the CoRef-GS paper")
    lb.add_argument("--format", required=True, choices=["md", "latex", "csv", "html"])
    lb.add_argument("--out", help="output file (default: standard output)")
    lb.add_argument("--plots", help="also write matplotlib plots (per-scene bars, cooperative gain) into this folder")
    lb.set_defaults(func=cmd_leaderboard)

    sh = sub.add_parser("show", help="draw a query (or a scene's gallery of queries) with its truth",
                        description="Draw a query view with the text, the target's amodal outline, its visible "
                                    "part and the landmark; without --query, an HTML gallery of the whole scene.")
    sh.add_argument("dataset", help="dataset root (with annotations/)")
    sh.add_argument("--scene", required=True, help="split/scene, e.g. sim/S1")
    sh.add_argument("--query", help="one query id (default: every query, as an HTML gallery)")
    sh.add_argument("--out", required=True, help="FILE.png for one query, a folder (or FILE.html) for a gallery")
    sh.set_defaults(func=cmd_show)

    c = sub.add_parser("check", help="verify a dataset's format and checksums",
                       description="Check every file of a CoQuad-Ref dataset against its coquad.json manifest "
                                   "(presence, sha256) and each scene's format. Exit 0 if clean, 1 if not.")
    c.add_argument("dataset", help="dataset root (the folder holding coquad.json)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=cmd_check)

    v = sub.add_parser("validate-submission", help="report every problem of a submission",
                       description="Validate a submission (folder or .zip) against a dataset: unknown scenes or "
                                   "queries, wrong mask sizes, NaN, non-orthonormal rotations, bad scales.")
    v.add_argument("submission", help="submission folder, .zip or submission.json")
    v.add_argument("--data", required=True, help="dataset root")
    v.add_argument("--scenes", help="comma-separated scenes to check (default: all)")
    v.set_defaults(func=cmd_validate)

    e = sub.add_parser("evaluate", help="score a submission: registration and referring metrics",
                       description="Score a submission against a dataset's annotations; writes "
                                   "OUT/results.json (coquad-results/1) and OUT/per_query.csv and prints a table.")
    e.add_argument("--data", required=True, help="dataset root (with annotations/)")
    e.add_argument("--submission", required=True, help="submission folder, .zip or submission.json")
    e.add_argument("--out", required=True, help="results folder")
    e.add_argument("--scenes", help="comma-separated scenes to score (default: all in the dataset)")
    e.add_argument("--quiet", action="store_true", help="no table, no progress bar")
    e.set_defaults(func=cmd_evaluate)

    t = sub.add_parser("toy", help="write the tiny analytic toy dataset (no renderer needed)",
                       description="Ray-cast boxes seen by two agents into a dataset of format 1. For trying "
                                   "the format, the evaluator and the CLI without MuJoCo.")
    t.add_argument("--out", required=True, help="dataset root to write")
    t.add_argument("--scenes", help="comma-separated scene names (default: T0,T1)")
    t.add_argument("--frames", type=int, default=8, help="mapping frames per agent (default: 8)")
    t.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    t.add_argument("--overwrite", action="store_true", help="replace existing scenes")
    t.set_defaults(func=cmd_toy)

    r = sub.add_parser("reference-submission", help="write an oracle / perturbed / empty submission from the truth",
                       description="Submissions made from a dataset's annotations, to check an evaluation setup: "
                                   "oracle must score 0°/100%%, empty 0%%; perturbed lies between.")
    r.add_argument("--data", required=True, help="dataset root (with annotations/)")
    r.add_argument("--kind", choices=["oracle", "perturbed", "empty"], default="oracle")
    r.add_argument("--out", required=True, help="submission folder to write")
    r.add_argument("--seed", type=int, default=0)
    r.set_defaults(func=cmd_reference_submission)

    for name, (help_text, _) in FORWARDED.items():
        f = sub.add_parser(name, help=help_text, add_help=False)
        f.add_argument("rest", nargs=argparse.REMAINDER)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in FORWARDED:
        return _forward(argv[0], argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    return _guarded(args.command, lambda: args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
