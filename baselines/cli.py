"""`coquad run baseline NAME DATASET --out SUB`: the command of baselines (arguments apart from the
body, `baselines.run_baseline`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from coquad.clikit import Command, parse_key_values
from coquad.executor import GIB, add_executor_arguments


def _arguments(p: argparse.ArgumentParser) -> None:
    from baselines.registry import BASELINES
    from baselines.run import TASK_CPUS, TASK_MEMORY_BYTES

    p.description = "Run a CPU baseline on a dataset's public data and write a submission. Baselines: " + "; ".join(
        f"{n}: {b.description}" for n, b in BASELINES.items()
    )
    p.add_argument("name", choices=list(BASELINES), metavar="NAME", help=f"one of: {', '.join(BASELINES)}")
    p.add_argument("dataset", help="dataset root (only the public part is read)")
    p.add_argument("--out", required=True, help="submission folder to write")
    p.add_argument("--scenes", help="comma-separated scenes, e.g. sim/S1,S2 (default: all)")
    p.add_argument("--conf", help="named configuration of the baseline (default: default)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one setting of the configuration (repeatable)",
    )
    p.add_argument(
        "--init",
        metavar="SUBMISSION",
        help="start from this submission's T_<X>_to_A (icp: e.g. CoRef-GS's coarse stage; the "
        "referring baselines: a CoRef-GS run, whose saved maps they reuse)",
    )
    p.add_argument("--merge", action="store_true", help="add to an existing submission in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no per-scene lines")
    add_executor_arguments(p, TASK_CPUS, f"{TASK_MEMORY_BYTES / GIB:g} GiB")


def _check_output(args: argparse.Namespace) -> None:
    """Refuse, before any work, an `--out` that is a file, cannot be written, or lies on, inside or
    around the dataset or the `--init` submission (docs/FORMAT.md §1.1); one line, exit code 2.

    With --merge the submission in --out is read and updated by design, so an --init naming that
    same submission (e.g. a CoRef-GS run whose referring a baseline replaces) is its own input."""
    from coquad.io import check_output_file, check_output_folder
    from coquad.submission import check_submission_writable

    out = Path(args.out)
    init = args.init
    if init is not None and args.merge and Path(init).resolve() in (out.resolve(), (out / "submission.json").resolve()):
        init = None
    check_output_folder(out, (args.dataset, init), option="--out")
    check_output_file(out / "submission.json", (args.dataset, init), option="--out")
    check_submission_writable(out, args.merge)


def _run(args: argparse.Namespace) -> int:
    from baselines.run import TASK_CPUS, TASK_MEMORY_BYTES, run_baseline
    from coquad.executor import executor_from_args, task_resources

    _check_output(args)
    cpus, memory = task_resources(args, TASK_CPUS, TASK_MEMORY_BYTES)
    # the submission is written by the driver once every scene ran: a failed scene writes nothing
    with executor_from_args(args) as ex:
        res = run_baseline(
            args.name,
            args.dataset,
            args.out,
            scenes=args.scenes,
            conf=args.conf,
            overrides=parse_key_values(args.set),
            init=args.init,
            merge=args.merge,
            progress=not args.quiet,
            executor=ex,
            task_cpus=cpus,
            task_memory_bytes=memory,
        )
    print(f"wrote {args.out}/submission.json ({args.name}, {len(res.scenes)} scene(s))")
    return 0


run = Command("run a CPU baseline (registration or referring) and write a submission", _arguments, _run)
