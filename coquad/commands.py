"""The core's own commands: `check`, `validate-submission`, `evaluate`, `show`, `toy`,
`reference-submission` (each a `Command`: arguments apart from the body, evo's split)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coquad.clikit import (
    EXIT_BAD_INPUT,
    EXIT_CHECK_FAILED,
    EXIT_TASKS_FAILED,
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
            if rep.missing_summary():  # which ones: "missing: T_<X>_to_A of <scene>:<X> (scored as identity); …"
                print(rep.missing_summary())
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
    from coquad.evaluate import TASK_CPUS, TASK_MEMORY_BYTES
    from coquad.executor import GIB, add_executor_arguments

    p.add_argument("--data", required=True, help="dataset root (with annotations/)")
    p.add_argument(
        "--submission",
        required=True,
        nargs="+",
        action="extend",  # `--submission a --submission b` adds b, rather than silently dropping a
        metavar="SUB",
        help="submission folder, .zip or submission.json; several: one task each (locally or on Ray), "
        "each written to OUT/NAME, NAME the submission's folder name, .zip stem or submission.json's folder",
    )
    p.add_argument(
        "--out",
        required=True,
        help="results folder (new, empty, or an earlier results folder, replaced whole); with several "
        "submissions, the folder of their results folders (new, empty, or an earlier such folder, replaced whole)",
    )
    add_scenes_argument(p, "scenes to score")
    p.add_argument(
        "--allow-modified",
        action="store_true",
        help="score a dataset whose files differ from its manifest (listed in results.json) instead of refusing",
    )
    p.add_argument("--quiet", action="store_true", help="no table, no progress bar")
    add_executor_arguments(p, TASK_CPUS, f"{TASK_MEMORY_BYTES / GIB:g} GiB", per="submission")


def _evaluate(args: argparse.Namespace) -> int:
    from coquad.dataset import Dataset
    from coquad.evaluate import (
        TASK_CPUS,
        TASK_MEMORY_BYTES,
        EvaluationError,
        evaluate_submissions,
        evaluation_time,
        not_a_results_collection,
        not_a_results_folder,
        results_names,
    )
    from coquad.executor import executor_from_args, failure_lines, task_resources
    from coquad.io import check_output_folder
    from coquad.submission import SubmissionError

    # every reason not to write there, before any work (docs/FORMAT.md §1.1)
    evaluated_at = evaluation_time()  # one stamp for the whole run; SOURCE_DATE_EPOCH checked here
    subs = list(args.submission)
    several = len(subs) > 1
    names = results_names(subs) if several else None
    out = check_output_folder(args.out, inputs=(args.data, *subs))
    replaceable = not_a_results_collection if several else not_a_results_folder
    if out.is_dir() and (why := replaceable(out)):
        raise EvaluationError(f"--out {out}: will not replace it: {why}")
    cpus, memory = task_resources(args, TASK_CPUS, TASK_MEMORY_BYTES)
    ds = Dataset(args.data)
    keys = resolve_scenes(ds.scene_keys, args.scenes, str(ds.root)) if args.scenes else None
    for s in map(Path, subs):  # a typo is bad input, not a failed task (nor a path a Ray node lacks)
        if not s.exists():
            raise SubmissionError(f"{s}: not found")
    with executor_from_args(args) as ex:
        outcomes = evaluate_submissions(
            args.data,
            subs,
            out,
            ex,
            keys,
            allow_modified=args.allow_modified,
            evaluated_at=evaluated_at,
            progress=not args.quiet,
            task_cpus=cpus,
            task_memory_bytes=memory,
        )
    if not several:
        (o,) = outcomes
        if not o.ok:  # off this process (Ray): the task's error, as the one line of bad input
            raise EvaluationError(o.error)
        if not args.quiet:
            print(o.value["table"])
        for f in o.value["modified_files"]:
            print(f"warning: scored a file that differs from the manifest: {f}", file=sys.stderr)
        print(f"wrote {out / 'results.json'} and {out / 'per_query.csv'}")
        return 0
    for n, o in zip(names, outcomes, strict=True):
        if o.ok:
            for f in o.value["modified_files"]:
                print(f"warning: {n}: scored a file that differs from the manifest: {f}", file=sys.stderr)
            print(f"{n}: method {o.value['method']!r} ({o.value['track']} track): {out / n}")
    for line in failure_lines(outcomes):
        print(f"coquad evaluate: error: {line}", file=sys.stderr)
    done = sum(o.ok for o in outcomes)
    if done:
        print(f"wrote {out}: {done} of {len(outcomes)} submission(s) evaluated")
    else:
        print(f"coquad evaluate: error: no submission could be evaluated; {out} was not written", file=sys.stderr)
    return 0 if done == len(outcomes) else EXIT_TASKS_FAILED


evaluate = Command(
    "score submissions: registration and referring metrics",
    _evaluate_arguments,
    _evaluate,
    description="Score a submission against a dataset's annotations; writes OUT/results.json (coquad-results/1) "
    "and OUT/per_query.csv and prints a table. Several submissions: one task each, here or on a Ray cluster "
    "(--executor ray), written to OUT/NAME/; SOURCE_DATE_EPOCH fixes evaluated_at (docs/FORMAT.md §12.1).",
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
