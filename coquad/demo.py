"""`coquad demo`: the whole benchmark on a small built-in scene, end to end.

It runs every stage that exists and names the ones still to come, so a newcomer sees at once
what works. Stages: dataset → check → submissions → evaluate → tables (→ report).
"""

from __future__ import annotations

import importlib.util
import shutil
import time
from pathlib import Path

from coquad.errors import CoquadError

#: Stages not built yet, each with the issue that brings it. A stage leaves this list when its
#: module exists; the demo then runs it instead of announcing it.
PLANNED = [
    ("sim_scenes.generate", "MuJoCo scene generation with two quadrupeds (simulated-split issue)"),
    ("methods.corefgs.run", "CoRef-GS registration: local maps, coarse Sim(3), refinement (CoRef-GS issue 1/2)"),
    ("methods.corefgs.referring", "CoRef-GS referring: semantics, fusion, relation graph (CoRef-GS issue 2/2)"),
    ("baselines.cli", "runnable CPU baselines: identity, ICP from CoRef-GS's coarse estimate (baselines issue)"),
    ("leaderboard.cli", "paper-style leaderboard tables (leaderboard issue)"),
    ("coquad.report", "HTML report with images and trajectories (first-run issue)"),
]


def _available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def run_demo(out: str | Path = "demo_out", fast: bool = False) -> int:
    from coquad.dataset import Dataset, check_dataset
    from coquad.evaluate import evaluate, format_results_table
    from coquad.sanity import reference_submission
    from coquad.toyscene import ToyConfig, make_toy_dataset

    out = Path(out)
    t0 = time.time()
    done: list[str] = []
    if out.exists():
        if not (out / "data" / "coquad.json").is_file() and any(out.iterdir()):
            raise CoquadError(f"{out}: exists and is not a demo folder; choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)

    if _available("sim_scenes.generate"):
        from sim_scenes.generate import GenerateConfig, main as generate_main

        print("[1/4] dataset: one small MuJoCo scene (sim/S1: two quadrupeds walking a living room)")
        gcfg = GenerateConfig(frames=24 if fast else 60, query_views=6 if fast else 10, width=320, height=240,
                              motion="kinematic" if fast else "physics")
        data = out / "data"
        generate_main("sim", str(data), ["S1"], gcfg, progress=True)
        from sim_scenes.sheet import contact_sheet

        contact_sheet(data, "sim/S1", out / "sim_S1_contact_sheet.png")
        done.append(f"contact sheet {out / 'sim_S1_contact_sheet.png'}")
        from coquad.show import show

        done.append(f"query gallery {show(data, 'sim/S1', out / 'queries')}")
    else:
        print("[1/4] dataset: toy scene (analytic ray casting; install the 'sim' extra for MuJoCo scenes)")
        cfg = ToyConfig(frames=4 if fast else 8, query_views=3)
        data = make_toy_dataset(out / "data", ("T0",) if fast else ("T0", "T1"), config=cfg)
    done.append(f"dataset      {data}")

    print("[2/4] check: manifest and format")
    rep = check_dataset(data)
    print("      " + rep.summary().replace("\n", "\n      "))
    if not rep.ok:
        raise CoquadError("the demo dataset failed its own check")

    print("[3/4] submissions: evaluator reference submissions (oracle, perturbed, empty)")
    subs = {}
    for kind in ("oracle", "perturbed", "empty"):
        subs[kind] = reference_submission(data, out / "submissions" / kind, kind)
    on_sim = _available("sim_scenes.generate")
    if on_sim and _available("methods.corefgs.run"):
        from methods.corefgs.run import RunConfig, main as corefgs_main

        print("      CoRef-GS: local Gaussian maps of A and B, coarse Sim(3), rendering refinement, referring "
              "(leaf semantics, instance fusion, relation graph) for the settings A, B and fused")
        sub = out / "submissions" / "CoRef-GS"
        # default maps even with --fast: the refinement needs dense maps (sparse ones bias L_CAA)
        corefgs_main(str(data), str(sub), None, RunConfig(stage="full", mapping="default", refine="fast",
                                                               referring="fast" if fast else "default"),
                     progress=True)
        subs["CoRef-GS"] = sub
    if on_sim and _available("baselines.cli"):
        from baselines.cli import run_main as baseline_main

        print("      baselines: identity; point-to-plane ICP from CoRef-GS's estimate; semantic-only referring "
              "(CoRef-GS's maps and candidates, no relation reasoning)")
        runs = [("identity", [])]
        if "CoRef-GS" in subs:
            init = ["--init", str(subs["CoRef-GS"])]
            runs += [("icp", init), ("semantic-only", init + (["--conf", "fast"] if fast else []))]
        for name, extra in runs:
            label = f"{name} (CoRef-GS init)" if name == "icp" else name
            sub = out / "submissions" / label.replace(" ", "_").replace("(", "").replace(")", "")
            if baseline_main([name, str(data), "--out", str(sub), "--quiet", *extra]) == 0:
                subs[label] = sub
    done.append(f"submissions  {out / 'submissions'}")

    print("[4/4] evaluate")
    results = {}
    for kind, sub in subs.items():
        results[kind] = evaluate(data, sub, out / "results" / kind)
    done.append(f"results      {out / 'results'}/<submission>/results.json, per_query.csv")

    print()
    for kind, res in results.items():
        print(format_results_table(res))
        print()
    print(_comparison(results))
    if _available("leaderboard.cli"):
        from leaderboard.cli import main as leaderboard_main

        paths = [str(out / "results" / k / "results.json") for k in results]
        leaderboard_main(paths, True, "html", str(out / "leaderboard.html"))
        leaderboard_main(paths, False, "md", str(out / "leaderboard.md"))
        print()
        print((out / "leaderboard.md").read_text())
        done.append(f"leaderboard  {out / 'leaderboard.html'} (with the paper's published numbers), "
                    f"{out / 'leaderboard.md'}")
    if _available("coquad.report"):
        from coquad.report import write_report

        scene_key = Dataset(data).scene_keys[0]
        lb = out / "leaderboard.html"
        report = write_report(out / "report.html", data, scene_key, {k: subs[k] for k in results},
                              {k: out / "results" / k / "results.json" for k in results},
                              lb if lb.is_file() else None)
        done.insert(0, f"REPORT       {report}  (open in a browser)")
    print()
    print(f"demo finished in {time.time() - t0:.1f} s. Written:")
    for d in done:
        print(f"  {d}")
    missing = [(m, what) for m, what in PLANNED if not _available(m)]
    if missing:
        print("Stages still to come (not run):")
        for m, what in missing:
            print(f"  TO COME  {what}  [{m}]")
    return 0


def _comparison(results: dict) -> str:
    """One line per submission: split means of registration and fused referring."""
    lines = [f"{'submission':<22} {'Rot°':>7} {'T-dir°':>7} {'ATE m':>7} {'fused mIoU':>11} {'fused mAcc':>11} "
             f"{'A mIoU':>7} {'B mIoU':>7}"]
    for name, res in results.items():
        for split, sp in res["splits"].items():
            r = sp["registration"]
            f = sp["referring"].get("fused", {}).get("amodal", {})
            a = sp["referring"].get("A", {}).get("amodal", {})
            b = sp["referring"].get("B", {}).get("amodal", {})

            def p(x):
                return "—" if x is None else f"{100 * x:.1f}"

            def g(x):
                return "—" if x is None else f"{x:.3f}"

            lines.append(f"{name + ' (' + split + ')':<22} {g(r['rot_deg']['mean']):>7} {g(r['tdir_deg']['mean']):>7} "
                         f"{g(r['ate_rmse']['mean']):>7} {p(f.get('mIoU')):>11} {p(f.get('mAcc')):>11} "
                         f"{p(a.get('mIoU')):>7} {p(b.get('mIoU')):>7}")
    return "\n".join(lines)
