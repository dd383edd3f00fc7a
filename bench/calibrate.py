"""Benchmark of the calibration stage on synthetic captures with known truth.

1. Accuracy: N random captures (seeded; random X, Y, δ ∈ ±80 ms, trajectory phases), 0.3 px
   corner noise, 0.5 mm / 0.1° MoCap noise, 1 % dropped MoCap rows, occlusion bursts and 5 %
   frames with a 180°-reversed corner order. Full path: cross-correlation δ → RANSAC → best
   OpenCV solver → Huber refinement with δ. Prints extrinsic (mm, deg) and δ (ms) errors,
   median and worst, and the same for plain least squares.
2. Speed: one capture of 1,000 frames rendered at 960×540 (rendering not timed), then board
   detection + PnP + sync + extrinsic + reference poses timed end to end (target < 30 s).

    .venv/bin/python bench/calibrate.py [--captures 20] [--frames 1000] [--no-images]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def accuracy(n: int, duration_s: float) -> None:
    from calibration.extrinsic import solve_extrinsic
    from calibration.pipeline import calibrate, observations_from_detections, problem
    from calibration.poses import RelativeMoCap
    from calibration.simulate import SimConfig, make_capture, synthetic_detections
    from calibration.transforms import pose_errors

    rows, plain = [], []
    for seed in range(n):
        cap = make_capture(SimConfig(seed=1000 + seed, duration_s=duration_s, corrupt_fraction=0.05))
        cam = cap.cameras["A"]
        dets = synthetic_detections(cap, "A", 0.3, np.random.default_rng(seed))
        obs = observations_from_detections(cam.stamps, dets, cam.K, min_ambiguity=1.0)
        rel = RelativeMoCap(cap.mocap["CamA"], cap.mocap["Board"])
        res, cs = calibrate(obs, rel)
        dt, dr = pose_errors(res.X, cam.X)
        rows.append(
            (1e3 * dt, math.degrees(dr), 1e3 * abs(res.delta_s - cam.delta_s), 1e3 * abs(cs.delta_s - cam.delta_s))
        )
        p = solve_extrinsic(
            problem(obs, rel), cs.delta_s, robust=False, use_ransac=False, refine_delta=True, frame_ok=obs.ok
        )
        pt, pr = pose_errors(p.X, cam.X)
        plain.append((1e3 * pt, math.degrees(pr), 1e3 * abs(p.delta_s - cam.delta_s)))
    a, b = np.array(rows), np.array(plain)
    print(
        f"accuracy over {n} synthetic captures ({int(duration_s * 30)} frames each; "
        "0.3 px, 0.5 mm / 0.1°, 5 % flipped):"
    )
    print("| path | X trans median / worst (mm) | X rot median / worst (deg) | δ median / worst (ms) |")
    print("|---|---|---|---|")
    print(
        f"| robust (RANSAC + Huber, δ joint) | {np.median(a[:, 0]):.2f} / {a[:, 0].max():.2f} | "
        f"{np.median(a[:, 1]):.3f} / {a[:, 1].max():.3f} | {np.median(a[:, 2]):.2f} / {a[:, 2].max():.2f} |"
    )
    print(f"| coarse cross-correlation only | | | {np.median(a[:, 3]):.2f} / {a[:, 3].max():.2f} |")
    print(
        f"| plain least squares | {np.median(b[:, 0]):.2f} / {b[:, 0].max():.2f} | "
        f"{np.median(b[:, 1]):.3f} / {b[:, 1].max():.3f} | {np.median(b[:, 2]):.2f} / {b[:, 2].max():.2f} |"
    )


def speed(frames: int, images: bool) -> None:
    from calibration.boards import detect_board, render_board, render_view
    from calibration.pipeline import calibrate, observations_from_detections
    from calibration.poses import RelativeMoCap, reference_poses
    from calibration.simulate import SimConfig, make_capture, synthetic_detections
    from calibration.transforms import pose_errors

    cfg = SimConfig(seed=7, duration_s=frames / 30.0)
    cap = make_capture(cfg)
    cam = cap.cameras["A"]
    if images:
        board, S = render_board(cfg.board)
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        views = [render_view(board, S, cam.K, T, cfg.width, cfg.height, rng) for T in cam.T_O_P]
        took = time.perf_counter() - t0
        print(f"rendered {len(views)} frames at {cfg.width}×{cfg.height} in {took:.1f} s (not timed)")
    t0 = time.perf_counter()
    if images:
        dets = [detect_board(v, cfg.board) for v in views]
    else:
        dets = synthetic_detections(cap, "A", 0.3, np.random.default_rng(0))
    t1 = time.perf_counter()
    obs = observations_from_detections(cam.stamps, dets, cam.K, min_ambiguity=1.0)
    rel = RelativeMoCap(cap.mocap["CamA"], cap.mocap["Board"])
    t2 = time.perf_counter()
    res, cs = calibrate(obs, rel)
    t3 = time.perf_counter()
    ref = reference_poses(cap.mocap["CamA"], cam.stamps, res.X, res.delta_s)
    t4 = time.perf_counter()
    dt, dr = pose_errors(res.X, cam.X)
    print(
        f"{len(cam.stamps)} frames ({'rendered images' if images else 'synthetic corners'}): detection "
        f"{t1 - t0:.1f} s, PnP {t2 - t1:.1f} s, sync + extrinsic {t3 - t2:.1f} s, reference poses {t4 - t3:.2f} s; "
        f"total {t4 - t0:.1f} s (target < 30 s); {int(obs.ok.sum())} usable frames, {int(ref.valid.sum())} with "
        f"reference pose; X error {1e3 * dt:.2f} mm / {math.degrees(dr):.3f}°, δ error "
        f"{1e3 * abs(res.delta_s - cam.delta_s):.2f} ms"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--captures", type=int, default=20)
    p.add_argument("--duration", type=float, default=12.0, help="seconds per accuracy capture (default: 12)")
    p.add_argument("--frames", type=int, default=1000)
    p.add_argument("--no-images", action="store_true", help="time on synthetic corners instead of rendered images")
    a = p.parse_args()
    accuracy(a.captures, a.duration)
    speed(a.frames, not a.no_images)


if __name__ == "__main__":
    main()
