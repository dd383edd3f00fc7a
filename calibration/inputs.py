"""What a calibration run reads: the capture description, one camera's recording (MoCap, board
observations, stamps), its camera.json, and the results of earlier runs (extrinsic.json, sync.json).

The file formats of the recordings themselves are `calibration.readers`; this module puts them
together as docs/CALIBRATION.md (Commands) describes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from coquad.errors import CoquadError

if TYPE_CHECKING:  # the modules themselves are imported when used (cv2, scipy: a fast --help)
    from calibration.pipeline import Observations
    from calibration.poses import RelativeMoCap
    from calibration.readers import PoseSeries
    from coquad.dataset import Camera

CAPTURE_FORMAT = "coquad-capture/1"
EXTRINSIC_FORMAT = "coquad-extrinsic/1"


class CalibrationInputError(CoquadError):
    """A capture description, camera file or earlier result that cannot be used, or a recording
    that lacks what the step needs."""


def read_capture(path: str | Path) -> tuple[Path, dict]:
    """A capture description (a folder with capture.json, or the file): (its folder, its content)."""
    from coquad.io import IOFormatError, read_json

    p = Path(path)
    if p.is_dir():
        p = p / "capture.json"
    try:
        cap = read_json(p)
    except IOFormatError as e:
        raise CalibrationInputError(str(e)) from None
    if not isinstance(cap, dict) or cap.get("format") != CAPTURE_FORMAT or not isinstance(cap.get("agents"), dict):
        raise CalibrationInputError(f"{p}: not a coquad capture description (format {CAPTURE_FORMAT} with 'agents')")
    _check_capture(p, cap)
    return p.parent, cap


#: The fields of capture.json that hold text (paths, body and topic names), per level.
_CAPTURE_TEXT = ("board", "board_body")
_MOCAP_TEXT = ("path", "format")
_AGENT_TEXT = ("images", "timestamps", "intrinsics", "camera_body", "depth", "bag", "image_topic")


def _check_capture(p: Path, cap: dict) -> None:
    """Every field a step reads has the documented type, so no reader meets a number or a list
    where it expects a path (one line naming the file and the field)."""

    def text(obj: dict, keys: tuple[str, ...], where: str) -> None:
        for k in keys:
            v = obj.get(k)
            if v is not None and (not isinstance(v, str) or not v.strip()):
                raise CalibrationInputError(f"{p}: {where}{k} must be a non-empty string, got {v!r}")

    if not cap["agents"]:
        raise CalibrationInputError(f"{p}: 'agents' is empty")
    text(cap, _CAPTURE_TEXT, "")
    mocap = cap.get("mocap")
    if mocap is not None:
        if not isinstance(mocap, dict):
            raise CalibrationInputError(f"{p}: mocap must be an object {{path, format}}")
        text(mocap, _MOCAP_TEXT, "mocap.")
    for a, v in cap["agents"].items():
        if not isinstance(v, dict):
            raise CalibrationInputError(f"{p}: agents.{a} must be an object")
        text(v, _AGENT_TEXT, f"agents.{a}.")


@dataclass(frozen=True)
class Recording:
    """Where one camera's recording is (paths as strings; None = not given)."""

    images: str | None = None
    timestamps: str | None = None
    intrinsics: str | None = None
    camera_poses: str | None = None  # camera-to-target poses T_P_O instead of images
    board: str | None = None
    mocap: str | None = None
    mocap_format: str = "auto"
    camera_body: str | None = None
    board_body: str | None = None


#: The fields of a Recording (the names of the command-line options that give them).
RECORDING_FIELDS = tuple(f.name for f in fields(Recording))


