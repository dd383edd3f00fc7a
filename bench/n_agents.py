"""CoRef-GS with three and more robots (docs/METHOD.md §6): per-agent registration errors of the
pairwise coarse transforms (no synchronisation), the synchronised ones and the refined ones, and
referring mIoU of each single map, the best pair of maps (fused in A's frame) and all maps fused.

    python bench/n_agents.py [--agents 3,4] [--scenes S1,...,S7] [--resolution 320x240]
                             [--frames 40] [--fast] [--out DIR] [--json FILE] [--compare-refinement]

Generates `sim/<scene>` with N robots into DIR/agents<N> (kept, `--resume` on a second run), runs
the method per scene in this process, and scores every variant with `coquad evaluate`: the
pairwise row is the coarse edge X–A alone (an agent whose pair with A did not verify has none:
scored as missing, i.e. the identity); a pair of maps is scored as the fused setting of a
submission holding that pair's fusion. Prints one table per N and writes the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from itertools import combinations
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coquad.geometry import Sim3  # noqa: E402
from coquad.io import rle_encode  # noqa: E402

METHOD = ("CoRef-GS (coquad)", "0.1", "", "rgbd-posed", ["rgb", "depth", "poses", "masks2d"])


def generate(root: Path, scenes: list[str], n: int, a) -> None:
    cmd = [sys.executable, "-m", "coquad", "generate", "--split", "sim", "--scenes", ",".join(scenes)]
    cmd += ["--out", str(root), "--agents", str(n), "--resolution", a.resolution, "--frames", str(a.frames)]
    cmd += ["--query-views", "2", "--motion", "kinematic", "--resume", "--quiet"]
    subprocess.run(cmd, check=True)
    subprocess.run([sys.executable, "-m", "coquad", "check", str(root)], check=True, stdout=subprocess.DEVNULL)


def run_scene(root: Path, key: str, a, models) -> dict:
    """The method on one scene: {variant: submission body} and the stats."""
    from coquad.dataset import Dataset
    from methods.corefgs import referring
    from methods.corefgs.run import RunConfig, register_scene

    sc = Dataset(root).scene(key)
    cfg = RunConfig(
        mapping="fast" if a.fast else "default",
        refine="fast" if a.fast else None,
        referring="fast" if a.fast else "default",
        save_maps=False,
    )
    t0 = time.time()
    r = register_scene(sc, cfg)
    t_reg = time.time() - t0
    S = r["S_to_A"]
    pairwise = {}
    for x in sc.agents[1:]:
        edge = r["pairwise"].get(f"A-{x}", {}).get(f"S_{x}_to_A")
        if edge is not None:
            pairwise[f"T_{x}_to_A"] = Sim3.from_json(edge)
    bodies = {
        "pairwise": {"registration": pairwise},
        "synchronised": {"registration": {f"T_{x}_to_A": s for x, s in r["S_coarse"].items()}},
    }
    placed = ["A", *sorted(S)]
    pairs = [f"fused:{x}{y}" for x, y in combinations(placed, 2)]
    t = time.time()
    ans = referring.answer_scene(sc, r["maps"], S, models, cfg.referring, (*sc.agents, "fused", *pairs))
    t_ref = time.time() - t
    body = {s: {q: rle_encode(m) for q, m in masks.items()} for s, masks in ans["masks"].items()}
    bodies["refined"] = {
        "registration": {f"T_{x}_to_A": s for x, s in S.items()},
        "referring": {s: body[s] for s in (*sc.agents, "fused")},
    }
    for p in pairs:
        bodies[p] = {"referring": {"fused": body[p]}}
    stats = {
        "seconds": {"registration": t_reg, "referring": t_ref, **r["seconds"]},
        "kept": r["synchronization"]["kept"],
        "rejected": r["synchronization"]["rejected"],
        "unreached": r["synchronization"]["unreached"],
        "pairs_failed": [k for k, v in r["pairwise"].items() if "failed" in v],
        "fusion": ans["stats"]["fusion"],
    }
    return {"bodies": bodies, "stats": stats, "agents": sc.agents}


def compare_refinement(root: Path, key: str, a) -> dict:
    """`--compare-refinement`: the two refinement forms of methods/corefgs/multi.py from the same
    coarse pairs, synchronisation and maps; per agent X ≠ A the rotation / translation-direction
    error of S_X_to_A against the truth (the evaluator's rot_deg / tdir_deg) for the synchronised
    coarse transforms, `pairs` and `sequential`."""
    from dataclasses import astuple

    from coquad.dataset import Dataset
    from coquad.metrics import registration_errors
    from coquad.synchronization import synchronize_sim3
    from methods.corefgs import coarse, mapping, multi
    from methods.corefgs.run import RunConfig

    ds = Dataset(root)
    sc, truth = ds.scene(key), ds.annotations(key).truth
    cfg = RunConfig(mapping="fast" if a.fast else "default", refine="fast" if a.fast else None, save_maps=False)
    agents = list(sc.agents)
    est_scale = not coarse.scene_has_metric_depth(sc, agents)
    edges, pair_results, _ = multi.coarse_edges(sc, cfg)
    sync = synchronize_sim3(edges, agents, "A", estimate_scale=est_scale)
    S0 = {x: S for x, S in sync.S_to_reference.items() if x != "A"}
    maps = mapping.agent_maps(sc, agents, cfg.mapping, False, None, {}, {})
    t = time.time()
    S_pairs = multi._refine_pairs(sc, cfg, maps, pair_results, sync, S0, est_scale, False)[0]
    t_pairs = time.time() - t
    t = time.time()
    S_seq = multi._refine_sequential(sc, cfg, maps, pair_results, sync, S0, est_scale, False)[0]
    t_seq = time.time() - t

    def err(S_to_A):
        return {x: astuple(registration_errors(S, truth.T_to_A(x)))[:2] for x, S in S_to_A.items()}

    row = {"synchronised": err(S0), "pairs": err(S_pairs), "sequential": err(S_seq)}
    row["seconds"] = {"pairs": t_pairs, "sequential": t_seq}
    print(
        f"{key}: "
        + "; ".join(
            f"{x} rot° sync {row['synchronised'][x][0]:.3f} / pairs {row['pairs'][x][0]:.3f} / "
            f"sequential {row['sequential'][x][0]:.3f}"
            for x in sorted(S0)
        )
        + f" | {t_pairs:.0f} s / {t_seq:.0f} s",
        flush=True,
    )
    return row


def score(root: Path, key: str, bodies: dict, tmp: Path) -> dict:
    from coquad.evaluate import evaluate
    from coquad.submission import MethodInfo, write_submission

    out = {}
    for name, body in bodies.items():
        d = tmp / key.replace("/", "_") / name.replace(":", "_")
        write_submission(d, MethodInfo(*METHOD), {key: body}, overwrite=True)
        out[name] = evaluate(root, d, scene_keys=[key])["scenes"][key]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="3,4")
    ap.add_argument("--scenes", default="S1,S2,S3,S4,S5,S6,S7")
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--fast", action="store_true", help="the method's fast settings")
    ap.add_argument("--out", default="/tmp/coquad-bench-n-agents")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument(
        "--compare-refinement",
        action="store_true",
        help="only the two refinement forms (pairs, sequential) from the same coarse pairs and maps: registration",
    )
    a = ap.parse_args()
    from methods.corefgs.referring import load_models

    models = load_models()
    scenes = a.scenes.split(",")
    figures: dict = {}
    for n in (int(x) for x in a.agents.split(",")):
        root = Path(a.out) / f"agents{n}"
        generate(root, scenes, n, a)
        rows = {}
        if a.compare_refinement:
            rows = {f"sim/{s}": compare_refinement(root, f"sim/{s}", a) for s in scenes}
            figures[str(n)] = rows
            _refine_table(n, rows)
            continue
        for s in scenes:
            key = f"sim/{s}"
            run = run_scene(root, key, a, models)
            res = score(root, key, run["bodies"], Path(a.out) / f"subs{n}")
            agents = run["agents"]
            reg = {
                v: {
                    x: res[v]["registration"]["per_agent"][x]
                    for x in agents[1:]
                    if x in res[v]["registration"].get("per_agent", {})
                }
                for v in ("pairwise", "synchronised", "refined")
            }

            def miou(v, setting):
                return 100 * res[v]["referring"][setting]["amodal"]["mIoU"]

            single = {x: miou("refined", x) for x in agents}
            pair = {p[6:]: miou(p, "fused") for p in run["bodies"] if p.startswith("fused:")}
            rows[key] = {
                "registration": reg,
                "single": single,
                "pairs": pair,
                "fused": miou("refined", "fused"),
                "stats": run["stats"],
            }
            best_pair = max(pair.values()) if pair else float("nan")
            print(
                f"N={n} {key}: "
                + "; ".join(
                    f"{x} rot° pairwise {reg['pairwise'].get(x, {}).get('rot_deg', float('nan')):.3f} / "
                    f"sync {reg['synchronised'][x]['rot_deg']:.3f} / refined {reg['refined'][x]['rot_deg']:.3f}"
                    for x in agents[1:]
                )
                + f" | mIoU best single {max(single.values()):.1f}, best pair {best_pair:.1f}, "
                f"fused {rows[key]['fused']:.1f} | {run['stats']['seconds']['registration']:.0f}+"
                f"{run['stats']['seconds']['referring']:.0f} s",
                flush=True,
            )
        figures[str(n)] = rows
        _table(n, rows)
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=1, default=float))
    return 0


def _table(n: int, rows: dict) -> None:
    print(f"\n{n} robots (rot° / tdir° mean over agents X ≠ A; mIoU amodal, %)")
    print(
        "| scene | pairwise rot / tdir | synchronised rot / tdir | refined rot / tdir "
        "| best single | best pair | fused |"
    )
    print("|:---|---:|---:|---:|---:|---:|---:|")
    cols: dict[str, list] = {k: [] for k in ("p", "s", "r", "single", "pair", "fused")}
    for key, r in rows.items():

        def m(v, metric):
            vals = [x[metric] for x in r["registration"][v].values() if x.get(metric) is not None]
            return float(np.mean(vals)) if vals else float("nan")

        p, s_, f = ((m(v, "rot_deg"), m(v, "tdir_deg")) for v in ("pairwise", "synchronised", "refined"))
        single, pair = max(r["single"].values()), max(r["pairs"].values(), default=float("nan"))
        for k, v in zip(cols, (p, s_, f, single, pair, r["fused"])):
            cols[k].append(v)
        print(
            f"| {key} | {p[0]:.3f} / {p[1]:.3f} | {s_[0]:.3f} / {s_[1]:.3f} | {f[0]:.3f} / {f[1]:.3f} "
            f"| {single:.1f} | {pair:.1f} | {r['fused']:.1f} |"
        )

    def mean2(c):
        return f"{np.nanmean([x[0] for x in c]):.3f} / {np.nanmean([x[1] for x in c]):.3f}"

    print(
        f"| **mean** | {mean2(cols['p'])} | {mean2(cols['s'])} | {mean2(cols['r'])} | "
        f"{np.mean(cols['single']):.1f} | {np.nanmean(cols['pair']):.1f} | {np.mean(cols['fused']):.1f} |"
    )


def _refine_table(n: int, rows: dict) -> None:
    print(f"\n{n} robots, refinement forms (rot° / tdir°, mean over agents X ≠ A)")
    print("| scene | synchronised | pairs | sequential | seconds pairs / sequential |")
    print("|:---|---:|---:|---:|---:|")
    cols: dict[str, list] = {k: [] for k in ("synchronised", "pairs", "sequential")}
    for key, r in rows.items():
        cells = []
        for k in cols:
            v = np.array(list(r[k].values())) if r[k] else np.full((1, 2), np.nan)
            cols[k].append(v.mean(0))
            cells.append(f"{v[:, 0].mean():.3f} / {v[:, 1].mean():.3f}")
        print(f"| {key} | {' | '.join(cells)} | {r['seconds']['pairs']:.0f} / {r['seconds']['sequential']:.0f} |")
    means = [np.nanmean(np.array(cols[k]), axis=0) for k in cols]
    print("| **mean** | " + " | ".join(f"{m[0]:.3f} / {m[1]:.3f}" for m in means) + " | |")


if __name__ == "__main__":
    sys.exit(main())
