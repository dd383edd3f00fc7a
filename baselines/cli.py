"""`coquad run baseline NAME DATASET --out SUB` and `coquad adapt METHOD NATIVE --data DATASET --out SUB`.

Both parse their own arguments (argparse, usage errors: one line, exit code 2) and raise a
`CoquadError` subclass on bad input, which `coquad.cli` prints as one line with exit code 2.
"""

from __future__ import annotations

import sys
import time

from coquad import __version__
from coquad.cli import Parser
from coquad.errors import CoquadError

EXIT_BAD_INPUT = 2


def _resolve_scenes(ds, names: str | None) -> list[str]:
    from baselines.registry import BaselineError

    if not names:
        return list(ds.scene_keys)
    out = []
    for n in (x.strip() for x in names.split(",") if x.strip()):
        hits = [k for k in ds.scene_keys if k == n or ("/" not in n and k.split("/")[1] == n)]
        if not hits:
            raise BaselineError(f"--scenes: no scene {n!r} in {ds.root} (scenes: {', '.join(ds.scene_keys)})")
        out.extend(hits)
    return out


def _overrides(items: list[str]) -> dict[str, str]:
    from baselines.registry import BaselineError

    out = {}
    for it in items or []:
        if "=" not in it:
            raise BaselineError(f"--set {it!r}: expected KEY=VALUE")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _init_transforms(path: str | None, keys: list[str]) -> dict[str, dict]:
    """`--init SUBMISSION`: its T_<X>_to_A per scene (e.g. CoRef-GS's coarse stage)."""
    from coquad.submission import SubmissionError, load_submission, transform

    if path is None:
        return {k: {} for k in keys}
    out = {}
    with load_submission(path) as sub:
        for k in keys:
            ss = sub.scenes.get(k)
            out[k] = {}
            if ss is None:
                continue
            for a in ss.transforms:
                try:
                    T = transform(ss, a, f"{path}: scenes.{k}")
                except SubmissionError as e:
                    raise SubmissionError(f"--init: {e}") from None
                if T is not None:
                    out[k][a] = T
    return out


def build_run_parser():
    from baselines.registry import BASELINES

    p = Parser(prog="coquad run baseline",
                description="Run a CPU baseline on a dataset's public data and write a submission. "
                            "Baselines: " + "; ".join(f"{n}: {b.description}" for n, b in BASELINES.items()))
    p.add_argument("name", choices=list(BASELINES), metavar="NAME", help=f"one of: {', '.join(BASELINES)}")
    p.add_argument("dataset", help="dataset root (only the public part is read)")
    p.add_argument("--out", required=True, help="submission folder to write")
    p.add_argument("--scenes", help="comma-separated scenes, e.g. sim/S1,S2 (default: all)")
    p.add_argument("--conf", help="named configuration of the baseline (default: default)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one setting of the configuration (repeatable)")
    p.add_argument("--init", metavar="SUBMISSION",
                   help="start from this submission's T_<X>_to_A (icp: e.g. CoRef-GS's coarse stage; the "
                        "referring baselines: a CoRef-GS run, whose saved maps they reuse)")
    p.add_argument("--merge", action="store_true", help="add to an existing submission in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no per-scene lines")
    return p


def run_main(argv: list[str]) -> int:
    """`coquad run baseline NAME DATASET --out SUB [--scenes ...] [--conf C] [--set K=V] [--init SUB]`."""
    from tqdm import tqdm

    from baselines import output
    from baselines.registry import get
    from coquad.dataset import Dataset

    args = build_run_parser().parse_args(argv)
    b = get(args.name)
    conf = b.conf(args.conf, _overrides(args.set))
    output.check_writable(args.out, args.merge)
    ds = Dataset(args.dataset)
    keys = _resolve_scenes(ds, args.scenes)
    inits = _init_transforms(args.init, keys)
    if "maps_from" in conf and not conf["maps_from"] and args.init:
        from pathlib import Path

        init = Path(args.init)
        conf["maps_from"] = str(init if init.is_dir() else init.parent)  # the run's saved maps, if any
    scenes, info = {}, {}
    for key in tqdm(keys, desc=f"baseline {b.name}", unit="scene", disable=args.quiet or None):
        t0 = time.perf_counter()
        res = b.run(ds.scene(key), conf, inits[key])
        scenes[key] = res.to_json()
        info[key] = {"seconds": time.perf_counter() - t0, **res.info}
        if not args.quiet:
            tqdm.write(f"{key}: " + ", ".join(
                f"{a}: " + " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in d.items())
                for a, d in res.info.items()) if res.info else f"{key}: done")
    inputs = list(b.inputs) + ([f"initial transforms from {args.init}"] if args.init else [])
    method = {"name": f"baseline:{b.name}" + (f"[{args.conf}]" if args.conf else ""), "version": __version__,
              "url": "", "track": "rgbd-posed", "inputs": inputs}
    output.write(args.out, method, scenes, merge=args.merge)
    print(f"wrote {args.out}/submission.json ({b.name}, {len(scenes)} scene(s))")
    return 0


def adapt_main(argv: list[str]) -> int:
    """`coquad adapt METHOD NATIVE_OUTPUT --data DATASET --out SUB [...]`."""
    from baselines.adapters import build_adapt_parser, run_adapter

    args = build_adapt_parser(Parser).parse_args(argv)
    if not getattr(args, "method", None):
        build_adapt_parser(Parser).print_help()
        return EXIT_BAD_INPUT
    return run_adapter(args)


if __name__ == "__main__":  # pragma: no cover
    try:
        raise SystemExit(run_main(sys.argv[1:]))
    except CoquadError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)
