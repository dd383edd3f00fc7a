"""The one geometry kernel: quaternions (both orders), rotations, 4×4 stacks, pinhole projection
and depth back-projection, Sim(3) / SE(3), Umeyama alignment, angle errors.

Conventions (docs/FORMAT.md §1): `T_a_b` maps points of frame b into frame a, `x_a = T_a_b x_b`;
a camera pose `T_W_C` is camera-to-world. A Sim(3) `S = (s, R, t)` acts as `x_a = s R x_b + t`
and is written to JSON as `{"scale": s, "rotation_xyzw": [x, y, z, w], "translation": [..]}`.

Quaternions come in two orders and every name says which: **x, y, z, w** is scipy's, TUM's and
every coquad file's; **w, x, y, z** is MuJoCo's, COLMAP's and the Gaussian maps'. Both are
Hamilton quaternions, `R(q1 ⊗ q2) = R(q1) R(q2)`. Every package uses these functions; the
differentiable torch versions live in `methods/corefgs/rasterizer.py` under the same names.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from coquad import limits
from coquad.errors import CoquadError

#: A unit quaternion may be off by this much in norm (JSON rounding); it is renormalised.
QUAT_NORM_TOL = 1e-5
#: ``R^T R`` may differ from the identity by this much (max abs entry) for a rotation.
ORTHO_TOL = 1e-5


class GeometryError(CoquadError):
    """A transform, rotation or point set that is malformed or degenerate."""


# --------------------------------------------------------------------------- quaternions


def xyzw_to_wxyz(q_xyzw: Any) -> np.ndarray:
    """Reorder quaternions (…, 4) from x, y, z, w to w, x, y, z."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def wxyz_to_xyzw(q_wxyz: Any) -> np.ndarray:
    """Reorder quaternions (…, 4) from w, x, y, z to x, y, z, w."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def quat_xyzw_to_matrix(q_xyzw: Any) -> np.ndarray:
    """Rotation matrix of a unit quaternion in x, y, z, w order (renormalised within tolerance)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise GeometryError(f"a quaternion needs 4 finite numbers (x, y, z, w), got {q_xyzw!r}")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > QUAT_NORM_TOL:
        raise GeometryError(f"rotation_xyzw is not a unit quaternion (norm {n:.6g})")
    return quats_xyzw_to_matrices(q / n)


def quats_xyzw_to_matrices(q_xyzw: Any) -> np.ndarray:
    """Rotation matrices (…, 3, 3) of unit quaternions (…, 4) in x, y, z, w order (unchecked).

    Written out in numpy rather than through scipy's Rotation: importing scipy.spatial costs
    ~0.8 s, which `coquad evaluate` would pay at every start for a ten-term formula.
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quats_wxyz_to_matrices(q_wxyz: Any, normalise: bool = False) -> np.ndarray:
    """Rotation matrices (…, 3, 3) of quaternions (…, 4) in w, x, y, z order.

    With `normalise`, each quaternion is divided by its norm first (a quaternion of any length
    then gives a rotation); without, it must already be a unit quaternion.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    if normalise:
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return quats_xyzw_to_matrices(wxyz_to_xyzw(q))


