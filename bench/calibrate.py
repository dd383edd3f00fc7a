"""Benchmark of the calibration stage on synthetic captures with known truth.

1. Accuracy: N random captures (seeded; random X, Y, δ ∈ ±80 ms, trajectory phases), 0.3 px
   corner noise, 0.5 mm / 0.1° MoCap noise, 1 % dropped MoCap rows, occlusion bursts and 5 %
   frames with a 180°-reversed corner order. Full path: cross-correlation δ → RANSAC → best
   OpenCV solver → Huber refinement with δ. Prints extrinsic (mm, deg) and δ (ms) errors,
   median and worst, and the same for plain least squares.
2. Speed: one capture of 1,000 frames rendered at 960×540 (rendering not timed), then board
   detection + PnP + sync + extrinsic + reference poses timed end to end (target < 30 s).
3. Detection on realistic images (issue 26): a 9×6-inner-corner chessboard with 4 cm squares,
   960×540 grey frames warped at 4× supersampling, σ = 2 grey levels of noise, motion blur from
   the hand-held motion over a 10 ms exposure (5 sub-frame renders averaged), the board filling
   about 20–60 % of the frame; detection + PnP timed for the fast path (`sb`, the default) and
   the exhaustive detector (`sb-exhaustive`), on one core and spread over the machine's cores,
   in frames per second (target ≥ 30), each followed by the full calibration so that the
   extrinsic and δ errors can be compared.

    .venv/bin/python bench/calibrate.py [--captures 20] [--frames 1000] [--no-images] [--realistic 300]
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


def realistic_views(frames: int, seed: int = 11, exposure_s: float = 0.010, subframes: int = 5):
    """The capture and its rendered realistic frames (module docstring, item 3), with the fraction
    of each frame the board's outline covers."""
    import cv2
    from scipy.spatial.transform import Rotation, Slerp

    from calibration.boards import BoardSpec, render_board, render_view
    from calibration.simulate import SimConfig, make_capture

    board_spec = BoardSpec("chessboard", 10, 7, 0.04)
    cfg = SimConfig(seed=seed, duration_s=max(frames / 30.0, 3.0), board=board_spec, distance_m=0.5)
    cap = make_capture(cfg)
    cam = cap.cameras["A"]
    board, S = render_board(cfg.board, px_per_square=80)
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = cfg.board.outline_m()
    outline = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)
    views, fill = [], []
    n = len(cam.T_O_P)
    for i in range(n):
        j = min(i + 1, n - 1)
        Ti, Tj = cam.T_O_P[i], cam.T_O_P[j]
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix([Ti[:3, :3], Tj[:3, :3]]))
        frac = exposure_s * cfg.fps  # the exposure as a fraction of the frame interval
        acc = np.zeros((cfg.height, cfg.width), np.float32)
        for k in range(subframes):  # the exposure starts at the frame's stamp
            a = frac * k / max(subframes - 1, 1)
            T = np.eye(4)
            T[:3, :3] = slerp([a]).as_matrix()[0]
            T[:3, 3] = Ti[:3, 3] + a * (Tj[:3, 3] - Ti[:3, 3])
            acc += render_view(board, S, cam.K, T, cfg.width, cfg.height, None, supersample=4)[..., 0]
        img = acc / subframes + rng.normal(0.0, 2.0, acc.shape).astype(np.float32)
        views.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        from coquad.geometry import project_points, transform_points

        q = project_points(cam.K, transform_points(Ti, outline)).astype(np.float32)
        fill.append(float(cv2.contourArea(q)) / (cfg.width * cfg.height))
    return cfg, cap, views, np.array(fill)


def realistic(frames: int) -> None:
    import os
    from concurrent.futures import ThreadPoolExecutor

    from calibration.boards import detect_board
    from calibration.pipeline import calibrate, observations_from_detections
    from calibration.poses import RelativeMoCap
    from calibration.transforms import pose_errors

    t0 = time.perf_counter()
    cfg, cap, views, fill = realistic_views(frames)
    cam = cap.cameras["A"]
    print(
        f"rendered {len(views)} realistic frames at {cfg.width}×{cfg.height} in {time.perf_counter() - t0:.0f} s "
        f"(not timed); board fills {100 * fill.min():.0f}–{100 * fill.max():.0f} % of the frame "
        f"(median {100 * np.median(fill):.0f} %)"
    )
    rel = RelativeMoCap(cap.mocap["CamA"], cap.mocap["Board"])
    workers = min(os.cpu_count() or 1, 8)
    print("| detector | workers | detection + PnP fps | detected | usable (PnP gates) | X err mm / deg | δ err ms |")
    print("|---|---:|---:|---:|---:|---|---:|")
    for det in ("sb", "sb-exhaustive"):
        for w in sorted({1, workers}):
            t1 = time.perf_counter()
            if w == 1:
                dets = [detect_board(v, cfg.board, det) for v in views]
            else:
                with ThreadPoolExecutor(w) as ex:
                    dets = list(ex.map(lambda v: detect_board(v, cfg.board, det), views))
            obs = observations_from_detections(cam.stamps, dets, cam.K, min_ambiguity=1.0)
            took = time.perf_counter() - t1
            res, _cs = calibrate(obs, rel)
            dt, dr = pose_errors(res.X, cam.X)
            found = sum(d is not None for d in dets)
            print(
                f"| {det} | {w} | {len(views) / took:.1f} | {found}/{len(views)} | {int(obs.ok.sum())} | "
                f"{1e3 * dt:.2f} / {math.degrees(dr):.3f} | {1e3 * abs(res.delta_s - cam.delta_s):.2f} |"
            )
    # end to end as `coquad calibrate extrinsic` reads a capture: PNGs from disk (checked, decoded)
    import tempfile
    from pathlib import Path

    import cv2

    from calibration.pipeline import observations_from_images
    from calibration.readers import read_image_folder

    with tempfile.TemporaryDirectory() as tmp:
        names = [f"{i:06d}.png" for i in range(len(views))]
        for n, v in zip(names, views, strict=True):
            cv2.imwrite(str(Path(tmp) / n), v)
        (Path(tmp) / "timestamps.txt").write_text("".join(f"{n} {float(t)!r}\n" for n, t in zip(names, cam.stamps)))
        folder = read_image_folder(tmp, Path(tmp) / "timestamps.txt")
        for det in ("sb", "sb-exhaustive"):
            t1 = time.perf_counter()
            obs = observations_from_images(folder, cfg.board, cam.K, detector=det, min_ambiguity=1.0)
            took = time.perf_counter() - t1
            print(
                f"{det}: {len(folder) / took:.1f} frames/s end to end from PNG files (read + detect + PnP, "
                f"{workers} threads), {int(obs.ok.sum())} usable"
            )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--captures", type=int, default=20)
    p.add_argument("--duration", type=float, default=12.0, help="seconds per accuracy capture (default: 12)")
    p.add_argument("--frames", type=int, default=1000)
    p.add_argument("--no-images", action="store_true", help="time on synthetic corners instead of rendered images")
    p.add_argument(
        "--realistic", type=int, default=300, metavar="N", help="frames of the realistic detection bench (0: skip)"
    )
    p.add_argument("--only-realistic", action="store_true", help="run the realistic detection bench alone")
    a = p.parse_args()
    if not a.only_realistic:
        accuracy(a.captures, a.duration)
        speed(a.frames, not a.no_images)
    if a.realistic:
        realistic(a.realistic)


if __name__ == "__main__":
    main()
