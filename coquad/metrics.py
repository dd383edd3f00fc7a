"""The metrics of CoQuad-Ref, exactly as docs/METRICS.md defines them.

Registration (per scene and agent X ≠ A, estimate and truth both X→A): rotation error,
translation-direction error, scale error; aligned ATE RMSE over the joint trajectory of all
agents (A+B, or A+B+C+…; equal to `evo_ape tum truth.txt estimate.txt -a -s`). Referring (per
query): IoU of binary masks; a scene's mIoU is the mean IoU, mAcc the fraction with IoU > 0.25
(strict); a split's value is the plain mean of its scenes'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import Sim3, direction_angle_deg, rotation_angle_deg, umeyama_alignment

#: mAcc counts a query as correct when IoU is strictly greater than this (OpenGaussian LERF).
ACC_IOU_THRESHOLD = 0.25
ACC50_IOU_THRESHOLD = 0.5


class MetricsError(CoquadError):
    """Inputs a metric cannot be computed on (empty truth, mismatched shapes)."""


# --------------------------------------------------------------------------- registration


@dataclass(frozen=True)
class RegistrationErrors:
    rot_deg: float
    tdir_deg: float
    scale_err: float  # |log(s_e / s_g)|

    def undefined(self) -> dict[str, str]:
        """Each metric that is undefined here, with the reason."""
        if math.isnan(self.tdir_deg):
            return {"tdir_deg": "the true translation is zero: its direction is undefined"}
        return {}

    def to_json(self) -> dict:
        return {"rot_deg": self.rot_deg, "tdir_deg": self.tdir_deg, "scale_err": self.scale_err}


def registration_errors(T_est: Sim3, T_gt: Sim3) -> RegistrationErrors:
    """Rotation, translation-direction and scale errors of an estimated X→A similarity (X ≠ A).

    A `Sim3` already holds R with the scale removed (from a matrix it is split by
    `geometry.split_scaled_rotation`: s = det^(1/3), R = polar(sR / s)), so the clip in the
    arccos cannot hide an error. The direction angle is not folded to 0–90°; a zero estimated
    translation (e.g. the identity a missing transform is scored as) counts as 180°; a zero true
    translation (agents whose local frames share an origin) leaves it undefined: NaN.
    """
    if not np.linalg.norm(T_gt.t) > 0:
        tdir = float("nan")  # undefined, recorded as such with its reason (docs/METRICS.md §1.3)
    elif np.linalg.norm(T_est.t) > 0:
        tdir = direction_angle_deg(T_est.t, T_gt.t)
    else:  # an estimate with no translation has no direction: scored as the worst one, 180°
        tdir = 180.0
    return RegistrationErrors(
        rot_deg=rotation_angle_deg(T_est.R, T_gt.R),
        tdir_deg=tdir,
        scale_err=abs(math.log(T_est.scale / T_gt.scale)),
    )


@dataclass(frozen=True)
class ATEResult:
    rmse: float
    alignment: Sim3  # estimate → truth
    num_poses: int
    errors: np.ndarray  # per-pose ‖s R p + t − q‖
    #: RMSE over the registered poses only (= rmse when every pose is registered: evo's value)
    rmse_registered: float = float("nan")
    num_registered: int = 0


def aligned_ate(est_positions: np.ndarray, ref_positions: np.ndarray, fit: np.ndarray | None = None) -> ATEResult:
    """Aligned ATE RMSE: one Umeyama Sim(3) of the estimate onto the truth, then the RMSE.

    `sqrt(mean ‖s R p_i + t − q_i‖²)` over all poses, estimate → reference, with scale — evo's
    `-a -s` (docs/METRICS.md §1.5). With `fit` (bool per pose) the alignment is fitted on those
    poses only and the RMSE taken over all (the rgb track's unregistered frames, §1.5.1).
    """
    est = np.asarray(est_positions, dtype=np.float64)
    ref = np.asarray(ref_positions, dtype=np.float64)
    fit = np.ones(len(est), bool) if fit is None else np.asarray(fit, bool)
    S = umeyama_alignment(est[fit], ref[fit], with_scale=True)
    e = np.linalg.norm(S.apply(est) - ref, axis=1)
    return ATEResult(
        float(np.sqrt(np.mean(e * e))), S, int(e.size), e, float(np.sqrt(np.mean(e[fit] ** 2))), int(fit.sum())
    )


def fill_unregistered(stamps: np.ndarray, registered: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Positions for every frame (docs/METRICS.md §1.5.1): a frame without a pose takes the position
    of its agent's registered frame nearest in time (the earlier on a tie), as a tracker that
    holds its last estimate would; `positions` (n, 3) holds valid rows where `registered`."""
    stamps = np.asarray(stamps, dtype=np.float64)
    reg = np.flatnonzero(registered)
    out = np.array(positions, dtype=np.float64, copy=True)
    if not len(reg) or len(reg) == len(stamps):
        return out
    t = stamps[reg]
    j = np.searchsorted(t, stamps)  # first registered frame at or after each stamp
    lo, hi = np.clip(j - 1, 0, len(t) - 1), np.clip(j, 0, len(t) - 1)
    k = np.where(np.abs(stamps - t[lo]) <= np.abs(t[hi] - stamps), lo, hi)
    miss = ~np.asarray(registered, bool)
    out[miss] = out[reg[k[miss]]]
    return out


def joint_ate(
    centres_local: dict[str, np.ndarray],
    centres_world: dict[str, np.ndarray],
    T_to_A: dict[str, Sim3],
    registered: dict[str, np.ndarray] | None = None,
) -> ATEResult:
    """ATE of the cooperative trajectory (docs/METRICS.md §1.5): A's centres in L_A plus every other agent's
    centres mapped into L_A by its estimated `T_<X>_to_A`, aligned jointly onto the world truth.

    Aligning B alone would absorb the registration error entirely (docs/METRICS.md §1.5). With
    `registered` (agent → bool per centre; the rgb track) the alignment is fitted on the
    registered centres and the RMSE taken over all; the unregistered ones are already filled
    (`fill_unregistered`), except those of an agent with no registered frame at all, which are
    put at the centroid of every registered estimated centre (§1.5.1).
    """
    est, ref, fit = [], [], []
    for a in sorted(centres_local):
        p = np.asarray(centres_local[a], dtype=np.float64)
        est.append(p if a == "A" else T_to_A[a].apply(p))
        ref.append(np.asarray(centres_world[a], dtype=np.float64))
        fit.append(np.ones(len(p), bool) if registered is None else np.asarray(registered[a], bool))
    est_all, fit_all = np.concatenate(est), np.concatenate(fit)
    if fit_all.any():
        for k, f in enumerate(fit):
            if not f.any():
                est[k] = np.broadcast_to(est_all[fit_all].mean(axis=0), est[k].shape)
    return aligned_ate(np.concatenate(est), np.concatenate(ref), fit_all)


def registration_induced_rmse(centres_B: np.ndarray, T_est: Sim3, T_gt: Sim3) -> float:
    """Un-aligned diagnostic: RMSE of ‖T_est(c) − T_gt(c)‖ over agent X's centres, in A's units."""
    d = T_est.apply(centres_B) - T_gt.apply(centres_B)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


# --------------------------------------------------------------------------- referring


@dataclass(frozen=True)
class MaskScore:
    iou: float
    intersection: int
    union: int
    pred_area: int
    gt_area: int


def mask_iou(pred: np.ndarray | None, gt: np.ndarray) -> MaskScore:
    """IoU of two dense boolean masks from integer counts; a missing prediction scores 0."""
    g = np.asarray(gt, dtype=bool)
    ga = int(g.sum())
    if ga == 0:
        raise MetricsError("ground-truth mask is empty (the dataset builder must reject such queries)")
    if pred is None:
        return MaskScore(0.0, 0, ga, 0, ga)
    p = np.asarray(pred, dtype=bool)
    if p.shape != g.shape:
        raise MetricsError(f"prediction is {p.shape}, truth is {g.shape}")
    inter = int(np.count_nonzero(p & g))
    union = int(np.count_nonzero(p | g))
    return MaskScore(inter / union, inter, union, int(p.sum()), ga)


def rle_iou(pred_rle: dict | None, gt_rle: dict) -> MaskScore:
    """IoU of two compressed COCO RLEs (pycocotools, without decoding to pixels).

    Counts come from `area` and the RLE intersection (`merge(intersect=True)`), so the IoU is
    the ratio of integers, identical to the dense computation.
    """
    from pycocotools import mask as mask_utils

    ga = int(mask_utils.area(gt_rle))
    if ga == 0:
        raise MetricsError("ground-truth mask is empty (the dataset builder must reject such queries)")
    if pred_rle is None:
        return MaskScore(0.0, 0, ga, 0, ga)
    if list(pred_rle["size"]) != list(gt_rle["size"]):
        raise MetricsError(f"prediction is {pred_rle['size']}, truth is {gt_rle['size']}")
    pa = int(mask_utils.area(pred_rle))
    if pa == 0:
        return MaskScore(0.0, 0, ga, 0, ga)
    inter = int(mask_utils.area(mask_utils.merge([pred_rle, gt_rle], intersect=True)))
    union = pa + ga - inter
    return MaskScore(inter / union, inter, union, pa, ga)


def miou(ious: np.ndarray) -> float:
    a = np.asarray(ious, dtype=np.float64)
    return float(a.mean()) if a.size else float("nan")


def macc(ious: np.ndarray, threshold: float = ACC_IOU_THRESHOLD) -> float:
    """Fraction of queries with IoU strictly greater than `threshold` (0.25 by default)."""
    a = np.asarray(ious, dtype=np.float64)
    return float(np.mean(a > threshold)) if a.size else float("nan")
