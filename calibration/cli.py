"""`coquad calibrate extrinsic | sync | poses | simulate` and `coquad import capture | annotations`.

Each command writes JSON plus a Markdown report (with plots) into `--out`. Bad input raises a
`CalibrationCliError` (or the reader's / solver's own error): one line, exit code 2, and nothing
written half-way (reports are written only after the computation succeeded).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from coquad.errors import CoquadError


class CalibrationCliError(CoquadError):
    """Bad command-line input for `coquad calibrate` / `coquad import`."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (the caller prints "coquad …: error: …")
        raise CalibrationCliError(f"{message} (see {self.prog} --help)")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr)


# --------------------------------------------------------------------------- shared inputs


def _capture_json(path: str | Path) -> tuple[Path, dict]:
    from coquad.io import IOFormatError, read_json

    p = Path(path)
    if p.is_dir():
        p = p / "capture.json"
    try:
        cap = read_json(p)
    except IOFormatError as e:
        raise CalibrationCliError(str(e)) from None
    if not isinstance(cap, dict) or cap.get("format") != "coquad-capture/1" or not isinstance(cap.get("agents"), dict):
        raise CalibrationCliError(f"{p}: not a coquad capture description (format coquad-capture/1 with 'agents')")
    return p.parent, cap


def _add_inputs(p: argparse.ArgumentParser, need_board: bool = True) -> None:
    g = p.add_argument_group("recording (or --capture DIR --agent X to take them from capture.json)")
    g.add_argument("--capture", help="capture folder (or its capture.json), e.g. from `coquad calibrate simulate`")
    g.add_argument("--agent", default="A", help="camera of the capture (default: A)")
    g.add_argument("--images", help="image folder of the camera")
    g.add_argument("--timestamps", help="timestamps file ('name seconds' per line; default: beside the images)")
    g.add_argument("--intrinsics", help="camera.json (K, width, height, distortion)")
    g.add_argument("--camera-poses", help="precomputed camera-to-target poses T_P_O instead of images "
                                          "(TUM or CSV t,x,y,z,qx,qy,qz,qw, as in the ETH data)")
    if need_board:
        g.add_argument("--board", help="board: chessboard:10x7:0.03, charuco:7x5:0.04:0.03[:DICT] or board.json")
        g.add_argument("--detector", choices=["sb", "classic"], default="sb", help="chessboard detector (default: sb)")
    g.add_argument("--mocap", help="MoCap log: Motive CSV, Vicon CSV, TUM/CSV, or a bag")
    g.add_argument("--mocap-format", default="auto", choices=["auto", "motive", "vicon", "tum", "csv", "bag"])
    g.add_argument("--camera-body", help="rigid body / segment / topic of the camera markers")
    g.add_argument("--board-body", help="rigid body of the board markers (omit for a static, untracked target)")
    g.add_argument("--max-gap-ms", type=float, default=25.0, help="MoCap gap that invalidates a frame (default: 25)")


def _resolve(args) -> dict:
    """Fill recording paths from --capture, then check that what is needed is there."""
    v = {k: getattr(args, k, None) for k in ("images", "timestamps", "intrinsics", "camera_poses", "board",
                                              "mocap", "mocap_format", "camera_body", "board_body")}
    if args.capture:
        root, cap = _capture_json(args.capture)
        if args.agent not in cap["agents"]:
            raise CalibrationCliError(f"{root}: capture has no agent {args.agent!r} (has {', '.join(cap['agents'])})")
        a = cap["agents"][args.agent]
        fill = {"images": a.get("images"), "timestamps": a.get("timestamps"), "intrinsics": a.get("intrinsics"),
                "camera_body": a.get("camera_body"), "board": cap.get("board"), "board_body": cap.get("board_body"),
                "mocap": (cap.get("mocap") or {}).get("path")}
        for k, val in fill.items():
            if v.get(k) is None and val is not None:
                v[k] = val if k in ("camera_body", "board_body") or Path(val).is_absolute() else str(root / val)
        if v["mocap_format"] == "auto" and (cap.get("mocap") or {}).get("format"):
            v["mocap_format"] = cap["mocap"]["format"]
    return v