def resolve_recording(capture: str | Path | None = None, agent: str = "A", **given: str | None) -> Recording:
    """One camera's recording: the paths given (Recording fields; None = not given), the rest
    filled from the capture description of `capture` for camera `agent` (paths relative to it)."""
    rec = Recording(**{k: v for k, v in given.items() if v is not None})
    if not capture:
        return rec
    root, cap = read_capture(capture)
    if agent not in cap["agents"]:
        raise CalibrationInputError(f"{root}: capture has no agent {agent!r} (has {', '.join(cap['agents'])})")
    a = cap["agents"][agent]
    mocap = cap.get("mocap") or {}
    fill = {
        "images": a.get("images"),
        "timestamps": a.get("timestamps"),
        "intrinsics": a.get("intrinsics"),
        "camera_body": a.get("camera_body"),
        "board": cap.get("board"),
        "board_body": cap.get("board_body"),
        "mocap": mocap.get("path"),
    }
    new = {}
    for k, val in fill.items():
        if getattr(rec, k) is None and val is not None:
            new[k] = val if k in ("camera_body", "board_body") or Path(val).is_absolute() else str(root / val)
    if rec.mocap_format == "auto" and mocap.get("format"):
        new["mocap_format"] = mocap["format"]
    return replace(rec, **new)


def read_camera(path: str | Path) -> Camera:
    """coquad's camera.json (K, width, height, distortion)."""
    from coquad.dataset import Camera, DatasetError
    from coquad.io import IOFormatError, read_json

    try:
        obj = read_json(path)
    except IOFormatError as e:
        raise CalibrationInputError(str(e)) from None
    _check_camera_json(path, obj)
    try:
        return Camera.from_json(obj, str(path))
    except DatasetError as e:
        raise CalibrationInputError(str(e)) from None


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_camera_json(path: str | Path, obj) -> None:
    """The fields of camera.json that `Camera.from_json` converts, checked first: a ragged or
    textual K, or a distortion of strings, must be one line naming the field, not a numpy error."""
    if not isinstance(obj, dict):
        raise CalibrationInputError(f"{path}: must be a JSON object (K, width, height, distortion)")
    K = obj.get("K")
    if not (
        isinstance(K, list)
        and len(K) == 3
        and all(isinstance(r, list) and len(r) == 3 and all(_is_number(v) for v in r) for r in K)
    ):
        raise CalibrationInputError(f"{path}: K must be a 3×3 matrix of finite numbers")
    for k in ("width", "height"):
        v = obj.get(k)
        if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
            raise CalibrationInputError(f"{path}: {k} must be a positive integer, got {v!r}")
    d = obj.get("distortion", [0.0] * 5)
    if not isinstance(d, list) or len(d) not in (4, 5, 8, 12, 14) or not all(_is_number(v) for v in d):
        raise CalibrationInputError(f"{path}: distortion must be 4, 5, 8, 12 or 14 finite numbers (OpenCV order)")
    s = obj.get("depth_scale_m_per_unit", 0.001)
    if not _is_number(s) or s <= 0:
        raise CalibrationInputError(f"{path}: depth_scale_m_per_unit must be a positive number")


def read_camera_body(rec: Recording, max_gap_s: float) -> PoseSeries:
    """The MoCap series of the camera's rigid body."""
    from calibration.readers import read_poses

    if not rec.mocap or not rec.camera_body:
        raise CalibrationInputError("need --mocap and --camera-body (or --capture)")
    return _enough_samples(rec.mocap, read_poses(rec.mocap, rec.mocap_format, rec.camera_body, max_gap_s))


def _enough_samples(path: str, s: PoseSeries) -> PoseSeries:
    """Interpolation needs two tracked samples; say so naming the file, not only the body."""
    n = int(s.valid.sum())
    if n < 2:
        raise CalibrationInputError(
            f"{path}: body {s.name!r} has {n} tracked sample(s) of {len(s)} (occluded or zero quaternions); need ≥ 2"
        )
    return s


def read_mocap(rec: Recording, max_gap_s: float) -> tuple[PoseSeries, PoseSeries | None, RelativeMoCap]:
    """(camera body series, board body series or None, their `RelativeMoCap` T_B_C(t))."""
    from calibration.poses import RelativeMoCap
    from calibration.readers import read_poses

    cam = read_camera_body(rec, max_gap_s)
    board = (
        _enough_samples(rec.mocap, read_poses(rec.mocap, rec.mocap_format, rec.board_body, max_gap_s))
        if rec.board_body
        else None
    )
    return cam, board, RelativeMoCap(cam, board, max_gap_s)


