"""The core's own commands: `check`, `validate-submission`, `evaluate`, `show`, `toy`,
`reference-submission` (each a `Command`: arguments apart from the body, evo's split)."""

from __future__ import annotations

import argparse
import sys

from coquad.clikit import (
    EXIT_BAD_INPUT,
    EXIT_CHECK_FAILED,
    Command,
    add_scenes_argument,
    resolve_scenes,
    split_list,
)
from coquad.errors import CoquadError

# --------------------------------------------------------------------------- check


def _check_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", help="dataset root (the folder holding coquad.json)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="decode only 3 images per folder (first, middle, last); checksums are still all verified",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _check(args: argparse.Namespace) -> int:
    from coquad.dataset import check_dataset

    rep = check_dataset(args.dataset, progress=not args.quiet, quick=args.quick)
    print(rep.summary())
    return 0 if rep.ok else EXIT_CHECK_FAILED


check = Command(
    "verify a dataset's format and checksums",
    _check_arguments,
    _check,
    description="Check every file of a CoQuad-Ref dataset against its coquad.json manifest (presence, sha256), "
    "each scene's format, and decode every image (type, channels, size). Exit 0 if clean, 1 if not.",
)

# --------------------------------------------------------------------------- validate-submission


def _validate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("submission", help="submission folder, .zip or submission.json")
    p.add_argument("--data", required=True, help="dataset root")
    add_scenes_argument(p, "scenes to check")


def _validate(args: argparse.Namespace) -> int:
    from coquad.dataset import Dataset
    from coquad.submission import load_submission, validate_submission

    ds = Dataset(args.data)
    keys = resolve_scenes(ds.scene_keys, args.scenes, str(ds.root)) if args.scenes else None
    with load_submission(args.submission) as sub:
        rep = validate_submission(sub, ds, keys)
        for p in rep.problems:
            print(p)
        miss = sum(rep.missing_predictions.values())
        if rep.ok:
            print(
                f"OK: {args.submission}: method {sub.method.name!r}, track {sub.method.track}, "
                f"{len(sub.scenes)} scene(s), {rep.num_masks} mask(s) valid"
                + (
                    f"; {miss} prediction(s) and {len(rep.missing_transforms)} transform(s) missing "
                    "(they will score zero / as identity)"
                    if miss or rep.missing_transforms
                    else ""
                )
                + (
                    f"; {len(rep.unregistered_agents)} agent(s) with under 3 registered frames "
                    f"(scored as failed registrations): {', '.join(rep.unregistered_agents)}"
                    if rep.unregistered_agents
                    else ""
                )
            )
            return 0
        print(f"FAILED: {len(rep.problems)} problem(s)", file=sys.stderr)
        return EXIT_BAD_INPUT


validate_submission = Command(
    "report every problem of a submission",
    _validate_arguments,
    _validate,
    description="Validate a submission (folder or .zip) against a dataset: unknown scenes or queries, wrong mask "
    "sizes, NaN, non-orthonormal rotations, bad scales.",
)

# --------------------------------------------------------------------------- evaluate


def _evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset root (with annotations/)")
    p.add_argument("--submission", required=True, help="submission folder, .zip or submission.json")
    p.add_argument(
        "--out", required=True, help="results folder (new, empty, or an earlier results folder, replaced whole)"
    )
    add_scenes_argument(p, "scenes to score")
    p.add_argument(
        "--allow-modified",
        action="store_true",
        help="score a dataset whose files differ from its manifest (listed in results.json) instead of refusing",
    )
    p.add_argument("--quiet", action="store_true", help="no table, no progress bar")