def matrix_to_quat_xyzw(R: Any) -> np.ndarray:
    """Unit quaternions (…, 4) in x, y, z, w order of rotation matrices (…, 3, 3), with w ≥ 0
    (the canonical sign of the pair ±q)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def matrix_to_quat_wxyz(R: Any) -> np.ndarray:
    """Unit quaternions (…, 4) in w, x, y, z order of rotation matrices (…, 3, 3), with w ≥ 0."""
    return xyzw_to_wxyz(matrix_to_quat_xyzw(R))


def quat_multiply_wxyz(q1: Any, q2: Any) -> np.ndarray:
    """Hamilton product q1 ⊗ q2 of quaternions (…, 4) in w, x, y, z order, broadcasting:
    R(q1 ⊗ q2) = R(q1) R(q2) (apply q2 first)."""
    q1 = np.asarray(q1, dtype=np.float64) if not isinstance(q1, np.ndarray) else q1
    q2 = np.asarray(q2, dtype=np.float64) if not isinstance(q2, np.ndarray) else q2
    w1, v1 = q1[..., :1], q1[..., 1:]
    w2, v2 = q2[..., :1], q2[..., 1:]
    w = w1 * w2 - np.sum(v1 * v2, axis=-1, keepdims=True)
    v = w1 * v2 + w2 * v1 + np.cross(v1, v2)
    return np.concatenate([w, v], axis=-1)


def quat_multiply_xyzw(q1: Any, q2: Any) -> np.ndarray:
    """Hamilton product q1 ⊗ q2 of quaternions (…, 4) in x, y, z, w order (see quat_multiply_wxyz)."""
    return wxyz_to_xyzw(quat_multiply_wxyz(xyzw_to_wxyz(q1), xyzw_to_wxyz(q2)))


def axis_angle_to_quat_wxyz(axis: Any, angle_rad: Any) -> np.ndarray:
    """Unit quaternions (…, 4), w, x, y, z, of rotations by `angle_rad` about `axis` (…, 3)
    (the axis need not be unit): (cos θ/2, sin θ/2 · a)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle_rad, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * a], axis=-1)


