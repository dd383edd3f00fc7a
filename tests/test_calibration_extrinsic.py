"""Extrinsic (AX = ZB) and clock offset on synthetic captures with known truth."""

import math

import numpy as np
import pytest

from calibration.boards import BoardError, BoardSpec, detect_board, render_board, render_view, solve_pnp
from calibration.extrinsic import ALL_METHODS, ExtrinsicError, consistency, refine, solve_extrinsic, solve_linear
from calibration.pipeline import calibrate, coarse_sync, observations_from_detections, problem
from calibration.poses import RelativeMoCap
from calibration.simulate import SimConfig, make_capture, synthetic_detections
from calibration.transforms import pose_errors
from coquad.geometry import invert_T, make_T, project_points, transform_points


def _setup(cfg, noise_px, seed=1):
    cap = make_capture(cfg)
    cam = cap.cameras["A"]
    dets = synthetic_detections(cap, "A", noise_px, np.random.default_rng(seed))
    obs = observations_from_detections(cam.stamps, dets, cam.K, min_ambiguity=1.0)
    rel = RelativeMoCap(cap.mocap["CamA"], cap.mocap["Board"])
    return cap, cam, obs, rel


NOISE_FREE = dict(
    mocap_hz=1000.0, mocap_noise_mm=0.0, mocap_noise_deg=0.0, dropout_rate=0.0, occlusions=0, stamp_jitter_s=0.0
)


@pytest.fixture(scope="module")
def noise_free():
    # MoCap at 1 kHz: SLERP between samples is then exact to ~1e-7 m (a·dt²/8), below the 1e-6 bar
    return _setup(SimConfig(seed=3, duration_s=6, delta_s=0.0373, **NOISE_FREE), 0.0)


@pytest.mark.parametrize("method", ALL_METHODS)
def test_noise_free_linear_solvers_exact(noise_free, method):
    cap, cam, obs, rel = noise_free
    A, ok = rel(obs.stamps + cam.delta_s)
    f = np.nonzero(ok & obs.ok)[0]
    X, Y = solve_linear(A[f], obs.B[f], method)
    for est, true in ((X, cam.X), (Y, cap.Y)):
        dt, dr = pose_errors(est, true)
        assert dt < 1e-6 and dr < 1e-6, (method, dt, dr)


@pytest.mark.parametrize("residual", ["pose", "reprojection"])
def test_noise_free_full_pipeline_recovers_X_Y_delta(noise_free, residual):
    cap, cam, obs, rel = noise_free
    res, cs = calibrate(obs, rel, residual=residual)  # δ from cross-correlation, then refined jointly
    assert abs(cs.delta_s - cam.delta_s) < 2e-3
    assert abs(res.delta_s - cam.delta_s) < 1e-6
    for est, true in ((res.X, cam.X), (res.Y, cap.Y)):
        dt, dr = pose_errors(est, true)
        assert dt < 1e-6 and dr < 1e-6


def test_opencv_mapping_direction(noise_free):
    """Guards the #1 user error (inverted transforms): swapping the inputs must not fit."""
    cap, cam, obs, rel = noise_free
    A, ok = rel(obs.stamps + cam.delta_s)
    f = np.nonzero(ok & obs.ok)[0]
    X, Y = solve_linear(A[f], obs.B[f], "shah")
    dt, _ = consistency(A[f], obs.B[f], X, Y)
    assert dt.max() < 1e-6
    Xw, Yw = solve_linear(invert_T(A[f]), obs.B[f], "shah")
    assert np.median(consistency(invert_T(A[f]), obs.B[f], Xw, Yw)[0]) > 1e-3


@pytest.fixture(scope="module")
def noisy():
    # 0.3 px corners, 0.5 mm / 0.1° MoCap per axis, dropouts, occlusions, 5 % frames flipped
    return [_setup(SimConfig(seed=s, duration_s=10, corrupt_fraction=0.05), 0.3, seed=s) for s in (0, 1)]


def test_noisy_robust_meets_tolerances_and_beats_plain_ls(noisy):
    for _cap, cam, obs, rel in noisy:
        assert len(cam.corrupted) >= 10
        res, cs = calibrate(obs, rel)
        dt, dr = pose_errors(res.X, cam.X)
        assert dt < 2e-3 and math.degrees(dr) < 0.1, (dt, math.degrees(dr))
        assert abs(res.delta_s - cam.delta_s) < 1e-3
        # every flipped frame that had MoCap is rejected
        used = set(res.frames[res.used].tolist())
        assert not used & set(cam.corrupted.tolist())
        plain = solve_extrinsic(
            problem(obs, rel), cs.delta_s, robust=False, use_ransac=False, refine_delta=True, frame_ok=obs.ok
        )
        pt, pr = pose_errors(plain.X, cam.X)
        assert pt > 5 * dt and pt > 3e-3, (pt, dt)


def test_degenerate_single_axis_motion_refused():
    cap, cam, obs, rel = _setup(SimConfig(seed=0, duration_s=6, single_axis=True, delta_s=0.0), 0.2)
    with pytest.raises(ExtrinsicError, match="one axis only") as e:
        solve_extrinsic(problem(obs, rel), 0.0, frame_ok=obs.ok)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("delta", [-0.08, -0.0123, 0.0, 0.0373, 0.15])
def test_coarse_sync_sign_and_accuracy(delta):
    cap, cam, obs, rel = _setup(SimConfig(seed=5, duration_s=10, delta_s=delta), 0.3)
    cs = coarse_sync(obs, rel)
    assert abs(cs.delta_s - delta) < 2e-3, (cs.delta_s, delta)
    assert cs.ncc_peak > 0.9 and cs.confidence > 0.2


