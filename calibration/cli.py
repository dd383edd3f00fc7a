"""The commands `coquad calibrate extrinsic | sync | poses | simulate` and `coquad import capture |
annotations` (docs/CALIBRATION.md, Commands).

Each checks its `--out` before any work (a folder where a file is expected, a file where a folder
is expected, a read-only folder, an output that is one of its inputs: one line, exit code 2), then
writes JSON plus a Markdown report (with plots) into `--out` only after the computation
succeeded, so bad input leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coquad.clikit import EXIT_CHECK_FAILED, Command, parse_resolution, split_list
from coquad.errors import CoquadError


class CalibrationCliError(CoquadError):
    """Command-line input of `coquad calibrate` / `coquad import` that does not fit."""


def _log(lines, args: argparse.Namespace) -> None:
    """What the readers found (stamps, gaps, usable frames), unless --quiet: then an error is
    the only line on standard error."""
    if getattr(args, "quiet", False):
        return
    for line in lines:
        print(line, file=sys.stderr)


def _out_dir(p: str) -> Path:
    out = Path(p)
    if out.exists() and not out.is_dir():
        raise CalibrationCliError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def _check_out_files(out: str | Path, names: tuple[str, ...], inputs) -> None:
    """Before any work: `--out` must be a folder that can be made and written, and none of the
    files the command writes there may be a folder or one of its inputs (one line, exit 2)."""
    from coquad.io import check_output_file, check_output_folder

    check_output_folder(out, option="--out")
    for n in names:
        check_output_file(Path(out) / n, inputs=inputs, option="--out")


def _recording_inputs(rec, args: argparse.Namespace, *extra: str) -> list[str]:
    """Every path a command reads: the recording's, its capture.json and the named options."""
    from calibration.inputs import RECORDING_FIELDS

    paths = [getattr(rec, k) for k in RECORDING_FIELDS if k not in ("mocap_format", "camera_body", "board_body")]
    if args.capture:
        c = Path(args.capture)
        paths.append(str(c / "capture.json" if c.is_dir() else c))
    paths += [getattr(args, k, None) for k in extra]
    return [p for p in paths if p]


# --------------------------------------------------------------------------- the recording options


def add_recording_arguments(p: argparse.ArgumentParser, need_board: bool = True) -> None:
    """The options naming one camera's recording, shared by extrinsic, sync and poses."""
    g = p.add_argument_group("recording (or --capture DIR --agent X to take them from capture.json)")
    g.add_argument("--capture", help="capture folder (or its capture.json), e.g. from `coquad calibrate simulate`")
    g.add_argument("--agent", default="A", help="camera of the capture (default: A)")
    g.add_argument("--images", help="image folder of the camera")
    g.add_argument("--timestamps", help="timestamps file ('name seconds' per line; default: beside the images)")
    g.add_argument("--intrinsics", help="camera.json (K, width, height, distortion)")
    g.add_argument(
        "--camera-poses",
        help="precomputed camera-to-target poses T_P_O instead of images "
        "(TUM or CSV t,x,y,z,qx,qy,qz,qw, as in the ETH data)",
    )
    if need_board:
        g.add_argument("--board", help="board: chessboard:10x7:0.03, charuco:7x5:0.04:0.03[:DICT] or board.json")
        g.add_argument(
            "--detector",
            choices=["sb", "sb-exhaustive", "classic"],
            default="sb",
            help="chessboard detector (default: sb, the fast path: coarse detection at 480 px wide, "
            "sub-pixel refinement at full resolution; sb-exhaustive: OpenCV's exhaustive SB detector, "
            "slower, finds a few more blurred frames)",
        )
    g.add_argument("--mocap", help="MoCap log: Motive CSV, Vicon CSV, TUM/CSV, or a bag")
    g.add_argument("--mocap-format", default="auto", choices=["auto", "motive", "vicon", "tum", "csv", "bag"])
    g.add_argument("--camera-body", help="rigid body / segment / topic of the camera markers")
    g.add_argument("--board-body", help="rigid body of the board markers (omit for a static, untracked target)")
    g.add_argument("--max-gap-ms", type=float, default=25.0, help="MoCap gap that invalidates a frame (default: 25)")


def _recording(args: argparse.Namespace):
    from calibration.inputs import RECORDING_FIELDS, resolve_recording

    return resolve_recording(args.capture, args.agent, **{k: getattr(args, k, None) for k in RECORDING_FIELDS})