def quats_wxyz_z_to(directions: Any) -> np.ndarray:
    """Unit quaternions (M, 4), w, x, y, z, of the shortest rotations taking the z axis onto the
    unit vectors `directions` (M, 3): q ∝ (1 + z·n, z × n); for n = −z, a half-turn about x."""
    n = np.asarray(directions, dtype=np.float64)
    q = np.stack([1.0 + n[:, 2], -n[:, 1], n[:, 0], np.zeros(len(n))], axis=1)
    anti = q[:, 0] < 1e-6
    q[anti] = [0.0, 1.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# --------------------------------------------------------------------------- rotations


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

    This is the scale removal of docs/METRICS.md §2: feeding `sR` directly into the angle formula
    lets the clip hide rotation errors whenever s > 1.
    """
    sR = np.asarray(sR, dtype=np.float64)
    det = float(np.linalg.det(sR))
    if not math.isfinite(det) or det <= 0:
        raise GeometryError(f"the 3×3 block has determinant {det:.6g}; a similarity needs > 0")
    s = det ** (1.0 / 3.0)
    return s, project_to_so3(sR / s)


def rotation_angles_rad(R: Any) -> np.ndarray:
    """Geodesic angles (…) of rotations (…, 3, 3) in radians: ``arccos(clip((tr R − 1) / 2, −1, 1))``.

    The one rotation-angle formula of coquad (docs/METRICS.md §2), the metric's and calibration's.
    Resolution: ~2e-8 rad (1e-6°) near 0, from the rounding of the trace.
    """
    R = np.asarray(R, dtype=np.float64)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def rotation_angles_between_rad(R_a: Any, R_b: Any) -> np.ndarray:
    """Geodesic angles (…) in radians between rotations R_a and R_b (…, 3, 3), broadcasting:
    the angle of R_aᵀ R_b by the formula of `rotation_angles_rad`, with tr(R_aᵀ R_b) summed as
    Σ_ij R_a,ij R_b,ij (no product is formed, so one set against many costs one pass)."""
    c = (np.einsum("...ij,...ij->...", np.asarray(R_a, dtype=np.float64), np.asarray(R_b, dtype=np.float64)) - 1) / 2
    return np.arccos(np.clip(c, -1.0, 1.0))


def rotation_angle_deg(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """Geodesic angle between two rotations in degrees (docs/METRICS.md §2).

    ``arccos(clip((tr(R_estᵀ R_gt) − 1) / 2, −1, 1))``, the GaussReg / NoPoSplat formula (the same
    as `rotation_angles_rad`, for one pair). Both inputs must be rotations; strip a scale first
    with `split_scaled_rotation`.
    """
    c = (np.trace(np.asarray(R_est).T @ np.asarray(R_gt)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, float(c)))))


def direction_angle_deg(v_est: np.ndarray, v_gt: np.ndarray) -> float:
    """Angle between two vectors in degrees, in [0°, 180°], not folded (docs/METRICS.md §2).

    Raises GeometryError for a zero vector: the direction is undefined and no epsilon is added.
    """
    a = np.asarray(v_est, dtype=np.float64)
    b = np.asarray(v_gt, dtype=np.float64)
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na == 0.0 or nb == 0.0 or not (math.isfinite(na) and math.isfinite(nb)):
        raise GeometryError("a translation direction is undefined for a zero or non-finite vector")
    # atan2(|a×b|, a·b): the same angle as arccos of the cosine, without its ~1e-6° floor
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


def rotvec_to_matrix(rotvec: Any) -> np.ndarray:
    """Rotation matrices (…, 3, 3) of rotation vectors (…, 3) (axis × angle in radians)."""
    from scipy.spatial.transform import Rotation

    r = np.asarray(rotvec, dtype=np.float64)
    return Rotation.from_rotvec(r.reshape(-1, 3)).as_matrix().reshape(r.shape[:-1] + (3, 3))


def matrix_to_rotvec(R: Any) -> np.ndarray:
    """Rotation vectors (…, 3) of rotation matrices (…, 3, 3)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation drawn uniformly from SO(3) with the given generator (never the global RNG)."""
    from scipy.spatial.transform import Rotation

    return Rotation.random(random_state=rng).as_matrix()


def axis_angle_rotation(axis: Any, angle_deg: float) -> np.ndarray:
    """The rotation matrix of `angle_deg` degrees about `axis` (any length)."""
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(a / np.linalg.norm(a) * math.radians(angle_deg)).as_matrix()


# --------------------------------------------------------------------------- 4×4 stacks


def make_T(R: Any, t: Any) -> np.ndarray:
    """Homogeneous transforms (…, 4, 4) from rotations (…, 3, 3) and translations (…, 3)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_T(T: Any) -> np.ndarray:
    """Inverses of rigid transforms (…, 4, 4): ``[Rᵀ, −Rᵀ t]``."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_T(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def transform_points(T: Any, points: Any) -> np.ndarray:
    """Points (…, N, 3) mapped by 4×4 transforms (…, 4, 4) (rigid or similarity): ``A p + t``."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ np.swapaxes(T[..., :3, :3], -1, -2) + T[..., None, :3, 3]


# --------------------------------------------------------------------------- pinhole cameras


def project_points(K: Any, p_C: Any, distortion: Any = None) -> np.ndarray:
    """Pixel coordinates (…, 2) of points (…, 3) in the OpenCV camera frame (x right, y down,
    z forward), OpenCV pixel centres (docs/FORMAT.md §1).

    `distortion`: OpenCV's k1 k2 p1 p2 k3 (fewer values are padded with zeros); None or zeros
    project through `K` alone. Points behind the camera are not filtered (the caller decides).
    """
    K = np.asarray(K, dtype=np.float64)
    p = np.asarray(p_C, dtype=np.float64)
    d = None if distortion is None else np.r_[np.asarray(distortion, dtype=np.float64).ravel(), np.zeros(5)][:5]
    if d is None or not np.any(d):
        uvw = p @ K.T
        return uvw[..., :2] / uvw[..., 2:3]
    x, y = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
    k1, k2, p1, p2, k3 = d
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2**3
    x, y = (x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
    return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], -1)


def unproject(u: Any, v: Any, z: Any, K: Any) -> np.ndarray:
    """Points (…, 3) in the camera frame of pixels (u, v) (OpenCV centres) at z-depth `z`:
    ``z K⁻¹ [u, v, 1]ᵀ`` for a pinhole K without skew. Non-finite depths give non-finite points."""
    K = np.asarray(K, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z * np.ones_like(u)], axis=-1)


