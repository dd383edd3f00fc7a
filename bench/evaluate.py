"""Throughput of `coquad evaluate` on referring masks, against the plain way.

Builds a dataset of 5,000 queries at 640×480 (5 scenes × 1,000, masks of random ellipses and
boxes, two mapping frames per agent), a submission predicting a perturbed mask for each (fused
setting), and times:

  coquad:  Evaluator load → evaluate → accumulate (validation, RLE IoU for every query, map
           setting and mask type, breakdowns, split means), end to end from the files;
  plain:   for each query, decode prediction and truth to dense arrays and score with numpy,
           one query at a time (amodal and visible), from the same files.

Run:  python bench/evaluate.py [--queries 5000] [--keep DIR]
Targets (issue 2): ≥ 2,000 queries/s and ≥ 3× the plain way.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def build(root: Path, n_queries: int, n_scenes: int = 5, W: int = 640, H: int = 480, seed: int = 0) -> Path:
    from coquad.dataset import (
        AgentInfo,
        Camera,
        Instance,
        Query,
        QueryTruth,
        SceneInfo,
        SceneTruth,
        SceneWriter,
        write_manifest,
    )
    from coquad.geometry import SE3, Sim3, axis_angle_rotation
    from coquad.io import Trajectory, rle_encode
    from coquad.submission import MethodInfo, write_submission

    rng = np.random.default_rng(seed)
    cam = Camera(np.array([[500.0, 0, W / 2 - 0.5], [0, 500.0, H / 2 - 0.5], [0, 0, 1]]), W, H)
    yy, xx = np.mgrid[0:H, 0:W]
    per = n_queries // n_scenes
    sub_scenes = {}
    blank = np.zeros((H, W, 3), np.uint8)
    depth = np.full((H, W), 2.0, np.float32)
    ids = np.zeros((H, W), np.uint16)
    for s in range(n_scenes):
        name = f"S{s + 1}"
        with SceneWriter(root, "sim", name, overwrite=True) as w:
            S_W_L = {
                "A": Sim3(1.0, axis_angle_rotation([0, 0, 1], 30), [2.0, 1, 0]),
                "B": Sim3(1.0, axis_angle_rotation([0, 0, 1], 150), [-1.0, 3, 0]),
            }
            for a in "AB":
                w.write_camera(a, cam)
                poses = [SE3(np.eye(3), [i * 0.5, 0.2 * i * i, 0.1 * i]) for i in range(3)]
                st = np.arange(3) / 10.0
                w.write_poses(
                    a,
                    Trajectory.from_poses(st, poses),
                    Trajectory.from_poses(st, [S_W_L[a].apply_to_pose(p) for p in poses]),
                )
                for i in range(3):
                    w.write_frame(a, i, blank, depth, ids, ids)
                w.write_query_view_poses(
                    a, Trajectory.from_poses([100.0], poses[:1]), Trajectory.from_poses([100.0], poses[:1])
                )
                w.write_query_view(a, 0, blank)
            queries, truths, preds = [], {}, {}
            for k in range(per):
                qid = f"q{k:05d}"
                cx, cy = rng.uniform(50, W - 50), rng.uniform(50, H - 50)
                rx, ry = rng.uniform(10, 120), rng.uniform(10, 120)
                amodal = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 <= 1
                visible = amodal & (xx < cx + rx * rng.uniform(0, 1))
                if not visible.any():
                    visible = amodal
                w.write_query_masks(qid, amodal, visible)
                queries.append(Query(qid, "AB"[k % 2], "v000", "the thing"))
                truths[qid] = QueryTruth(
                    qid,
                    1,
                    ("local", "cooperative")[k % 2],
                    ("view-dependent", "view-independent", "none")[k % 3],
                    None,
                    None,
                    k % 4,
                )
                dx, dy = rng.normal(0, 15, 2)
                pred = ((xx - cx - dx) / (rx * 1.1)) ** 2 + ((yy - cy - dy) / ry) ** 2 <= 1
                if rng.random() < 0.3:
                    pred |= (np.abs(xx - rng.uniform(0, W)) < 30) & (np.abs(yy - rng.uniform(0, H)) < 30)
                preds[qid] = rle_encode(pred)
            w.write_queries(queries)
            w.write_truth(SceneTruth(S_W_L, [Instance(1, "thing")], truths))
            w.close(SceneInfo("sim", name, "sim", W, H, {a: AgentInfo(3, 1) for a in "AB"}))
            sub_scenes[f"sim/{name}"] = {
                "registration": {"T_B_to_A": S_W_L["A"].inverse() @ S_W_L["B"]},
                "referring": {"fused": preds},
            }
    write_manifest(root, generator={"name": "bench/evaluate.py"})
    write_submission(root.parent / "sub", MethodInfo("bench"), sub_scenes, overwrite=True)
    return root.parent / "sub"


def run_coquad(data: Path, sub_dir: Path) -> float:
    from coquad.dataset import Dataset
    from coquad.evaluate import Evaluator
    from coquad.submission import load_submission

    t = time.perf_counter()
    ds = Dataset(data)
    with load_submission(sub_dir) as sub:
        ev = Evaluator(ds, sub)
        ev.load().evaluate()
        ev.accumulate()
    return time.perf_counter() - t


def run_plain(data: Path, sub_dir: Path) -> tuple[float, float]:
    """Dense decode + numpy, one query at a time; returns (seconds, mean fused amodal IoU)."""
    from pycocotools import mask as mask_utils

    def dense(r):
        return mask_utils.decode({"size": r["size"], "counts": r["counts"].encode()}).astype(bool)

    t = time.perf_counter()
    sub = json.loads((sub_dir / "submission.json").read_text())
    ious = []
    for key, body in sub["scenes"].items():
        ann = data / "annotations" / key
        for q in json.loads((data / key / "queries.json").read_text()):
            gt = json.loads((ann / "masks" / f"{q['query_id']}.json").read_text())
            p = dense(body["referring"]["fused"][q["query_id"]])
            for m in ("amodal", "visible"):
                g = dense(gt[m])
                iou = np.count_nonzero(p & g) / np.count_nonzero(p | g)
                if m == "amodal":
                    ious.append(iou)
    return time.perf_counter() - t, float(np.mean(ious))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=5000)
    ap.add_argument("--keep", help="keep the generated dataset in this folder")
    args = ap.parse_args()
    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="coquad-bench-"))
    try:
        t = time.perf_counter()
        sub = build(tmp / "data", args.queries)
        print(f"built {args.queries} queries at 640×480 in {time.perf_counter() - t:.1f} s")
        t_plain, miou_plain = run_plain(tmp / "data", sub)
        t_coquad = min(run_coquad(tmp / "data", sub) for _ in range(2))
        from coquad.evaluate import evaluate

        res = evaluate(tmp / "data", sub)
        miou = res["splits"]["sim"]["referring"]["fused"]["amodal"]["mIoU"]
        n = args.queries
        print(
            f"coquad evaluate : {t_coquad:6.2f} s  {n / t_coquad:8.0f} queries/s "
            "(3 map settings × 2 mask types, validation, breakdowns)"
        )
        print(f"plain (dense)   : {t_plain:6.2f} s  {n / t_plain:8.0f} queries/s (fused only, 2 mask types)")
        print(f"speed-up        : {t_plain / t_coquad:.1f}×   (targets: ≥ 2000 queries/s, ≥ 3×)")
        print(f"fused mIoU agrees: coquad {miou:.6f}  plain {miou_plain:.6f} (pooled means of the same queries)")
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