def _mocap(v: dict, max_gap_s: float):
    from calibration.poses import RelativeMoCap
    from calibration.readers import read_poses

    if not v["mocap"] or not v["camera_body"]:
        raise CalibrationCliError("need --mocap and --camera-body (or --capture)")
    cam = read_poses(v["mocap"], v["mocap_format"], v["camera_body"], max_gap_s)
    board = read_poses(v["mocap"], v["mocap_format"], v["board_body"], max_gap_s) if v["board_body"] else None
    for s in [cam] + ([board] if board else []):
        for line in s.report.lines(f"MoCap {s.name}"):
            _log(line)
    return cam, board, RelativeMoCap(cam, board, max_gap_s)


def _observations(v: dict, args):
    from calibration.boards import BoardSpec
    from calibration.pipeline import load_camera, observations_from_images, observations_from_poses
    from calibration.readers import read_image_folder, read_pose_csv

    if v["camera_poses"]:
        s = read_pose_csv(v["camera_poses"], "camera poses", max_gap_s=1.0)
        for line in s.report.lines("camera poses"):
            _log(line)
        return observations_from_poses(s)
    if not v["images"] or not v["intrinsics"] or not v["board"]:
        raise CalibrationCliError("need --images, --intrinsics and --board (or --camera-poses, or --capture)")
    cam = load_camera(v["intrinsics"])
    spec = BoardSpec.parse(v["board"])
    folder = read_image_folder(v["images"], v["timestamps"])
    for line in folder.report.lines("images"):
        _log(line)
    obs = observations_from_images(folder, spec, np.asarray(cam.K), np.asarray(cam.distortion),
                                   detector=getattr(args, "detector", "sb"), progress=not args.quiet)
    _log(f"board: {int(obs.ok.sum())}/{len(obs.ok)} frames usable "
         + ", ".join(f"{k}: {n}" for k, n in obs.summary()["rejected"].items()))
    return obs


def _out_dir(p: str) -> Path:
    out = Path(p)
    if out.exists() and not out.is_dir():
        raise CalibrationCliError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def _read_delta(args) -> float | None:
    from coquad.io import IOFormatError, read_json

    if getattr(args, "delta_ms", None) is not None:
        return float(args.delta_ms) / 1000.0
    if getattr(args, "sync", None):
        try:
            d = read_json(args.sync)
        except IOFormatError as e:
            raise CalibrationCliError(str(e)) from None
        if not isinstance(d, dict) or not isinstance(d.get("delta_s"), (int, float)):
            raise CalibrationCliError(f"{args.sync}: no 'delta_s' (expected the sync.json of `coquad calibrate sync`)")
        return float(d["delta_s"])
    return None


def _read_extrinsic(path: str) -> dict:
    from calibration.transforms import T_from_json
    from coquad.io import IOFormatError, read_json

    try:
        d = read_json(path)
    except IOFormatError as e:
        raise CalibrationCliError(str(e)) from None
    if not isinstance(d, dict) or d.get("format") != "coquad-extrinsic/1":
        raise CalibrationCliError(f"{path}: not an extrinsic result (format coquad-extrinsic/1)")
    return {"X": T_from_json(d["X_T_C_O"], f"{path}: X_T_C_O"), "Y": T_from_json(d["Y_T_B_P"], f"{path}: Y_T_B_P"),
            "delta_s": float(d["delta_s"])}


# --------------------------------------------------------------------------- commands


def cmd_extrinsic(args) -> int:
    from calibration.pipeline import calibrate
    from calibration.report import extrinsic_report
    from coquad.io import atomic_write_json

    v = _resolve(args)
    _, _, rel = _mocap(v, args.max_gap_ms / 1000)
    obs = _observations(v, args)
    methods = tuple(m.strip() for m in args.methods.split(",")) if args.methods else None
    kw = {"methods": methods} if methods else {}
    res, cs = calibrate(obs, rel, _read_delta(args), refine_delta=not args.fixed_delta, loss=args.loss,
                        residual=args.residual, use_ransac=not args.no_ransac, robust=args.loss != "linear",
                        seed=args.seed, **kw)
    j = res.to_json()
    j["observations"] = obs.summary()
    if cs is not None:
        j["coarse_sync"] = cs.to_json()
    out = _out_dir(args.out)
    atomic_write_json(out / "extrinsic.json", j)
    md = extrinsic_report(out, j, j.get("coarse_sync"))
    s = j["residuals"]
    print(f"X = T_C_O: t = {np.round(res.X[:3, 3], 4).tolist()} m; δ = {res.delta_s * 1e3:.2f} ms; residual median "
          f"{s['trans_mm']['median']:.2f} mm / {s['rot_deg']['median']:.3f}° over {s['used']} frames "
          f"(init {res.method}) → {out / 'extrinsic.json'}, {md}")
    return 0