def _evaluate(args: argparse.Namespace) -> int:
    from coquad.dataset import Dataset
    from coquad.evaluate import EvaluationError, Evaluator, not_a_results_folder
    from coquad.io import check_output_folder
    from coquad.submission import load_submission

    # every reason not to write there, before any work (docs/FORMAT.md §1.1)
    out = check_output_folder(args.out, inputs=(args.data, args.submission))
    if out.is_dir() and (why := not_a_results_folder(out)):
        raise EvaluationError(f"--out {out}: will not replace it: {why}")
    ds = Dataset(args.data)
    keys = resolve_scenes(ds.scene_keys, args.scenes, str(ds.root)) if args.scenes else None
    with load_submission(args.submission) as sub:
        ev = Evaluator(ds, sub, keys, progress=not args.quiet, allow_modified=args.allow_modified)
        ev.load().evaluate()
        ev.accumulate()
        if not args.quiet:
            print(ev.summarize())
        out = ev.write(args.out)
    for f in ev.modified_files:
        print(f"warning: scored a file that differs from the manifest: {f}", file=sys.stderr)
    print(f"wrote {out / 'results.json'} and {out / 'per_query.csv'}")
    return 0


evaluate = Command(
    "score a submission: registration and referring metrics",
    _evaluate_arguments,
    _evaluate,
    description="Score a submission against a dataset's annotations; writes OUT/results.json (coquad-results/1) "
    "and OUT/per_query.csv and prints a table.",
)

# --------------------------------------------------------------------------- show


def _show_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", help="dataset root (with annotations/)")
    p.add_argument("--scene", required=True, help="a scene, e.g. sim/S1 (or S1)")
    p.add_argument("--query", help="one query id (default: every query, as an HTML gallery)")
    p.add_argument("--out", required=True, help="FILE.png for one query, a folder (or FILE.html) for a gallery")


def _show(args: argparse.Namespace) -> int:
    from coquad.dataset import Dataset
    from coquad.show import show as show_query

    ds = Dataset(args.dataset)
    key = resolve_scenes(ds.scene_keys, args.scene, str(ds.root), option="--scene")[0]
    out = show_query(args.dataset, key, args.out, args.query)
    print(f"wrote {out}")
    return 0


show = Command(
    "draw a query (or a scene's gallery of queries) with its truth",
    _show_arguments,
    _show,
    description="Draw a query view with the text, the target's amodal outline, its visible part and the landmark; "
    "without --query, an HTML gallery of the whole scene.",
)

# --------------------------------------------------------------------------- toy


def _toy_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="dataset root to write")
    p.add_argument("--scenes", help="comma-separated scene names (default: T0,T1)")
    p.add_argument("--frames", type=int, default=8, help="mapping frames per agent (default: 8)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--overwrite", action="store_true", help="replace existing scenes")


def _toy(args: argparse.Namespace) -> int:
    from coquad.io import check_output_folder
    from coquad.toyscene import ToyConfig, make_toy_dataset

    out = check_output_folder(args.out)
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        raise CoquadError(f"{out}: exists and is not empty (pass --overwrite)")
    names = tuple(split_list(args.scenes) or ["T0", "T1"])
    make_toy_dataset(out, names, seed=args.seed, config=ToyConfig(frames=args.frames))
    print(f"wrote toy dataset {out} ({len(names)} scene(s))")
    return 0


toy = Command(
    "write the tiny analytic toy dataset (no renderer needed)",
    _toy_arguments,
    _toy,
    description="Ray-cast boxes seen by two agents into a dataset of format 1. For trying the format, the "
    "evaluator and the CLI without MuJoCo.",
)

# --------------------------------------------------------------------------- reference-submission


def _reference_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset root (with annotations/)")
    p.add_argument("--kind", choices=["oracle", "perturbed", "empty"], default="oracle")
    p.add_argument("--out", required=True, help="submission folder to write")
    p.add_argument("--seed", type=int, default=0)


def _reference(args: argparse.Namespace) -> int:
    from coquad.io import check_output_folder
    from coquad.sanity import reference_submission as make

    check_output_folder(args.out, inputs=(args.data,))
    out = make(args.data, args.out, args.kind, seed=args.seed)
    print(f"wrote {out / 'submission.json'}")
    return 0


reference_submission = Command(
    "write an oracle / perturbed / empty submission from the truth",
    _reference_arguments,
    _reference,
    description="Submissions made from a dataset's annotations, to check an evaluation setup: oracle must score "
    "0°/100%%, empty 0%%; perturbed lies between.",
)
