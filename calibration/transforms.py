"""Calibration's JSON form of a transform, and the per-pose error its reports give.

The geometry itself (4×4 stacks, quaternions, rotation angles) is `coquad.geometry`.
"""

from __future__ import annotations

import math

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import make_T, matrix_to_quat_xyzw, quats_xyzw_to_matrices, rotation_angles_rad


class TransformJSONError(CoquadError):
    """A transform in a calibration JSON file that is malformed."""


def pose_errors(T_est: np.ndarray, T_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pose translation difference (m) and rotation angle (rad) between two pose stacks,
    as the calibration residuals are reported (docs/CALIBRATION.md, Conventions)."""
    T_est, T_ref = np.asarray(T_est, dtype=np.float64), np.asarray(T_ref, dtype=np.float64)
    dt = np.linalg.norm(T_est[..., :3, 3] - T_ref[..., :3, 3], axis=-1)
    return dt, rotation_angles_rad(np.swapaxes(T_est[..., :3, :3], -1, -2) @ T_ref[..., :3, :3])


def T_to_json(T: np.ndarray) -> dict:
    """`{"translation": [..] (m), "rotation_xyzw": [..] (w ≥ 0), "matrix": 4×4}` of one transform."""
    T = np.asarray(T, dtype=np.float64)
    return {
        "translation": [float(v) for v in T[:3, 3]],
        "rotation_xyzw": [float(v) for v in matrix_to_quat_xyzw(T[:3, :3])],
        "matrix": T.tolist(),
    }


def T_from_json(obj: dict, where: str) -> np.ndarray:
    """Inverse of `T_to_json` (the translation + quaternion are authoritative, the matrix is not read)."""
    if not isinstance(obj, dict) or "translation" not in obj or "rotation_xyzw" not in obj:
        raise TransformJSONError(f"{where}: a transform needs 'translation' and 'rotation_xyzw'")
    vals = {}
    for k, n in (("translation", 3), ("rotation_xyzw", 4)):
        v = obj[k]
        # numbers only: numpy would take "abc" → error, True → 1.0 and ragged lists → objects
        if not (
            isinstance(v, list)
            and len(v) == n
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        ):
            raise TransformJSONError(f"{where}: {k} must be {n} finite numbers")
        vals[k] = np.asarray(v, dtype=np.float64)
    p, q = vals["translation"], vals["rotation_xyzw"]
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-5:
        raise TransformJSONError(f"{where}: rotation_xyzw is not a unit quaternion (norm {n:.6g})")
    return make_T(quats_xyzw_to_matrices(q / n), p)