def pixel_grid(height: int, width: int, stride: int = 1, offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices (v, u) of every `stride`-th pixel from `offset`, as (h', w') arrays."""
    return np.mgrid[offset:height:stride, offset:width:stride]


def backproject_depth(
    depth_m: np.ndarray,
    K: Any,
    T_F_C: Any = None,
    stride: int = 1,
    offset: int = 0,
    min_depth: float = 0.0,
    max_depth: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """The valid pixels of a z-depth map (metres, NaN / 0 = none) as points in frame F.

    Every `stride`-th pixel from `offset` whose depth is finite and in (min_depth, max_depth] is
    unprojected (`unproject`) and mapped by `T_F_C` (4×4 camera-to-F; None: the camera frame).
    Returns (points (M, 3) float64, pixel indices (M, 2) as rows (v, u)).
    """
    H, W = depth_m.shape
    v, u = pixel_grid(H, W, stride, offset)
    z = depth_m[v, u].astype(np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(z) & (z > min_depth) & (z <= max_depth)
    v, u, z = v[ok], u[ok], z[ok]
    p = unproject(u, v, z, K)
    if T_F_C is not None:
        p = transform_points(T_F_C, p)
    return p, np.stack([v, u], axis=1)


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
    def identity() -> SE3:
        return SE3(np.eye(3), np.zeros(3))

    @staticmethod
    def from_matrix(T: Any) -> SE3:
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise GeometryError("an SE3 matrix must be 4×4 with last row [0, 0, 0, 1]")
        return SE3(T[:3, :3], T[:3, 3])

    @staticmethod
    def from_quat_xyzw(t: Any, q_xyzw: Any) -> SE3:
        return SE3(quat_xyzw_to_matrix(q_xyzw), t)

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R, self.t
        return T

    def quat_xyzw(self) -> np.ndarray:
        return matrix_to_quat_xyzw(self.R)

    def inverse(self) -> SE3:
        return SE3(self.R.T, -self.R.T @ self.t)

    def __matmul__(self, other: SE3) -> SE3:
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
    def identity() -> Sim3:
        return Sim3(1.0, np.eye(3), np.zeros(3))

    @staticmethod
    def from_se3(T: SE3) -> Sim3:
        return Sim3(1.0, T.R, T.t)

    @staticmethod
    def from_matrix(T: Any, tol: float = ORTHO_TOL) -> Sim3:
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

    def inverse(self) -> Sim3:
        s_inv = 1.0 / self.scale
        return Sim3(s_inv, self.R.T, -s_inv * (self.R.T @ self.t))

    def __matmul__(self, other: Sim3 | SE3) -> Sim3:
        """Composition `self ∘ other`: apply `other` first."""
        if isinstance(other, SE3):
            other = Sim3.from_se3(other)
        return Sim3(self.scale * other.scale, self.R @ other.R, self.scale * (self.R @ other.t) + self.t)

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
    def from_json(obj: Any) -> Sim3:
        """From `{"scale", "rotation_xyzw", "translation"}` or `{"matrix": 4×4}` (docs/FORMAT.md §1)."""
        if not isinstance(obj, Mapping):
            raise GeometryError("a Sim(3) must be a JSON object")
        if "matrix" in obj:
            return sim3_from_json_matrix(obj["matrix"])
        missing = [k for k in ("scale", "rotation_xyzw", "translation") if k not in obj]
        if missing:
            raise GeometryError(f"a Sim(3) lacks {', '.join(missing)}")
        s = obj["scale"]
        if isinstance(s, bool) or not isinstance(s, (int, float)):
            raise GeometryError(f"scale must be a number, got {s!r}")
        q = _json_numbers(obj["rotation_xyzw"], 4, "rotation_xyzw")
        t = _json_numbers(obj["translation"], 3, "translation")
        return _bounded(Sim3(_json_scale(s), quat_xyzw_to_matrix(q), t))


def _json_numbers(v: Any, n: int, what: str) -> np.ndarray:
    """`n` finite JSON numbers; strings, booleans and nested lists are refused (numpy would
    quietly turn "1" and true into 1.0)."""
    if not isinstance(v, list) or len(v) != n:
        raise GeometryError(f"{what} must be a list of {n} numbers")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise GeometryError(f"{what} must be a list of {n} numbers, got {v!r:.80}")
    try:
        a = np.array(v, dtype=np.float64)
    except OverflowError:
        raise GeometryError(f"{what}: a number out of range") from None
    if not np.all(np.isfinite(a)):
        raise GeometryError(f"{what} must be finite numbers")
    return a


def _json_scale(s: float) -> float:
    s = float(s)
    if not math.isfinite(s) or s <= 0:
        raise GeometryError(f"scale must be finite and > 0, got {s!r}")
    if not limits.MIN_SCALE <= s <= limits.MAX_SCALE:
        raise GeometryError(f"scale {s!r} is outside [{limits.MIN_SCALE:g}, {limits.MAX_SCALE:g}]")
    return s


def _bounded(T: Sim3) -> Sim3:
    if float(np.max(np.abs(T.t))) > limits.MAX_TRANSLATION_M:
        raise GeometryError(f"translation beyond ±{limits.MAX_TRANSLATION_M:g} m")
    return T


def sim3_from_json_matrix(rows: Any) -> Sim3:
    """A submitted 4×4 `matrix` (a list of 4 lists of 4 numbers), within the limits."""
    if not isinstance(rows, list) or len(rows) != 4:
        raise GeometryError("matrix must be 4 rows of 4 numbers")
    M = np.stack([_json_numbers(r, 4, f"matrix row {i}") for i, r in enumerate(rows)])
    T = Sim3.from_matrix(M)
    _json_scale(T.scale)
    return _bounded(T)


# --------------------------------------------------------------------------- alignment


def umeyama_alignment(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Sim3:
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
    if np.count_nonzero(np.finfo(np.float64).eps * max(1.0, D[0]) < D) < 2:
        raise GeometryError("degenerate point set for alignment (collinear or coincident points)")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    c = float(np.trace(np.diag(D) @ S)) / var_x if with_scale else 1.0
    t = mu_y - c * (R @ mu_x)
    return Sim3(c, R, t)


def umeyama_batched(src: Any, dst: Any, with_scale: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Umeyama's fit (the equations of `umeyama_alignment`) for a batch of point sets at once:
    `src`, `dst` (…, N, 3) → scales (…), rotations (…, 3, 3), translations (…, 3), with
    `dst ≈ s R src + t`; s = 1 unless `with_scale`.

    Unchecked (no degeneracy test) and vectorised, for hypothesis loops such as 3-point RANSAC,
    where most samples are thrown away; a single fit whose result is reported goes through
    `umeyama_alignment`, which checks its input (the metrics use that one, so their numbers do
    not depend on how the batch is reduced).
    """
    x = np.asarray(src, dtype=np.float64)
    y = np.asarray(dst, dtype=np.float64)
    n = x.shape[-2]
    mu_x, mu_y = x.mean(axis=-2), y.mean(axis=-2)
    xc, yc = x - mu_x[..., None, :], y - mu_y[..., None, :]
    U, D, Vt = np.linalg.svd(np.swapaxes(yc, -1, -2) @ xc / n)
    S = np.broadcast_to(np.eye(3), U.shape).copy()
    S[..., 2, 2] = np.where(np.linalg.det(U) * np.linalg.det(Vt) < 0, -1.0, 1.0)
    R = U @ S @ Vt
    if with_scale:
        c = np.sum(D * S[..., [0, 1, 2], [0, 1, 2]], axis=-1) / (np.sum(xc * xc, axis=(-2, -1)) / n)
    else:
        c = np.ones(x.shape[:-2])
    t = mu_y - c[..., None] * np.einsum("...ij,...j->...i", R, mu_x)
    return c, R, t
