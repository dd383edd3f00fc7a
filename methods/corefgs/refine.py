"""Rendering-based refinement of the cross-agent Sim(3) (CoRef-GS §III-D, L_CAA).

Only the transform is optimised: (ω, t, log s) around the coarse estimate, Adam for 500
iterations at learning rate 1e-2 (the paper's settings). Each iteration takes one target view
from the set both maps see (the cameras of the verified cross-agent pairs, from both agents),
renders A's map (no grad, cached per view) and B's map moved by S (with grad) and minimises

    L_CAA = Σ_p w_p (λ_rgb·|I_A − I_B|₁ + λ_d·|D_A − D_B|) / Σ_p w_p,   w_p = α_A(p)·α_B(p)

with λ_rgb = 1 and the common-visibility weight w detached (docs/METHOD.md §4.7); the paper's λ_d = 0.2,
ours 1.0 by default (see `confs`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coquad.confs import resolve_conf
from coquad.errors import CoquadError
from coquad.geometry import Sim3, project_to_so3, rotation_angles_rad, transform_points

confs = {
    # lr: the paper's 1e-2 for the translation (metres); ω (radians) and log s take lr·rot_lr_factor,
    # since 1e-2 rad is 0.57° — Adam's steps are ~lr in size, which would jitter far above the
    # 0.1°-level accuracy the coarse stage already reaches. Cosine decay to 0 over the iterations.
    # lambda_depth 1.0, not the paper's 0.2: with our briefly refined, isotropic-blob maps the
    # photometric term's minimum is off the truth; the depth term pulls it back (train/T01 from its
    # coarse 0.225°: λ_d 0.2 → 0.399°, 1.0 → 0.191°; sim S1–S7 mean 0.273° → 0.218°, coarse 0.239°).
    # render_width 128 (160×120 before): train T01–T03 with surfel maps gave the same mean errors
    # (0.123° / 0.051° at both) in 75 % of the time.
    # max_views 20, i.e. every view of the (at most 10) verified pairs from both agents: with 12 of
    # them the result depended on which 12 (train T01–T07, seed 0 / 1: rotation mean 0.131° /
    # 0.145°, T07 0.030° / 0.215°); with all 20, 0.127° / 0.131°, direction 0.071° / 0.049° → 0.047°
    "default": {
        "iters": 500,
        "lr": 1e-2,
        "rot_lr_factor": 0.05,
        "lambda_rgb": 1.0,
        "lambda_depth": 1.0,
        "render_width": 128,
        "max_views": 20,
        "estimate_scale": "auto",
        "seed": 0,
        # a view's pixel–Gaussian pairs are enumerated once and re-enumerated only when B's
        # camera has moved a sample of its Gaussians by more than this many pixels since
        # (0: every iteration, the exact rasterizer); each iteration still composites the
        # pairs with grad at the current transform (rasterizer.PairList). 3 px, not less:
        # Adam's early translation steps (lr 1e-2 m) jitter the camera by ~0.5–1 px, so a
        # sub-pixel threshold re-enumerates nearly every iteration and saves nothing
        # (train/T03: 0.25 px → 388 enumerations in 500 iterations, 1 px → 153, 3 px → 18;
        # train T01–T07 with 12 views: rotation mean 0.131° at 1 px, the same transforms as
        # enumerating every iteration, 0.136° at 3 px, far inside the spread over view
        # subsets above; sim/S7's L_CAA 140 s → 60 s)
        "pair_refresh_px": 3.0,
        # L_CAA is a local correction: a refined transform that turned more than this away
        # from the coarse one fitted something other than the overlap (seen with sparse maps)
        "max_correction_deg": 1.0,
        # optional: drop pixels where the two maps' depths differ by more than this (metres):
        # they show different surfaces; None (off) by default
        "depth_gate_m": None,
    },
}
confs["fast"] = {**confs["default"], "iters": 120, "max_views": 6}
# the rgb track (maps seeded from sparse SfM points, docs/METHOD.md §5.2): L_CAA's minimum is off
# the true alignment there, so a correction is trusted only within the start's own error. On
# train T01–T02, from the lifted-match Sim(3) 0.125° / 0.52° off, L_CAA turned 2.5° / 1.9° (both
# rejected at 1°); on sim S1–S7 it turned 1.4°–3.5° and once 0.99° (S5: 0.47° → 1.32°, accepted)
confs["rgb"] = {**confs["default"], "max_correction_deg": 0.5}
confs["rgb-fast"] = {**confs["fast"], "max_correction_deg": 0.5}
DEFAULT_CONF = "default"


class RefinementError(CoquadError):
    """The refinement could not run (no common views, maps missing)."""


@dataclass
class RefineResult:
    S_B_to_A: Sim3
    stats: dict = field(default_factory=dict)


def _in_view(means_A: np.ndarray, T_A_cam: np.ndarray, camera, margin: float = 0.2) -> np.ndarray:
    """Indices of points (already in A's frame) inside one view's frustum, with a margin."""
    pc = transform_points(np.linalg.inv(T_A_cam), means_A)
    ok = pc[:, 2] > 0.05
    u, v = camera.project(pc[ok]).T
    mw, mh = margin * camera.width, margin * camera.height
    inside = (u > -mw) & (u < camera.width + mw) & (v > -mh) & (v < camera.height + mh)
    return np.nonzero(ok)[0][inside]


def main(
    gmap_A,
    gmap_B,
    S_init: Sim3,
    views_T_A_cam: list[np.ndarray],
    camera,
    conf: dict | str = DEFAULT_CONF,
    estimate_scale: bool = True,
    progress: bool = False,
) -> RefineResult:
    """Refine S_B_to_A. `views_T_A_cam`: camera-to-A poses (4×4) of the target views; `camera`: a
    coquad.dataset.Camera giving the intrinsics (rendered `render_width` pixels wide).

    B is rendered in its own frame from the view's camera composed with the transform,
    T_cam_B = T_cam_A·S, instead of moving every Gaussian by S: the image is the same (projection
    and EWA are invariant to a common scale of points and covariances; only the depth scales by
    s, applied after), and the gradient reaches the 7 parameters through one 4×4 matrix rather
    than through every Gaussian. Each view renders only B's Gaussians inside its frustum under
    S_init (with a 20 % margin; the correction is a fraction of a degree).
    """
    import torch
    from tqdm import tqdm

    from methods.corefgs.rasterizer import Camera, enumerate_pairs, render, sim3_exp

    conf = resolve_conf(confs, conf, DEFAULT_CONF, "refine conf")
    if not views_T_A_cam:
        raise RefinementError("no common target views to refine on")
    if conf["estimate_scale"] != "auto":
        estimate_scale = bool(conf["estimate_scale"])
    rng = np.random.default_rng(conf["seed"])
    views = [
        views_T_A_cam[i]
        for i in sorted(rng.choice(len(views_T_A_cam), min(conf["max_views"], len(views_T_A_cam)), replace=False))
    ]
    factor = conf["render_width"] / camera.width
    cams_A = [Camera.from_opencv(camera.K, camera.width, camera.height, np.linalg.inv(T)).scaled(factor) for T in views]

    def tens(gm, idx=None):
        gm = gm if idx is None else gm.subset(idx)
        return (
            torch.from_numpy(gm.means),
            torch.from_numpy(gm.quats_wxyz),
            torch.from_numpy(gm.log_scales),
            torch.from_numpy(gm.opacity_logits),
            torch.from_numpy(gm.colors),
        )

    A = tens(gmap_A)
    with torch.no_grad():
        targets = [render(*A[:4], A[4], c) for c in cams_A]
    mB_in_A = S_init.apply(gmap_B.means.astype(np.float64))
    subsets = [_in_view(mB_in_A, T, camera) for T in views]
    B_views = [tens(gmap_B, idx) for idx in subsets]
    # per view: its PairList, the camera it was enumerated at, and probe points for the shift test
    pair_lists: list = [None] * len(cams_A)
    pair_T: list = [None] * len(cams_A)
    probe_rng = np.random.default_rng(conf["seed"] + 1)
    probes = [
        bv[0][torch.from_numpy(probe_rng.choice(len(bv[0]), min(2000, len(bv[0])), replace=False))].double()
        if len(bv[0])
        else bv[0].double()
        for bv in B_views
    ]
    n_enumerations = [0]
    # the correction ΔS (x ↦ s R (x − p) + p + t) pivots about B's centroid in A, so ω and t are
    # decoupled; S = ΔS·S_init, composed in float64
    seen = np.unique(np.concatenate(subsets)) if subsets else np.arange(0)
    p = torch.from_numpy(mB_in_A[seen].mean(axis=0) if len(seen) else mB_in_A.mean(axis=0))
    M_init = torch.from_numpy(S_init.matrix())
    T_C_A = [torch.from_numpy(np.linalg.inv(T)) for T in views]
    omega = torch.zeros(3, requires_grad=True)
    dt = torch.zeros(3, requires_grad=True)
    log_s = torch.zeros((), requires_grad=estimate_scale)
    groups = [
        {"params": [dt], "lr": conf["lr"]},
        {"params": [omega] + ([log_s] if estimate_scale else []), "lr": conf["lr"] * conf["rot_lr_factor"]},
    ]
    opt = torch.optim.Adam(groups)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, conf["iters"]))

    def delta_matrix():
        s, R, t = sim3_exp(omega.double(), dt.double(), log_s.double())
        top = torch.cat([s * R, (p + t - s * (R @ p))[:, None]], dim=1)
        return torch.cat([top, torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64)], dim=0), s

    def shift_px(k, T_old, T_new):
        """The largest pixel displacement of view k's probe points between two B cameras."""
        c, P = cams_A[k], probes[k]
        uv = []
        for T in (T_old, T_new):
            pc = P @ T[:3, :3].T + T[:3, 3]
            z = pc[:, 2].clamp(min=0.05)
            uv.append(torch.stack([c.fx * pc[:, 0] / z, c.fy * pc[:, 1] / z], 1))
        return float((uv[1] - uv[0]).norm(dim=1).max()) if len(P) else 0.0

    def view_loss(k, D, s, reuse_pairs=False):
        # T_cam_B = T_cam_A · ΔS · S_init, its 3×4 block divided by s: a rigid camera on B's own frame
        M = T_C_A[k] @ D @ M_init
        sc = s * float(S_init.scale)
        T_cam_B = torch.cat([M[:3] / sc, M[3:]], dim=0)
        c = cams_A[k]
        cam = Camera(c.fx, c.fy, c.cx, c.cy, c.width, c.height, T_cam_B.float())
        pairs = None
        if reuse_pairs:
            T_now = T_cam_B.detach()
            if pair_lists[k] is None or shift_px(k, pair_T[k], T_now) > conf["pair_refresh_px"]:
                pair_lists[k], pair_T[k] = enumerate_pairs(*B_views[k][:4], cam), T_now
                n_enumerations[0] += 1
            pairs = pair_lists[k]
        out = render(*B_views[k][:4], B_views[k][4], cam, pairs=pairs)
        tgt = targets[k]
        depth = out.depth * sc.float()
        w = (tgt.alpha * out.alpha).detach()
        if conf.get("depth_gate_m"):
            # a pixel where the two maps show different surfaces (one sees an object the other's map
            # lacks) is not common visibility: it would pull the transform towards a wrong fit
            w = w * ((depth - tgt.depth).abs() < conf["depth_gate_m"]).detach()
        l_rgb = (out.features - tgt.features).abs().sum(-1)
        l_d = (depth - tgt.depth).abs()
        return (w * (conf["lambda_rgb"] * l_rgb + conf["lambda_depth"] * l_d)).sum() / w.sum().clamp(min=1e-6), w.sum()

    def total_loss():
        with torch.no_grad():
            D, s = delta_matrix()
            return float(np.mean([float(view_loss(k, D, s)[0]) for k in range(len(cams_A))]))

    loss_before = total_loss()
    losses = []
    order = rng.integers(len(cams_A), size=conf["iters"])
    for it in tqdm(range(conf["iters"]), desc="refine: L_CAA", leave=False, disable=not progress):
        k = int(order[it])
        D, s = delta_matrix()
        loss, wsum = view_loss(k, D, s, reuse_pairs=bool(conf.get("pair_refresh_px")))
        if float(wsum) < 1.0:
            sched.step()
            continue
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
    loss_after = total_loss()
    with torch.no_grad():
        s, R, t = sim3_exp(omega.double(), dt.double(), log_s.double())
    s, R, t = float(s), project_to_so3(R.numpy()), t.numpy()
    pv = p.numpy()
    delta = Sim3(s, R, pv + t - s * R @ pv)
    # the refinement only replaces the coarse transform when it lowered L_CAA over all target views
    correction_deg = float(np.degrees(rotation_angles_rad(R)))
    accepted = loss_after < loss_before and correction_deg <= conf["max_correction_deg"]
    S = delta @ S_init if accepted else S_init
    return RefineResult(
        S,
        {
            "iters": len(losses),
            "views": len(cams_A),
            "pair_enumerations": n_enumerations[0],
            "gaussians_B": int(len(seen)),
            "gaussians_B_per_view": float(np.mean([len(i) for i in subsets])),
            "loss_all_views_before": loss_before,
            "loss_all_views_after": loss_after,
            "accepted": bool(accepted),
            "correction_deg": correction_deg,
            "loss_first": float(np.mean(losses[:10])) if losses else None,
            "loss_last": float(np.mean(losses[-10:])) if losses else None,
        },
    )
