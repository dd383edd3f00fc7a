"""A differentiable 3D Gaussian splatting rasterizer in plain torch, for CPUs.

Math (docs/METHOD.md §4.1, Inria 3DGS / gsplat conventions):
  * camera frame x right, y down, z forward (OpenCV); μ_c = R_cw μ + t_cw, culled where z < near;
  * EWA splatting (Zwicker et al. 2002; Kerbl et al. 2023 eq. 5): Σ2 = J W Σ Wᵀ Jᵀ + ε I with
    Σ = R S Sᵀ Rᵀ, J the projection Jacobian at the (fov-clamped) mean, ε = 0.3 px² (gsplat eps2d);
  * pixel centres at (i + 0.5, j + 0.5) with u = fx x/z + cx, so a point projects into pixel
    floor(u); d = p − u, α = min(0.99, o·exp(−½ dᵀ Σ2⁻¹ d)), pairs with α < 1/255 skipped;
  * exact front-to-back compositing by camera depth (Kerbl et al. eq. 3): T_k = Π_{j<k}(1 − α_j),
    w_k = α_k T_k, stopping once T_k < 1e-4; colour Σ w c + T_end·bg, alpha 1 − T_end = Σ w,
    expected depth Σ w z / Σ w, median depth the z at which T first drops below 0.5.

Design (docs/METHOD.md §4.2, "packed pairs, exact compositing"): every (pixel, Gaussian) pair
inside a Gaussian's footprint is enumerated (without grad) in bands of rows, pairs with α < 1/255
are dropped, the rest sorted by (pixel, depth rank), pairs behind the early-termination point
(T < 1e-4) dropped too, α recomputed with grad on the kept pairs and composited with a float64
segmented cumulative sum of log(1 − α). Autograd gives the backward.

The footprint is the exact box of the ellipse where α ≥ 1/255, i.e. dᵀΣ2⁻¹d ≤ 2 ln(255·o), so no
pair above the threshold is lost (gsplat's 3σ box would drop some); `max_radius_px` clamps it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from coquad.errors import CoquadError

EPS2D = 0.3  # px², low-pass added to the 2D covariance (gsplat eps2d)
ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
T_MIN = 1e-4  # early termination: pairs whose transmittance is below this are dropped
FOV_CLAMP = 0.3  # the Jacobian is taken at x/z clamped to 1.3× the field of view (gsplat)
#: a band whose candidate pairs exceed this is split in two (bounds memory with big footprints)
MAX_PAIRS_PER_BAND = 8_000_000


class RasterizerError(CoquadError):
    """Bad rasterizer input: shapes, dtypes, non-finite values or an invalid camera."""


# ---------------------------------------------------------------------------- camera


@dataclass
class Camera:
    """A pinhole camera in the rasterizer's convention: pixel centres at (i + 0.5, j + 0.5).

    Intrinsics from a dataset `K` (OpenCV convention, pixel centres at integers) need
    cx + 0.5, cy + 0.5: use `Camera.from_opencv`. `T_cam_world` maps world (map-frame) points
    into the camera (OpenCV axes); it may be a torch tensor that carries grad.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    T_cam_world: Any  # np.ndarray | torch.Tensor, 4×4

    def __post_init__(self) -> None:
        for k in ("fx", "fy", "cx", "cy"):
            v = float(getattr(self, k))
            if not math.isfinite(v):
                raise RasterizerError(f"camera {k} must be finite, got {v}")
            setattr(self, k, v)
        if self.fx <= 0 or self.fy <= 0:
            raise RasterizerError(f"camera focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")
        if int(self.width) != self.width or int(self.height) != self.height or self.width < 1 or self.height < 1:
            raise RasterizerError(f"camera size must be positive integers, got {self.width}×{self.height}")
        self.width, self.height = int(self.width), int(self.height)
        T = self.T_cam_world
        shape = tuple(T.shape) if hasattr(T, "shape") else np.shape(T)
        if shape != (4, 4):
            raise RasterizerError(f"T_cam_world must be 4×4, got shape {shape}")
        if isinstance(T, torch.Tensor):
            finite = bool(torch.isfinite(T.detach()).all())
        else:
            finite = bool(np.isfinite(np.asarray(T, dtype=np.float64)).all())
        if not finite:
            raise RasterizerError("T_cam_world has non-finite entries")
        if not isinstance(T, torch.Tensor):
            self.T_cam_world = np.asarray(T, dtype=np.float64)

    @classmethod
    def from_opencv(cls, K: Any, width: int, height: int, T_cam_world: Any) -> Camera:
        """From a 3×3 K in the dataset's OpenCV convention (pixel centre at integer coordinates)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise RasterizerError(f"K must be 3×3, got {K.shape}")
        return cls(K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, width, height, T_cam_world)

    def scaled(self, factor: float) -> Camera:
        """The same camera rendering at `factor` × the resolution (e.g. 0.25 for 640×480 → 160×120).

        With pixel centres at i + 0.5, image coordinates scale linearly: u' = factor·u, so fx, fy,
        cx, cy are all multiplied by `factor` (no half-pixel shift). The size is rounded to integers.
        """
        f = float(factor)
        if not math.isfinite(f) or f <= 0:
            raise RasterizerError(f"scale factor must be finite and > 0, got {factor!r}")
        w, h = int(round(self.width * f)), int(round(self.height * f))
        if w < 1 or h < 1:
            raise RasterizerError(f"scaling {self.width}×{self.height} by {f} leaves no pixels")
        return Camera(self.fx * f, self.fy * f, self.cx * f, self.cy * f, w, h, self.T_cam_world)

    def T_tensor(self, dtype: torch.dtype) -> torch.Tensor:
        T = self.T_cam_world
        if isinstance(T, torch.Tensor):
            return T.to(dtype)
        return torch.as_tensor(np.asarray(T), dtype=dtype)


@dataclass
class RenderOutput:
    features: torch.Tensor  # (H, W, C) composited features, background added
    depth: torch.Tensor  # (H, W) expected depth Σwz/Σw, 0 where nothing was hit
    alpha: torch.Tensor  # (H, W) accumulated opacity 1 − T_end
    median_depth: torch.Tensor | None  # (H, W) z where T first drops below 0.5 (0 if never); no grad
    n_pairs: int  # pixel–Gaussian pairs composited (α ≥ 1/255, in front of T < 1e-4)


# ---------------------------------------------------------------------------- small math


def quats_wxyz_to_matrices(q: torch.Tensor, normalise: bool = True) -> torch.Tensor:
    """Rotation matrices (…, 3, 3) of quaternions (…, 4) in w, x, y, z order, differentiable
    (`coquad.geometry.quats_wxyz_to_matrices` in torch). Normalised by default, unlike the numpy
    kernel's: the rasterizer's quaternions are optimised and need not stay unit."""
    if normalise:
        q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def quat_multiply_wxyz(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Hamilton product q1 ⊗ q2 (w, x, y, z), broadcasting: R(q1 ⊗ q2) = R(q1) R(q2)
    (`coquad.geometry.quat_multiply_wxyz` in torch)."""
    w1, v1 = q1[..., :1], q1[..., 1:]
    w2, v2 = q2[..., :1], q2[..., 1:]
    v1, v2 = torch.broadcast_tensors(v1, v2)
    w = w1 * w2 - (v1 * v2).sum(-1, keepdim=True)
    v = w1 * v2 + w2 * v1 + torch.linalg.cross(v1, v2, dim=-1)
    return torch.cat([w, v], dim=-1)


