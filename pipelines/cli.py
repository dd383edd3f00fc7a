"""`coquad demo`."""

from __future__ import annotations

import argparse

from coquad.clikit import Command


def _demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    p.add_argument("--fast", action="store_true", help="smallest settings (for a quick look)")


def _demo(args: argparse.Namespace) -> int:
    from pipelines.demo import run_demo

    run_demo(args.out, fast=args.fast)
    return 0


demo = Command(
    "run the whole benchmark on a small built-in scene and print the tables",
    _demo_arguments,
    _demo,
    description="Generate a small scene, check and draw it, run CoRef-GS and the baselines, evaluate them beside "
    "reference submissions, print the tables and write a leaderboard and an HTML report.",
)
