"""Camera-to-marker extrinsic `X = T_C_O` and board-pattern-to-board-body `Y = T_B_P` from
AX = ZB, `A_i X = Y B_i` per synchronised frame (docs/CALIBRATION.md, Conventions): the
excitation check, OpenCV's linear solvers, RANSAC, robust refinement and the residual report
(`solve_extrinsic` runs them in order; the OpenCV argument mapping is at `solve_linear`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calibration.boards import Detection
from calibration.transforms import T_to_json, pose_errors
from coquad.errors import CoquadError
from coquad.geometry import (
    invert_T,
    make_T,
    matrix_to_rotvec,
    project_points,
    project_to_so3,
    rotation_angles_rad,
    rotvec_to_matrix,
    transform_points,
)

RWHE_METHODS = ("shah", "li")
HANDEYE_METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")
ALL_METHODS = RWHE_METHODS + HANDEYE_METHODS
#: how far the joint refinement may move δ from its start without frames losing their MoCap
DELTA_MARGIN_S = 0.03
#: RANSAC must find at least this fraction of the frames consistent with one X. Measured on
#: 3–6 s synthetic captures (5 % corrupt frames allowed for): a right δ gives 69–99 % inliers, a
#: wrong coarse-sync peak (δ off by 0.7–3 s) 7–45 %, and then a result 30–120 mm off.
MIN_INLIER_FRACTION = 0.5


class ExtrinsicError(CoquadError):
    """An extrinsic problem that cannot be solved: too few frames, degenerate motion, no inliers."""


def single_thread_blas(fn):
    """Run `fn` with one BLAS thread: the small SVDs of least_squares are ~200× slower when
    OpenBLAS threads contend for a busy CPU (measured: 0.16 s vs 0.8 ms for 2100×13)."""
    import functools

    @functools.wraps(fn)
    def wrapper(*a, **kw):
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            return fn(*a, **kw)
        with threadpool_limits(1, user_api="blas"):
            return fn(*a, **kw)

    return wrapper


# --------------------------------------------------------------------------- excitation


def excitation(A: np.ndarray, B: np.ndarray, min_angle_deg: float = 5.0) -> dict:
    """Spread of the relative-rotation axes of the camera motion (OpenCV doc: ≥ 2 motions with
    non-parallel axes are needed). Uses pairs of frames ≥ `min_angle_deg` apart; returns the
    largest pairwise angle, the pair count and `axis_spread` = the second singular value of the
    stacked unit axes / √n (0 for one axis only, ~0.58 for isotropic axes)."""
    n = len(A)
    idx = np.arange(n)
    step = max(1, n // 60)
    sel = idx[::step]
    axes, angles = [], []
    for k, i in enumerate(sel):
        j = sel[k + 1 :]
        if j.size == 0:
            break
        Rrel = np.swapaxes(A[i, :3, :3], -1, -2)[None] @ A[j, :3, :3]
        ang = rotation_angles_rad(Rrel)
        w = matrix_to_rotvec(Rrel)  # only its direction (the rotation axis) is used
        good = ang > math.radians(min_angle_deg)
        if good.any():
            ww = w[good] / np.linalg.norm(w[good], axis=1, keepdims=True)
            axes.append(ww)
            angles.append(ang[good])
    if not axes:
        return {"pairs": 0, "axis_spread": 0.0, "max_angle_deg": 0.0}
    ax = np.concatenate(axes)
    s = np.linalg.svd(ax, compute_uv=False) / math.sqrt(len(ax))
    return {
        "pairs": int(len(ax)),
        "axis_spread": float(s[1]),
        "third_axis": float(s[2]),
        "max_angle_deg": float(np.degrees(np.concatenate(angles).max())),
    }


def check_excitation(A: np.ndarray, B: np.ndarray, min_spread: float = 0.05) -> dict:
    ex = excitation(A, B)
    if ex["pairs"] < 3:
        raise ExtrinsicError(
            f"degenerate motion: the camera barely rotated (largest rotation between frames "
            f"{ex['max_angle_deg']:.1f}°); rotate it ±30° about at least two axes while keeping the board in view"
        )
    if ex["axis_spread"] < min_spread:
        raise ExtrinsicError(
            f"degenerate motion: the camera rotated about one axis only (axis spread "
            f"{ex['axis_spread']:.3f} < {min_spread}); X is not observable — rotate about at least two axes"
        )
    return ex


# --------------------------------------------------------------------------- linear solvers


def _R_t_lists(T: np.ndarray) -> tuple[list, list]:
    return [np.ascontiguousarray(m[:3, :3], dtype=np.float64) for m in T], [
        np.ascontiguousarray(m[:3, 3:4], dtype=np.float64) for m in T
    ]  # (3,1): 5.1 gemm bug


def solve_linear(
    A: np.ndarray, B: np.ndarray, method: str = "shah", max_handeye_frames: int = 60
) -> tuple[np.ndarray, np.ndarray]:
    """X = T_C_O and Y = T_B_P by one OpenCV solver.

    Argument mapping (docs/CALIBRATION.md, OpenCV mapping; exact on noise-free data, tested):
    `calibrateRobotWorldHandEye(R_world2cam=T_O_P, R_base2gripper=T_C_B)` → base2world = `Y⁻¹`,
    gripper2cam = `X⁻¹`; `calibrateHandEye(gripper2base=T_B_C, target2cam=T_O_P)` → cam2gripper = X.
    """
    import cv2

    if len(A) < 3:
        raise ExtrinsicError(f"need at least 3 frames, have {len(A)}")
    T_O_P = invert_T(B)
    if method in RWHE_METHODS:
        flag = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}[method]
        Rw, tw = _R_t_lists(T_O_P)
        Rb, tb = _R_t_lists(invert_T(A))
        R_b2w, t_b2w, R_g2c, t_g2c = cv2.calibrateRobotWorldHandEye(Rw, tw, Rb, tb, method=flag)
        X = invert_T(make_T(R_g2c, np.ravel(t_g2c)))
        Y = invert_T(make_T(R_b2w, np.ravel(t_b2w)))
        return X, Y
    if method in HANDEYE_METHODS:
        if len(A) > max_handeye_frames:
            # OpenCV's hand-eye solvers use every pair of poses (O(n²): 1.7 s for 300 poses);
            # an evenly spaced subset initialises just as well
            sub = np.linspace(0, len(A) - 1, max_handeye_frames).round().astype(int)
            A, B, T_O_P = A[sub], B[sub], T_O_P[sub]
        flag = {
            "tsai": cv2.CALIB_HAND_EYE_TSAI,
            "park": cv2.CALIB_HAND_EYE_PARK,
            "horaud": cv2.CALIB_HAND_EYE_HORAUD,
            "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
            "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
        }[method]
        Ra, ta = _R_t_lists(A)
        Rt, tt = _R_t_lists(T_O_P)
        R_c2g, t_c2g = cv2.calibrateHandEye(Ra, ta, Rt, tt, method=flag)
        X = make_T(R_c2g, np.ravel(t_c2g))
        if not np.all(np.isfinite(X)):
            raise ExtrinsicError(f"{method} returned a non-finite X")
        return X, mean_Y(A, B, X)
    raise ExtrinsicError(f"unknown method {method!r} (one of {', '.join(ALL_METHODS)})")


def mean_Y(A: np.ndarray, B: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Y from X: the chordal L2 mean of `A_i X B_i⁻¹` over frames (rotation by SVD projection)."""
    Ys = A @ X @ invert_T(B)
    return make_T(project_to_so3(Ys[:, :3, :3].sum(0)), np.median(Ys[:, :3, 3], axis=0))


