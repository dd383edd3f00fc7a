"""CoRef-GS registration on the simulated split: per scene and mean rotation error, translation-
direction error and ATE for coarse-only and full, beside the paper's Table 1 / Table 4a figures,
with the run time per scene.

    python bench/corefgs_registration.py --data data [--scenes sim/S1,...] [--fast] [--out FILE.json]
    python bench/corefgs_registration.py --data data --from-run SUB   # figures of a finished run

With --from-run SUB (a `coquad run corefgs` output) nothing is recomputed: the coarse and full
transforms and the per-stage times are read from SUB/corefgs_stats.json.

Run `coquad generate --split sim --out data` first (default settings: 640×480, 200 frames).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coquad.clikit import resolve_scenes  # noqa: E402
from coquad.dataset import Dataset  # noqa: E402
from coquad.geometry import direction_angle_deg, rotation_angle_deg  # noqa: E402
from coquad.io import atomic_write_json  # noqa: E402
from coquad.metrics import joint_ate  # noqa: E402

# CoRef-GS paper, simulation: Table 1 (full) and Table 4a (without refinement: "w/o PO")
PAPER = {"full": {"rot_deg": 0.146, "tdir_deg": 0.176, "ate": 0.029}, "coarse": {"rot_deg": 0.205}}


def ate(ds, key, S):
    """Joint aligned ATE RMSE of A's and B's (moved by S) camera centres against the world truth."""
    sc, ann = ds.scene(key), ds.annotations(key)
    return joint_ate(
        {a: sc.poses(a).positions for a in "AB"}, {a: ann.world_poses(a).positions for a in "AB"}, {"B": S}
    ).rmse


def main() -> int:
    from methods.corefgs.run import RunConfig, register_scene

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data")
    p.add_argument("--scenes")
    p.add_argument("--fast", action="store_true")
    p.add_argument("--out", help="also write the figures as JSON")
    p.add_argument("--from-run", help="a finished `coquad run corefgs` output: read its transforms and times")
    a = p.parse_args()
    ds = Dataset(a.data)
    keys = resolve_scenes(ds.scene_keys, a.scenes, a.data, default_split="sim")
    run_stats = None
    if a.from_run:
        f = Path(a.from_run) / "corefgs_stats.json"
        if not f.exists():
            print(f"error: {f} not found (is {a.from_run} a coquad run corefgs output?)", file=sys.stderr)
            return 2
        run_stats = json.loads(f.read_text())
        keys = [k for k in keys if k in run_stats] if a.scenes else [k for k in run_stats if k.startswith("sim/")]
    cfg = RunConfig(
        stage="full", mapping="fast" if a.fast else "default", refine="fast" if a.fast else "default", save_maps=False
    )
    rows = []
    print(f"{'scene':8} {'stage':6} {'rot°':>7} {'tdir°':>7} {'ATE m':>7} {'s':>7}")
    for key in keys:
        if run_stats is not None:
            from coquad.geometry import Sim3

            st = run_stats[key]
            r = {
                "S_coarse": Sim3.from_json(st["S_coarse"]),
                "S_B_to_A": Sim3.from_json(st["S_B_to_A"]),
                "seconds": {k: v for k, v in st["seconds"].items() if k != "referring"},
                "refine": st.get("refine"),
            }
            # registration only: the run's total may include the referring stage
            r["seconds"]["total"] = sum(v for k, v in r["seconds"].items() if k != "total")
        else:
            r = register_scene(ds.scene(key), cfg)
        gt = ds.annotations(key).truth.T_to_A("B")
        row = {"scene": key, "seconds": r["seconds"], "refine": r.get("refine")}
        for stage, S in (("coarse", r["S_coarse"]), ("full", r["S_B_to_A"])):
            row[stage] = {
                "rot_deg": rotation_angle_deg(S.R, gt.R),
                "tdir_deg": direction_angle_deg(S.t, gt.t),
                "ate": ate(ds, key, S),
            }
            f = row[stage]
            print(f"{key:8} {stage:6} {f['rot_deg']:7.3f} {f['tdir_deg']:7.3f} {f['ate']:7.4f} {S.scale:7.4f}")
        print(
            f"{key:8} time   {r['seconds']['total']:.0f} s "
            + json.dumps({k: round(v) for k, v in r["seconds"].items()})
        )
        rows.append(row)
        if a.out:
            atomic_write_json(a.out, {"rows": rows, "paper": PAPER})
    print(
        "\nmean over scenes (paper, simulation: full 0.146° / 0.176° / ATE 0.029 scene units; "
        "without refinement 0.205°)"
    )
    for stage in ("coarse", "full"):
        m = {k: float(np.mean([r[stage][k] for r in rows])) for k in ("rot_deg", "tdir_deg", "ate")}
        print(
            f"  {stage:6} rot {m['rot_deg']:.3f}°  tdir {m['tdir_deg']:.3f}°  ATE {m['ate']:.4f} m"
            f"   (paper {PAPER[stage]})"
        )
    t = [r["seconds"]["total"] for r in rows]
    print(f"  time per scene: mean {np.mean(t):.0f} s, max {np.max(t):.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
