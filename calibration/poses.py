"""Reference poses: MoCap interpolated at corrected camera stamps, composed with the extrinsic,
`T_M_O(t_cam) = T_M_C(t_cam + δ) · X` (docs/CALIBRATION.md, Method 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.readers import PoseSeries
from coquad.errors import CoquadError
from coquad.geometry import invert_T, make_T, matrix_to_quat_xyzw

MAX_GAP_S = 0.025


class PosesError(CoquadError):
    """Reference poses that cannot be computed (no overlap, no valid MoCap)."""


# reasons a frame has no reference pose
OK, OUTSIDE, GAP, OCCLUDED = "ok", "outside MoCap span", "MoCap gap", "occluded"


class PoseInterpolator:
    """`T_M_body(t)` from a MoCap series, with a validity flag and a reason per query.

    Rotation by SLERP (scipy `Slerp`, shortest arc), position linearly; never extrapolated. A
    query is invalid when the bracketing MoCap samples are more than `max_gap_s` (25 ms, 2.5
    periods at 100 Hz) apart or either is occluded. The interpolation error at 100 Hz is
    a·dt²/8 ≈ 0.06 mm for 5 m/s², negligible beside the MoCap noise.
    """

    def __init__(self, series: PoseSeries, max_gap_s: float = MAX_GAP_S):
        from scipy.spatial.transform import Rotation, Slerp

        self.series = series
        self.max_gap_s = float(max_gap_s)
        self.t_all = series.stamps
        self.ok_all = series.valid
        v = series.valid
        if v.sum() < 2:
            raise PosesError(f"{series.name}: fewer than 2 valid MoCap samples")
        self.t_v = series.stamps[v]
        self.p_v = series.positions[v]
        self._slerp = Slerp(self.t_v, Rotation.from_quat(series.quats_xyzw[v]))

    def validity(self, t: np.ndarray) -> tuple[np.ndarray, list[str]]:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        ta = self.t_all
        j = np.searchsorted(ta, t, side="right") - 1
        j = np.where(t == ta[-1], len(ta) - 2, j)  # the last sample brackets from the left
        inside = (j >= 0) & (j < len(ta) - 1) & np.isfinite(t)
        jc = np.clip(j, 0, len(ta) - 2)
        gap = (ta[jc + 1] - ta[jc]) > self.max_gap_s + 1e-9
        occl = ~(self.ok_all[jc] & self.ok_all[jc + 1])
        ok = inside & ~gap & ~occl
        why = [OK if o else OUTSIDE if not i else OCCLUDED if c else GAP for o, i, c in zip(ok, inside, occl)]
        return ok, why

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses `(N, 4, 4)` (identity where invalid) and validity `(N,)` at MoCap times t."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        ok, _ = self.validity(t)
        T = np.tile(np.eye(4), (len(t), 1, 1))
        if ok.any():
            tq = np.clip(t[ok], self.t_v[0], self.t_v[-1])
            R = self._slerp(tq).as_matrix()
            p = np.stack([np.interp(tq, self.t_v, self.p_v[:, k]) for k in range(3)], -1)
            T[ok] = make_T(R, p)
        return T, ok


class RelativeMoCap:
    """`T_B_C(t) = T_M_B(t)⁻¹ T_M_C(t)`: the camera body in the board body's frame (relative, so
    the MoCap world frame drops out and the board may move; docs/CALIBRATION.md, Conventions),
    or `T_M_C(t)` when there is no board body (a static, untracked target)."""

    def __init__(self, camera: PoseSeries, board: PoseSeries | None = None, max_gap_s: float = MAX_GAP_S):
        self.cam = PoseInterpolator(camera, max_gap_s)
        self.board = PoseInterpolator(board, max_gap_s) if board is not None else None

    def __call__(self, t_mocap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T_M_C, ok = self.cam(t_mocap)
        if self.board is None:
            return T_M_C, ok
        T_M_B, okb = self.board(t_mocap)
        return invert_T(T_M_B) @ T_M_C, ok & okb

    def validity(self, t_mocap: np.ndarray) -> tuple[np.ndarray, list[str]]:
        ok, why = self.cam.validity(t_mocap)
        if self.board is not None:
            okb, whyb = self.board.validity(t_mocap)
            why = [w if w != OK else (OK if wb == OK else f"board {wb}") for w, wb in zip(why, whyb)]
            ok = ok & okb
        return ok, why


@dataclass
class ReferencePoses:
    stamps: np.ndarray  # camera clock
    T_M_O: np.ndarray  # (N, 4, 4), identity where invalid
    valid: np.ndarray
    reasons: list[str]
    delta_s: float

    def summary(self) -> dict:
        from collections import Counter

        c = Counter(self.reasons)
        return {
            "frames": int(len(self.stamps)),
            "valid": int(self.valid.sum()),
            "invalid": {k: int(v) for k, v in c.items() if k != OK},
            "delta_s": self.delta_s,
        }


def reference_poses(
    camera_body: PoseSeries, stamps_cam: np.ndarray, X_T_C_O: np.ndarray, delta_s: float, max_gap_s: float = MAX_GAP_S
) -> ReferencePoses:
    """Camera (optical-frame) poses `T_M_O = T_M_C(t + δ) · X` in the MoCap world at the camera
    stamps; frames without valid MoCap (see `PoseInterpolator`) are marked invalid, with the reason."""
    interp = PoseInterpolator(camera_body, max_gap_s)
    t = np.asarray(stamps_cam, dtype=np.float64) + float(delta_s)
    _, why = interp.validity(t)
    T_M_C, ok = interp(t)
    if not ok.any():
        lo, hi = camera_body.stamps[0], camera_body.stamps[-1]
        raise PosesError(
            f"no camera frame falls inside the valid MoCap span ({lo:.3f}–{hi:.3f} s) at δ = "
            f"{delta_s * 1000:.1f} ms (camera stamps {t[0] - delta_s:.3f}–{t[-1] - delta_s:.3f} s): "
            "wrong δ or clocks?"
        )
    T = T_M_C @ X_T_C_O
    T[~ok] = np.eye(4)
    return ReferencePoses(np.asarray(stamps_cam, dtype=np.float64), T, ok, why, float(delta_s))


def write_reference_poses(path, ref: ReferencePoses, header: str = "") -> None:
    """TUM file of the valid frames (T_M_O, camera clock stamps) and a `<stem>_validity.csv`."""
    from pathlib import Path

    from coquad.io import Trajectory, atomic_write_text, write_tum

    path = Path(path)
    v = ref.valid
    traj = Trajectory(ref.stamps[v].copy(), ref.T_M_O[v, :3, 3].copy(), matrix_to_quat_xyzw(ref.T_M_O[v, :3, :3]))
    write_tum(
        path,
        traj,
        header=header
        or f"T_M_O: camera optical frame in the MoCap world at camera stamps; "
        f"delta = {ref.delta_s!r} s (t_mocap = t_camera + delta)",
    )
    atomic_write_text(
        path.with_name(path.stem + "_validity.csv"),
        "frame,stamp_camera_s,valid,reason\n"
        + "".join(
            f"{i},{float(t)!r},{int(ok)},{why}\n" for i, (t, ok, why) in enumerate(zip(ref.stamps, v, ref.reasons))
        ),
    )