def consistency(A: np.ndarray, B: np.ndarray, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, as the paper reports it (docs/CALIBRATION.md, Conventions): the board pose predicted from the MoCap,
    `X⁻¹ A_i⁻¹ Y = T_O_P`, against the measured one `B_i⁻¹`: distance of the board origin in the
    camera frame (m) and rotation angle (rad)."""
    return pose_errors(invert_T(X)[None] @ invert_T(A) @ Y[None], invert_T(B))


# --------------------------------------------------------------------------- RANSAC


@dataclass
class RansacResult:
    inliers: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    iterations: int


def ransac(
    A: np.ndarray,
    B: np.ndarray,
    rng: np.random.Generator,
    thresh_m: float = 0.02,
    thresh_deg: float = 2.0,
    iterations: int = 200,
    method: str = "shah",
) -> RansacResult:
    """RANSAC over 3-frame samples (Fischler & Bolles 1981); inliers by pose consistency
    (ETH hand_eye_calibration defaults: 20 mm, 1–2°). Samples whose rotations are within 5°
    of each other are redrawn (they do not constrain X)."""
    n = len(A)
    best = None
    thr_r = math.radians(thresh_deg)
    it = 0
    for it in range(1, iterations + 1):
        s = rng.choice(n, 3, replace=False)
        d01 = rotation_angles_rad(A[s[0], :3, :3].T @ A[s[1], :3, :3])
        d02 = rotation_angles_rad(A[s[0], :3, :3].T @ A[s[2], :3, :3])
        if min(d01, d02) < math.radians(5):
            continue
        try:
            X, Y = solve_linear(A[s], B[s], method)
        except Exception:  # cv2.error on a degenerate sample: draw another
            continue
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            continue
        dt, dr = consistency(A, B, X, Y)
        inl = (dt < thresh_m) & (dr < thr_r)
        score = (int(inl.sum()), -float(np.median(dt[inl])) if inl.any() else 0.0)
        if best is None or score > best[0]:
            best = (score, inl, X, Y)
            frac = inl.mean()
            # standard adaptive stop: P(all-inlier sample) ≥ 99.9 %
            if frac > 0 and it >= 20 and (1 - frac**3) ** it < 1e-3:
                break
    if best is None or best[0][0] < 3:
        raise ExtrinsicError(
            "RANSAC found no consistent set of 3 frames: check the body names, the clock "
            "offset and that the board is the tracked one"
        )
    return RansacResult(best[1], best[2], best[3], it)


# --------------------------------------------------------------------------- refinement


@dataclass
class Problem:
    """What the refinement sees: camera stamps, measured board poses, MoCap and the corners."""

    stamps: np.ndarray  # camera clock (N,)
    B: np.ndarray  # T_P_O per frame (N, 4, 4)
    mocap: object  # RelativeMoCap (callable t_mocap → (T_B_C, valid))
    detections: list[Detection] | None = None
    K: np.ndarray | None = None
    dist: np.ndarray | None = None

    def A_at(self, delta: float) -> tuple[np.ndarray, np.ndarray]:
        return self.mocap(self.stamps + delta)


def _corner_arrays(dets: list[Detection], frames: np.ndarray):
    P, uv, fi = [], [], []
    for k, i in enumerate(frames):
        d = dets[i]
        P.append(d.object_points)
        uv.append(d.image_points)
        fi.append(np.full(len(d.object_points), k))
    return np.concatenate(P), np.concatenate(uv), np.concatenate(fi)


def _pose_residual_parts(B: np.ndarray, Tp: np.ndarray) -> np.ndarray:
    """(N, 6): rotation vector of `B_i⁻¹ Tp_i` and the camera-centre error, both in the optical
    frame O (so the PnP depth error, ≫ the lateral one, is its own component)."""
    E = invert_T(B) @ Tp
    return np.c_[matrix_to_rotvec(E[:, :3, :3]), E[:, :3, 3]]


@single_thread_blas
def refine(
    prob: Problem,
    frames: np.ndarray,
    X0: np.ndarray,
    Y0: np.ndarray,
    delta0: float,
    loss: str = "huber",
    with_delta: bool = False,
    f_scale: float | None = None,
    residual: str = "pose",
) -> dict:
    """Least squares over (X, Y[, δ]) (docs/CALIBRATION.md, Method 3), X and Y as increments on X0, Y0.

    `residual="pose"` (default): per frame, the camera pose predicted from MoCap `Y⁻¹ A_i(δ) X`
    against the measured `B_i`, as 6 components in the optical frame (rotation vector, centre
    error with the depth separate), each divided by its robust scale (1.4826 · MAD at the
    start) — one observation per frame, which is what the MoCap noise is.
    `residual="reprojection"`: board corners projected through the MoCap-predicted board pose
    `X⁻¹ A_i⁻¹ Y` minus the detected corners (px, `f_scale` 1 px). It treats the corners of a
    frame as independent although the MoCap error of a frame moves them together, so with MoCap
    noise above the corner noise it is ~3× less precise (measured: 0.15° vs 0.04° on X).
    `loss`: "huber" / "cauchy" (robust) or "linear" (plain least squares).
    """
    from scipy.optimize import least_squares

    frames = np.asarray(frames)
    corners = residual == "reprojection" and prob.detections is not None and prob.K is not None
    if residual not in ("pose", "reprojection"):
        raise ExtrinsicError(f"residual must be 'pose' or 'reprojection', got {residual!r}")
    if corners:
        P, uv, fi = _corner_arrays(prob.detections, frames)
    B = prob.B[frames]
    A0, _ = prob.A_at(delta0)
    A0 = A0[frames]

    def unpack(p):
        X = X0 @ make_T(rotvec_to_matrix(p[0:3]), p[3:6])
        Y = Y0 @ make_T(rotvec_to_matrix(p[6:9]), p[9:12])
        return X, Y, (delta0 + p[12] if with_delta else delta0)

    cache = {delta0: A0}

    def A_of(delta):
        if delta not in cache:
            if len(cache) > 4:
                cache.clear()
            cache[delta] = prob.A_at(delta)[0][frames]
        return cache[delta]

    if not corners:
        # one robust scale for the rotation and one for the translation (isotropic: the reported
        # residual is the centre distance, and per-axis scales trade it for lateral accuracy)
        e0 = _pose_residual_parts(B, invert_T(Y0)[None] @ A0 @ X0[None])
        s_r = max(1.4826 * float(np.median(np.linalg.norm(e0[:, :3], axis=1))) / math.sqrt(3), 1e-7)
        s_t = max(1.4826 * float(np.median(np.linalg.norm(e0[:, 3:], axis=1))) / math.sqrt(3), 1e-6)
        scale = np.array([s_r] * 3 + [s_t] * 3)

    def resid(p):
        X, Y, d = unpack(p)
        A = A_of(d)
        if corners:
            T_O_P = invert_T(X)[None] @ invert_T(A) @ Y[None]
            pred = project_points(prob.K, transform_points(T_O_P[fi], P[:, None, :]), prob.dist)[:, 0, :]
            return (pred - uv).ravel()
        return (_pose_residual_parts(B, invert_T(Y)[None] @ A @ X[None]) / scale).ravel()

    n_par = 13 if with_delta else 12
    fs = f_scale if f_scale is not None else (1.0 if corners else 1.5)
    res = least_squares(
        resid,
        np.zeros(n_par),
        loss=loss,
        f_scale=fs,
        x_scale="jac",
        method="trf",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=100,
    )
    X, Y, d = unpack(res.x)
    out = {
        "X": X,
        "Y": Y,
        "delta_s": float(d),
        "cost": float(res.cost),
        "nfev": int(res.nfev),
        "residual_kind": "reprojection_px" if corners else "pose_normalised",
    }
    # parameter standard deviations from (JᵀJ)⁻¹ σ² (σ² from the residuals, Gauss–Newton)
    try:
        J = res.jac
        dof = max(1, J.shape[0] - J.shape[1])
        s2 = float(np.sum(res.fun**2)) / dof
        cov = np.linalg.pinv(J.T @ J) * s2
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
        out["std"] = {
            "X_rot_deg": float(np.degrees(np.linalg.norm(sd[0:3]))),
            "X_trans_mm": float(1e3 * np.linalg.norm(sd[3:6])),
            "Y_rot_deg": float(np.degrees(np.linalg.norm(sd[6:9]))),
            "Y_trans_mm": float(1e3 * np.linalg.norm(sd[9:12])),
        }
        if with_delta:
            out["std"]["delta_ms"] = float(1e3 * sd[12])
    except np.linalg.LinAlgError:
        pass
    return out


# --------------------------------------------------------------------------- report


def _stats(v: np.ndarray) -> dict:
    v = np.asarray(v, dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "rms": None, "median": None, "max": None}
    return {
        "mean": float(v.mean()),
        "rms": float(np.sqrt(np.mean(v * v))),
        "median": float(np.median(v)),
        "max": float(v.max()),
    }


def residual_report(
    A: np.ndarray,
    B: np.ndarray,
    X: np.ndarray,
    Y: np.ndarray,
    frames: np.ndarray,
    used: np.ndarray,
    prob: Problem | None = None,
) -> dict:
    """Per-frame and summary residuals: camera pose predicted from MoCap vs measured (mm, deg),
    and the board-corner reprojection RMS (px) when corners are known."""
    dt, dr = consistency(A, B, X, Y)
    per = [
        {"frame": int(f), "trans_mm": float(1e3 * a), "rot_deg": float(math.degrees(b)), "used": bool(u)}
        for f, a, b, u in zip(frames, dt, dr, used)
    ]
    if prob is not None and prob.detections is not None and prob.K is not None:
        T_O_P = invert_T(X)[None] @ invert_T(A) @ Y[None]
        for k, f in enumerate(frames):
            d = prob.detections[f]
            r = project_points(prob.K, transform_points(T_O_P[k], d.object_points), prob.dist) - d.image_points
            per[k]["reproj_rms_px"] = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    u = np.asarray(used, bool)
    summ = {
        "frames": int(len(frames)),
        "used": int(u.sum()),
        "trans_mm": _stats(1e3 * dt[u]),
        "rot_deg": _stats(np.degrees(dr[u])),
        "all_frames": {"trans_mm": _stats(1e3 * dt), "rot_deg": _stats(np.degrees(dr))},
    }
    if per and "reproj_rms_px" in per[0]:
        summ["reproj_px"] = _stats(np.array([p["reproj_rms_px"] for p in per])[u])
    return {"per_frame": per, "summary": summ}


# --------------------------------------------------------------------------- pipeline


@dataclass
class ExtrinsicResult:
    X: np.ndarray  # T_C_O
    Y: np.ndarray  # T_B_P
    delta_s: float
    method: str  # the linear solver that initialised the refinement
    candidates: dict  # method → {trans_mm_median, rot_deg_median}
    report: dict
    excitation: dict
    frames: np.ndarray  # frame indices that had PnP + MoCap
    used: np.ndarray  # bool per entry of `frames`
    refine_info: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "format": "coquad-extrinsic/1",
            "convention": "X = T_C_O maps optical-frame points into the camera marker body; "
            "Y = T_B_P maps board-pattern points into the board marker body; "
            "t_mocap = t_camera + delta_s",
            "X_T_C_O": T_to_json(self.X),
            "Y_T_B_P": T_to_json(self.Y),
            "delta_s": self.delta_s,
            "init_method": self.method,
            "candidates": self.candidates,
            "excitation": self.excitation,
            "refinement": self.refine_info,
            "residuals": self.report["summary"],
            "per_frame": self.report["per_frame"],
            "notes": self.notes,
        }


@single_thread_blas
def solve_extrinsic(
    prob: Problem,
    delta_s: float = 0.0,
    methods: tuple[str, ...] = ALL_METHODS,
    robust: bool = True,
    use_ransac: bool = True,
    refine_delta: bool = False,
    loss: str = "huber",
    seed: int = 0,
    thresh_m: float = 0.02,
    thresh_deg: float = 2.0,
    frame_ok: np.ndarray | None = None,
    residual: str = "pose",
) -> ExtrinsicResult:
    """The whole extrinsic pipeline: excitation check (refuses one-axis motion) → RANSAC over
    3-frame samples with SHAH → every OpenCV linear solver in `methods` on the inliers, the best
    kept by median pose-consistency residual → robust (`loss`) least squares on the `residual`
    (`refine`), with δ when `refine_delta` → 3×MAD frame rejection and one re-run → residual report
    per frame (mm / deg, as the paper reports them). `robust=False, use_ransac=False` gives plain
    least squares over all frames (the comparison the tests make)."""
    A_all, okm = prob.A_at(delta_s)
    if refine_delta:
        # frames must keep their MoCap over the whole range δ may move in, or the cost jumps
        okm = okm & prob.A_at(delta_s - DELTA_MARGIN_S)[1] & prob.A_at(delta_s + DELTA_MARGIN_S)[1]
    frame_ok = okm if frame_ok is None else okm & frame_ok
    ok = frame_ok.copy()
    frames = np.nonzero(ok)[0]
    notes = []
    if len(frames) < 3:
        raise ExtrinsicError(
            f"only {len(frames)} frames have both a board pose and MoCap at "
            f"δ = {delta_s * 1e3:.1f} ms (need ≥ 3): check the clock offset and the body names"
        )
    A, B = A_all[frames], prob.B[frames]
    ex = check_excitation(A, B)
    rng = np.random.default_rng(seed)
    if use_ransac:
        rs = ransac(A, B, rng, thresh_m, thresh_deg)
        inl = rs.inliers
        if inl.mean() < MIN_INLIER_FRACTION:
            raise ExtrinsicError(
                f"only {int(inl.sum())} of {len(inl)} frames agree on one extrinsic (RANSAC, "
                f"{thresh_m * 1e3:.0f} mm / {thresh_deg:g}°; need ≥ {MIN_INLIER_FRACTION:.0%}): the clock offset "
                f"δ = {delta_s * 1e3:.1f} ms is probably wrong — give it (--delta-ms, or --sync from "
                "`coquad calibrate sync --max-lag-ms`), or record longer with brisk rotations about several axes"
            )
        notes.append(f"RANSAC: {int(inl.sum())}/{len(inl)} inlier frames after {rs.iterations} samples")
    else:
        inl = np.ones(len(frames), bool)
    # every linear solver on the inliers; keep the best by median consistency (never trust one:
    # DANIILIDIS fails on the ETH robot-arm set, docs/CALIBRATION.md, Method 3)
    cands = {}
    best = None
    for m in methods:
        try:
            X, Y = solve_linear(A[inl], B[inl], m)
        except Exception as e:  # a solver that fails is reported, the others still run
            cands[m] = {"error": str(e).splitlines()[0][:120]}
            continue
        dt, dr = consistency(A[inl], B[inl], X, Y)
        score = float(np.median(dt)) + 0.01 * float(np.median(np.degrees(dr)))  # 1° ≙ 10 mm
        cands[m] = {"trans_mm_median": float(1e3 * np.median(dt)), "rot_deg_median": float(np.degrees(np.median(dr)))}
        if not np.isfinite(score):
            continue
        if best is None or score < best[0]:
            best = (score, m, X, Y)
    if best is None:
        why = "; ".join(f"{k}: {v.get('error')}" for k, v in cands.items())
        raise ExtrinsicError(f"every linear solver failed: {why}")
    _, method, X, Y = best
    delta = float(delta_s)
    info = {}
    sel = frames[inl]
    if True:  # plain least squares (robust=False) is the comparison path
        r = refine(
            prob, sel, X, Y, delta, loss=loss if robust else "linear", with_delta=refine_delta, residual=residual
        )
        X, Y, delta = r["X"], r["Y"], r["delta_s"]
        info = {k: v for k, v in r.items() if k not in ("X", "Y")}
        if robust:
            # 3×MAD rejection over all frames, then one re-run (docs/CALIBRATION.md, Method 3)
            A2, okm2 = prob.A_at(delta)
            ok2 = okm2 & (np.ones(len(okm2), bool) if frame_ok is None else frame_ok)
            frames = np.nonzero(ok2)[0]
            A, B = A2[frames], prob.B[frames]
            dt, dr = consistency(A, B, X, Y)
            keep = np.ones(len(frames), bool)
            for v in (dt, dr):
                med = np.median(v)
                mad = 1.4826 * np.median(np.abs(v - med))
                keep &= v <= med + 3 * max(mad, 1e-6)
            inl = keep
            r = refine(prob, frames[inl], X, Y, delta, loss=loss, with_delta=refine_delta, residual=residual)
            X, Y, delta = r["X"], r["Y"], r["delta_s"]
            info = {k: v for k, v in r.items() if k not in ("X", "Y")}
            notes.append(f"robust refinement ({loss}); 3×MAD kept {int(inl.sum())}/{len(inl)} frames")
    A, okm = prob.A_at(delta)
    ok = okm & (np.ones(len(okm), bool) if frame_ok is None else frame_ok)
    used_set = set(frames[inl].tolist())
    frames = np.nonzero(ok)[0]
    used = np.array([f in used_set for f in frames])
    rep = residual_report(A[frames], prob.B[frames], X, Y, frames, used, prob)
    info["loss"] = loss if robust else "linear"
    info["ransac"] = bool(use_ransac)
    return ExtrinsicResult(X, Y, delta, method, cands, rep, ex, frames, used, info, notes)