def cmd_sync(args) -> int:
    from calibration.extrinsic import single_thread_blas
    from calibration.pipeline import coarse_sync, problem
    from calibration.readers import read_bag_imu
    from calibration.report import sync_report
    from calibration.sync import coarse_offset, refine_delta, speed_from_gyro, speed_from_mocap, trigger_check
    from coquad.io import atomic_write_json

    v = _resolve(args)
    cam_series, _, rel = _mocap(v, args.max_gap_ms / 1000)
    max_lag = args.max_lag_ms / 1000 if args.max_lag_ms else None
    fine = None
    obs = None
    if args.gyro:
        t, w = read_bag_imu(args.gyro, args.gyro_topic)
        h = 1.0 / args.fps
        s = cam_series.stamps
        # the gyro measures inertial ω: compare with the camera body in the MoCap world
        from calibration.poses import PoseInterpolator

        cam_interp = PoseInterpolator(cam_series, args.max_gap_ms / 1000)
        tg, wg = speed_from_gyro(t, w, h)
        cs = coarse_offset(tg, wg, lambda g: speed_from_mocap(cam_interp, g, h), (float(s[0]), float(s[-1])), h,
                           max_lag_s=max_lag)
        signal = f"IMU gyro {args.gyro_topic}"
        delta, method = cs.delta_s, "cross-correlation of the gyro (no fine stage: no board poses)"
    else:
        obs = _observations(v, args)
        cs = coarse_sync(obs, rel, max_lag_s=max_lag)
        signal = "PnP rotations vs MoCap T_B_C"
        X = Y = None
        if args.extrinsic:
            e = _read_extrinsic(args.extrinsic)
            X, Y = e["X"], e["Y"]
        fine = single_thread_blas(refine_delta)(problem(obs, rel), cs.delta_s, X=X, Y=Y,
                                                 window_s=args.window_ms / 1000, frame_ok=obs.ok)
        delta, method = fine["delta_s"], "cross-correlation + pose-consistency refinement"
    j = {"format": "coquad-sync/1", "convention": "t_mocap = t_camera + delta_s", "delta_s": float(delta),
         "method": method, "camera_signal": signal, "coarse": cs.to_json(),
         "fine": {k: val for k, val in fine.items() if not k.startswith("curve")} if fine else None,
         "confidence": cs.confidence}
    if args.events_camera or args.events_mocap:
        if not (args.events_camera and args.events_mocap):
            raise CalibrationCliError("the trigger check needs both --events-camera and --events-mocap")
        tc = _read_events(args.events_camera)
        tm = _read_events(args.events_mocap)
        j["trigger"] = trigger_check(tc, tm, delta, 1.0 / args.fps).to_json()
    out = _out_dir(args.out)
    atomic_write_json(out / "sync.json", j)
    md = sync_report(out, j, cs, fine)
    trig = ""
    if j.get("trigger"):
        trig = f"; trigger check {'PASS' if j['trigger']['passed'] else 'FAIL'} (max {j['trigger']['max_abs_ms']:.1f} ms)"
    print(f"δ = {delta * 1e3:.2f} ms (coarse {cs.delta_s * 1e3:.2f} ms, peak r {cs.ncc_peak:.3f}, "
          f"confidence {cs.confidence:.2f}){trig} → {out / 'sync.json'}, {md}")
    return 0 if not j.get("trigger") or j["trigger"]["passed"] else 1


def _read_events(path: str) -> np.ndarray:
    from calibration.readers import ReaderError

    vals = []
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as e:
        raise ReaderError(f"{path}: cannot read ({e})") from None
    for k, line in enumerate(lines, 1):
        s = line.split("#")[0].strip().split(",")[0].split()
        if not s:
            continue
        try:
            vals.append(float(s[0]))
        except ValueError:
            raise ReaderError(f"{path}:{k}: not a time in seconds: {line.strip()!r}") from None
    if not vals:
        raise ReaderError(f"{path}: no event times")
    return np.asarray(vals)


