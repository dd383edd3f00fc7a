"""From recordings to results: board observations (PnP or given poses), clock offset, extrinsic.

The library functions the commands, the tests and the benchmark call, so all run the same path.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from calibration.boards import BoardSpec, Detection, detect_board, solve_pnp
from calibration.extrinsic import ExtrinsicResult, Problem, solve_extrinsic
from calibration.poses import PoseInterpolator, RelativeMoCap
from calibration.readers import ImageFolder, PoseSeries
from calibration.sync import CoarseSync, camera_speed_from_poses, coarse_offset, speed_from_gyro, speed_from_mocap
from coquad.geometry import invert_T


@dataclass
class Observations:
    """Per camera frame: stamp (camera clock), measured `T_P_O` and whether it is usable."""

    stamps: np.ndarray
    B: np.ndarray  # T_P_O (N, 4, 4)
    ok: np.ndarray
    detections: list[Detection | None] | None = None
    K: np.ndarray | None = None
    dist: np.ndarray | None = None
    reasons: list[str] = field(default_factory=list)
    rms_px: np.ndarray | None = None
    names: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        from collections import Counter

        c = Counter(r for r in self.reasons if r)
        return {"frames": int(len(self.stamps)), "usable": int(self.ok.sum()), "rejected": dict(c)}


def observations_from_detections(
    stamps: np.ndarray,
    dets: list[Detection | None],
    K: np.ndarray,
    dist: np.ndarray | None = None,
    max_rms_px: float = 1.0,
    min_ambiguity: float = 1.2,
    names: list[str] | None = None,
) -> Observations:
    n = len(dets)
    B = np.tile(np.eye(4), (n, 1, 1))
    ok = np.zeros(n, bool)
    reasons, rms = [], np.full(n, np.nan)
    for i, d in enumerate(dets):
        if d is None:
            reasons.append("board not found")
            continue
        r = solve_pnp(d, K, dist, max_rms_px=max_rms_px, min_ambiguity=min_ambiguity)
        rms[i] = r.rms_px
        reasons.append(r.reason)
        if r.ok:
            B[i] = invert_T(r.T_O_P)
            ok[i] = True
    return Observations(np.asarray(stamps, dtype=np.float64), B, ok, list(dets), K, dist, reasons, rms, names or [])


def observations_from_images(
    folder: ImageFolder,
    spec: BoardSpec,
    K: np.ndarray,
    dist: np.ndarray | None = None,
    detector: str = "sb",
    progress: bool = False,
    size: tuple[int, int] | None = None,
    **kw,
) -> Observations:
    """Detect the board in every image, then PnP with the per-frame gates; with `size` (h, w,
    the intrinsics') an image of another size is an error."""
    from concurrent.futures import ThreadPoolExecutor

    def one(i: int):
        return detect_board(folder.read(i, size, grey=True), spec, detector)

    # OpenCV releases the GIL: a thread per core reads and detects (docs/CALIBRATION.md "Board
    # detection": ~10 % over one thread, OpenCV already runs two of its own)
    with ThreadPoolExecutor(max(1, min(os.cpu_count() or 1, 8))) as ex:
        it = ex.map(one, range(len(folder)))
        if progress:
            from tqdm import tqdm

            it = tqdm(it, total=len(folder), desc="detect board", unit="img", leave=False)
        dets = list(it)
    return observations_from_detections(folder.stamps, dets, K, dist, names=folder.names, **kw)


def observations_from_poses(series: PoseSeries) -> Observations:
    """Precomputed camera-to-target poses `T_P_O` (e.g. ETH's `*_W_camera_rgb_image_raw.csv`)."""
    return Observations(
        series.stamps.copy(),
        series.matrices(),
        series.valid.copy(),
        reasons=["" if v else "invalid pose" for v in series.valid],
    )


def problem(obs: Observations, rel: RelativeMoCap) -> Problem:
    return Problem(obs.stamps, obs.B, rel, obs.detections, obs.K, obs.dist)


def coarse_sync(
    obs: Observations, rel: RelativeMoCap, grid_s: float = 0.002, max_lag_s: float | None = None
) -> CoarseSync:
    """Stage-1 δ from PnP rotations against MoCap `T_B_C` (not `T_M_C`: only the relative pose
    has the same ‖ω‖ as the camera-to-board PnP poses; docs/CALIBRATION.md, Method 2)."""
    tc, wc = camera_speed_from_poses(obs.stamps, obs.B, obs.ok)
    t = obs.stamps[obs.ok]
    h = float(np.median(np.diff(t))) if t.size > 1 else 1 / 30
    s = rel.cam.series.stamps
    return coarse_offset(
        tc,
        wc,
        lambda g: speed_from_mocap(rel, g, h),
        (float(s[0]), float(s[-1])),
        h,
        grid_s=grid_s,
        max_lag_s=max_lag_s,
    )


def coarse_sync_gyro(
    camera_body: PoseSeries,
    t_gyro: np.ndarray,
    w_gyro: np.ndarray,
    h: float,
    max_gap_s: float = 0.025,
    max_lag_s: float | None = None,
) -> CoarseSync:
    """Stage-1 δ from an IMU gyro (stamps, rad/s) against the camera body's MoCap `T_M_C`, over
    the baseline `h` (one camera period). The gyro measures inertial ω, so it is compared with
    the camera body in the MoCap world, not with `T_B_C`; there is no fine stage (no board poses)."""
    interp = PoseInterpolator(camera_body, max_gap_s)
    s = camera_body.stamps
    tg, wg = speed_from_gyro(t_gyro, w_gyro, h)
    return coarse_offset(
        tg, wg, lambda g: speed_from_mocap(interp, g, h), (float(s[0]), float(s[-1])), h, max_lag_s=max_lag_s
    )


def calibrate(
    obs: Observations, rel: RelativeMoCap, delta_s: float | None = None, refine_delta: bool = True, **kw
) -> tuple[ExtrinsicResult, CoarseSync | None]:
    """Coarse δ (unless given) → extrinsic with δ refined jointly (unless `refine_delta=False`)."""
    cs = None
    if delta_s is None:
        cs = coarse_sync(obs, rel)
        delta_s = cs.delta_s
    res = solve_extrinsic(problem(obs, rel), delta_s, refine_delta=refine_delta, frame_ok=obs.ok, **kw)
    return res, cs
