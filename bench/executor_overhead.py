"""Executor overhead: `coquad generate` of the same tiny scenes locally and through Ray.

Runs the command as a user does (a fresh process each time, everything it imports and starts
counted), three ways: `--executor local`; `--executor ray` with no cluster running, so the command
starts a local Ray instance and stops it; and `--executor ray` connected to a Ray head already
running on this machine (`RAY_ADDRESS`, as on a cluster). Prints each wall time, its ratio to
the local one, and whether the datasets are byte-identical (every file, the manifest included).

On this 2-core machine a scene's task declares 2 CPUs, so Ray runs one scene at a time, like the
local executor: the ratio is the overhead (starting or reaching Ray, the workers' imports, the
shared-folder probe), not a speed-up. This VM's speed varies by up to 1.6× within a session, so the
rounds are interleaved, and two ratios are printed: of the minima, and the median of each round's
own ratio (its runs are back to back, at the VM's speed of the moment).

Run:  python bench/executor_overhead.py [--scenes S1,S2,S3,S4] [--frames 10] [--resolution 200x150]
                                        [--repeats 5]
Target: Ray ≤ 1.2× the local wall time.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def digest(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def generate(out: Path, args, executor: str, env: dict) -> float:
    cmd = [sys.executable, "-m", "coquad", "generate", "--split", "sim", "--scenes", args.scenes, "--out", str(out)]
    cmd += ["--frames", str(args.frames), "--query-views", "4", "--resolution", args.resolution]
    cmd += ["--motion", "kinematic", "--quiet", "--executor", executor]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode:
        sys.exit(f"{executor}: exit {r.returncode}: {r.stderr[-2000:]}")
    return dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="S1,S2,S3,S4")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--resolution", default="200x150")
    ap.add_argument("--repeats", type=int, default=5, help="rounds of the three runs (default: 5)")
    args = ap.parse_args()
    from ray.cluster_utils import Cluster

    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    times: dict[str, list[float]] = {"local": [], "ray (instance started by the command)": [], "ray (running head)": []}
    digests: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="coquad-bench-exec-") as tmp:
        for rep in range(args.repeats):
            for mode in ("local", "ray (instance started by the command)"):
                out = Path(tmp) / f"{mode.split()[0]}-{len(times[mode])}-{rep}"
                times[mode].append(generate(out, args, mode.split()[0], env))
                digests[mode] = digest(out)
            head = Cluster(
                initialize_head=True, head_node_args={"num_cpus": os.cpu_count(), "include_dashboard": False}
            )
            try:
                mode = "ray (running head)"
                out = Path(tmp) / f"head-{rep}"
                times[mode].append(generate(out, args, "ray", {**env, "RAY_ADDRESS": head.address}))
                digests[mode] = digest(out)
            finally:
                head.shutdown()
    n = len(args.scenes.split(","))
    base = min(times["local"])
    print(f"{n} scenes ({args.resolution}, {args.frames} frames per agent, kinematic), {os.cpu_count()} CPUs")
    print(
        f"{args.repeats} rounds of the three runs, back to back. wall s: the minimum (median); × local: the "
        "minimum over the local minimum, and the median of each round's own ratio (a round's runs share "
        "the VM's speed of the moment)"
    )
    print(f"{'executor':40s} {'wall s':>13s} {'× local, minima':>16s} {'× local, rounds':>16s}  identical to local")
    for mode, ts in times.items():
        same = digests[mode] == digests["local"]
        walls = f"{min(ts):.1f} ({statistics.median(ts):.1f})"
        paired = statistics.median(t / t_local for t, t_local in zip(ts, times["local"], strict=True))
        print(f"{mode:40s} {walls:>13s} {min(ts) / base:16.2f} {paired:16.2f}  {'yes' if same else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
