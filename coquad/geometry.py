"""Rigid and similarity transforms, quaternions (xyzw), Umeyama alignment, angle errors.

Conventions (DESIGN §2): `T_a_b` maps points of frame b into frame a, `x_a = T_a_b x_b`; a
camera pose `T_W_C` is camera-to-world. A Sim(3) `S = (s, R, t)` acts as `x_a = s R x_b + t`
and is written to JSON as `{"scale": s, "rotation_xyzw": [x, y, z, w], "translation": [..]}`.
Quaternions are always x, y, z, w (scipy's and TUM's order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from coquad.errors import CoquadError

#: A unit quaternion may be off by this much in norm (JSON rounding); it is renormalised.
QUAT_NORM_TOL = 1e-5
#: ``R^T R`` may differ from the identity by this much (max abs entry) for a rotation.
ORTHO_TOL = 1e-5


class GeometryError(CoquadError):
    """A transform, rotation or point set that is malformed or degenerate."""


# --------------------------------------------------------------------------- rotations


def quat_xyzw_to_matrix(q_xyzw: Any) -> np.ndarray:
    """Rotation matrix of a unit quaternion in x, y, z, w order (renormalised within tolerance)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise GeometryError(f"a quaternion needs 4 finite numbers (x, y, z, w), got {q_xyzw!r}")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > QUAT_NORM_TOL:
        raise GeometryError(f"rotation_xyzw is not a unit quaternion (norm {n:.6g})")
    return quats_xyzw_to_matrices(q / n)