def cmd_poses(args) -> int:
    from calibration.poses import reference_poses, write_reference_poses
    from calibration.readers import read_image_folder, read_pose_csv, read_poses

    v = _resolve(args)
    if not v["mocap"] or not v["camera_body"]:
        raise CalibrationCliError("need --mocap and --camera-body (or --capture)")
    cam = read_poses(v["mocap"], v["mocap_format"], v["camera_body"], args.max_gap_ms / 1000)
    for line in cam.report.lines(f"MoCap {cam.name}"):
        _log(line)
    e = _read_extrinsic(args.extrinsic)
    delta = _read_delta(args)
    if delta is None:
        delta = e["delta_s"]
    if v["images"] or v["timestamps"]:
        stamps = read_image_folder(v["images"], v["timestamps"]).stamps if v["images"] else \
            read_pose_csv_stamps(v["timestamps"])
    else:
        raise CalibrationCliError("need --images / --timestamps (or --capture) for the camera stamps")
    ref = reference_poses(cam, stamps, e["X"], delta, args.max_gap_ms / 1000)
    out = Path(args.out)
    if out.suffix != ".txt":
        out = _out_dir(args.out) / "poses.txt"
    write_reference_poses(out, ref)
    s = ref.summary()
    from coquad.io import atomic_write_json

    atomic_write_json(out.with_name(out.stem + "_summary.json"), s)
    inv = ", ".join(f"{k}: {n}" for k, n in s["invalid"].items()) or "none"
    print(f"{s['valid']}/{s['frames']} frames have a reference pose (invalid: {inv}); δ = {delta * 1e3:.2f} ms → {out}")
    return 0


