"""Map compatibility (the paper's Table 3a) on the simulated split: B's queries answered on B's
map in three settings — B's own frame and decoder; moved into A's frame by the estimated
S_B_to_A and decoded with A's decoder (the fused-map situation); moved, with B's own decoder
(coordinates only) — for a per-map semantic space (ReferSplat / LangSplat practice,
`methods.corefgs.permap`, docs/METHOD.md §4.12) and for CoRef-GS's shared space, scored as
`coquad evaluate` scores referring (amodal), beside the paper's numbers with the relative drops.

    python bench/map_compatibility.py --data data [--scenes sim/S1,...] [--reuse SUB] [--out DIR]

With --reuse SUB (a `coquad run corefgs` output holding maps/ and its submission) the Gaussians
and T_B_to_A are taken from there and leaf instances are lifted again (bench/corefgs_referring.py's
loader); without it the maps and the transform are built here (`run.register_scene`). Writes
DIR/map_compatibility.json (atomically; `coquad leaderboard --map-compatibility FILE` makes its
table) and the six submissions it scored.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from corefgs_referring import scene_maps  # noqa: E402

from coquad.clikit import resolve_scenes  # noqa: E402
from coquad.dataset import Dataset  # noqa: E402
from coquad.io import atomic_write_json, rle_encode  # noqa: E402
from methods.corefgs.permap import SETTING_LABELS, SETTINGS  # noqa: E402

FORMAT = "coquad-map-compatibility/1"
METHODS = {"per_map": "Per-map space (ReferSplat-style)", "corefgs": "CoRef-GS (shared space)"}
#: the paper's Table 3a rows (ablations.csv `setting`) → (method, setting or relative change)
PAPER_ROWS = {
    "ReferSplat B": ("per_map", "own"),
    "ReferSplat B->A with A's net": ("per_map", "other_decoder"),
    "ReferSplat B->A with B's net (coordinates only)": ("per_map", "coordinates_only"),
    "ReferSplat change full": ("per_map", "relative:other_decoder"),
    "ReferSplat change coordinates only": ("per_map", "relative:coordinates_only"),
    "CoRef-GS B": ("corefgs", "own"),
    "CoRef-GS B->A with A's net": ("corefgs", "other_decoder"),
    "CoRef-GS B->A coordinates only": ("corefgs", "coordinates_only"),
}


def paper_figures() -> dict:
    """Table 3a as published: {method: {setting: mIoU %, "relative:setting": %}}, from the
    published numbers that ship with coquad (leaderboard/reported/paper_reported.csv)."""
    from leaderboard.reported_data import load_reported

    out: dict = {"per_map": {}, "corefgs": {}}
    for r in load_reported():
        if r["table"] == "3a" and r["method"] in PAPER_ROWS:
            m, s = PAPER_ROWS[r["method"]]
            out[m][s] = r["value"]
    return out


def relative_percent(value: float | None, base: float | None) -> float | None:
    """100·(value − base) / base, the paper's "relative change"."""
    if value is None or base is None or not np.isfinite(value) or not np.isfinite(base) or base == 0:
        return None
    return 100.0 * (value - base) / base


def score_b_queries(data: str, sub: Path, keys: list[str]) -> dict:
    """{scene: {"mIoU", "mAcc", "num_queries"}} over B's queries, amodal masks, from the
    evaluator's own per-query records (`coquad evaluate`'s IoU and truth), setting slot "B"."""
    from coquad.evaluate import Evaluator
    from coquad.metrics import macc, miou
    from coquad.submission import load_submission

    with load_submission(sub) as s:
        ev = Evaluator(Dataset(data), s, keys).load().evaluate()
    out = {}
    for key in keys:
        recs = [
            r for r in ev.query_records if r.scene == key and r.agent == "B" and r.setting == "B" and r.mask == "amodal"
        ]
        ious = np.array([r.iou for r in recs])
        out[key] = {"mIoU": miou(ious), "mAcc": macc(ious), "num_queries": len(recs)}
    return out


