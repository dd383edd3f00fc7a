"""`coquad demo`: the whole benchmark on a small built-in scene, end to end, through the stages'
library functions: dataset → check → submissions → evaluate → tables → leaderboard → report.

Without the `sim` extra the dataset is the ray-cast toy scene and the methods are skipped (they
need a rendered scene); without the `method` extra CoRef-GS and the baselines built on it are
skipped. The demo says which, and how to install what is missing.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from coquad.clikit import is_available
from coquad.errors import CoquadError


def _slug(label: str) -> str:
    return label.replace(" ", "_").replace("(", "").replace(")", "")


def run_demo(out: str | Path = "demo_out", fast: bool = False) -> dict[str, Path]:
    """Run the demo into `out` (replacing an earlier demo there, never another folder) and return
    {submission label: results.json path}."""
    from coquad.dataset import Dataset, check_dataset
    from coquad.evaluate import evaluate, format_results_table
    from coquad.sanity import reference_submission
    from coquad.toyscene import ToyConfig, make_toy_dataset

    out = Path(out)
    t0 = time.time()
    done: list[str] = []
    skipped: list[str] = []
    if out.exists():
        if not (out / "data" / "coquad.json").is_file() and any(out.iterdir()):
            raise CoquadError(f"{out}: exists and is not a demo folder; choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    on_sim = is_available("mujoco")
    with_method = on_sim and is_available("torch")

    data = out / "data"
    if on_sim:
        from coquad.show import show
        from sim_scenes.generate import GenerateConfig
        from sim_scenes.generate import main as generate
        from sim_scenes.sheet import contact_sheet

        print("[1/4] dataset: one small MuJoCo scene (sim/S1: two quadrupeds walking a living room)")
        gcfg = GenerateConfig(
            frames=24 if fast else 60,
            query_views=6 if fast else 10,
            width=320,
            height=240,
            motion="kinematic" if fast else "physics",
        )
        for line in generate("sim", str(data), ["S1"], gcfg, progress=True).summary_lines():
            print(line)
        contact_sheet(data, "sim/S1", out / "sim_S1_contact_sheet.png")
        done.append(f"contact sheet {out / 'sim_S1_contact_sheet.png'}")
        done.append(f"query gallery {show(data, 'sim/S1', out / 'queries')}")
    else:
        print('[1/4] dataset: toy scene (analytic ray casting; for MuJoCo scenes: pip install "coquad[sim]")')
        make_toy_dataset(
            data, ("T0",) if fast else ("T0", "T1"), config=ToyConfig(frames=4 if fast else 8, query_views=3)
        )
        skipped.append(
            'MuJoCo scene, CoRef-GS and the baselines (they need a rendered scene): pip install "coquad[sim]"'
        )
    done.append(f"dataset      {data}")

    print("[2/4] check: manifest and format")
    rep = check_dataset(data)
    print("      " + rep.summary().replace("\n", "\n      "))
    if not rep.ok:
        raise CoquadError("the demo dataset failed its own check")

    print("[3/4] submissions: evaluator reference submissions (oracle, perturbed, empty)")
    subs = {
        kind: reference_submission(data, out / "submissions" / kind, kind) for kind in ("oracle", "perturbed", "empty")
    }
    if with_method:
        from baselines import run_baseline
        from methods.corefgs.run import RunConfig
        from methods.corefgs.run import main as corefgs

        print(
            "      CoRef-GS: local Gaussian maps of A and B, coarse Sim(3), rendering refinement, referring "
            "(leaf semantics, instance fusion, relation graph) for the settings A, B and fused"
        )
        sub = out / "submissions" / "CoRef-GS"
        # default maps even with --fast: the refinement needs dense maps (sparse ones bias L_CAA)
        run = corefgs(
            str(data),
            str(sub),
            None,
            RunConfig(stage="full", mapping="default", refine="fast", referring="fast" if fast else "default"),
            progress=True,
        )
        print("      " + run.summary())
        subs["CoRef-GS"] = sub
        print(
            "      baselines: identity; point-to-plane ICP from CoRef-GS's estimate; semantic-only referring "
            "(CoRef-GS's maps and candidates, no relation reasoning)"
        )
        init = str(subs["CoRef-GS"])
        for label, name, kw in (
            ("identity", "identity", {}),
            ("icp (CoRef-GS init)", "icp", {"init": init}),
            ("semantic-only", "semantic-only", {"init": init, "conf": "fast" if fast else None}),
        ):
            subs[label] = run_baseline(name, str(data), str(out / "submissions" / _slug(label)), **kw).path
    elif on_sim:
        skipped.append('CoRef-GS and the baselines: pip install "coquad[method]"')
    done.append(f"submissions  {out / 'submissions'}")

    print("[4/4] evaluate")
    results, table = {}, {}
    for label, sub in subs.items():
        table[label] = evaluate(data, sub, out / "results" / label)
        results[label] = out / "results" / label / "results.json"
    done.append(f"results      {out / 'results'}/<submission>/results.json, per_query.csv")

    print()
    for res in table.values():
        print(format_results_table(res))
        print()
    print(comparison(table))

    from leaderboard import write as write_leaderboard

    paths = [str(p) for p in results.values()]
    write_leaderboard(paths, True, "html", str(out / "leaderboard.html"))
    write_leaderboard(paths, False, "md", str(out / "leaderboard.md"))
    print()
    print((out / "leaderboard.md").read_text())
    done.append(
        f"leaderboard  {out / 'leaderboard.html'} (with the paper's published numbers), {out / 'leaderboard.md'}"
    )

    from pipelines.report import write_report

    key = Dataset(data).scene_keys[0]
    report = write_report(out / "report.html", data, key, subs, results, out / "leaderboard.html")
    done.insert(0, f"REPORT       {report}  (open in a browser)")
    print()
    print(f"demo finished in {time.time() - t0:.1f} s. Written:")
    for d in done:
        print(f"  {d}")
    for s in skipped:
        print(f"  not run: {s}")
    return results


def comparison(results: dict[str, dict]) -> str:
    """One line per submission: split means of registration and fused referring."""
    lines = [
        f"{'submission':<22} {'Rot°':>7} {'T-dir°':>7} {'ATE m':>7} {'fused mIoU':>11} {'fused mAcc':>11} "
        f"{'A mIoU':>7} {'B mIoU':>7}"
    ]

    def p(x):
        return "—" if x is None else f"{100 * x:.1f}"

    def g(x):
        return "—" if x is None else f"{x:.3f}"

    for name, res in results.items():
        for split, sp in res["splits"].items():
            r = sp["registration"]
            f = sp["referring"].get("fused", {}).get("amodal", {})
            a = sp["referring"].get("A", {}).get("amodal", {})
            b = sp["referring"].get("B", {}).get("amodal", {})
            lines.append(
                f"{name + ' (' + split + ')':<22} {g(r['rot_deg']['mean']):>7} {g(r['tdir_deg']['mean']):>7} "
                f"{g(r['ate_rmse']['mean']):>7} {p(f.get('mIoU')):>11} {p(f.get('mAcc')):>11} "
                f"{p(a.get('mIoU')):>7} {p(b.get('mIoU')):>7}"
            )
    return "\n".join(lines)