def _mocap(rec, args: argparse.Namespace):
    from calibration.inputs import read_mocap

    cam, board, rel = read_mocap(rec, args.max_gap_ms / 1000)
    for s in [cam] + ([board] if board else []):
        _log(s.report.lines(f"MoCap {s.name}"), args)
    return cam, board, rel


def _observations(rec, args: argparse.Namespace):
    from calibration.inputs import read_observations

    obs, lines = read_observations(rec, getattr(args, "detector", "sb"), progress=not args.quiet)
    _log(lines, args)
    return obs


def _delta(args: argparse.Namespace) -> float | None:
    """δ (s) from --delta-ms, else from --sync's sync.json, else None."""
    from calibration.inputs import read_sync_delta

    if getattr(args, "delta_ms", None) is not None:
        return float(args.delta_ms) / 1000.0
    if getattr(args, "sync", None):
        return read_sync_delta(args.sync)
    return None


# --------------------------------------------------------------------------- calibrate extrinsic


def _extrinsic_arguments(p: argparse.ArgumentParser) -> None:
    add_recording_arguments(p)
    p.add_argument("--delta-ms", type=float, help="clock offset δ (t_mocap = t_camera + δ); default: estimated")
    p.add_argument("--sync", help="sync.json from `coquad calibrate sync` (its δ as the start)")
    p.add_argument("--fixed-delta", action="store_true", help="do not refine δ in the joint refinement")
    p.add_argument(
        "--methods", help="comma-separated linear solvers (default: shah,li,tsai,park,horaud,andreff,daniilidis)"
    )
    p.add_argument(
        "--loss", choices=["huber", "cauchy", "linear"], default="huber", help="refinement loss (default: huber)"
    )
    p.add_argument(
        "--residual",
        choices=["pose", "reprojection"],
        default="pose",
        help="refinement residual (default: pose; see docs/CALIBRATION.md)",
    )
    p.add_argument("--no-ransac", action="store_true", help="skip RANSAC (all frames initialise the solvers)")
    p.add_argument("--seed", type=int, default=0, help="RANSAC seed (default: 0)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no reading reports")


def _extrinsic(args: argparse.Namespace) -> int:
    import numpy as np

    from calibration.pipeline import calibrate
    from calibration.report import extrinsic_report
    from coquad.io import atomic_write_json

    rec = _recording(args)
    _check_out_files(
        args.out, ("extrinsic.json", "extrinsic.md", "extrinsic_residuals.png"), _recording_inputs(rec, args, "sync")
    )
    delta = _delta(args)
    _, _, rel = _mocap(rec, args)
    obs = _observations(rec, args)
    methods = split_list(args.methods)
    kw = {"methods": tuple(methods)} if methods else {}
    res, cs = calibrate(
        obs,
        rel,
        delta,
        refine_delta=not args.fixed_delta,
        loss=args.loss,
        residual=args.residual,
        use_ransac=not args.no_ransac,
        robust=args.loss != "linear",
        seed=args.seed,
        **kw,
    )
    j = res.to_json()
    j["observations"] = obs.summary()
    if cs is not None:
        j["coarse_sync"] = cs.to_json()
    out = _out_dir(args.out)
    atomic_write_json(out / "extrinsic.json", j)
    md = extrinsic_report(out, j, j.get("coarse_sync"))
    s = j["residuals"]
    print(
        f"X = T_C_O: t = {np.round(res.X[:3, 3], 4).tolist()} m; δ = {res.delta_s * 1e3:.2f} ms; residual median "
        f"{s['trans_mm']['median']:.2f} mm / {s['rot_deg']['median']:.3f}° over {s['used']} frames "
        f"(init {res.method}) → {out / 'extrinsic.json'}, {md}"
    )
    return 0


extrinsic = Command(
    "camera-to-marker extrinsic X (and board Y) from a board recording",
    _extrinsic_arguments,
    _extrinsic,
    description="Detect the board (or read given camera-to-target poses), find δ by cross-correlation unless "
    "given, solve AX = ZB with several OpenCV methods, keep the best, RANSAC over frames, robust "
    "refinement; writes extrinsic.json + .md.",
)

# --------------------------------------------------------------------------- calibrate sync