def quats_xyzw_to_matrices(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices (…, 3, 3) of unit quaternions (…, 4) in x, y, z, w order.

    Written out in numpy rather than through scipy's Rotation: importing scipy.spatial costs
    ~0.8 s, which `coquad evaluate` would pay at every start for a ten-term formula.
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, with w >= 0 for a canonical sign."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    return -q if q[3] < 0 else q


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation to a 3×3 matrix in the Frobenius norm (polar decomposition by SVD)."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def is_rotation(R: np.ndarray, tol: float = ORTHO_TOL) -> bool:
    """True when R is 3×3, finite, orthonormal within `tol` and has determinant +1."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.max(np.abs(R.T @ R - np.eye(3))) <= tol and np.linalg.det(R) > 0)


def split_scaled_rotation(sR: np.ndarray) -> tuple[float, np.ndarray]:
    """Split a scaled rotation `sR` into `(s, R)`: s = det(sR)^(1/3), R = polar(sR / s).

    This is the scale removal of DESIGN §5: feeding `sR` directly into the angle formula lets the
    clip hide rotation errors whenever s > 1 (metrics.md §2.5).
    """
    sR = np.asarray(sR, dtype=np.float64)
    det = float(np.linalg.det(sR))
    if not math.isfinite(det) or det <= 0:
        raise GeometryError(f"the 3×3 block has determinant {det:.6g}; a similarity needs > 0")
    s = det ** (1.0 / 3.0)
    return s, project_to_so3(sR / s)


def rotation_angle_deg(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """Geodesic angle between two rotations in degrees (DESIGN §5).

    ``arccos(clip((tr(R_estᵀ R_gt) − 1) / 2, −1, 1))``, the GaussReg / NoPoSplat formula.
    Both inputs must be rotations; strip a scale first with `split_scaled_rotation`.
    """
    c = (np.trace(np.asarray(R_est).T @ np.asarray(R_gt)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, float(c)))))


def direction_angle_deg(v_est: np.ndarray, v_gt: np.ndarray) -> float:
    """Angle between two vectors in degrees, in [0°, 180°], not folded (metrics.md §2.4).

    Raises GeometryError for a zero vector: the direction is undefined and no epsilon is added.
    """
    a = np.asarray(v_est, dtype=np.float64)
    b = np.asarray(v_gt, dtype=np.float64)
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na == 0.0 or nb == 0.0 or not (math.isfinite(na) and math.isfinite(nb)):
        raise GeometryError("a translation direction is undefined for a zero or non-finite vector")
    # atan2(|a×b|, a·b): the same angle as arccos of the cosine, without its ~1e-6° floor
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


# --------------------------------------------------------------------------- transforms


def _vec3(x: Any, what: str) -> np.ndarray:
    v = np.asarray(x, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise GeometryError(f"{what} needs 3 finite numbers, got {x!r}")
    return v


@dataclass(frozen=True, eq=False)
class SE3:
    """A rigid transform `x_a = R x_b + t` (use names like `T_W_C` for instances)."""

    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64)
        if not is_rotation(R):
            raise GeometryError("SE3 needs an orthonormal 3×3 rotation with determinant +1")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", _vec3(self.t, "a translation"))

    @staticmethod
    def identity() -> "SE3":
        return SE3(np.eye(3), np.zeros(3))

    @staticmethod
    def from_matrix(T: Any) -> "SE3":
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise GeometryError("an SE3 matrix must be 4×4 with last row [0, 0, 0, 1]")
        return SE3(T[:3, :3], T[:3, 3])

    @staticmethod
    def from_quat_xyzw(t: Any, q_xyzw: Any) -> "SE3":
        return SE3(quat_xyzw_to_matrix(q_xyzw), t)

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R, self.t
        return T

    def quat_xyzw(self) -> np.ndarray:
        return matrix_to_quat_xyzw(self.R)

    def inverse(self) -> "SE3":
        return SE3(self.R.T, -self.R.T @ self.t)

    def __matmul__(self, other: "SE3") -> "SE3":
        if isinstance(other, Sim3):
            return Sim3.from_se3(self) @ other  # type: ignore[return-value]
        return SE3(self.R @ other.R, self.R @ other.t + self.t)

    def apply(self, points: Any) -> np.ndarray:
        """Map points (…, 3) from frame b into frame a."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.R.T + self.t


@dataclass(frozen=True, eq=False)
class Sim3:
    """A similarity `x_a = s R x_b + t` with s > 0 (e.g. `T_B_to_A`, `S_W_LA`)."""

    scale: float
    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        s = float(self.scale)
        if not math.isfinite(s) or s <= 0:
            raise GeometryError(f"a Sim(3) scale must be finite and > 0, got {self.scale!r}")
        R = np.asarray(self.R, dtype=np.float64)
        if not is_rotation(R):
            raise GeometryError("Sim3 needs an orthonormal 3×3 rotation with determinant +1")
        object.__setattr__(self, "scale", s)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", _vec3(self.t, "a translation"))

    @staticmethod
    def identity() -> "Sim3":
        return Sim3(1.0, np.eye(3), np.zeros(3))

    @staticmethod
    def from_se3(T: SE3) -> "Sim3":
        return Sim3(1.0, T.R, T.t)

    @staticmethod
    def from_matrix(T: Any, tol: float = ORTHO_TOL) -> "Sim3":
        """From a 4×4 `[[sR, t], [0, 1]]`; refuses a block that is not a scaled rotation."""
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise GeometryError("a Sim(3) matrix must be a finite 4×4 array")
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise GeometryError("a Sim(3) matrix must have last row [0, 0, 0, 1]")
        s, R = split_scaled_rotation(T[:3, :3])
        if np.max(np.abs(T[:3, :3] / s - R)) > tol:
            raise GeometryError("the 3×3 block is not a scaled rotation (non-orthonormal)")
        return Sim3(s, R, T[:3, 3])

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.scale * self.R, self.t
        return T

    def inverse(self) -> "Sim3":
        s_inv = 1.0 / self.scale
        return Sim3(s_inv, self.R.T, -s_inv * (self.R.T @ self.t))

    def __matmul__(self, other: "Sim3 | SE3") -> "Sim3":
        """Composition `self ∘ other`: apply `other` first."""
        if isinstance(other, SE3):
            other = Sim3.from_se3(other)
        return Sim3(
            self.scale * other.scale, self.R @ other.R, self.scale * (self.R @ other.t) + self.t
        )

    def apply(self, points: Any) -> np.ndarray:
        """Map points (…, 3) from frame b into frame a: `s R x + t`."""
        p = np.asarray(points, dtype=np.float64)
        return self.scale * (p @ self.R.T) + self.t

    def apply_to_pose(self, T_b_C: SE3) -> SE3:
        """A camera pose in frame b expressed in frame a (centre mapped, orientation rotated).

        The camera frame keeps metric size, so the result is rigid: `R_a = R R_b`,
        `c_a = s R c_b + t`.
        """
        return SE3(self.R @ T_b_C.R, self.apply(T_b_C.t))

    def to_json(self) -> dict:
        return {
            "scale": float(self.scale),
            "rotation_xyzw": [float(v) for v in matrix_to_quat_xyzw(self.R)],
            "translation": [float(v) for v in self.t],
        }

    @staticmethod
    def from_json(obj: Any) -> "Sim3":
        """From `{"scale", "rotation_xyzw", "translation"}` or `{"matrix": 4×4}` (DESIGN §2)."""
        if not isinstance(obj, Mapping):
            raise GeometryError("a Sim(3) must be a JSON object")
        if "matrix" in obj:
            return Sim3.from_matrix(obj["matrix"])
        missing = [k for k in ("scale", "rotation_xyzw", "translation") if k not in obj]
        if missing:
            raise GeometryError(f"a Sim(3) lacks {', '.join(missing)}")
        s = obj["scale"]
        if isinstance(s, bool) or not isinstance(s, (int, float)):
            raise GeometryError(f"scale must be a number, got {s!r}")
        if not math.isfinite(float(s)) or float(s) <= 0:
            raise GeometryError(f"scale must be finite and > 0, got {s!r}")
        try:
            q = np.asarray(obj["rotation_xyzw"], dtype=np.float64)
            t = np.asarray(obj["translation"], dtype=np.float64)
        except (TypeError, ValueError):
            raise GeometryError("rotation_xyzw and translation must be lists of numbers") from None
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise GeometryError("translation must be 3 finite numbers")
        return Sim3(float(s), quat_xyzw_to_matrix(q), t)


# --------------------------------------------------------------------------- alignment


def umeyama_alignment(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = True
) -> Sim3:
    """Least-squares similarity (or rigid) transform mapping `src` onto `dst` (both N×3).

    Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", TPAMI 1991: means and variance (eqs. 34–36, population 1/n), cross-covariance
    Σ = (1/n) Σ (y − μ_y)(x − μ_x)ᵀ (eq. 38), SVD Σ = U D Vᵀ with S = diag(1, 1, −1) when
    det(U) det(V) < 0 (eq. 39), R = U S Vᵀ (eq. 40), c = tr(D S) / σ_x² (eq. 42),
    t = μ_y − c R μ_x (eq. 41). Minimises Σ‖y_i − (c R x_i + t)‖² with x = estimate and
    y = reference, the same direction as evo's `-a -s`. With `with_scale=False`, c = 1.
    """
    x = np.asarray(src, dtype=np.float64)
    y = np.asarray(dst, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape != y.shape:
        raise GeometryError(f"alignment needs two N×3 arrays of equal shape, got {x.shape}, {y.shape}")
    n = x.shape[0]
    if n < 3 or not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise GeometryError("alignment needs at least 3 finite point pairs")
    mu_x, mu_y = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mu_x, y - mu_y
    var_x = float(np.sum(xc * xc)) / n
    cov = yc.T @ xc / n
    U, D, Vt = np.linalg.svd(cov)
    if np.count_nonzero(D > np.finfo(np.float64).eps * max(1.0, D[0])) < 2:
        raise GeometryError("degenerate point set for alignment (collinear or coincident points)")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    c = float(np.trace(np.diag(D) @ S)) / var_x if with_scale else 1.0
    t = mu_y - c * (R @ mu_x)
    return Sim3(c, R, t)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation drawn uniformly from SO(3) with the given generator (never the global RNG)."""
    from scipy.spatial.transform import Rotation

    return Rotation.random(random_state=rng).as_matrix()


def axis_angle_rotation(axis: Any, angle_deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(a / np.linalg.norm(a) * math.radians(angle_deg)).as_matrix()
