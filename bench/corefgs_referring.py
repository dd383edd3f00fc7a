"""CoRef-GS referring on the simulated split: per-scene mIoU and mAcc (amodal, as scored by
`coquad evaluate`) for the settings A, B and fused, the cooperative gain, and the ablation
without instance fusion, beside the paper's Table 2 / 3b / 4b figures, with the run time per scene.

    python bench/corefgs_referring.py --data data [--scenes sim/S1,...] [--reuse SUB] [--out DIR]

Without --reuse the whole method runs per scene (maps, coarse, refinement, referring) and the
time is the whole method's. With --reuse SUB (a `coquad run corefgs` output holding maps/ and
its submission) the Gaussians and T_B_to_A are taken from there, leaf instances are lifted again
with the current code, and the referring time is measured; the whole-method time is then the
one `coquad run corefgs` recorded in SUB/corefgs_stats.json, when that run included referring. Run
`coquad generate --split sim --out data` first; the learned parts are the shipped weights (`coquad train corefgs`).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coquad.clikit import resolve_scenes  # noqa: E402
from coquad.dataset import Dataset  # noqa: E402
from coquad.geometry import Sim3  # noqa: E402
from coquad.io import atomic_write_json, rle_encode  # noqa: E402


def paper_figures() -> dict:
    """Table 2 (CoRef-GS, sim, per scene), 3b (A, B, fused) and 4b (w/o fusion), in percent, from
    the published numbers that ship with coquad (leaderboard/reported/paper_reported.csv)."""
    from leaderboard.reported_data import load_reported

    out = {"per_scene": {}, "A": {}, "B": {}, "fused": {}, "no_fusion": {}}
    keys = {
        "Agent A local map": "A",
        "Agent B local map": "B",
        "Cooperative aligned map": "fused",
        "w/o fusion": "no_fusion",
    }
    for r in load_reported():
        if r["table"] == "2" and r["split"] == "sim" and r["method"] == "CoRef-GS":
            out["per_scene"].setdefault(r["metric"], {})[r["scene"]] = r["value"]
        elif r["table"] in ("3b", "4b") and r["method"] in keys:
            out[keys[r["method"]]][r["metric"]] = r["value"]
    return out


def scene_maps(sc, key: str, cfg, reuse: str | None = None):
    """({agent: GaussianMap with leaf instances}, S_B_to_A) of one scene: taken from a `coquad run
    corefgs` output (`load_reused`) or built here (`run.register_scene` with `cfg`)."""
    if reuse:
        return load_reused(Path(reuse), key, sc)
    from methods.corefgs.run import register_scene

    r = register_scene(sc, cfg)
    return dict(r["maps"].items()), r["S_B_to_A"]


def load_reused(sub: Path, key: str, scene):
    from methods.corefgs import lifting
    from methods.corefgs.gaussians import GaussianMap

    body = json.loads((sub / "submission.json").read_text())["scenes"][key]
    S = Sim3.from_json(body["registration"]["T_B_to_A"])
    maps = {}
    for ag in ("A", "B"):
        gm = GaussianMap.load_npz(sub / "maps" / key / f"{ag}.npz")
        gm.leaf_ids = lifting.main(gm, scene, ag)
        maps[ag] = gm
    return maps, S


def main() -> int:
    from coquad.evaluate import evaluate
    from coquad.submission import MethodInfo, write_submission
    from methods.corefgs import referring
    from methods.corefgs.run import RunConfig

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data", help="a dataset root holding the scenes (default: data)")
    p.add_argument("--scenes", help="scene names or keys, comma-separated (default: the sim split's)")
    p.add_argument("--reuse", help="a coquad run corefgs output with maps/ to take Gaussians and T_B_to_A from")
    p.add_argument("--fast", action="store_true", help="the fast mapping, refinement and referring confs")
    p.add_argument("--out", help="folder for the two submissions and the figures (default: a temporary one)")
    a = p.parse_args()
    ds = Dataset(a.data)
    keys = resolve_scenes(ds.scene_keys, a.scenes, a.data, default_split="sim")
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="corefgs_referring_"))
    models = referring.load_models()
    conf = "fast" if a.fast else "default"
    cfg = RunConfig(
        stage="full", mapping="fast" if a.fast else "default", refine="fast" if a.fast else "default", save_maps=False
    )
    bodies = {"full": {}, "no_fusion": {}}
    times, stats = {}, {}
    run_stats = {}
    if a.reuse and (Path(a.reuse) / "corefgs_stats.json").exists():
        run_stats = json.loads((Path(a.reuse) / "corefgs_stats.json").read_text())
    for key in keys:
        sc = ds.scene(key)
        t0 = time.time()
        maps, S = scene_maps(sc, key, cfg, a.reuse)
        t1 = time.time()
        full = referring.answer_scene(sc, maps, S, models, conf)
        t2 = time.time()
        ablation = referring.answer_scene(sc, maps, S, models, conf, settings=("fused",), fusion=False)
        times[key] = {
            "registration_and_maps": None if a.reuse else t1 - t0,
            "referring": t2 - t1,
            "whole_method": None if a.reuse else t2 - t0,
        }
        if a.reuse and "referring" in run_stats.get(key, {}).get("seconds", {}):
            # the reused run did the whole method (registration + referring): its time is the one to report
            times[key]["whole_method"] = run_stats[key]["seconds"]["total"]
        stats[key] = full["stats"]
        for name, res in (("full", full), ("no_fusion", ablation)):
            bodies[name][key] = {
                "registration": {"T_B_to_A": S},
                "referring": {s: {q: rle_encode(m) for q, m in ms.items()} for s, ms in res["masks"].items()},
            }
        whole = times[key]["whole_method"]
        print(
            f"  {key}: {t2 - t1:.0f} s referring"
            + ("" if whole is None else f", {whole:.0f} s whole method")
            + f"; {full['stats']['fusion']}",
            flush=True,
        )
    results = {}
    for name, body in bodies.items():
        d = out / name
        write_submission(
            d,
            MethodInfo(
                f"CoRef-GS (coquad){'' if name == 'full' else ' w/o fusion'}",
                "0.1",
                "",
                "rgbd-posed",
                ["rgb", "depth", "poses", "masks2d"],
            ),
            body,
        )
        results[name] = evaluate(a.data, d)

    def fig(name, key, setting, metric):
        v = results[name]["scenes"][key]["referring"].get(setting, {}).get("amodal", {}).get(metric)
        return float("nan") if v is None else 100 * v

    paper = paper_figures()
    rows = []
    hdr = (
        f"{'scene':8} {'A mIoU':>7} {'B mIoU':>7} {'fused':>7} {'gain':>6} {'w/o fus':>7} | {'A mAcc':>7} "
        f"{'B mAcc':>7} {'fused':>7} {'w/o fus':>7} | {'paper':>6} | {'s':>5}"
    )
    print(hdr)
    for key in keys:
        row = {
            "scene": key,
            **{f"{s}_{m}": fig("full", key, s, m) for s in ("A", "B", "fused") for m in ("mIoU", "mAcc")},
            "no_fusion_mIoU": fig("no_fusion", key, "fused", "mIoU"),
            "no_fusion_mAcc": fig("no_fusion", key, "fused", "mAcc"),
            "seconds": times[key],
        }
        row["gain"] = row["fused_mIoU"] - max(row["A_mIoU"], row["B_mIoU"])
        rows.append(row)
        sec = times[key]["whole_method"] or times[key]["referring"]
        ps = paper["per_scene"].get("mIoU", {}).get(key.split("/")[1], float("nan"))
        print(
            f"{key:8} {row['A_mIoU']:7.1f} {row['B_mIoU']:7.1f} {row['fused_mIoU']:7.1f} {row['gain']:6.1f} "
            f"{row['no_fusion_mIoU']:7.1f} | {row['A_mAcc']:7.1f} {row['B_mAcc']:7.1f} {row['fused_mAcc']:7.1f} "
            f"{row['no_fusion_mAcc']:7.1f} | {ps:6.1f} | {sec:5.0f}"
        )
    mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k not in ("scene", "seconds", "gain")}
    mean["gain"] = mean["fused_mIoU"] - max(mean["A_mIoU"], mean["B_mIoU"])
    print(
        f"{'mean':8} {mean['A_mIoU']:7.1f} {mean['B_mIoU']:7.1f} {mean['fused_mIoU']:7.1f} {mean['gain']:6.1f} "
        f"{mean['no_fusion_mIoU']:7.1f} | {mean['A_mAcc']:7.1f} {mean['B_mAcc']:7.1f} {mean['fused_mAcc']:7.1f} "
        f"{mean['no_fusion_mAcc']:7.1f} |"
    )
    pa, pb, pf, pn = (paper[k] for k in ("A", "B", "fused", "no_fusion"))
    if pf:
        print(
            f"{'paper':8} {pa.get('mIoU', np.nan):7.1f} {pb.get('mIoU', np.nan):7.1f} {pf.get('mIoU', np.nan):7.1f} "
            f"{pf.get('mIoU', np.nan) - max(pa.get('mIoU', 0), pb.get('mIoU', 0)):6.1f} "
            f"{pn.get('mIoU', np.nan):7.1f} | "
            f"{pa.get('mAcc', np.nan):7.1f} {pb.get('mAcc', np.nan):7.1f} {pf.get('mAcc', np.nan):7.1f} "
            f"{pn.get('mAcc', np.nan):7.1f} |  (Table 3b / 4b; Table 2 mean fused mIoU "
            f"{paper['per_scene'].get('mIoU', {}).get('mean', np.nan):.1f})"
        )
    print("targets: fused mean mIoU ≥ 46; fused ≥ best local + 5; w/o fusion below fused; ≤ 300 s per scene")

    # seen vs unseen phrasing (docs/GENERATION.md "Query language"), and by relation kind
    def bd(key, group, val, metric="mIoU"):
        b = results["full"]["scenes"][key]["referring"].get("fused", {}).get("amodal", {}).get("breakdown", {})
        g = b.get(group, {}).get(val)
        return (float("nan"), 0) if g is None or g[metric] is None else (100 * g[metric], g["num_queries"])

    kinds = ("attribute", "pairwise", "unary", "negated")
    print(
        f"\n{'scene':8} {'seen':>11} {'unseen':>11} {'drop':>6} | fused mIoU by kind: "
        + " ".join(f"{k:>12}" for k in kinds)
    )
    phr_rows = []
    for key in keys:
        (sm, sn), (um, un) = bd(key, "phrasing", "seen"), bd(key, "phrasing", "unseen")
        by_kind = {k: bd(key, "relation_kind", k) for k in kinds}
        phr_rows.append({"scene": key, "seen": sm, "unseen": um, "n_seen": sn, "n_unseen": un, "kinds": by_kind})
        print(
            f"{key:8} {sm:6.1f} ({sn:3d}) {um:6.1f} ({un:3d}) {sm - um:6.1f} | {'':19}"
            + " ".join(f"{m:6.1f} ({n:3d})" for m, n in by_kind.values())
        )
    ms, mu = (float(np.nanmean([r[k] for r in phr_rows])) for k in ("seen", "unseen"))
    print(f"{'mean':8} {ms:6.1f}       {mu:6.1f}       {ms - mu:6.1f}   (target: drop ≤ 3 mIoU)")
    atomic_write_json(
        out / "figures.json", {"rows": rows, "mean": mean, "paper": paper, "stats": stats, "phrasing": phr_rows}
    )
    print(f"figures and submissions in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