def test_sync_clocks_hours_apart():
    cap, cam, obs, rel = _setup(SimConfig(seed=6, duration_s=10, delta_s=0.02), 0.3)
    obs.stamps = obs.stamps + 7200.0  # camera clock two hours ahead: δ = 0.02 − 7200 s
    cs = coarse_sync(obs, rel)
    assert abs(cs.delta_s - (0.02 - 7200.0)) < 3e-3


def test_static_camera_sync_refused():
    from calibration.sync import SyncError

    cap, cam, obs, rel = _setup(SimConfig(seed=2, duration_s=6, motion_scale=0.0), 0.1)
    with pytest.raises(SyncError, match="not observable"):
        coarse_sync(obs, rel)


def test_refine_delta_1d(noisy):
    from calibration.sync import refine_delta

    cap, cam, obs, rel = noisy[0]
    r = refine_delta(problem(obs, rel), cam.delta_s + 0.006, frame_ok=obs.ok)
    assert abs(r["delta_s"] - cam.delta_s) < 1.5e-3 and not r["at_window_edge"]


def test_trigger_check():
    from calibration.sync import detect_onsets, trigger_check

    tc = np.array([1.0, 3.0, 5.5])
    ok = trigger_check(tc, tc + 0.040 + np.array([0.01, -0.012, 0.02]), 0.040)
    assert ok.passed and ok.max_abs_s == pytest.approx(0.02)
    bad = trigger_check(tc, tc + 0.040 + np.array([0.0, 0.05, 0.0]), 0.040)
    assert not bad.passed and bad.max_abs_s == pytest.approx(0.05)
    t = np.arange(0, 5, 1 / 30)
    sig = ((t > 1.01) & (t < 1.5)) | (t > 3.02)
    on = detect_onsets(t, sig.astype(float))
    assert len(on) == 2 and abs(on[0] - 1.01) < 1 / 30 and abs(on[1] - 3.02) < 1 / 30


@pytest.mark.parametrize("spec", [BoardSpec("chessboard", 10, 7, 0.03), BoardSpec("charuco", 7, 5, 0.04, 0.03)])
def test_rendered_board_detection_order_and_pnp(spec):
    """Rendered views, both chessboard detectors: corners sub-pixel, the corner order always the
    pattern's (the 180° ambiguity resolved from the colouring), PnP within 1 mm / 0.1°."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    img, S = render_board(spec)
    K = np.array([[690.0, 0, 479.5], [0, 690, 269.5], [0, 0, 1]])
    x0, y0, x1, y1 = spec.outline_m()
    found = 0
    for _k in range(6):
        R = Rotation.from_rotvec(rng.normal(0, 0.3, 3) + [0, 0, rng.choice([0, math.pi])]).as_matrix()
        t = -R @ [(x0 + x1) / 2, (y0 + y1) / 2, 0] + [0, 0, rng.uniform(0.5, 0.7)]
        T = make_T(R, t)
        view = render_view(img, S, K, T, 960, 540, rng)
        for det_name in ("sb", "sb-exhaustive", "classic") if spec.kind == "chessboard" else ("sb",):
            d = detect_board(view, spec, det_name)
            if d is None:
                continue
            found += 1
            err = np.linalg.norm(d.image_points - project_points(K, transform_points(T, d.object_points)), axis=1)
            assert err.mean() < 0.2, (det_name, err.mean())
            p = solve_pnp(d, K)
            dt, dr = pose_errors(p.T_O_P, T)
            assert p.ok and dt < 1e-3 and math.degrees(dr) < (0.1 if spec.kind == "chessboard" else 0.3)
    assert found >= 6


def test_refine_rejects_bad_residual_kind(noise_free):
    cap, cam, obs, rel = noise_free
    with pytest.raises(ExtrinsicError, match="residual must be"):
        refine(problem(obs, rel), np.nonzero(obs.ok)[0][:10], cam.X, cap.Y, cam.delta_s, residual="nope")


def test_fast_path_matches_the_exhaustive_detector_and_keeps_small_frames_whole():
    """The default chessboard path (coarse SB at 480 px, cornerSubPix at full size) against the
    truth and against the exhaustive detector, at 960×540 and at 320×240 (no downscaling)."""
    spec = BoardSpec("chessboard", 10, 7, 0.04)
    img, S = render_board(spec)
    rng = np.random.default_rng(5)
    x0, y0, x1, y1 = spec.outline_m()
    for w, h, f, z in ((960, 540, 690.0, 0.7), (320, 240, 230.0, 0.7)):
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
        T = make_T(np.eye(3), [-(x0 + x1) / 2, -(y0 + y1) / 2, z])
        view = render_view(img, S, K, T, w, h, rng, supersample=4)
        truth = project_points(K, transform_points(T, spec.object_points()))
        fast = detect_board(view, spec, "sb")
        slow = detect_board(view, spec, "sb-exhaustive")
        assert fast is not None and slow is not None
        e_fast = np.sqrt(np.mean(np.sum((fast.image_points - truth) ** 2, axis=1)))
        e_slow = np.sqrt(np.mean(np.sum((slow.image_points - truth) ** 2, axis=1)))
        assert e_fast < 0.15 and e_fast < 1.5 * e_slow + 0.02, (w, e_fast, e_slow)
    with pytest.raises(BoardError, match="sb, sb-exhaustive, classic"):
        detect_board(view, spec, "fast")