def _sync_arguments(p: argparse.ArgumentParser) -> None:
    add_recording_arguments(p)
    p.add_argument("--extrinsic", help="extrinsic.json to hold X, Y fixed in the fine stage (default: re-solved)")
    p.add_argument("--gyro", help="bag with the camera IMU (then no board is needed)")
    p.add_argument("--gyro-topic", default="gyro", help="IMU topic or part of its name (default: gyro)")
    p.add_argument("--max-lag-ms", type=float, help="search |δ| ≤ this (default: every lag with enough overlap)")
    p.add_argument("--window-ms", type=float, default=20.0, help="fine-stage window around the coarse δ (default: 20)")
    p.add_argument(
        "--fps", type=float, default=30.0, help="camera frame rate: trigger limit = one period (default: 30)"
    )
    p.add_argument("--events-camera", help="trigger events seen in the images: one camera-clock time (s) per line")
    p.add_argument("--events-mocap", help="the same events seen by the MoCap: one MoCap-clock time (s) per line")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no reading reports")


def _sync(args: argparse.Namespace) -> int:
    from calibration.inputs import read_extrinsic
    from calibration.pipeline import coarse_sync, coarse_sync_gyro, problem
    from calibration.readers import read_bag_imu, read_event_times
    from calibration.report import sync_report
    from calibration.sync import refine_delta, trigger_check
    from coquad.io import atomic_write_json

    rec = _recording(args)
    _check_out_files(
        args.out,
        ("sync.json", "sync.md", "sync_xcorr.png", "sync_traces.png"),
        _recording_inputs(rec, args, "extrinsic", "gyro", "events_camera", "events_mocap"),
    )
    if bool(args.events_camera) != bool(args.events_mocap):
        raise CalibrationCliError("the trigger check needs both --events-camera and --events-mocap")
    events = (read_event_times(args.events_camera), read_event_times(args.events_mocap)) if args.events_camera else None
    saved = read_extrinsic(args.extrinsic) if args.extrinsic and not args.gyro else None
    cam_series, _, rel = _mocap(rec, args)
    max_lag = args.max_lag_ms / 1000 if args.max_lag_ms else None
    fine = None
    if args.gyro:
        t, w = read_bag_imu(args.gyro, args.gyro_topic)
        cs = coarse_sync_gyro(cam_series, t, w, 1.0 / args.fps, args.max_gap_ms / 1000, max_lag)
        signal = f"IMU gyro {args.gyro_topic}"
        delta, method = cs.delta_s, "cross-correlation of the gyro (no fine stage: no board poses)"
    else:
        obs = _observations(rec, args)
        cs = coarse_sync(obs, rel, max_lag_s=max_lag)
        signal = "PnP rotations vs MoCap T_B_C"
        X, Y = (saved.X, saved.Y) if saved is not None else (None, None)
        fine = refine_delta(problem(obs, rel), cs.delta_s, X=X, Y=Y, window_s=args.window_ms / 1000, frame_ok=obs.ok)
        delta, method = fine["delta_s"], "cross-correlation + pose-consistency refinement"
    j = {
        "format": "coquad-sync/1",
        "convention": "t_mocap = t_camera + delta_s",
        "delta_s": float(delta),
        "method": method,
        "camera_signal": signal,
        "coarse": cs.to_json(),
        "fine": {k: val for k, val in fine.items() if not k.startswith("curve")} if fine else None,
        "confidence": cs.confidence,
    }
    if events is not None:
        j["trigger"] = trigger_check(*events, delta, 1.0 / args.fps).to_json()
    out = _out_dir(args.out)
    atomic_write_json(out / "sync.json", j)
    md = sync_report(out, j, cs, fine)
    trig = ""
    if j.get("trigger"):
        t = j["trigger"]
        trig = f"; trigger check {'PASS' if t['passed'] else 'FAIL'} (max {t['max_abs_ms']:.1f} ms)"
    print(
        f"δ = {delta * 1e3:.2f} ms (coarse {cs.delta_s * 1e3:.2f} ms, peak r {cs.ncc_peak:.3f}, "
        f"confidence {cs.confidence:.2f}){trig} → {out / 'sync.json'}, {md}"
    )
    return 0 if not j.get("trigger") or j["trigger"]["passed"] else EXIT_CHECK_FAILED


sync = Command(
    "clock offset δ by cross-correlating angular speeds; trigger check",
    _sync_arguments,
    _sync,
    description="δ with t_mocap = t_camera + δ: normalised cross-correlation of ‖ω‖ (camera from board PnP "
    "rotations, or from an IMU gyro in a bag), sub-sample peak, then refinement on pose consistency; "
    "optional visual-trigger check. Writes sync.json + .md. Exit 1 if the trigger check fails.",
)

# --------------------------------------------------------------------------- calibrate poses