def read_observations(rec: Recording, detector: str = "sb", progress: bool = False) -> tuple[Observations, list[str]]:
    """The camera-to-target poses of every frame: read from
    `camera_poses`, or detected in the images (board + PnP); with the report lines of what was read."""
    from calibration.boards import BoardSpec
    from calibration.pipeline import observations_from_images, observations_from_poses
    from calibration.readers import read_image_folder, read_pose_csv

    if rec.camera_poses:
        s = read_pose_csv(rec.camera_poses, "camera poses", max_gap_s=1.0)
        return observations_from_poses(s), s.report.lines("camera poses")
    if not rec.images or not rec.intrinsics or not rec.board:
        raise CalibrationInputError("need --images, --intrinsics and --board (or --camera-poses, or --capture)")
    cam = read_camera(rec.intrinsics)
    spec = BoardSpec.parse(rec.board)
    folder = read_image_folder(rec.images, rec.timestamps)
    lines = folder.report.lines("images")
    obs = observations_from_images(
        folder,
        spec,
        np.asarray(cam.K),
        np.asarray(cam.distortion),
        detector=detector,
        progress=progress,
        size=(cam.height, cam.width),
    )
    lines.append(
        f"board: {int(obs.ok.sum())}/{len(obs.ok)} frames usable "
        + ", ".join(f"{k}: {n}" for k, n in obs.summary()["rejected"].items())
    )
    return obs, lines


def read_camera_stamps(rec: Recording) -> np.ndarray:
    """The camera's frame stamps (camera clock, s): of the image folder, or of a timestamps file alone."""
    from calibration.readers import read_image_folder, read_stamps

    if rec.images:
        return read_image_folder(rec.images, rec.timestamps).stamps
    if rec.timestamps:
        return read_stamps(rec.timestamps)
    raise CalibrationInputError("need --images / --timestamps (or --capture) for the camera stamps")


@dataclass(frozen=True)
class SavedExtrinsic:
    """What extrinsic.json (`coquad-extrinsic/1`) gives a later step: X = T_C_O, Y = T_B_P, δ."""

    X: np.ndarray
    Y: np.ndarray
    delta_s: float


def _read_json(path: str | Path):
    from coquad.io import IOFormatError, read_json

    try:
        return read_json(path)
    except IOFormatError as e:
        raise CalibrationInputError(str(e)) from None


def read_extrinsic(path: str | Path) -> SavedExtrinsic:
    """extrinsic.json of `coquad calibrate extrinsic`."""
    from calibration.transforms import T_from_json

    d = _read_json(path)
    if not isinstance(d, dict) or d.get("format") != EXTRINSIC_FORMAT:
        raise CalibrationInputError(f"{path}: not an extrinsic result (format {EXTRINSIC_FORMAT})")
    if not _is_number(d.get("delta_s")):
        raise CalibrationInputError(f"{path}: delta_s must be a finite number of seconds")
    return SavedExtrinsic(
        T_from_json(d.get("X_T_C_O"), f"{path}: X_T_C_O"),
        T_from_json(d.get("Y_T_B_P"), f"{path}: Y_T_B_P"),
        float(d["delta_s"]),
    )


def read_sync_delta(path: str | Path) -> float:
    """δ (s) of sync.json from `coquad calibrate sync`."""
    d = _read_json(path)
    if not isinstance(d, dict) or "delta_s" not in d:
        raise CalibrationInputError(f"{path}: no 'delta_s' (expected the sync.json of `coquad calibrate sync`)")
    if not _is_number(d["delta_s"]):
        raise CalibrationInputError(f"{path}: delta_s must be a finite number of seconds")
    return float(d["delta_s"])