def matrix_to_quat_wxyz(R: torch.Tensor) -> torch.Tensor:
    """Unit quaternion (w, x, y, z) of one 3×3 rotation, differentiable (`coquad.geometry.
    matrix_to_quat_wxyz` in torch, for one matrix). Shepperd's method: the branch with the largest
    of 1 ± m00 ± m11 ± m22 (= 4 q_k²) keeps the square root well away from 0. That branch's
    component comes out positive, so w > 0 for every rotation of less than 90° (the numpy kernel
    always gives w ≥ 0); q and −q are the same rotation."""
    m = R
    d = torch.stack(
        [
            1 + m[0, 0] + m[1, 1] + m[2, 2],
            1 + m[0, 0] - m[1, 1] - m[2, 2],
            1 - m[0, 0] + m[1, 1] - m[2, 2],
            1 - m[0, 0] - m[1, 1] + m[2, 2],
        ]
    )
    k = int(torch.argmax(d.detach()))
    r = 2.0 * torch.sqrt(d[k])  # = 4·|q_k|, ≥ 2 because the largest of the four is ≥ 1
    if k == 0:
        q = [r / 4, (m[2, 1] - m[1, 2]) / r, (m[0, 2] - m[2, 0]) / r, (m[1, 0] - m[0, 1]) / r]
    elif k == 1:
        q = [(m[2, 1] - m[1, 2]) / r, r / 4, (m[0, 1] + m[1, 0]) / r, (m[0, 2] + m[2, 0]) / r]
    elif k == 2:
        q = [(m[0, 2] - m[2, 0]) / r, (m[0, 1] + m[1, 0]) / r, r / 4, (m[1, 2] + m[2, 1]) / r]
    else:
        q = [(m[1, 0] - m[0, 1]) / r, (m[0, 2] + m[2, 0]) / r, (m[1, 2] + m[2, 1]) / r, r / 4]
    q = torch.stack(q)
    return q / q.norm()


