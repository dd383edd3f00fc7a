"""Rendering-based refinement of the cross-agent Sim(3) (CoRef-GS §III-D, L_CAA).

Only the transform is optimised: (ω, t, log s) around the coarse estimate, Adam for 500
iterations at learning rate 1e-2 (the paper's settings). Each iteration takes one target view
from the set both maps see (the cameras of the verified cross-agent pairs, from both agents),
renders A's map (no grad, cached per view) and B's map moved by S (with grad) and minimises

    L_CAA = Σ_p w_p (λ_rgb·|I_A − I_B|₁ + λ_d·|D_A − D_B|) / Σ_p w_p,   w_p = α_A(p)·α_B(p)

with λ_rgb = 1, λ_d = 0.2 and the common-visibility weight w detached (method.md §7).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import Sim3

confs = {
    # lr: the paper's 1e-2 for the translation (metres); ω (radians) and log s take lr·rot_lr_factor,
    # since 1e-2 rad is 0.57° — Adam's steps are ~lr in size, which would jitter far above the
    # 0.1°-level accuracy the coarse stage already reaches. Cosine decay to 0 over the iterations.
    # lambda_depth 1.0, not the paper's 0.2: with our briefly refined, isotropic-blob maps the
    # photometric term's minimum is off the truth; the depth term pulls it back (train/T01 from its
    # coarse 0.225°: λ_d 0.2 → 0.399°, 1.0 → 0.191°; sim S1–S7 mean 0.273° → 0.218°, coarse 0.239°).
    "default": {"iters": 500, "lr": 1e-2, "rot_lr_factor": 0.05, "lambda_rgb": 1.0, "lambda_depth": 1.0, "render_width": 160,
                "max_views": 12, "estimate_scale": "auto", "seed": 0,
                # L_CAA is a local correction: a refined transform that turned more than this away
                # from the coarse one fitted something other than the overlap (seen with sparse maps)
                "max_correction_deg": 1.0},
}
confs["fast"] = {**confs["default"], "iters": 120, "max_views": 6}
DEFAULT_CONF = "default"


class RefinementError(CoquadError):
    """The refinement could not run (no common views, maps missing)."""


@dataclass
class RefineResult:
    S_B_to_A: Sim3
    stats: dict = field(default_factory=dict)


def _seen_by_any(means_B: np.ndarray, S: Sim3, views_T_A_cam: list[np.ndarray], camera, margin: float = 0.2) -> np.ndarray:
    """Indices of B's Gaussians (moved into A by S) inside at least one view's frustum (with a margin)."""
    p = S.apply(means_B.astype(np.float64))
    keep = np.zeros(len(p), bool)
    for T in views_T_A_cam:
        T_C_A = np.linalg.inv(T)
        pc = p @ T_C_A[:3, :3].T + T_C_A[:3, 3]
        ok = pc[:, 2] > 0.05
        u, v = camera.project(pc[ok]).T
        mw, mh = margin * camera.width, margin * camera.height
        inside = (u > -mw) & (u < camera.width + mw) & (v > -mh) & (v < camera.height + mh)
        keep[np.nonzero(ok)[0][inside]] = True
    return np.nonzero(keep)[0]


def main(gmap_A, gmap_B, S_init: Sim3, views_T_A_cam: list[np.ndarray], camera, conf: dict | str = DEFAULT_CONF,
         estimate_scale: bool = True, progress: bool = False) -> RefineResult:
    """Refine S_B_to_A. `views_T_A_cam`: camera-to-A poses (4×4) of the target views; `camera`: a
    coquad.dataset.Camera giving the intrinsics (rendered `render_width` pixels wide)."""
    import torch
    from tqdm import tqdm

    from methods.corefgs.rasterizer import Camera, render, sim3_exp, transform_gaussians

    conf = confs[conf] if isinstance(conf, str) else conf
    if not views_T_A_cam:
        raise RefinementError("no common target views to refine on")
    if conf["estimate_scale"] != "auto":
        estimate_scale = bool(conf["estimate_scale"])
    rng = np.random.default_rng(conf["seed"])
    views = [views_T_A_cam[i] for i in sorted(rng.choice(len(views_T_A_cam), min(conf["max_views"], len(views_T_A_cam)),
                                                         replace=False))]
    cams = [Camera.from_opencv(camera.K, camera.width, camera.height, np.linalg.inv(T)).scaled(conf["render_width"] / camera.width)
            for T in views]

    def tens(gm):
        return (torch.from_numpy(gm.means), torch.from_numpy(gm.quats_wxyz), torch.from_numpy(gm.log_scales),
                torch.from_numpy(gm.opacity_logits), torch.from_numpy(gm.colors))

    # only Gaussians of B that some target view can see take part (the rest cost time, add nothing)
    gmap_B = gmap_B.subset(_seen_by_any(gmap_B.means, S_init, views, camera))
    A, B = tens(gmap_A), tens(gmap_B)
    # B's Gaussians in A's frame by the initial transform; the refinement is a correction ΔS on top
    s0, R0, t0 = (torch.tensor(S_init.scale, dtype=torch.float32), torch.from_numpy(S_init.R.astype(np.float32)),
                  torch.from_numpy(S_init.t.astype(np.float32)))
    mB0, qB0, lB0 = transform_gaussians(B[0], B[1], B[2], s0, R0, t0)
    with torch.no_grad():
        targets = [render(*A[:4], A[4], c) for c in cams]
    # pivot the correction's rotation about B's centroid (in A) so ω and t are decoupled
    pivot = mB0.mean(dim=0).detach()
    omega = torch.zeros(3, requires_grad=True)
    dt = torch.zeros(3, requires_grad=True)
    log_s = torch.zeros((), requires_grad=estimate_scale)
    groups = [{"params": [dt], "lr": conf["lr"]},
              {"params": [omega] + ([log_s] if estimate_scale else []), "lr": conf["lr"] * conf["rot_lr_factor"]}]
    opt = torch.optim.Adam(groups)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, conf["iters"]))

    def view_loss(k, m, q, ls):
        out = render(m, q, ls, B[3], B[4], cams[k])
        tgt = targets[k]
        w = (tgt.alpha * out.alpha).detach()
        if conf.get("depth_gate_m"):
            # a pixel where the two maps show different surfaces (one sees an object the other's map
            # lacks) is not common visibility: it would pull the transform towards a wrong fit
            w = w * ((out.depth - tgt.depth).abs() < conf["depth_gate_m"]).detach()
        l_rgb = (out.features - tgt.features).abs().sum(-1)
        l_d = (out.depth - tgt.depth).abs()
        return (w * (conf["lambda_rgb"] * l_rgb + conf["lambda_depth"] * l_d)).sum() / w.sum().clamp(min=1e-6), w.sum()

    def total_loss():
        with torch.no_grad():
            s, R, t = sim3_exp(omega, dt, log_s)
            m, q, ls = transform_gaussians(mB0 - pivot, qB0, lB0, s, R, pivot + t)
            return float(np.mean([float(view_loss(k, m, q, ls)[0]) for k in range(len(cams))]))

    loss_before = total_loss()
    losses = []
    order = rng.integers(len(cams), size=conf["iters"])
    for it in tqdm(range(conf["iters"]), desc="refine: L_CAA", leave=False, disable=not progress):
        k = int(order[it])
        s, R, t = sim3_exp(omega, dt, log_s)
        # x' = s R (x − p) + p + t
        m, q, ls = transform_gaussians(mB0 - pivot, qB0, lB0, s, R, pivot + t)
        loss, wsum = view_loss(k, m, q, ls)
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
        s, R, t = sim3_exp(omega, dt, log_s)
    from coquad.geometry import project_to_so3

    s, R, t = float(s), project_to_so3(R.detach().double().numpy()), t.detach().double().numpy()
    p = pivot.double().numpy()
    delta = Sim3(s, R, p + t - s * R @ p)
    # the refinement only replaces the coarse transform when it lowered L_CAA over all target views
    correction_deg = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    accepted = loss_after < loss_before and correction_deg <= conf["max_correction_deg"]
    S = delta @ S_init if accepted else S_init
    return RefineResult(S, {"iters": len(losses), "views": len(cams), "gaussians_B": len(gmap_B), "loss_all_views_before": loss_before,
                            "loss_all_views_after": loss_after, "accepted": bool(accepted), "correction_deg": correction_deg,
                            "loss_first": float(np.mean(losses[:10])) if losses else None,
                            "loss_last": float(np.mean(losses[-10:])) if losses else None})
