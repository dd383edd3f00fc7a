"""Sim(3) from the verified pairs' matches lifted to 3D in each agent's SfM points (rgb track).

An addition to the paper (docs/METHOD.md §5.2 step 4): its coarse stage fixes the scale from the
pairs' translation directions alone (§4.6), 3.9 % and 5.1 % mean scale error on sim S1–S7 in two
runs (§5.3), and L_CAA on maps seeded from sparse SfM points never improved it. Each agent's SfM already holds
triangulated points, so every inlier match (x_a, x_b) of a kept cross-agent pair gives a 3D–3D
correspondence (X_B, X_A) where both keypoints lie on a point of their own agent's model; a robust
Sim(3) over those fixes the scale metrically in A's frame. The correspondence is found by
projection, not by an SfM track (the SfM output keeps no observations): the nearest SfM point in
front of the camera whose projection lies within `radius_px` of the keypoint (the front-most one
when several do, so a point behind the visible surface is not taken).

The estimate replaces the coarse transform only when it is well supported and its rotation agrees
with the coarse one (`confs`): a wrong SfM, or matches on one small patch, leaves the coarse
transform in place.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coquad.confs import resolve_conf
from coquad.geometry import Sim3, project_points, rotation_angle_deg, transform_points

confs = {
    "default": {
        "radius_px": 1.5,  # a keypoint takes an SfM point projecting this close to it
        # LO-RANSAC inlier threshold, × the nominal median depth (2.5 m: docs/METHOD.md §5.2).
        # Chosen on train T01–T02 (coarse: 0.243° / 2.88 % and 0.474° / 0.39 %): 0.4 % gave
        # 0.13–0.25° / 0.08–0.17 % and 0.47–0.54° / 0.20–0.22 %, 1 % 0.13° / 0.08–0.09 % and
        # 0.52–0.63° / 0.03–0.05 %, 2 % 0.14–0.24° / 0.02–0.13 % and 0.38–0.42° / 0.31–0.36 %
        # (two LO-RANSAC seeds each)
        "threshold_rel": 0.01,
        "min_inliers": 40,
        "min_inlier_ratio": 0.3,
        # agreement with the coarse rotation (the pairs' rotations fix R well): beyond this the
        # lifted points are judged wrong, not the coarse stage. No bound on the scale, which is
        # what this step is for: a first bound (×1.5) refused sim/S3 in one run where the coarse
        # scale was ×1.75 off and the lifted one 1.0 % (291 of 309 correspondences agreeing)
        "max_rotation_change_deg": 3.0,
        "seed": 0,  # LO-RANSAC's sampling
    },
}
DEFAULT_CONF = "default"


@dataclass
class PointAlignResult:
    S_B_to_A: Sim3
    accepted: bool
    stats: dict = field(default_factory=dict)


def lift_keypoints(kps: np.ndarray, T_M_C: np.ndarray, camera, points: np.ndarray, radius_px: float) -> np.ndarray:
    """(n, 3) points of `points` (in frame M) seen at the keypoints `kps` (n, 2, OpenCV pixels) by
    `camera` (a `coquad.dataset.Camera`) at the pose `T_M_C`; NaN where no point projects within
    `radius_px` (module docstring)."""
    from scipy.spatial import cKDTree

    out = np.full((len(kps), 3), np.nan)
    if not len(kps) or not len(points):
        return out
    W, H = camera.width, camera.height
    X_C = transform_points(np.linalg.inv(T_M_C), points)
    front = X_C[:, 2] > 1e-6
    uv = project_points(camera.K, X_C[front], camera.distortion)
    z = X_C[front, 2]
    inside = (uv[:, 0] > -radius_px) & (uv[:, 0] < W + radius_px) & (uv[:, 1] > -radius_px) & (uv[:, 1] < H + radius_px)
    if not inside.any():
        return out
    idx = np.flatnonzero(front)[inside]
    uv, z = uv[inside], z[inside]
    near = cKDTree(uv).query_ball_point(np.asarray(kps, float), r=radius_px)
    for k, cand in enumerate(near):
        if cand:
            out[k] = points[idx[cand[int(np.argmin(z[cand]))]]]
    return out


def correspondences(scene, pairs, agents: tuple[str, str], radius_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Pooled 3D–3D correspondences (X_B in B's frame, X_A in A's) of the pairs' inlier matches."""
    a, b = agents
    pts = {ag: scene.seed_points(ag)[0] for ag in agents}
    cam = {ag: scene.camera(ag) for ag in agents}
    XA, XB = [], []
    for p in pairs:
        if p.pts_a is None or not len(p.pts_a):
            continue
        xa = lift_keypoints(p.pts_a, scene.poses(a).pose(p.frame_a).matrix(), cam[a], pts[a], radius_px)
        xb = lift_keypoints(p.pts_b, scene.poses(b).pose(p.frame_b).matrix(), cam[b], pts[b], radius_px)
        ok = np.isfinite(xa).all(axis=1) & np.isfinite(xb).all(axis=1)
        XA.append(xa[ok])
        XB.append(xb[ok])
    if not XA:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(XB), np.concatenate(XA)


def main(scene, pairs, S_coarse: Sim3, conf: dict | str = DEFAULT_CONF, agents=("A", "B")) -> PointAlignResult:
    """The lifted-match Sim(3) of one rgb-track scene (`methods.corefgs.rgb_track.RgbScene`),
    accepted in place of `S_coarse` under the checks of `confs`."""
    from methods.corefgs.rgb_track import NOMINAL_MEDIAN_DEPTH_M
    from methods.sfm.local import robust_sim3

    conf = resolve_conf(confs, conf, DEFAULT_CONF, "point-align conf")
    X_B, X_A = correspondences(scene, pairs, agents, float(conf["radius_px"]))
    stats: dict = {"correspondences": len(X_A)}

    def keep(reason: str) -> PointAlignResult:
        return PointAlignResult(S_coarse, False, {**stats, "accepted": False, "reason": reason})

    if len(X_A) < int(conf["min_inliers"]):
        return keep(f"{len(X_A)} lifted matches (need ≥ {conf['min_inliers']})")
    fit = robust_sim3(X_B, X_A, float(conf["threshold_rel"]) * NOMINAL_MEDIAN_DEPTH_M, int(conf["seed"]))
    if fit is None:
        return keep("LO-RANSAC found no Sim(3)")
    S, inl = fit
    d_rot = rotation_angle_deg(S.R, S_coarse.R)
    d_log_s = float(np.log(S.scale / S_coarse.scale))
    stats.update(
        inliers=int(inl.sum()),
        inlier_ratio=round(float(inl.mean()), 3),
        rotation_change_deg=round(d_rot, 4),
        log_scale_change=round(d_log_s, 5),
        S_points=S.to_json(),
    )
    if inl.sum() < int(conf["min_inliers"]) or inl.mean() < float(conf["min_inlier_ratio"]):
        return keep(f"{int(inl.sum())} of {len(inl)} lifted matches agree")
    if d_rot > float(conf["max_rotation_change_deg"]):
        return keep(f"disagrees with the coarse rotation by {d_rot:.2f}°")
    return PointAlignResult(S, True, {**stats, "accepted": True})