def _finite(x):
    """JSON without NaN: None where a figure is undefined."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def summarise(scores: dict, keys: list[str]) -> dict:
    """{method: {"label", "per_scene", "mean", "relative_percent"}} from per-scene scores
    {method: {scene: {setting: {"mIoU", "mAcc", "num_queries"}}}}: means over the scenes (macro,
    as `coquad evaluate`'s split means) and the relative change of the mean mIoU against "own"."""
    out = {}
    for m, per in scores.items():
        mean = {s: {k: float(np.mean([per[key][s][k] for key in keys])) for k in ("mIoU", "mAcc")} for s in SETTINGS}
        rel = {s: relative_percent(mean[s]["mIoU"], mean["own"]["mIoU"]) for s in SETTINGS[1:]}
        out[m] = {"label": METHODS.get(m, m), "per_scene": per, "mean": mean, "relative_percent": rel}
    return out


def document(figures: dict, keys: list[str], paper: dict, **extra) -> dict:
    """The JSON figures file (format `FORMAT`, read by `coquad leaderboard --map-compatibility`)."""
    return _finite(
        {
            "format": FORMAT,
            "scenes": list(keys),
            "units": {"mIoU": "fraction 0-1", "mAcc": "fraction 0-1, IoU > 0.25", "relative_percent": "%"},
            "settings": SETTING_LABELS,
            "queries": "agent B's, amodal masks, scored by coquad.evaluate.Evaluator (setting slot B)",
            "methods": figures,
            "paper": paper,
            **extra,
        }
    )


def print_table(figures: dict, keys: list[str], paper: dict) -> None:
    def row(name: str, vals) -> str:
        return f"{name:10} | " + " | ".join("".join(f"{v:>10.1f}" for v in vs) for vs in vals)

    print(f"\n{'mIoU %':10} | " + " | ".join(f"{figures[m]['label'][:30]:^30}" for m in figures))
    print(f"{'scene':10} | " + " | ".join(f"{'B':>10}{'B→A A-dec':>10}{'B→A B-dec':>10}" for _ in figures))
    for key in keys:
        print(row(key, [[100 * figures[m]["per_scene"][key][s]["mIoU"] for s in SETTINGS] for m in figures]))
    for k in ("mIoU", "mAcc"):
        print(row(f"mean {k}", [[100 * figures[m]["mean"][s][k] for s in SETTINGS] for m in figures]))

    def pct(v):
        return "–" if v is None else f"{v:+.1f} %"

    for m in figures:
        r, pp = figures[m]["relative_percent"], paper.get(m, {})
        pr = {s: pp.get(f"relative:{s}", relative_percent(pp.get(s), pp.get("own"))) for s in SETTINGS[1:]}
        print(
            f"{figures[m]['label']}: relative change under A's decoder {pct(r['other_decoder'])}, coordinates "
            f"only {pct(r['coordinates_only'])} | paper ({'ReferSplat' if m == 'per_map' else 'CoRef-GS'}): "
            + " / ".join(f"{pp.get(s, float('nan')):.2f}" for s in SETTINGS)
            + f" mIoU, {pct(pr['other_decoder'])}, {pct(pr['coordinates_only'])}"
        )
    print("expected: the per-map space drops under A's decoder, hardly with coordinates alone; CoRef-GS never drops")


def main() -> int:
    from coquad.submission import MethodInfo, write_submission
    from methods.corefgs import permap, referring
    from methods.corefgs.run import RunConfig

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data", help="a dataset root holding the scenes (default: data)")
    p.add_argument(
        "--scenes", help="scene names or keys, comma-separated (default: the sim split's that the dataset holds)"
    )
    p.add_argument("--reuse", help="a coquad run corefgs output with maps/ to take Gaussians and T_B_to_A from")
    p.add_argument("--fast", action="store_true", help="the fast referring and per-map confs")
    p.add_argument("--seed-b", type=int, help="train B's space with this seed instead of the conf's (A keeps it)")
    p.add_argument("--out", help="folder for the figures and the submissions (default: a temporary one)")
    a = p.parse_args()
    ds = Dataset(a.data)
    keys = resolve_scenes(ds.scene_keys, a.scenes, a.data, default_split="sim")
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="map_compatibility_"))
    t_start = time.time()
    models = referring.load_models()
    rconf = referring.confs["fast" if a.fast else "default"]
    pconf = permap.confs["fast" if a.fast else "default"]
    pconf_B = pconf if a.seed_b is None else {**pconf, "seed": a.seed_b}
    cfg = RunConfig(
        stage="full", mapping="fast" if a.fast else "default", refine="fast" if a.fast else "default", save_maps=False
    )
    bodies: dict = {(m, s): {} for m in METHODS for s in SETTINGS}
    diag, seconds = {}, {}
    for key in keys:
        sc = ds.scene(key)
        t0 = time.time()
        maps, S = scene_maps(sc, key, cfg, a.reuse)
        t1 = time.time()
        records, shared_B = {}, None
        for ag in ("A", "B"):
            records[ag] = []
            emb = referring.leaf_embeddings(maps[ag], sc, ag, models.embed_fn, rconf, records[ag])
            if ag == "B":  # exactly referring.semantic_map's map (the same two calls inside it)
                shared_B = referring.semantic_map_from_embeddings(maps[ag], ag, emb)
        t2 = time.time()
        lat = {
            ag: permap.latent_map_from_records(maps[ag], ag, records[ag], pconf if ag == "A" else pconf_B)
            for ag in "AB"
        }
        t3 = time.time()
        frame_A = maps["A"].frame
        maps_of = {
            "per_map": permap.setting_maps(lat["B"], S, frame_A, lat["A"].space),
            "corefgs": permap.setting_maps(shared_B, S, frame_A),
        }
        answers = {m: permap.answer_settings(sc, maps_of[m], S, models, rconf) for m in METHODS}
        t4 = time.time()
        for m, per in answers.items():
            for s, ans in per.items():
                bodies[(m, s)][key] = {
                    "registration": {"T_B_to_A": S},
                    "referring": {"B": {q: rle_encode(x.mask) for q, x in ans.items()}},
                }
        # how far A's decoder moves B's leaves in the shared space, and how many answers change
        zB = lat["B"].latents
        own_e, other_e = lat["B"].space.decode(zB), lat["A"].space.decode(zB)
        shared_e = np.stack([x.embedding for x in shared_B.instances])
        same = {
            m: sum(x.target == answers[m]["other_decoder"][q].target for q, x in answers[m]["own"].items())
            for m in METHODS
        }
        d = diag[key] = {
            "instances_B": len(shared_B.instances),
            "segments": {ag: len(records[ag]) for ag in "AB"},
            "frames_trained_on": {ag: len(lat[ag].space.trained_on) for ag in "AB"},
            "agents_trained_on": {ag: sorted({x for x, _ in lat[ag].space.trained_on}) for ag in "AB"},
            "autoencoder": {ag: lat[ag].space.stats for ag in "AB"},
            "cos_own_decoder_to_shared": float(np.mean(np.sum(own_e * shared_e, 1))),
            "cos_A_decoder_to_shared": float(np.mean(np.sum(other_e * shared_e, 1))),
            "B_queries": len(answers["corefgs"]["own"]),
            "same_target_under_A_decoder": same,
        }
        seconds[key] = {
            "load_and_lift" if a.reuse else "maps_and_registration": t1 - t0,
            "embeddings": t2 - t1,
            "autoencoders": t3 - t2,
            "answering": t4 - t3,
            "total": t4 - t0,
        }
        print(
            f"  {key}: {d['B_queries']} B queries, {d['instances_B']} leaves of B, "
            f"{d['segments']['A']}/{d['segments']['B']} segments A/B; AE cos A {d['autoencoder']['A']['mean_cos']:.3f}"
            f" B {d['autoencoder']['B']['mean_cos']:.3f}; decoded vs shared: own {d['cos_own_decoder_to_shared']:.3f}"
            f", A's {d['cos_A_decoder_to_shared']:.3f}; same target under A's decoder {same['per_map']}"
            f" (CoRef-GS {same['corefgs']}); {t4 - t0:.0f} s",
            flush=True,
        )
    scores: dict = {}
    inputs = ["rgb", "depth", "poses", "masks2d"]
    for (m, s), body in bodies.items():
        d = out / "submissions" / f"{m}_{s}"
        info = MethodInfo(f"{METHODS[m]}, {SETTING_LABELS[s]}", "0.1", "", "rgbd-posed", inputs)
        write_submission(d, info, body, overwrite=True)
        for key, v in score_b_queries(a.data, d, keys).items():
            scores.setdefault(m, {}).setdefault(key, {})[s] = v
    paper = paper_figures()
    figures = summarise(scores, keys)
    print_table(figures, keys, paper)
    doc = document(
        figures,
        keys,
        paper,
        dataset=str(Path(a.data).resolve()),
        reuse=None if a.reuse is None else str(Path(a.reuse).resolve()),
        confs={"referring": rconf, "per_map": pconf, "per_map_B": pconf_B},
        diagnostics=diag,
        seconds={**seconds, "bench_total": time.time() - t_start},
    )
    atomic_write_json(out / "map_compatibility.json", doc)
    print(f"figures in {out / 'map_compatibility.json'}, submissions in {out / 'submissions'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