def read_pose_csv_stamps(path: str) -> np.ndarray:
    """Stamps of a timestamps file without images ('name seconds' or 'seconds' per line)."""
    from calibration.readers import ReaderError

    vals = []
    for k, line in enumerate(Path(path).read_text().splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        f = s.replace(",", " ").split()
        try:
            vals.append(float(f[-1]))
        except ValueError:
            raise ReaderError(f"{path}:{k}: not a time: {s!r}") from None
    return np.sort(np.asarray(vals))


def cmd_simulate(args) -> int:
    from calibration.boards import BoardSpec
    from calibration.simulate import SimConfig, make_capture, write_capture

    kw = {}
    if args.board:
        kw["board"] = BoardSpec.parse(args.board)
    try:
        w, h = (int(x) for x in args.resolution.lower().split("x"))
    except ValueError:
        raise CalibrationCliError(f"--resolution must be WIDTHxHEIGHT, got {args.resolution!r}") from None
    kw.update(width=w, height=h)
    cfg = SimConfig(seed=args.seed, duration_s=args.duration, cameras=args.cameras,
                    delta_s=None if args.delta_ms is None else args.delta_ms / 1000, corrupt_fraction=args.corrupt,
                    mocap_noise_mm=args.mocap_noise_mm, mocap_noise_deg=args.mocap_noise_deg, units=args.units, **kw)
    cap = make_capture(cfg)
    out = write_capture(cap, args.out, render=not args.no_images, progress=not args.quiet)
    ds = ", ".join(f"{a}: δ = {c.delta_s * 1e3:.2f} ms" for a, c in cap.cameras.items())
    print(f"synthetic capture ({len(next(iter(cap.cameras.values())).stamps)} frames per camera; {ds}) → {out}")
    return 0


# --------------------------------------------------------------------------- parsers


def build_calibrate_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="coquad calibrate", description="Calibrate a real capture against motion capture: "
                "camera-to-marker extrinsic (AX = ZB), clock offset, reference poses; and synthetic captures.")
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=_Parser)
    e = sub.add_parser("extrinsic", help="camera-to-marker extrinsic X (and board Y) from a board recording",
                       description="Detect the board (or read given camera-to-target poses), find δ by "
                                   "cross-correlation unless given, solve AX = ZB with several OpenCV methods, keep "
                                   "the best, RANSAC over frames, robust refinement; writes extrinsic.json + .md.")
    _add_inputs(e)
    e.add_argument("--delta-ms", type=float, help="clock offset δ (t_mocap = t_camera + δ); default: estimated")
    e.add_argument("--sync", help="sync.json from `coquad calibrate sync` (its δ as the start)")
    e.add_argument("--fixed-delta", action="store_true", help="do not refine δ in the joint refinement")
    e.add_argument("--methods", help="comma-separated linear solvers (default: shah,li,tsai,park,horaud,andreff,daniilidis)")
    e.add_argument("--loss", choices=["huber", "cauchy", "linear"], default="huber", help="refinement loss (default: huber)")
    e.add_argument("--residual", choices=["pose", "reprojection"], default="pose",
                   help="refinement residual (default: pose; see docs/CALIBRATION.md)")
    e.add_argument("--no-ransac", action="store_true", help="skip RANSAC (all frames initialise the solvers)")
    e.add_argument("--seed", type=int, default=0, help="RANSAC seed (default: 0)")
    e.add_argument("--out", required=True, help="output folder")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_extrinsic)

    s = sub.add_parser("sync", help="clock offset δ by cross-correlating angular speeds; trigger check",
                       description="δ with t_mocap = t_camera + δ: normalised cross-correlation of ‖ω‖ (camera from "
                                   "board PnP rotations, or from an IMU gyro in a bag), sub-sample peak, then "
                                   "refinement on pose consistency; optional visual-trigger check. Writes sync.json + .md. "
                                   "Exit 1 if the trigger check fails.")
    _add_inputs(s)
    s.add_argument("--extrinsic", help="extrinsic.json to hold X, Y fixed in the fine stage (default: re-solved)")
    s.add_argument("--gyro", help="bag with the camera IMU (then no board is needed)")
    s.add_argument("--gyro-topic", default="gyro", help="IMU topic or part of its name (default: gyro)")
    s.add_argument("--max-lag-ms", type=float, help="search |δ| ≤ this (default: every lag with enough overlap)")
    s.add_argument("--window-ms", type=float, default=20.0, help="fine-stage window around the coarse δ (default: 20)")
    s.add_argument("--fps", type=float, default=30.0, help="camera frame rate: trigger limit = one period (default: 30)")
    s.add_argument("--events-camera", help="trigger events seen in the images: one camera-clock time (s) per line")
    s.add_argument("--events-mocap", help="the same events seen by the MoCap: one MoCap-clock time (s) per line")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sync)

    q = sub.add_parser("poses", help="reference camera poses: MoCap at t_camera + δ, composed with X (TUM)",
                       description="Interpolate the camera body (SLERP + linear, never extrapolated; frames whose "
                                   "bracketing MoCap samples are > --max-gap-ms apart or occluded are invalid), "
                                   "compose with X = T_C_O; writes poses.txt (TUM, T_M_O) + poses_validity.csv.")
    _add_inputs(q, need_board=False)
    q.add_argument("--extrinsic", required=True, help="extrinsic.json (X and, unless --sync/--delta-ms, δ)")
    q.add_argument("--sync", help="sync.json (its δ)")
    q.add_argument("--delta-ms", type=float, help="clock offset δ in ms")
    q.add_argument("--out", required=True, help="output folder, or FILE.txt")
    q.set_defaults(func=cmd_poses, quiet=True)

    m = sub.add_parser("simulate", help="a synthetic capture with known truth (images, Motive CSV, truth.json)",
                       description="A moving camera (or two) seeing a marker-equipped board; RGB 30 Hz rendered by "
                                   "warping the board image, MoCap 100 Hz written as Motive CSV with noise, dropouts, "
                                   "occlusion blanks and a known δ.")
    m.add_argument("--out", required=True, help="capture folder to write (replaced if it exists)")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--duration", type=float, default=20.0, help="seconds (default: 20)")
    m.add_argument("--cameras", type=int, default=1, choices=[1, 2], help="cameras / agents (default: 1)")
    m.add_argument("--delta-ms", type=float, help="clock offset of camera A (default: random in ±80 ms)")
    m.add_argument("--corrupt", type=float, default=0.0, help="fraction of frames with wrong stamps (default: 0)")
    m.add_argument("--mocap-noise-mm", type=float, default=0.5)
    m.add_argument("--mocap-noise-deg", type=float, default=0.1)
    m.add_argument("--units", default="Millimeters", choices=["Millimeters", "Meters", "Centimeters"])
    m.add_argument("--board", help="board (default: charuco:7x5:0.04:0.03)")
    m.add_argument("--resolution", default="960x540", help="WIDTHxHEIGHT (default: 960x540, the D435i RGB mode)")
    m.add_argument("--no-images", action="store_true", help="MoCap and stamps only")
    m.add_argument("--quiet", action="store_true")
    m.set_defaults(func=cmd_simulate)
    return p