def _skew(w: torch.Tensor) -> torch.Tensor:
    z = torch.zeros((), dtype=w.dtype, device=w.device)
    return torch.stack([torch.stack([z, -w[2], w[1]]), torch.stack([w[2], z, -w[0]]), torch.stack([-w[1], w[0], z])])


def sim3_exp(
    omega: torch.Tensor, t: torch.Tensor, log_s: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(s, R, t) = (exp(log_s), exp([ω]×), t): the refinement's Sim(3) parametrisation (docs/METHOD.md §4.7).

    The translation is used as is (not the group exponential's V·t), so the three parts stay
    decoupled for Adam. Differentiable in all of omega (3,), t (3,) and log_s ().
    """
    if omega.shape != (3,) or t.shape != (3,) or log_s.numel() != 1:
        raise RasterizerError(
            f"sim3_exp needs omega (3,), t (3,), log_s (); got {tuple(omega.shape)}, "
            f"{tuple(t.shape)}, {tuple(log_s.shape)}"
        )
    return torch.exp(log_s.reshape(())), torch.linalg.matrix_exp(_skew(omega)), t


def transform_gaussians(
    means: torch.Tensor,
    quats_wxyz: torch.Tensor,
    log_scales: torch.Tensor,
    s: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Gaussians moved by the similarity x' = s R x + t, differentiable in s, R, t and the inputs.

    μ' = s R μ + t; q' = q(R) ⊗ q, so R(q') = R R(q); log scales + log s (covariance s² R Σ Rᵀ).
    """
    s = torch.as_tensor(s, dtype=means.dtype).reshape(())
    R = torch.as_tensor(R, dtype=means.dtype)
    t = torch.as_tensor(t, dtype=means.dtype)
    if R.shape != (3, 3) or t.shape != (3,):
        raise RasterizerError(f"transform_gaussians needs R (3, 3) and t (3,), got {tuple(R.shape)}, {tuple(t.shape)}")
    means2 = s * (means @ R.T) + t
    quats2 = quat_multiply_wxyz(matrix_to_quat_wxyz(R)[None], quats_wxyz)
    return means2, quats2, log_scales + torch.log(s)


# ---------------------------------------------------------------------------- checks


def _check_inputs(means, quats_wxyz, log_scales, opacity_logits, features, camera, background, near, band_rows) -> None:
    named = {
        "means": means,
        "quats_wxyz": quats_wxyz,
        "log_scales": log_scales,
        "opacity_logits": opacity_logits,
        "features": features,
    }
    for k, v in named.items():
        if not isinstance(v, torch.Tensor):
            raise RasterizerError(f"{k} must be a torch tensor, got {type(v).__name__}")
        if v.dtype not in (torch.float32, torch.float64):
            raise RasterizerError(f"{k} must be float32 or float64, got {v.dtype}")
    if means.ndim != 2 or means.shape[1] != 3:
        raise RasterizerError(f"means must have shape (N, 3), got {tuple(means.shape)}")
    n = means.shape[0]
    want = {"quats_wxyz": (n, 4), "log_scales": (n, 3), "opacity_logits": (n,)}
    for k, shape in want.items():
        if tuple(named[k].shape) != shape:
            raise RasterizerError(f"{k} must have shape {shape} for N={n}, got {tuple(named[k].shape)}")
    if features.ndim != 2 or features.shape[0] != n or features.shape[1] < 1:
        raise RasterizerError(f"features must have shape (N, C) with N={n}, C ≥ 1, got {tuple(features.shape)}")
    dtypes = {v.dtype for v in named.values()}
    if len(dtypes) != 1:
        raise RasterizerError(f"all per-Gaussian inputs must share one dtype, got {sorted(map(str, dtypes))}")
    for k, v in named.items():
        if not bool(torch.isfinite(v).all()):
            raise RasterizerError(f"{k} has {int((~torch.isfinite(v)).sum())} non-finite values")
    if n and bool((quats_wxyz.detach().norm(dim=1) < 1e-8).any()):
        raise RasterizerError("quats_wxyz has zero-norm quaternions")
    if not isinstance(camera, Camera):
        raise RasterizerError(f"camera must be a rasterizer.Camera, got {type(camera).__name__}")
    if background is not None:
        if not isinstance(background, torch.Tensor) or tuple(background.shape) != (features.shape[1],):
            raise RasterizerError(
                f"background must be a tensor of shape ({features.shape[1]},), got "
                f"{tuple(getattr(background, 'shape', ())) or type(background).__name__}"
            )
        if not bool(torch.isfinite(background).all()):
            raise RasterizerError("background has non-finite values")
    if not (isinstance(near, (int, float)) and math.isfinite(near) and near > 0):
        raise RasterizerError(f"near must be a finite number > 0, got {near!r}")
    if isinstance(band_rows, bool) or not isinstance(band_rows, (int, np.integer)) or band_rows < 1:
        raise RasterizerError(f"band_rows must be a positive integer, got {band_rows!r}")


def _world_to_cam(means: torch.Tensor, camera: Camera) -> tuple[torch.Tensor, torch.Tensor]:
    T = camera.T_tensor(means.dtype)
    R_cw, t_cw = T[:3, :3], T[:3, 3]
    return means @ R_cw.T + t_cw, R_cw


def _jacobian(mc: torch.Tensor, camera: Camera) -> torch.Tensor:
    """(N, 2, 3) Jacobian of the projection at the camera-frame means, with x/z and y/z clamped
    to 1.3× the field of view (gsplat `_persp_proj`) so off-screen Gaussians do not blow up."""
    x, y, z = mc.unbind(-1)
    W, H, fx, fy, cx, cy = camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy
    tan_x, tan_y = 0.5 * W / fx, 0.5 * H / fy
    tx = (x / z).clamp(-(cx / fx + FOV_CLAMP * tan_x), (W - cx) / fx + FOV_CLAMP * tan_x)
    ty = (y / z).clamp(-(cy / fy + FOV_CLAMP * tan_y), (H - cy) / fy + FOV_CLAMP * tan_y)
    zero = torch.zeros_like(z)
    return torch.stack(
        [torch.stack([fx / z, zero, -fx * tx / z], -1), torch.stack([zero, fy / z, -fy * ty / z], -1)], -2
    )


# ---------------------------------------------------------------------------- projection


def _take(x: torch.Tensor, i: torch.Tensor) -> torch.Tensor:
    """x[i] along dim 0 through index_select, several times faster than advanced indexing on CPU."""
    return torch.index_select(x, 0, i)


def _conics(means, quats_wxyz, log_scales, opacity_logits, camera: Camera):
    """(n, 7) differentiable [u, v, A, B, C, opacity, z] of the given Gaussians with the conic
    Q = [[A, B], [B, C]] = Σ2⁻¹ (EWA, Kerbl et al. eq. 5–6), and Σ2's a = Σ2_xx, c = Σ2_yy, det."""
    mc, R_cw = _world_to_cam(means, camera)
    opac = torch.sigmoid(opacity_logits)
    x, y, z = mc.unbind(-1)
    # Σ_cam = (R_cw R_q S)(R_cw R_q S)ᵀ, Kerbl et al. eq. 6, then EWA Σ2 = J Σ_cam Jᵀ + ε I
    M = (R_cw @ quats_wxyz_to_matrices(quats_wxyz)) * torch.exp(log_scales)[:, None, :]
    JM = _jacobian(mc, camera) @ M
    cov2 = JM @ JM.transpose(1, 2)
    a = cov2[:, 0, 0] + EPS2D
    b = cov2[:, 0, 1]
    c = cov2[:, 1, 1] + EPS2D
    det = a * c - b * b
    u = camera.fx * x / z + camera.cx
    v = camera.fy * y / z + camera.cy
    return torch.stack([u, v, c / det, -b / det, a / det, opac, z], dim=1), a, c, det


def _project(means, quats_wxyz, log_scales, opacity_logits, camera: Camera, near: float, max_radius_px: int | None):
    """Project every Gaussian (no grad); keep those in front of `near` whose α ≥ 1/255 footprint
    meets the image, sorted by depth (stable), so that position in the result is the depth rank.

    Returns (idx into the inputs, (n, 6) [u, v, A, B, C, opacity] with the conic
    Q = [[A, B], [B, C]], integer boxes (n, 4) [x0, x1, y0, y1] inclusive)."""
    W, H = camera.width, camera.height
    means, quats_wxyz, log_scales, opacity_logits = (
        x.detach() for x in (means, quats_wxyz, log_scales, opacity_logits)
    )
    # Conservative pre-cull before the covariance algebra, on a bound of the footprint:
    # ‖J‖² ≤ (f/z)²(1 + tx² + ty²) and λmax(Σ) = max scale², so the α ≥ 1/255 box half-width
    # is at most √(τ(‖J‖² s_max² + ε)) with τ = 2 ln(255 o) (see below).
    T_ng = camera.T_tensor(means.dtype).detach()
    md = means @ T_ng[:3, :3].T + T_ng[:3, 3]
    od = torch.sigmoid(opacity_logits)
    z = md[:, 2]
    front = (z > near) & (od >= ALPHA_MIN)
    zc = torch.where(front, z, torch.ones_like(z))
    J = _jacobian(md, camera).masked_fill(~front[:, None, None], 0.0)
    J2 = J.square().sum((1, 2))
    tau = 2.0 * torch.log((od * 255.0).clamp_min(1.0))
    bound = torch.sqrt(tau * (J2 * torch.exp(2.0 * log_scales.amax(1)) + EPS2D)) + 1.0
    u0 = camera.fx * md[:, 0] / zc + camera.cx
    v0 = camera.fy * md[:, 1] / zc + camera.cy
    front &= (u0 + bound > 0) & (u0 - bound < W) & (v0 + bound > 0) & (v0 - bound < H)
    idx = torch.nonzero(front).squeeze(1)
    cam_ng = Camera(camera.fx, camera.fy, camera.cx, camera.cy, W, H, T_ng)
    packed, a, c, det = _conics(
        _take(means, idx), _take(quats_wxyz, idx), _take(log_scales, idx), _take(opacity_logits, idx), cam_ng
    )
    u, v, z = packed[:, 0], packed[:, 1], packed[:, 6]
    # α ≥ 1/255  ⇔  dᵀQd ≤ τ = 2 ln(255 o); that ellipse's box is |dx| ≤ √(τ a), |dy| ≤ √(τ c)
    tau = _take(tau, idx)
    big = 4.0 * max(W, H)
    ex = torch.sqrt(tau * a).clamp(max=big) + 1e-3  # margin against round-off; α filters
    ey = torch.sqrt(tau * c).clamp(max=big) + 1e-3
    if max_radius_px is not None:
        ex, ey = ex.clamp(max=float(max_radius_px)), ey.clamp(max=float(max_radius_px))
    ud, vd = u.clamp(-big, W + big), v.clamp(-big, H + big)
    x0 = torch.ceil(ud - ex - 0.5).clamp(min=0).long()
    x1 = torch.floor(ud + ex - 0.5).clamp(max=W - 1).long()
    y0 = torch.ceil(vd - ey - 0.5).clamp(min=0).long()
    y1 = torch.floor(vd + ey - 0.5).clamp(max=H - 1).long()
    on = torch.nonzero((x0 <= x1) & (y0 <= y1) & (det > 0)).squeeze(1)
    order = _take(on, torch.sort(_take(z, on), stable=True).indices)
    boxes = _take(torch.stack([x0, x1, y0, y1], 1), order)
    return _take(idx, order), _take(packed[:, :6], order).contiguous(), boxes


def _pairs_in_rows(boxes: torch.Tensor, r0: int, r1: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Candidate pairs (gaussian, px, py) of the Gaussians whose box meets rows [r0, r1), in
    Gaussian (= depth) order, then row-major inside each box. No grad."""
    x0, x1, y0, y1 = boxes.unbind(1)
    sel = torch.nonzero((y0 < r1) & (y1 >= r0)).squeeze(1)
    bx0 = _take(x0, sel)
    bw = _take(x1, sel) - bx0 + 1
    by0 = _take(y0, sel).clamp(min=r0)
    bh = _take(y1, sel).clamp(max=r1 - 1) - by0 + 1
    cnt = bw * bh
    k = torch.repeat_interleave(torch.arange(sel.numel()), cnt)
    loc = torch.arange(k.numel()) - _take(torch.cumsum(cnt, 0) - cnt, k)
    bwk = _take(bw, k)
    row = torch.div(loc, bwk, rounding_mode="trunc")  # loc ≥ 0: trunc = floor, and faster
    return _take(sel, k), _take(bx0, k) + (loc - row * bwk), _take(by0, k) + row


# ---------------------------------------------------------------------------- pairs


@dataclass
class PairBand:
    """The pairs of rows [r0, r1), in (pixel, depth) order: `g` positions into PairList.gaussians,
    `px`/`py` pixel columns/rows, `pix` the pixel's index inside the band, `seg_start` the position
    of the pixel's first pair."""

    r0: int
    r1: int
    g: torch.Tensor
    px: torch.Tensor
    py: torch.Tensor
    pix: torch.Tensor
    seg_start: torch.Tensor


@dataclass
class PairList:
    """The pixel–Gaussian pairs of one view, enumerated without grad (`enumerate_pairs`).

    `render(..., pairs=)` composites exactly these pairs, with α, depth order inside a pixel
    aside, recomputed at the camera it is given; while that camera stays within a fraction of a
    pixel of the one they were enumerated at, the set is the one a fresh enumeration finds up
    to pairs at the α = 1/255 and T = 1e-4 boundaries (L_CAA, where only a sub-degree Sim(3)
    moves, reuses a view's list: refine.py)."""

    gaussians: torch.Tensor  # (m,) indices into the inputs of the Gaussians the pairs use
    bands: list[PairBand]
    width: int
    height: int

    @property
    def n_pairs(self) -> int:
        return int(sum(b.g.numel() for b in self.bands))


def enumerate_pairs(
    means: torch.Tensor,
    quats_wxyz: torch.Tensor,
    log_scales: torch.Tensor,
    opacity_logits: torch.Tensor,
    camera: Camera,
    *,
    near: float = 0.05,
    max_radius_px: int | None = None,
    band_rows: int = 40,
) -> PairList:
    """Every (pixel, Gaussian) pair with α ≥ 1/255 in front of the pixel's T < 1e-4 point, no grad.

    Candidates are the pixels of each Gaussian's box, in bands of `band_rows` rows (a band with
    more than MAX_PAIRS_PER_BAND candidates is halved); they are sorted by (pixel, depth rank).
    A pair behind T < T_MIN gets weight 0 and cannot change the transmittance of the pairs in
    front of it, so it is dropped here: in the sim rooms' maps more than half the pairs are such
    occluded ones (2.3 M → 1.0 M at 160×120 on sim/S1) and the backward pass shrinks with them.
    """
    W, H = camera.width, camera.height
    with torch.no_grad():
        idx, geo, boxes = _project(means, quats_wxyz, log_scales, opacity_logits, camera, near, max_radius_px)
        dtype = geo.dtype
        raw: list[tuple[int, int, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]] = []
        band_rows = int(band_rows)
        todo = [(r, min(r + band_rows, H)) for r in range(0, H, band_rows)][::-1]
        while todo:
            r0, r1 = todo.pop()
            g, px, py = _pairs_in_rows(boxes, r0, r1)
            if g.numel() > MAX_PAIRS_PER_BAND and r1 - r0 > 1:
                mid = (r0 + r1) // 2
                todo += [(mid, r1), (r0, mid)]
                continue
            t = _take(geo, g)
            dx = px.to(dtype) + 0.5 - t[:, 0]
            dy = py.to(dtype) + 0.5 - t[:, 1]
            power = -0.5 * (t[:, 2] * dx * dx + t[:, 4] * dy * dy) - t[:, 3] * dx * dy
            a_ng = t[:, 5] * torch.exp(power)
            ok = torch.nonzero(a_ng >= ALPHA_MIN).squeeze(1)
            # int32 keys sort several times faster than int64; pairs come in depth order, so a
            # stable sort by pixel gives (pixel, depth) order
            pix = ((_take(py, ok) - r0) * W + _take(px, ok)).to(torch.int32)
            pix, order = torch.sort(pix, stable=True)
            ok = _take(ok, order)
            la = torch.log1p(-_take(a_ng, ok).clamp(max=ALPHA_MAX).double())
            _, counts = torch.unique_consecutive(pix, return_counts=True)
            cs = torch.cumsum(la, 0)
            excl = cs - la
            first = torch.repeat_interleave(torch.cumsum(counts, 0) - counts, counts)
            live = torch.nonzero(excl - _take(excl, first) >= math.log(T_MIN)).squeeze(1)
            ok, pix = _take(ok, live), _take(pix, live)
            _, counts = torch.unique_consecutive(pix, return_counts=True)
            seg_start = torch.repeat_interleave(torch.cumsum(counts, 0) - counts, counts)
            raw.append((r0, r1, _take(g, ok), _take(px, ok), _take(py, ok), pix.long(), seg_start))
        # keep only the Gaussians some pair uses, so a render projects (with grad) just those
        used = torch.zeros(idx.numel(), dtype=torch.bool)
        for r in raw:
            used[r[2]] = True
        pos = torch.cumsum(used.long(), 0) - 1
        bands = [PairBand(r0, r1, _take(pos, g), px, py, pix, seg) for r0, r1, g, px, py, pix, seg in raw]
        return PairList(idx[used], bands, W, H)


# ---------------------------------------------------------------------------- render


def render(
    means: torch.Tensor,
    quats_wxyz: torch.Tensor,
    log_scales: torch.Tensor,
    opacity_logits: torch.Tensor,
    features: torch.Tensor,
    camera: Camera,
    *,
    background: torch.Tensor | None = None,
    near: float = 0.05,
    max_radius_px: int | None = None,
    band_rows: int = 40,
    with_median_depth: bool = False,
    pairs: PairList | None = None,
) -> RenderOutput:
    """Render N Gaussians with per-Gaussian features (N, C) from `camera` (see the module docstring).

    All per-Gaussian inputs are float32 (or float64, for gradient checks) tensors and receive
    gradients; `camera.T_cam_world` may also be a tensor with grad. `band_rows` rows are rasterized
    at a time (bands with more than MAX_PAIRS_PER_BAND candidate pairs are halved); the result
    does not depend on it beyond float rounding. `max_radius_px` clamps the footprint half-width
    (trades exactness for speed with very large splats). `pairs`: a PairList of these Gaussians
    from `enumerate_pairs` to composite instead of enumerating afresh (then `near`,
    `max_radius_px` and `band_rows` are the list's).
    """
    _check_inputs(means, quats_wxyz, log_scales, opacity_logits, features, camera, background, near, band_rows)
    if max_radius_px is not None and not (max_radius_px >= 1):
        raise RasterizerError(f"max_radius_px must be ≥ 1 or None, got {max_radius_px!r}")
    dtype = means.dtype
    W, H, C = camera.width, camera.height, features.shape[1]
    if pairs is None:
        pairs = enumerate_pairs(
            means,
            quats_wxyz,
            log_scales,
            opacity_logits,
            camera,
            near=near,
            max_radius_px=max_radius_px,
            band_rows=band_rows,
        )
    elif (pairs.width, pairs.height) != (W, H):
        raise RasterizerError(f"pairs were enumerated for {pairs.width}×{pairs.height}, the camera is {W}×{H}")
    elif pairs.gaussians.numel() and int(pairs.gaussians.max()) >= means.shape[0]:
        raise RasterizerError("pairs refer to more Gaussians than were given")
    gi = pairs.gaussians
    packed = _conics(_take(means, gi), _take(quats_wxyz, gi), _take(log_scales, gi), _take(opacity_logits, gi), camera)[
        0
    ]
    feats_used = _take(features, gi)

    bands: list[torch.Tensor] = []
    medians: list[torch.Tensor] = []
    for band in pairs.bands:
        r0, r1, g, pix, seg_start = band.r0, band.r1, band.g, band.pix, band.seg_start
        # one gather per pair for the geometry and one for the features, split by unbind: a
        # column slice's backward would allocate (and fill) a zero tensor of the whole gather each
        gu, gv, gA, gB, gC, go, gz = _take(packed, g).unbind(1)
        tf = _take(feats_used, g)
        dx, dy = band.px.to(dtype) + 0.5 - gu, band.py.to(dtype) + 0.5 - gv
        power = -0.5 * (gA * dx * dx + gC * dy * dy) - gB * dx * dy
        alpha = (go * torch.exp(power)).clamp(max=ALPHA_MAX)
        # T_k = exp(Σ_{j<k} log(1 − α_j)) within the pixel's segment, float64 (a float32 cumsum
        # over millions of pairs loses the small terms)
        la = torch.log1p(-alpha.double())
        cs = torch.cumsum(la, 0)
        excl = cs - la
        T = torch.exp(excl - _take(excl, seg_start))
        live = (T.detach() >= T_MIN).to(dtype)
        w = alpha * T.to(dtype) * live
        vals = torch.cat([w[:, None] * tf, (w * gz)[:, None], w[:, None]], dim=1)
        bands.append(torch.zeros((r1 - r0) * W, C + 2, dtype=dtype).index_add(0, pix, vals))
        if with_median_depth:
            with torch.no_grad():
                T_after = torch.exp(cs - _take(excl, seg_start))
                hit = torch.nonzero((T.detach() >= 0.5) & (T_after < 0.5)).squeeze(1)
                med = torch.zeros((r1 - r0) * W, dtype=dtype)
                med[_take(pix, hit)] = _take(gz.detach(), hit)
                medians.append(med)
    acc = torch.cat(bands, 0).reshape(H, W, C + 2) if bands else torch.zeros(H, W, C + 2, dtype=dtype)
    alpha_img = acc[..., C + 1]
    feats = acc[..., :C]
    if background is not None:
        feats = feats + (1.0 - alpha_img)[..., None] * background.to(dtype)
    hit = alpha_img.detach() > 1e-12
    depth = torch.where(
        hit, acc[..., C] / torch.where(hit, alpha_img, torch.ones_like(alpha_img)), torch.zeros_like(alpha_img)
    )
    median = (
        (torch.cat(medians, 0).reshape(H, W) if medians else torch.zeros(H, W, dtype=dtype))
        if with_median_depth
        else None
    )
    return RenderOutput(features=feats, depth=depth, alpha=alpha_img, median_depth=median, n_pairs=pairs.n_pairs)


def render_map(gmap, camera: Camera, features: str | np.ndarray = "rgb", **kw) -> RenderOutput:
    """Render a `GaussianMap` without grad. `features`: "rgb" (colours), "instance" (the raw 6-D
    instance features) or an (N, C) array. Keyword arguments go to `render`."""
    if isinstance(features, str):
        if features not in ("rgb", "instance"):
            raise RasterizerError(f"features must be 'rgb', 'instance' or an (N, C) array, got {features!r}")
        feats = gmap.colors if features == "rgb" else gmap.instance_feats
    else:
        feats = np.asarray(features, dtype=np.float32)
        if feats.ndim == 1:
            feats = feats[:, None]
    bg = kw.pop("background", None)
    if bg is not None and not isinstance(bg, torch.Tensor):
        bg = torch.as_tensor(np.asarray(bg, dtype=np.float32))
    with torch.no_grad():
        return render(
            torch.from_numpy(gmap.means),
            torch.from_numpy(gmap.quats_wxyz),
            torch.from_numpy(gmap.log_scales),
            torch.from_numpy(gmap.opacity_logits),
            torch.from_numpy(np.ascontiguousarray(feats, dtype=np.float32)),
            camera,
            background=bg,
            **kw,
        )


# ---------------------------------------------------------------------------- reference


def brute_force_render(
    means: torch.Tensor,
    quats_wxyz: torch.Tensor,
    log_scales: torch.Tensor,
    opacity_logits: torch.Tensor,
    features: torch.Tensor,
    camera: Camera,
    *,
    background: torch.Tensor | None = None,
    near: float = 0.05,
    max_radius_px: int | None = None,
    band_rows: int = 40,
    with_median_depth: bool = False,
) -> RenderOutput:
    """Dense reference for tests and small inputs: every pixel against every Gaussian.

    Written independently of `render`'s packed path: covariances through matrix products and
    `torch.linalg.inv`, α for the full (pixels × Gaussians) grid, compositing by an explicit
    float64 loop over the depth-sorted Gaussians. `band_rows` is accepted and ignored.
    """
    _check_inputs(means, quats_wxyz, log_scales, opacity_logits, features, camera, background, near, band_rows)
    dtype = means.dtype
    W, H, C = camera.width, camera.height, features.shape[1]
    mc, R_cw = _world_to_cam(means, camera)
    front = torch.nonzero(mc[:, 2].detach() > near).squeeze(1)
    front = front[torch.sort(mc[front, 2].detach(), stable=True).indices]
    mc = mc[front]
    Rq = quats_wxyz_to_matrices(quats_wxyz[front])
    S = torch.diag_embed(torch.exp(log_scales[front]))
    cov_world = Rq @ S @ S @ Rq.transpose(1, 2)
    J = _jacobian(mc, camera)
    cov2 = J @ R_cw @ cov_world @ R_cw.T @ J.transpose(1, 2) + EPS2D * torch.eye(2, dtype=dtype)
    Q = torch.linalg.inv(cov2)
    uv = torch.stack([camera.fx * mc[:, 0] / mc[:, 2] + camera.cx, camera.fy * mc[:, 1] / mc[:, 2] + camera.cy], 1)
    jj, ii = torch.meshgrid(torch.arange(H, dtype=dtype), torch.arange(W, dtype=dtype), indexing="ij")
    p = torch.stack([ii.reshape(-1) + 0.5, jj.reshape(-1) + 0.5], 1)  # (P, 2)
    d = p[:, None, :] - uv[None]  # (P, n, 2)
    m = torch.einsum("pni,nij,pnj->pn", d, Q, d)
    alpha = (torch.sigmoid(opacity_logits[front])[None] * torch.exp(-0.5 * m)).clamp(max=ALPHA_MAX)
    keep = alpha.detach() >= ALPHA_MIN
    if max_radius_px is not None:
        keep &= (d.detach().abs() <= float(max_radius_px)).all(-1)
    alpha = alpha * keep
    feats_sorted, z = features[front], mc[:, 2]
    T = torch.ones(H * W, dtype=torch.float64)
    out = torch.zeros(H * W, C, dtype=torch.float64)
    D = torch.zeros(H * W, dtype=torch.float64)
    A = torch.zeros(H * W, dtype=torch.float64)
    med = torch.zeros(H * W, dtype=torch.float64)
    for k in range(front.numel()):
        a = alpha[:, k].double()
        w = a * T * (T.detach() >= T_MIN)
        out = out + w[:, None] * feats_sorted[k].double()
        D = D + w * z[k].double()
        A = A + w
        T_next = T * (1 - a)
        med = torch.where((T.detach() >= 0.5) & (T_next.detach() < 0.5), z[k].detach().double(), med)
        T = T_next
    if background is not None:
        out = out + (1 - A)[:, None] * background.double()
    depth = torch.where(A > 1e-12, D / torch.where(A > 1e-12, A, torch.ones_like(A)), torch.zeros_like(A))
    return RenderOutput(
        features=out.to(dtype).reshape(H, W, C),
        depth=depth.to(dtype).reshape(H, W),
        alpha=A.to(dtype).reshape(H, W),
        median_depth=med.to(dtype).reshape(H, W) if with_median_depth else None,
        n_pairs=int(keep.sum()),
    )
