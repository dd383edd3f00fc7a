"""Clock offset δ between camera and MoCap, `t_mocap = t_camera + δ`, and the trigger check.

Two stages (docs/CALIBRATION.md, Method 2; cf. Kalibr `findTimeshiftCameraImuPrior`, Kimera
`CrossCorrTimeAligner`): coarse cross-correlation of angular speeds (`coarse_offset`), then a
1-D refinement on pose consistency (`refine_delta`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import rotation_angles_rad

#: Below this spread of ‖ω‖ (std over the overlap) the offset is not observable.
MIN_SPEED_STD_DEG_S = 2.0
#: Below this peak correlation the camera and MoCap speeds are unrelated (ETH real data: ~0.5).
MIN_PEAK = 0.3
#: The peak must exceed the best r outside its lobe by this much (ETH real data: 0.17–0.2).
MIN_MARGIN = 0.1


class SyncError(CoquadError):
    """A clock offset that cannot be found (no motion, no overlap, flat correlation)."""


def speed_from_rotations(
    stamps: np.ndarray, R: np.ndarray, max_step_s: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """‖ω‖ (rad/s) between consecutive rotations, at the interval midpoints; intervals longer
    than `max_step_s` (default 1.5 × the median period: dropped frames) are skipped."""
    t = np.asarray(stamps, dtype=np.float64)
    dt = np.diff(t)
    if max_step_s is None:
        max_step_s = 1.5 * float(np.median(dt))
    ang = rotation_angles_rad(np.swapaxes(R[:-1], 1, 2) @ R[1:])
    ok = (dt > 0) & (dt <= max_step_s)
    return (0.5 * (t[:-1] + t[1:]))[ok], (ang[ok] / dt[ok])


def speed_from_gyro(stamps: np.ndarray, gyro: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """‖mean ω over a window h‖: the gyro counterpart of a finite-difference rotation over h."""
    t = np.asarray(stamps, dtype=np.float64)
    c = np.vstack([np.zeros(3), np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) * np.diff(t)[:, None], axis=0)])
    lo = np.interp(t - h / 2, t, c[:, 0]), np.interp(t - h / 2, t, c[:, 1]), np.interp(t - h / 2, t, c[:, 2])
    hi = np.interp(t + h / 2, t, c[:, 0]), np.interp(t + h / 2, t, c[:, 1]), np.interp(t + h / 2, t, c[:, 2])
    mean = (np.stack(hi, -1) - np.stack(lo, -1)) / h
    ok = (t - h / 2 >= t[0]) & (t + h / 2 <= t[-1])
    return t[ok], np.linalg.norm(mean[ok], axis=1)


def speed_from_mocap(interp, grid: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """‖ω‖ of a MoCap pose function over the same baseline h as the camera, at `grid` times;
    returns the values and a validity mask (both ends valid)."""
    T0, ok0 = interp(grid - h / 2)
    T1, ok1 = interp(grid + h / 2)
    ang = rotation_angles_rad(np.swapaxes(T0[:, :3, :3], 1, 2) @ T1[:, :3, :3])
    return ang / h, ok0 & ok1


def _ncc_all_lags(a: np.ndarray, ma: np.ndarray, b: np.ndarray, mb: np.ndarray, min_overlap: int):
    """Pearson r of a[k] vs b[k + lag] over the samples both mark valid, for every lag
    (−(len(a)−1) … len(b)−1), by FFT correlation of the masked sums."""
    from scipy.signal import fftconvolve

    a = np.where(ma, a, 0.0)
    b = np.where(mb, b, 0.0)
    fa, fb = ma.astype(float), mb.astype(float)

    def corr(x, y):  # c[lag] = Σ_k x[k] y[k + lag]
        return fftconvolve(y, x[::-1], mode="full")

    n = corr(fa, fb)
    sa, sb = corr(a, fb), corr(fa, b)
    saa, sbb = corr(a * a, fb), corr(fa, b * b)
    sab = corr(a, b)
    lags = np.arange(-(len(a) - 1), len(b))
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = sab - sa * sb / n
        va = saa - sa * sa / n
        vb = sbb - sb * sb / n
        r = cov / np.sqrt(va * vb)
    r[(n < min_overlap) | ~np.isfinite(r)] = np.nan
    return lags, r, n


@dataclass
class CoarseSync:
    delta_s: float
    ncc_peak: float
    second_peak: float
    std_s: float  # from the peak curvature
    lags_s: np.ndarray  # the correlation curve (δ values)
    ncc: np.ndarray
    grid_s: float
    traces: dict = field(default_factory=dict)  # aligned traces for the report plot

    @property
    def confidence(self) -> float:
        """Margin of the peak over the best value outside the main lobe, in [0, 1]."""
        if not math.isfinite(self.second_peak):
            return float(max(0.0, self.ncc_peak))
        return float(np.clip(self.ncc_peak - max(self.second_peak, 0.0), 0.0, 1.0))

    def to_json(self) -> dict:
        return {
            "delta_s": self.delta_s,
            "ncc_peak": self.ncc_peak,
            "second_peak": self.second_peak,
            "confidence": self.confidence,
            "std_s": self.std_s,
            "grid_s": self.grid_s,
        }


def coarse_offset(
    t_cam: np.ndarray,
    w_cam: np.ndarray,
    mocap_speed,
    mocap_span: tuple[float, float],
    h: float,
    grid_s: float = 0.002,
    max_lag_s: float | None = None,
    smooth_s: float = 0.05,
    min_overlap_frac: float = 0.5,
) -> CoarseSync:
    """δ maximising NCC(‖ω_cam‖(t), ‖ω_mocap‖(t + δ)), the coarse stage.

    Normalised cross-correlation (Pearson r per lag over the overlap, computed with FFTs and
    running sums) of angular-speed norms on a common grid (default 2 ms), parabolic sub-sample
    peak. Both sides use the same finite-difference baseline h (one camera period), so they are
    low-passed alike and the peak is unbiased: camera ‖ω‖ from consecutive PnP rotations (or from
    the IMU gyro, box-filtered over h), MoCap ‖ω‖ from `T_B_C` SLERP-sampled h/2 either side of
    each grid time. ‖ω‖ of `T_P_O` and of `T_B_C` are identical by construction (body-frame
    rates of `Y⁻¹ A X` and of A differ by a constant rotation). Confidence: the peak r, the best
    r outside the main lobe, their margin, and the curvature-based standard deviation of the peak.

    `mocap_speed(grid) -> (values, valid)`; `mocap_span` the MoCap time span; `max_lag_s` bounds
    |δ − (mocap start − camera start)| search only when given (default: every lag with at least
    `min_overlap_frac` of the camera signal overlapping, so clocks hours apart are still found).
    """
    from scipy.ndimage import gaussian_filter1d

    t_cam = np.asarray(t_cam, dtype=np.float64)
    if t_cam.size < 10:
        raise SyncError(f"only {t_cam.size} camera angular-speed samples (need ≥ 10)")
    gc = np.arange(t_cam[0], t_cam[-1], grid_s)
    a = np.interp(gc, t_cam, w_cam)
    # grid points farther than 1.5 periods from a camera sample are holes, not data
    near = np.minimum(
        np.abs(gc - t_cam[np.clip(np.searchsorted(t_cam, gc), 0, t_cam.size - 1)]),
        np.abs(gc - t_cam[np.clip(np.searchsorted(t_cam, gc) - 1, 0, t_cam.size - 1)]),
    )
    ma = near <= 1.5 * h
    gm = np.arange(mocap_span[0] + h, mocap_span[1] - h, grid_s)
    if gm.size < 10:  # too short for one finite difference over h either side
        raise SyncError(
            f"the MoCap recording spans {mocap_span[1] - mocap_span[0]:.3f} s: too short for an angular speed "
            f"over one camera period ({h * 1e3:.1f} ms)"
        )
    b, mb = mocap_speed(gm)
    if smooth_s > 0:
        a = gaussian_filter1d(a, smooth_s / grid_s)
        b = gaussian_filter1d(np.where(mb, b, np.interp(gm, gm[mb], b[mb]) if mb.any() else 0.0), smooth_s / grid_s)
    sd_a = float(np.degrees(np.std(a[ma]))) if ma.any() else 0.0
    if sd_a < MIN_SPEED_STD_DEG_S:
        raise SyncError(
            f"the camera hardly changes its rotation speed (std {sd_a:.2f}°/s < "
            f"{MIN_SPEED_STD_DEG_S}°/s): the clock offset is not observable; move the camera "
            "with varying, brisk rotations"
        )
    min_ov = int(min_overlap_frac * ma.sum())
    lags, r, _ = _ncc_all_lags(a, ma, b, mb, max(min_ov, 10))
    deltas = gm[0] - gc[0] + lags * grid_s
    if max_lag_s is not None:
        r = np.where(np.abs(deltas) <= max_lag_s, r, np.nan)
    if not np.any(np.isfinite(r)):
        raise SyncError(
            "camera and MoCap recordings do not overlap enough in time for any offset "
            f"(camera {t_cam[0]:.3f}–{t_cam[-1]:.3f} s, MoCap {mocap_span[0]:.3f}–{mocap_span[1]:.3f} s)"
        )
    k = int(np.nanargmax(r))
    peak = float(r[k])
    if peak < MIN_PEAK:
        raise SyncError(
            f"no correlation peak (best r = {peak:.2f} < {MIN_PEAK}): the clock offset is not "
            "observable — is the camera moving, and are the recordings of the same motion?"
        )
    off = 0.0
    std = math.inf
    if 0 < k < len(r) - 1 and np.isfinite(r[k - 1]) and np.isfinite(r[k + 1]):
        y0, y1, y2 = r[k - 1], r[k], r[k + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            off = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5))
            # r ≈ peak − ½ c (δ−δ*)²: width where r drops by 1 % of the peak
            c = -den / grid_s**2
            std = float(math.sqrt(2 * 0.01 * max(peak, 1e-6) / c))
    delta = float(deltas[k] + off * grid_s)
    # second peak: best r outside the main lobe (where r first falls below half the peak)
    lobe = np.zeros(len(r), bool)
    i = k
    while i > 0 and np.isfinite(r[i]) and r[i] > 0.5 * peak:
        i -= 1
    j = k
    while j < len(r) - 1 and np.isfinite(r[j]) and r[j] > 0.5 * peak:
        j += 1
    lobe[i : j + 1] = True
    rest = r[~lobe & np.isfinite(r)]
    second = float(rest.max()) if rest.size else float("nan")
    if math.isfinite(second) and peak - second < MIN_MARGIN:
        raise SyncError(
            f"the correlation peak does not stand out (r = {peak:.2f}, elsewhere {second:.2f}): the "
            "clock offset is not observable — move the camera with varying, brisk rotations"
        )
    # keep the curve around the peak for the report (±0.5 s)
    win = np.abs(deltas - delta) <= 0.5
    bb = np.interp(gc + delta, gm, b)
    traces = {"t": gc[::5] - gc[0], "camera": a[::5], "mocap_aligned": bb[::5]}
    return CoarseSync(delta, peak, second, std, deltas[win], r[win], grid_s, traces)


def camera_speed_from_poses(
    stamps: np.ndarray, T_P_O: np.ndarray, ok: np.ndarray, max_speed_rad_s: float = 10.0
) -> tuple[np.ndarray, np.ndarray]:
    """‖ω‖ from consecutive PnP rotations. A flipped board pose gives two huge finite
    differences (180° in one period), so speeds over `max_speed_rad_s` (570°/s, beyond
    hand-held motion) are dropped. No median filter: a filter on one side only biases the peak."""
    t = np.asarray(stamps)[ok]
    tm, w = speed_from_rotations(t, T_P_O[ok][:, :3, :3])
    keep = w <= max_speed_rad_s
    return tm[keep], w[keep]


def refine_delta(prob, *a, **kw) -> dict:
    """The fine stage (`_refine_delta`), run with one BLAS thread."""
    from calibration.extrinsic import single_thread_blas

    return single_thread_blas(_refine_delta)(prob, *a, **kw)


def _refine_delta(
    prob,
    delta0: float,
    frames: np.ndarray | None = None,
    X: np.ndarray | None = None,
    Y: np.ndarray | None = None,
    window_s: float = 0.02,
    frame_ok: np.ndarray | None = None,
) -> dict:
    """Stage 2: δ minimising the Huber pose-consistency cost on [δ0 − w, δ0 + w] (Brent).

    `prob` is an `extrinsic.Problem`. With X, Y None they are re-solved (SHAH) at every δ,
    so a wrong coarse δ does not bias the extrinsic that judges it.
    """
    from scipy.optimize import minimize_scalar

    from calibration.extrinsic import consistency, solve_linear

    A0, ok0 = prob.A_at(delta0)
    lo, hi = delta0 - window_s, delta0 + window_s
    okl, _ = prob.A_at(lo)[1], None
    okh = prob.A_at(hi)[1]
    ok = ok0 & okl & okh & (frame_ok if frame_ok is not None else True)
    fr = np.nonzero(ok)[0] if frames is None else np.asarray([f for f in frames if ok[f]])
    if len(fr) < 5:
        raise SyncError(f"only {len(fr)} frames usable around δ = {delta0 * 1e3:.1f} ms")
    B = prob.B[fr]
    Xf, Yf = (X, Y) if X is not None and Y is not None else solve_linear(A0[fr], B, "shah")
    dt, dr = consistency(A0[fr], B, Xf, Yf)
    s_t = max(1.4826 * float(np.median(dt)), 1e-6)
    s_r = max(1.4826 * float(np.median(dr)), 1e-7)

    def huber(z, k=1.5):
        a = np.abs(z)
        return np.where(a <= k, 0.5 * a * a, k * (a - 0.5 * k))

    def cost(d):
        A = prob.A_at(d)[0][fr]
        if X is None or Y is None:
            Xd, Yd = solve_linear(A, B, "shah")
        else:
            Xd, Yd = X, Y
        et, er = consistency(A, B, Xd, Yd)
        return float(np.sum(huber(et / s_t) + huber(er / s_r)))

    res = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-7})
    d = float(res.x)
    curve_d = np.linspace(lo, hi, 41)
    curve = np.array([cost(x) for x in curve_d])
    at_edge = min(d - lo, hi - d) < 0.05 * window_s
    # the fine stage finds the best δ near the coarse one even when that is a false peak; a
    # right δ leaves most frames consistent with one X, a wrong one few (extrinsic.MIN_INLIER_FRACTION)
    from calibration.extrinsic import MIN_INLIER_FRACTION, ransac

    A = prob.A_at(d)[0][fr]
    if X is None or Y is None:
        inl = ransac(A, B, np.random.default_rng(0)).inliers
    else:
        et, er = consistency(A, B, X, Y)
        inl = (et < 0.02) & (er < math.radians(2.0))
    if inl.mean() < MIN_INLIER_FRACTION:
        raise SyncError(
            f"only {int(inl.sum())} of {len(fr)} frames agree on one extrinsic at δ = {d * 1e3:.1f} ms "
            f"(need ≥ {MIN_INLIER_FRACTION:.0%}): the correlation peak is probably a false one — bound the "
            "search (--max-lag-ms), or record longer with brisk rotations about several axes"
        )
    return {
        "delta_s": d,
        "cost": float(res.fun),
        "frames": int(len(fr)),
        "consistent_frames": int(inl.sum()),
        "at_window_edge": bool(at_edge),
        "curve_delta_s": curve_d,
        "curve_cost": curve,
    }


# --------------------------------------------------------------------------- trigger check


@dataclass
class TriggerCheck:
    residuals_s: np.ndarray  # t_cam_event + δ − t_mocap_event, per matched event
    matched: list[tuple[float, float]]
    unmatched_camera: list[float]
    frame_period_s: float

    @property
    def max_abs_s(self) -> float:
        return float(np.max(np.abs(self.residuals_s))) if self.residuals_s.size else math.nan

    @property
    def passed(self) -> bool:
        return bool(self.residuals_s.size) and self.max_abs_s < self.frame_period_s

    def to_json(self) -> dict:
        r = self.residuals_s
        return {
            "events": int(r.size),
            "residuals_ms": (1e3 * r).tolist(),
            "mean_ms": float(1e3 * r.mean()) if r.size else None,
            "max_abs_ms": float(1e3 * self.max_abs_s) if r.size else None,
            "frame_period_ms": 1e3 * self.frame_period_s,
            "passed": self.passed,
            "unmatched_camera_events": self.unmatched_camera,
        }


def trigger_check(
    t_camera_events: np.ndarray, t_mocap_events: np.ndarray, delta_s: float, frame_period_s: float = 1 / 30
) -> TriggerCheck:
    """The paper's visual-trigger check (docs/CALIBRATION.md, Trigger check): each camera event (e.g. an LED onset seen
    in the images) is matched to the nearest MoCap event after correction; residual =
    `t_cam + δ − t_mocap`; passes when every |residual| is below one frame period (33 ms)."""
    tc = np.sort(np.asarray(t_camera_events, dtype=np.float64))
    tm = np.sort(np.asarray(t_mocap_events, dtype=np.float64))
    if tc.size == 0 or tm.size == 0:
        raise SyncError("the trigger check needs at least one event seen by each system")
    res, matched, lost = [], [], []
    for t in tc:
        k = int(np.argmin(np.abs(tm - (t + delta_s))))
        r = t + delta_s - tm[k]
        if abs(r) > 0.5:  # farther than half a second: not the same event
            lost.append(float(t))
            continue
        res.append(r)
        matched.append((float(t), float(tm[k])))
    return TriggerCheck(np.asarray(res), matched, lost, float(frame_period_s))


def detect_onsets(
    stamps: np.ndarray, signal: np.ndarray, threshold: float | None = None, min_separation_s: float = 0.5
) -> np.ndarray:
    """Rising-edge times of a 1-D signal (mean LED-patch brightness per frame, or a marker's
    height): first sample over `threshold` (default halfway between the 5th and 95th
    percentiles) after being below it, linearly interpolated between samples."""
    t = np.asarray(stamps, dtype=np.float64)
    s = np.asarray(signal, dtype=np.float64)
    thr = threshold if threshold is not None else 0.5 * (np.percentile(s, 5) + np.percentile(s, 95))
    up = np.nonzero((s[:-1] < thr) & (s[1:] >= thr))[0]
    out = []
    for k in up:
        tk = t[k] + (thr - s[k]) / (s[k + 1] - s[k]) * (t[k + 1] - t[k])
        if not out or tk - out[-1] >= min_separation_s:
            out.append(float(tk))
    return np.asarray(out)
