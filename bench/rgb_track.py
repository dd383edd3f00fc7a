"""The rgb track on a split: per scene the registered fraction of each robot (local SfM), then
rotation / T-dir / scale error / ATE (all frames and registered only) for CoRef-GS coarse and
full, joint SfM and the identity, CoRef-GS's fused mIoU and its time per scene (SfM included).

    coquad run sfm DATA --out SFM                                  # local SfM: the identity row
    coquad run sfm DATA --joint --out JOINT                        # joint SfM
    coquad run corefgs DATA --track rgb --sfm SFM --out CG         # CoRef-GS (coarse and full)
    python bench/rgb_track.py --data DATA --sfm SFM --corefgs CG [--joint JOINT] [--out FILE.json]

Each submission is scored with `coquad.evaluate` (docs/METRICS.md §1.5.1); the coarse row is
CoRef-GS's own coarse transform (corefgs_stats.json `S_coarse`) with the same trajectories.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coquad.evaluate import evaluate  # noqa: E402
from coquad.io import atomic_write_json  # noqa: E402
from coquad.submission import read_submission_json, write_submission  # noqa: E402


def coarse_submission(cg: Path, out: Path) -> Path:
    """CoRef-GS's coarse transforms with its trajectories, as a submission of its own."""
    import shutil

    body = read_submission_json(cg)
    stats = json.loads((cg / "corefgs_stats.json").read_text())
    scenes = {}
    for key, sc in body["scenes"].items():
        reg = {"trajectories": sc["registration"].get("trajectories", {})}
        if "S_coarse" in stats.get(key, {}):
            reg["T_B_to_A"] = stats[key]["S_coarse"]
        scenes[key] = {"registration": reg}
    shutil.copytree(cg / "trajectories", out / "trajectories")
    m = dict(body["method"])
    m["name"] = m["name"] + " coarse"
    write_submission(out, m, scenes)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True)
    p.add_argument("--sfm", required=True, help="a `coquad run sfm` output (the identity row)")
    p.add_argument("--corefgs", required=True, help="a `coquad run corefgs --track rgb` output")
    p.add_argument("--joint", help="a `coquad run sfm --joint` output")
    p.add_argument("--out", help="also write the figures as JSON")
    a = p.parse_args()
    cg = Path(a.corefgs)
    keys = list(read_submission_json(cg)["scenes"])  # the scenes CoRef-GS ran on
    rows, results = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        subs = {"CoRef-GS full": cg, "CoRef-GS coarse": coarse_submission(cg, Path(tmp) / "coarse")}
        if a.joint:
            subs["joint SfM"] = Path(a.joint)
        subs["identity"] = Path(a.sfm)
        for name, sub in subs.items():
            results[name] = evaluate(a.data, sub, Path(tmp) / "res" / name.replace(" ", "_"), scene_keys=keys)
    sfm = json.loads((Path(a.sfm) / "sfm_stats.json").read_text())
    cgs = json.loads((cg / "corefgs_stats.json").read_text())
    joint = json.loads((Path(a.joint) / "sfm_stats.json").read_text()) if a.joint else {}
    f = lambda v, d=3: "—" if v is None else f"{v:.{d}f}"
    print("registered fraction (local SfM) and joint SfM")
    print(f"{'scene':8} {'A %':>6} {'B %':>6} {'joint A %':>9} {'joint B %':>9} {'joint holds':>11} {'CoRef-GS s':>10}")
    for k in keys:
        s, j = sfm.get(k, {}), joint.get(k, {})
        secs = cgs.get(k, {}).get("seconds", {}).get("total")
        sfm_s = (
            sum(s.get(x, {}).get("seconds_total", 0.0) for x in "AB")
            if "sfm" not in cgs.get(k, {}).get("seconds", {})
            else 0.0
        )
        rows.setdefault(k, {})["sfm"] = {x: s.get(x, {}).get("registered_fraction") for x in "AB"}
        rows[k]["joint"] = {x: j.get(x, {}).get("registered_fraction") for x in "AB"}
        rows[k]["joint_holds"] = next(iter(j.values()), {}).get("agents_in_model") if j else None
        rows[k]["corefgs_seconds"] = None if secs is None else secs + sfm_s
        print(
            f"{k:8} {f(100 * s['A']['registered_fraction'], 1) if 'A' in s else '—':>6} "
            f"{f(100 * s['B']['registered_fraction'], 1) if 'B' in s else '—':>6} "
            f"{f(100 * j['A']['registered_fraction'], 1) if 'A' in j else '—':>9} "
            f"{f(100 * j['B']['registered_fraction'], 1) if 'B' in j else '—':>9} "
            f"{','.join(rows[k]['joint_holds'] or []) or '—':>11} {f(rows[k]['corefgs_seconds'], 0):>10}"
        )
    print()
    print("CoRef-GS stage full: the lifted-match Sim(3) (docs/METHOD.md §5.2 step 4) and L_CAA")
    for k in keys:
        st = cgs.get(k, {})
        pa, rf = st.get("point_align"), st.get("refine")
        pa_s = (
            "—"
            if pa is None
            else f"{pa.get('inliers', 0)}/{pa['correspondences']} agree, "
            + ("accepted" if pa["accepted"] else f"kept coarse: {pa['reason']}")
        )
        rf_s = (
            "—"
            if rf is None
            else ("accepted" if rf.get("accepted") else "rejected")
            + (f" ({rf['correction_deg']:.2f}°)" if "correction_deg" in rf else "")
        )
        rows.setdefault(k, {})["point_align"] = pa
        rows[k]["l_caa_accepted"] = None if rf is None else rf.get("accepted")
        print(f"{k:8} points: {pa_s}; L_CAA: {rf_s}")
    print()
    print(
        f"{'method':16} {'scene':8} {'rot°':>8} {'tdir°':>8} {'scale':>8} {'ATE m':>8} {'ATE reg':>8} "
        f"{'fused mIoU':>10}"
    )
    for name, res in results.items():
        for k in [*keys, "mean"]:
            if k == "mean":
                sp = res["splits"][keys[0].split("/")[0]]  # the split the scenes are in
                r = {
                    m: sp["registration"][m]["mean"]
                    for m in ("rot_deg", "tdir_deg", "scale_err", "ate_rmse", "ate_rmse_registered")
                }
                miou = sp["referring"].get("fused", {}).get("amodal", {}).get("mIoU")
            else:
                r = res["scenes"][k]["registration"]
                miou = res["scenes"][k]["referring"].get("fused", {}).get("amodal", {}).get("mIoU")
            if name != "CoRef-GS full":
                miou = None  # the other rows submit no masks
            rows.setdefault(k, {})[name] = {
                **{m: r[m] for m in ("rot_deg", "tdir_deg", "scale_err", "ate_rmse", "ate_rmse_registered")},
                "fused_mIoU": miou,
            }
            print(
                f"{name:16} {k:8} {f(r['rot_deg']):>8} {f(r['tdir_deg']):>8} {f(r['scale_err'], 4):>8} "
                f"{f(r['ate_rmse']):>8} {f(r['ate_rmse_registered']):>8} "
                f"{f(None if miou is None else 100 * miou, 1):>10}"
            )
    good = [k for k in keys if all((rows[k]["sfm"][x] or 0) >= 0.8 for x in "AB")]
    if good:
        full = [rows[k]["CoRef-GS full"] for k in good]
        print(
            f"\nscenes with both robots ≥ 80 % registered ({len(good)}): CoRef-GS full rotation mean "
            f"{np.mean([r['rot_deg'] for r in full]):.3f}°, scale error mean "
            f"{100 * np.mean([np.expm1(r['scale_err']) for r in full if r['scale_err'] is not None]):.2f} %"
        )
    if a.out:
        atomic_write_json(a.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