def _poses_arguments(p: argparse.ArgumentParser) -> None:
    add_recording_arguments(p, need_board=False)
    p.add_argument("--extrinsic", required=True, help="extrinsic.json (X and, unless --sync/--delta-ms, δ)")
    p.add_argument("--sync", help="sync.json (its δ)")
    p.add_argument("--delta-ms", type=float, help="clock offset δ in ms")
    p.add_argument("--out", required=True, help="output folder, or FILE.txt")
    p.add_argument("--quiet", action="store_true", help="no reading reports")


def _poses(args: argparse.Namespace) -> int:
    from calibration.inputs import read_camera_body, read_camera_stamps, read_extrinsic
    from calibration.poses import reference_poses, write_reference_poses
    from coquad.io import atomic_write_json

    rec = _recording(args)
    out = Path(args.out)
    folder, first = (out.parent, out.name) if out.suffix == ".txt" else (out, "poses.txt")
    stem = Path(first).stem
    _check_out_files(
        folder,
        (first, f"{stem}_validity.csv", f"{stem}_summary.json"),
        _recording_inputs(rec, args, "extrinsic", "sync"),
    )
    cam = read_camera_body(rec, args.max_gap_ms / 1000)
    _log(cam.report.lines(f"MoCap {cam.name}"), args)
    e = read_extrinsic(args.extrinsic)
    delta = _delta(args)
    if delta is None:
        delta = e.delta_s
    stamps = read_camera_stamps(rec)
    ref = reference_poses(cam, stamps, e.X, delta, args.max_gap_ms / 1000)
    out = _out_dir(str(folder)) / first
    write_reference_poses(out, ref)
    s = ref.summary()
    atomic_write_json(out.with_name(out.stem + "_summary.json"), s)
    inv = ", ".join(f"{k}: {n}" for k, n in s["invalid"].items()) or "none"
    print(f"{s['valid']}/{s['frames']} frames have a reference pose (invalid: {inv}); δ = {delta * 1e3:.2f} ms → {out}")
    return 0


poses = Command(
    "reference camera poses: MoCap at t_camera + δ, composed with X (TUM)",
    _poses_arguments,
    _poses,
    description="Interpolate the camera body (SLERP + linear, never extrapolated; frames whose bracketing MoCap "
    "samples are > --max-gap-ms apart or occluded are invalid), compose with X = T_C_O; writes "
    "poses.txt (TUM, T_M_O) + poses_validity.csv.",
)

# --------------------------------------------------------------------------- calibrate simulate


def _simulate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="capture folder to write (replaced if it exists)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=20.0, help="seconds (default: 20)")
    p.add_argument("--cameras", type=int, default=1, choices=[1, 2], help="cameras / agents (default: 1)")
    p.add_argument("--delta-ms", type=float, help="clock offset of camera A (default: random in ±80 ms)")
    p.add_argument("--corrupt", type=float, default=0.0, help="fraction of frames with wrong stamps (default: 0)")
    p.add_argument("--mocap-noise-mm", type=float, default=0.5)
    p.add_argument("--mocap-noise-deg", type=float, default=0.1)
    p.add_argument("--units", default="Millimeters", choices=["Millimeters", "Meters", "Centimeters"])
    p.add_argument("--board", help="board (default: charuco:7x5:0.04:0.03)")
    p.add_argument("--resolution", default="960x540", help="WIDTHxHEIGHT (default: 960x540, the D435i RGB mode)")
    p.add_argument("--no-images", action="store_true", help="MoCap and stamps only")
    p.add_argument("--quiet", action="store_true")


def _simulate(args: argparse.Namespace) -> int:
    from calibration.boards import BoardSpec
    from calibration.simulate import SimConfig, make_capture, replaceable_capture, write_capture
    from coquad.io import check_output_folder

    check_output_folder(
        args.out, inputs=(args.board,) if args.board and Path(args.board).exists() else (), option="--out"
    )
    why = replaceable_capture(args.out)
    if why:
        raise CalibrationCliError(f"--out {args.out}: will not replace it: {why}")
    kw = {}
    if args.board:
        kw["board"] = BoardSpec.parse(args.board)
    w, h = parse_resolution(args.resolution)
    cfg = SimConfig(
        seed=args.seed,
        duration_s=args.duration,
        cameras=args.cameras,
        delta_s=None if args.delta_ms is None else args.delta_ms / 1000,
        corrupt_fraction=args.corrupt,
        mocap_noise_mm=args.mocap_noise_mm,
        mocap_noise_deg=args.mocap_noise_deg,
        units=args.units,
        width=w,
        height=h,
        **kw,
    )
    cap = make_capture(cfg)
    out = write_capture(cap, args.out, render=not args.no_images, progress=not args.quiet)
    ds = ", ".join(f"{a}: δ = {c.delta_s * 1e3:.2f} ms" for a, c in cap.cameras.items())
    print(f"synthetic capture ({len(next(iter(cap.cameras.values())).stamps)} frames per camera; {ds}) → {out}")
    return 0