def _dispatch(p: argparse.ArgumentParser, argv: list[str]) -> int:
    """Run the chosen sub-command; no sub-command prints the help and exits 2."""
    args = p.parse_args(argv) if argv else None
    if args is None or not getattr(args, "cmd", None):
        p.print_help()
        return 2
    return int(args.func(args) or 0)


def calibrate_main(argv: list[str]) -> int:
    return _dispatch(build_calibrate_parser(), argv)


def build_import_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="coquad import", description="Turn recordings into dataset format 1.")
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=_Parser)
    c = sub.add_parser("capture", help="a recorded capture + calibration → a real scene",
                       description="Images (or a bag) per camera, the MoCap log and each camera's calibration "
                                   "(extrinsic.json, sync.json) → a scene of dataset format 1 (source real, world = "
                                   "MoCap frame), then the manifest is rewritten. Frames without a reference pose are "
                                   "left out and counted.")
    c.add_argument("capture", help="capture folder or capture.json (format coquad-capture/1)")
    c.add_argument("--calib", action="append", default=[], required=True,
                   help="AGENT=DIR with DIR/extrinsic.json (and DIR/sync.json if any); once per agent")
    c.add_argument("--out", required=True, help="dataset root")
    c.add_argument("--split", default="real", help="split (default: real)")
    c.add_argument("--scene", required=True, help="scene name")
    c.add_argument("--stride", type=int, default=1, help="keep every n-th frame (default: 1)")
    c.add_argument("--query-every", type=int, default=10,
                   help="hold out every n-th kept frame as a query view (default: 10; 0 = none)")
    c.add_argument("--local-frame", choices=["first", "mocap"], default="first",
                   help="agent's local frame L: its first mapping pose (default) or the MoCap frame")
    c.add_argument("--max-gap-ms", type=float, default=25.0)
    c.add_argument("--overwrite", action="store_true", help="replace the scene if it exists")
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=cmd_import_capture)
    a = sub.add_parser("annotations", help="query masks drawn in CVAT / LabelMe (COCO JSON) → a scene's queries",
                       description="COCO JSON whose images are the scene's query views (file names ending in "
                                   "agent_X/query_views/rgb/vNNN.png, X_vNNN.png or vNNN.png) and whose annotations "
                                   "carry the referring text in attributes.text → queries.json, gt.json queries and "
                                   "masks; the manifest is rewritten.")
    a.add_argument("dataset", help="dataset root")
    a.add_argument("--scene", required=True, help="split/scene, e.g. real/R01")
    a.add_argument("--coco", required=True, help="COCO JSON export")
    a.add_argument("--replace", action="store_true", help="replace the scene's existing queries (default: add)")
    a.set_defaults(func=cmd_import_annotations)
    return p


def cmd_import_capture(args) -> int:
    from calibration.importer import import_capture

    calib = {}
    for spec in args.calib:
        if "=" not in spec:
            raise CalibrationCliError(f"--calib {spec!r}: expected AGENT=DIR")
        k, d = spec.split("=", 1)
        calib[k.strip()] = Path(d)
    msg = import_capture(args.capture, calib, args.out, args.split, args.scene, stride=args.stride,
                         query_every=args.query_every, local_frame=args.local_frame,
                         max_gap_s=args.max_gap_ms / 1000, overwrite=args.overwrite, progress=not args.quiet)
    print(msg)
    return 0


def cmd_import_annotations(args) -> int:
    from calibration.importer import import_annotations

    print(import_annotations(args.dataset, args.scene, args.coco, replace=args.replace))
    return 0


def import_main(argv: list[str]) -> int:
    return _dispatch(build_import_parser(), argv)
