"""Vectorised rigid-transform helpers on stacks of 4×4 matrices (`T_a_b[i]` maps b into a).

coquad.geometry's SE3 is the typed single-pose object; calibration works on hundreds of poses per
call inside optimisers, so here poses are plain `(N, 4, 4)` float64 arrays.
"""

from __future__ import annotations

import numpy as np


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """`(…, 4, 4)` from rotations `(…, 3, 3)` and translations `(…, 3)`."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms `(…, 4, 4)`: `[Rᵀ, −Rᵀt]`."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_T(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def T_from_rvec_t(rvec: np.ndarray, t: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return make_T(Rotation.from_rotvec(np.asarray(rvec, dtype=np.float64)).as_matrix(), t)


def rvec_t_from_T(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=np.float64)
    return Rotation.from_matrix(T[..., :3, :3]).as_rotvec(), T[..., :3, 3].copy()


def T_from_quat_xyzw(p: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return make_T(Rotation.from_quat(np.asarray(q_xyzw, dtype=np.float64)).as_matrix(), p)


def quat_xyzw_from_T(T: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) with w ≥ 0, as coquad writes them."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(T, dtype=np.float64)[..., :3, :3]).as_quat()
    return np.where(q[..., 3:4] < 0, -q, q)


def rotation_angle_rad(R: np.ndarray) -> np.ndarray:
    """Geodesic angle of rotations `(…, 3, 3)`, robust near 0 and π (atan2 of sin and cos parts)."""
    R = np.asarray(R, dtype=np.float64)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.linalg.norm(w, axis=-1) / 2.0
    return np.arctan2(s, c)


def pose_errors(T_est: np.ndarray, T_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pose translation difference (m) and rotation angle (rad) between two pose stacks."""
    dt = np.linalg.norm(np.asarray(T_est)[..., :3, 3] - np.asarray(T_ref)[..., :3, 3], axis=-1)
    dR = np.swapaxes(np.asarray(T_est)[..., :3, :3], -1, -2) @ np.asarray(T_ref)[..., :3, :3]
    return dt, rotation_angle_rad(dR)


def T_to_json(T: np.ndarray) -> dict:
    """`{"translation": [..] (m), "rotation_xyzw": [..], "matrix": 4×4}` of one transform."""
    T = np.asarray(T, dtype=np.float64)
    return {
        "translation": [float(v) for v in T[:3, 3]],
        "rotation_xyzw": [float(v) for v in quat_xyzw_from_T(T)],
        "matrix": T.tolist(),
    }


def T_from_json(obj: dict, where: str) -> np.ndarray:
    """Inverse of `T_to_json` (the translation + quaternion are authoritative)."""
    from coquad.errors import CoquadError

    try:
        p = np.asarray(obj["translation"], dtype=np.float64)
        q = np.asarray(obj["rotation_xyzw"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise CoquadError(f"{where}: a transform needs 'translation' and 'rotation_xyzw'") from None
    if p.shape != (3,) or q.shape != (4,) or not np.all(np.isfinite(p)) or not np.all(np.isfinite(q)):
        raise CoquadError(f"{where}: translation must be 3 numbers and rotation_xyzw 4 numbers")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-5:
        raise CoquadError(f"{where}: rotation_xyzw is not a unit quaternion (norm {n:.6g})")
    return T_from_quat_xyzw(p, q / n)