simulate = Command(
    "a synthetic capture with known truth (images, Motive CSV, truth.json)",
    _simulate_arguments,
    _simulate,
    description="A moving camera (or two) seeing a marker-equipped board; RGB 30 Hz rendered by warping the board "
    "image, MoCap 100 Hz written as Motive CSV with noise, dropouts, occlusion blanks and a known δ.",
)

# --------------------------------------------------------------------------- import capture


def _import_capture_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("capture", help="capture folder or capture.json (format coquad-capture/1)")
    p.add_argument(
        "--calib",
        action="append",
        default=[],
        required=True,
        help="AGENT=DIR with DIR/extrinsic.json (and DIR/sync.json if any); once per agent",
    )
    p.add_argument("--out", required=True, help="dataset root")
    p.add_argument("--split", default="real", help="split (default: real)")
    p.add_argument("--scene", required=True, help="scene name")
    p.add_argument("--stride", type=int, default=1, help="keep every n-th frame (default: 1)")
    p.add_argument(
        "--query-every",
        type=int,
        default=10,
        help="hold out every n-th kept frame as a query view (default: 10; 0 = none)",
    )
    p.add_argument(
        "--local-frame",
        choices=["first", "mocap"],
        default="first",
        help="agent's local frame L: its first mapping pose (default) or the MoCap frame",
    )
    p.add_argument("--max-gap-ms", type=float, default=25.0)
    p.add_argument("--overwrite", action="store_true", help="replace the scene if it exists")
    p.add_argument("--quiet", action="store_true")


def _import_capture(args: argparse.Namespace) -> int:
    from calibration.importer import import_capture
    from coquad.io import check_output_folder

    calib = {}
    for spec in args.calib:
        if "=" not in spec:
            raise CalibrationCliError(f"--calib {spec!r}: expected AGENT=DIR")
        k, d = spec.split("=", 1)
        calib[k.strip()] = Path(d)
    # the dataset must not be, hold or lie inside the capture or a calibration folder
    check_output_folder(args.out, inputs=(args.capture, *calib.values()), option="--out")
    res = import_capture(
        args.capture,
        calib,
        args.out,
        args.split,
        args.scene,
        stride=args.stride,
        query_every=args.query_every,
        local_frame=args.local_frame,
        max_gap_s=args.max_gap_ms / 1000,
        overwrite=args.overwrite,
        progress=not args.quiet,
    )
    print(res.summary())
    return 0


import_capture = Command(
    "a recorded capture + calibration → a real scene",
    _import_capture_arguments,
    _import_capture,
    description="Images (or a bag) per camera, the MoCap log and each camera's calibration (extrinsic.json, "
    "sync.json) → a scene of dataset format 1 (source real, world = MoCap frame), then the manifest is "
    "rewritten. Frames without a reference pose are left out and counted.",
)

# --------------------------------------------------------------------------- import annotations


def _import_annotations_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", help="dataset root")
    p.add_argument("--scene", required=True, help="a scene, e.g. real/R01 (or R01)")
    p.add_argument("--coco", required=True, help="COCO JSON export")
    p.add_argument("--replace", action="store_true", help="replace the scene's existing queries (default: add)")


def _import_annotations(args: argparse.Namespace) -> int:
    from calibration.importer import import_annotations
    from coquad.io import check_output_folder

    if Path(args.dataset).is_dir():  # a missing dataset is the reader's one line
        check_output_folder(args.dataset, option="dataset")
    print(import_annotations(args.dataset, args.scene, args.coco, replace=args.replace).summary())
    return 0


import_annotations = Command(
    "query masks drawn in CVAT / LabelMe (COCO JSON) → a scene's queries",
    _import_annotations_arguments,
    _import_annotations,
    description="COCO JSON whose images are the scene's query views (file names ending in "
    "agent_X/query_views/rgb/vNNN.png, X_vNNN.png or vNNN.png) and whose annotations carry the "
    "referring text in attributes.text → queries.json, gt.json queries and masks; the manifest is "
    "rewritten.",
)
