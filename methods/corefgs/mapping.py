"""Local semantic Gaussian mapping of one agent, in its own local frame (CoRef-GS §III-B).

Stages (each a function; `main` composes them):

1. `seed_gaussians` — SplaTAM-style seeding (docs/METHOD.md §4.3): one Gaussian per
   back-projected pixel of a strided keyframe, scale σ = z·stride/f, colour = pixel,
   de-duplicated on a voxel grid keeping the nearest observation (finest footprint); flattened
   along the depth map's surface normal to a surfel (thickness 0.1·σ) where the normal is reliable.
2. `refine_map` — a short Adam refinement of colour, opacity and scale on L1 RGB + λ_d·L1 depth
   over random keyframes at low resolution, jointly with the 6-D instance feature of each Gaussian
   trained as OpenGaussian does (intra-mask cohesion, eq. 1, and inter-mask separation, eq. 2) on
   the agent's class-agnostic `masks2d` (our stand-in for SAM masks); prune opacity < 0.005.
3. leaf instances — by default (`leaves: "lifted"`) the multi-view lifting of the 2D segments of
   `lifting.py` (one leaf per lifted object segment cluster); with `leaves: "codebook"`
   OpenGaussian's two-level codebook `cluster_leaves`: coarse k-means on [feature, w·xyz] (k1),
   fine k-means on the feature within each coarse cluster (k2), `leaf_id = root·k2 + j`. The
   codebook is the paper's; on the CPU budget its features do not separate objects from their
   surroundings (see lifting.py for the measurement), so the lifting is the default.

A map is built from one agent's public data only (its frames, depth, masks2d, local poses).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from coquad.confs import resolve_conf
from coquad.errors import CoquadError
from coquad.geometry import pixel_grid, quats_wxyz_z_to, transform_points, unproject
from methods.corefgs.gaussians import GaussianMap
from methods.corefgs.rgb_track import usable_frames

if TYPE_CHECKING:
    import torch

confs = {
    "default": {
        "keyframe_stride": 4,  # every 4th mapping frame seeds and supervises the map
        "pixel_stride": 4,  # 640×480 → one Gaussian per 4×4 pixel block
        "voxel_m": 0.02,  # de-duplication grid
        "max_depth_m": 8.0,
        # multi-view depth agreement before seeding (depth_filter.py, docs/METHOD.md §4.11); None: off
        "depth_filter": "default",
        # drop a seed when a seed of a lower depth-noise band lies within k·σ(z) of it
        # (`drop_redundant`; only where the depth filter found noise; None: off)
        "redundant_k": 2.0,
        "opacity_init": 0.8,
        # flatten each seed along its depth normal to 0.1·σ (None: isotropic blobs, SplaTAM's).
        # Measured on train T01–T03 (registration from the same coarse transforms): rotation error
        # after L_CAA 0.191/0.344/0.119° with blobs → 0.103/0.209/0.057° with surfels
        "surfel_thickness": 0.1,
        # 100 iterations at 128 px wide (150 at 160 before): on train T01–T03 the registration
        # after L_CAA was the same (mean 0.124° / 0.057° against 0.123° / 0.051°) in 45 % of the time
        "render_width": 128,  # refinement renders at 128 px wide (128×96 for 640×480 input)
        "iters": 100,
        "lambda_depth": 0.5,
        "lr": {"colors": 2.5e-3 * 4, "opacity_logits": 0.05, "log_scales": 1e-3 * 4, "instance_feats": 1e-2},
        "instance_weight": 0.2,  # weight of the instance-feature losses beside the photometric ones
        "cohesion_weight": 0.1,  # OpenGaussian: L = L_sep + 0.1·L_coh
        "prune_opacity": 0.005,
        "k1": 32,  # coarse (root) clusters
        "k2": 5,  # fine clusters per root (OpenGaussian ScanNet setting)
        "pos_weight": 0.5,  # weight of xyz beside the feature in the coarse k-means
        "min_leaf_gaussians": 20,
        "leaves": "lifted",  # "lifted": multi-view lifting of masks2d (lifting.py); "codebook": OpenGaussian's
        "lifting": "default",  # a lifting.confs name
        "seed": 0,
    },
}
confs["fast"] = {
    **confs["default"],
    "keyframe_stride": 8,
    "pixel_stride": 8,
    "iters": 40,
    "k1": 16,
    "render_width": 120,
    "lifting": "fast",
}
DEFAULT_CONF = "default"


class MappingError(CoquadError):
    """A local map could not be built (no valid depth, empty map)."""


@dataclass
class LocalMap:
    agent: str
    gmap: GaussianMap
    keyframes: list[int]
    stats: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- seeding


def backproject(
    depth_m: np.ndarray, K: np.ndarray, T_L_C: np.ndarray, stride: int, max_depth: float, with_normals: bool = False
):
    """Points (M, 3) in the local frame, their depth z and pixel indices (v, u) at `stride`; with
    `with_normals` also unit surface normals (M, 3) in the local frame, facing the camera, from the
    cross product of the depth map's central differences ±stride (NaN rows where a neighbour is
    missing or lies across a depth jump of more than 10 % of z: no reliable tangent plane there).

    Not `coquad.geometry.backproject_depth`: the normals need the whole strided grid (neighbours
    of invalid pixels included), and the valid depths here are 0.05 m < z < max_depth."""
    H, W = depth_m.shape
    v, u = pixel_grid(H, W, stride, stride // 2)
    z = depth_m[v, u]
    ok = np.isfinite(z) & (z > 0.05) & (z < max_depth)
    # invalid depths (inf, NaN) give non-finite points, masked out by `ok` afterwards
    p_grid = unproject(u, v, z, K)
    if with_normals:
        d = np.where(np.isfinite(depth_m), depth_m, 0.0)
        vp, vm = np.clip(v + stride, 0, H - 1), np.clip(v - stride, 0, H - 1)
        up, um = np.clip(u + stride, 0, W - 1), np.clip(u - stride, 0, W - 1)
        zs = [d[v, up], d[v, um], d[vp, u], d[vm, u]]
        du = unproject(up, v, zs[0], K) - unproject(um, v, zs[1], K)
        dv = unproject(u, vp, zs[2], K) - unproject(u, vm, zs[3], K)
        n_C = np.cross(du, dv)
        n_C /= np.maximum(np.linalg.norm(n_C, axis=-1, keepdims=True), 1e-12)
        smooth = np.all([(zk > 0.05) & (np.abs(zk - z) < 0.1 * z) for zk in zs], axis=0)
        n_C[~smooth] = np.nan
        flip = np.sum(n_C * p_grid, axis=-1) > 0  # face the camera (at the origin of its frame)
        n_C[flip] *= -1
        n_C = n_C[ok]
    v, u, z, p_C = v[ok], u[ok], z[ok], p_grid[ok]
    pts = transform_points(T_L_C, p_C)
    if with_normals:
        return pts, z, np.stack([v, u], axis=1), n_C @ T_L_C[:3, :3].T
    return pts, z, np.stack([v, u], axis=1)


def seed_gaussians(scene, agent: str, keyframes: list[int], conf: dict, stats: dict | None = None) -> GaussianMap:
    """One Gaussian per strided valid-depth pixel, voxel-deduplicated (nearest observation kept).

    Scale σ = z·stride/f (the pixel footprint, SplaTAM). With `surfel_thickness` (a fraction of
    σ) each Gaussian whose pixel has a reliable depth tangent plane is flattened along the surface
    normal (docs/METHOD.md §4.3's option): a flat splat renders the surface's depth from any viewpoint,
    where an isotropic blob's depth depends on where it is seen from. With `depth_filter` the
    keyframe depths first pass the multi-view agreement of depth_filter.py; its fitted noise and
    kept fraction go into `stats` (when given) under "depth_filter"."""
    K = np.asarray(scene.camera(agent).K, float)
    f = 0.5 * (K[0, 0] + K[1, 1])
    traj = scene.poses(agent)
    thin = conf.get("surfel_thickness")
    depths = [scene.depth_m(agent, i) for i in keyframes]
    noise, fstats = None, {}
    if conf.get("depth_filter"):
        from methods.corefgs import depth_filter

        fconf = resolve_conf(depth_filter.confs, conf["depth_filter"], what="depth filter conf")
        T_L_C = [traj.pose(i).matrix() for i in keyframes]
        depths, noise, fstats = depth_filter.filter_keyframes(
            depths, T_L_C, K, conf["pixel_stride"], conf["max_depth_m"], fconf
        )
        if stats is not None:
            stats["depth_filter"] = fstats
    P, Z, RGB, N = [], [], [], []
    for i, depth in zip(keyframes, depths, strict=True):
        got = backproject(
            depth,
            K,
            traj.pose(i).matrix(),
            conf["pixel_stride"],
            conf["max_depth_m"],
            with_normals=bool(thin),
        )
        pts, z, vu = got[:3]
        rgb = scene.rgb(agent, i)
        P.append(pts)
        Z.append(z)
        RGB.append(rgb[vu[:, 0], vu[:, 1]].astype(np.float32) / 255.0)
        if thin:
            N.append(got[3])
    if not P or sum(len(p) for p in P) == 0:
        raise MappingError(f"agent {agent}: no valid depth in its keyframes")
    P, Z, RGB = np.concatenate(P), np.concatenate(Z), np.concatenate(RGB)
    # nearest observation per voxel: sort by depth, keep the first of each voxel
    order = np.argsort(Z, kind="stable")
    vox = np.floor(P[order] / conf["voxel_m"]).astype(np.int64)
    _, first = np.unique(vox, axis=0, return_index=True)
    keep = order[np.sort(first)]
    if noise is not None and fstats.get("applied") and conf.get("redundant_k"):
        red = drop_redundant(P[keep], noise.sigma(Z[keep]), conf["redundant_k"], conf["voxel_m"])
        if stats is not None:
            stats["depth_filter"]["redundant_dropped"] = int(red.size - red.sum())
        keep = keep[red]
    P, Z, RGB = P[keep], Z[keep], RGB[keep]
    sigma = np.maximum(Z * conf["pixel_stride"] / f, conf["voxel_m"] * 0.5)
    log_scales = np.repeat(np.log(sigma)[:, None], 3, axis=1).astype(np.float32)
    quats = None
    if thin:
        normals = np.concatenate(N)[keep]
        flat = np.all(np.isfinite(normals), axis=1)
        quats = np.tile(np.float32([1, 0, 0, 0]), (len(P), 1))
        quats[flat] = quats_wxyz_z_to(normals[flat]).astype(np.float32)
        log_scales[flat, 2] += math.log(thin)
    o = conf["opacity_init"]
    return GaussianMap.from_arrays(
        P,
        quats_wxyz=quats,
        log_scales=log_scales,
        opacity_logits=np.full(len(P), math.log(o / (1 - o)), np.float32),
        colors=RGB,
        frame=f"local_{agent}",
    )


def seed_from_points(points: np.ndarray, colors: np.ndarray, conf: dict, frame: str) -> GaussianMap:
    """One isotropic Gaussian per sparse SfM point (the rgb track: no depth to back-project), of
    radius the mean distance to its 3 nearest points, clipped to [voxel/2, 8 voxels], so that
    neighbouring points' splats meet on a surface; points closer than `voxel_m` merged (first kept)."""
    from scipy.spatial import cKDTree

    P = np.asarray(points, np.float64)
    if len(P) < 4:
        raise MappingError(f"{frame}: {len(P)} SfM point(s), too few to seed a map")
    vox = np.floor(P / conf["voxel_m"]).astype(np.int64)
    _, first = np.unique(vox, axis=0, return_index=True)
    keep = np.sort(first)
    P, C = P[keep], np.asarray(colors, np.float32)[keep]
    d, _ = cKDTree(P).query(P, k=min(4, len(P)))
    r = np.clip(d[:, 1:].mean(axis=1), 0.5 * conf["voxel_m"], 8 * conf["voxel_m"])
    o = conf["opacity_init"]
    return GaussianMap.from_arrays(
        P,
        log_scales=np.repeat(np.log(r)[:, None], 3, axis=1).astype(np.float32),
        opacity_logits=np.full(len(P), math.log(o / (1 - o)), np.float32),
        colors=C,
        frame=frame,
    )


def drop_redundant(P: np.ndarray, sigma: np.ndarray, k: float, voxel_m: float) -> np.ndarray:
    """Keep-mask (N,) of seeds: a seed is redundant when a seed of a lower noise band lies within
    k·σ of it (bands: k·σ in [voxel·2^l, voxel·2^(l+1)), so a lower band's σ is below this one's,
    by up to half). The nearest-observation voxel rule alone keeps the far,
    noisy observations of a surface in every voxel off it that they scatter into, so the
    surface's thickness is set by its worst observations; this keeps the best (surfel fusion's
    rule that a better measurement replaces a worse one within its noise, e.g. ElasticFusion).
    Seeds with k·σ below the voxel are never dropped: exact depth keeps everything."""
    from scipy.spatial import cKDTree

    keep = np.ones(len(P), bool)
    radius = k * sigma
    level = np.where(radius < voxel_m, -1, np.floor(np.log2(np.maximum(radius, voxel_m) / voxel_m))).astype(int)
    for lv in range(0, int(level.max(initial=-1)) + 1):
        me = np.nonzero(level == lv)[0]
        good = np.nonzero(level < lv)[0]  # σ below this band's lower edge
        if len(me) == 0 or len(good) == 0:
            continue
        tree = cKDTree(P[good])
        d, _ = tree.query(P[me], k=1, distance_upper_bound=float(radius[me].max()))
        keep[me[d <= radius[me]]] = False
    return keep


# --------------------------------------------------------------------------- refinement


def _instance_losses(feat: torch.Tensor, seg: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """OpenGaussian eq. 1 (intra-mask cohesion) and eq. 2 (inter-mask separation) on one view.

    feat: (H, W, 6) rendered instance features; seg: (H, W) segment ids, 0 = no segment."""
    import torch

    m = seg.reshape(-1)
    fl = feat.reshape(-1, feat.shape[-1])
    ids, inv = torch.unique(m[m > 0], return_inverse=True)
    if len(ids) < 2:
        z = feat.sum() * 0
        return z, z
    f = fl[m > 0]
    cnt = torch.bincount(inv, minlength=len(ids)).to(f.dtype)
    mean = torch.zeros(len(ids), f.shape[1], dtype=f.dtype).index_add_(0, inv, f) / cnt[:, None]
    d = torch.linalg.norm(f - mean[inv], dim=1)
    coh = (torch.zeros(len(ids), dtype=f.dtype).index_add_(0, inv, d) / cnt).mean()
    dist2 = ((mean[:, None, :] - mean[None, :, :]) ** 2).sum(-1)
    off = ~torch.eye(len(ids), dtype=torch.bool)
    sep = (1.0 / (dist2[off] + 1.0)).mean()
    return coh, sep


def _downsample_nearest(img: np.ndarray, w: int, h: int) -> np.ndarray:
    import cv2

    return cv2.resize(img, (w, h), interpolation=cv2.INTER_NEAREST)


def refine_map(
    gmap: GaussianMap, scene, agent: str, keyframes: list[int], conf: dict, progress: bool = False
) -> tuple[GaussianMap, dict]:
    """Adam over colours, opacities, scales and instance features (means and rotations fixed)."""
    import cv2
    import torch

    from methods.corefgs.rasterizer import Camera, render

    rng = np.random.default_rng(conf["seed"])
    torch.manual_seed(conf["seed"])
    cam = scene.camera(agent)
    traj = scene.poses(agent)
    views = []
    for i in keyframes:
        T_C_L = np.linalg.inv(traj.pose(i).matrix())
        c = Camera.from_opencv(cam.K, cam.width, cam.height, T_C_L).scaled(conf["render_width"] / cam.width)
        rgb = cv2.resize(scene.rgb(agent, i), (c.width, c.height), interpolation=cv2.INTER_AREA)
        d = scene.depth_m(agent, i)
        d = _downsample_nearest(np.where(np.isfinite(d), d, 0).astype(np.float32), c.width, c.height)
        seg = _downsample_nearest(scene.masks2d(agent, i).astype(np.int32), c.width, c.height)
        views.append(
            (
                c,
                torch.from_numpy(rgb.astype(np.float32) / 255),
                torch.from_numpy(d),
                torch.from_numpy(seg.astype(np.int64)),
            )
        )
    means = torch.from_numpy(gmap.means)
    quats = torch.from_numpy(gmap.quats_wxyz)
    gen = np.random.default_rng(conf["seed"] + 1)
    params = {
        "colors": torch.from_numpy(gmap.colors.copy()).requires_grad_(),
        "opacity_logits": torch.from_numpy(gmap.opacity_logits.copy()).requires_grad_(),
        "log_scales": torch.from_numpy(gmap.log_scales.copy()).requires_grad_(),
        "instance_feats": torch.from_numpy(gen.normal(size=(len(gmap), 6)).astype(np.float32) * 0.1).requires_grad_(),
    }
    opt = torch.optim.Adam([{"params": [v], "lr": conf["lr"][k]} for k, v in params.items()])
    from tqdm import tqdm

    losses = []
    for _it in tqdm(range(conf["iters"]), desc=f"map {agent}: refine", leave=False, disable=not progress):
        c, rgb, d, seg = views[int(rng.integers(len(views)))]
        feats = torch.cat([params["colors"], params["instance_feats"]], dim=1)
        out = render(means, quats, params["log_scales"], params["opacity_logits"], feats, c)
        valid = d > 0
        l_rgb = (out.features[..., :3] - rgb).abs().mean()
        l_d = ((out.depth - d).abs() * valid).sum() / valid.sum().clamp(min=1)
        coh, sep = _instance_losses(out.features[..., 3:], seg)
        loss = l_rgb + conf["lambda_depth"] * l_d + conf["instance_weight"] * (sep + conf["cohesion_weight"] * coh)
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            params["colors"].clamp_(0, 1)
        losses.append(float(loss.detach()))
    out_map = GaussianMap(
        gmap.means,
        gmap.quats_wxyz,
        params["log_scales"].detach().numpy(),
        params["opacity_logits"].detach().numpy(),
        params["colors"].detach().numpy(),
        params["instance_feats"].detach().numpy(),
        gmap.leaf_ids,
        gmap.frame,
    )
    keep = np.nonzero(out_map.opacities >= conf["prune_opacity"])[0]
    out_map = out_map.subset(keep)
    return out_map, {
        "loss_first": losses[0] if losses else None,
        "loss_last": float(np.mean(losses[-10:])) if losses else None,
        "pruned": int(len(gmap) - len(keep)),
    }


# --------------------------------------------------------------------------- leaves


def cluster_leaves(gmap: GaussianMap, conf: dict) -> np.ndarray:
    """OpenGaussian's two-level codebook: leaf ids (N,), -1 for Gaussians in tiny leaves."""
    from scipy.cluster.vq import kmeans2

    n = len(gmap)
    feat = gmap.instance_feats / np.maximum(np.linalg.norm(gmap.instance_feats, axis=1, keepdims=True), 1e-9)
    xyz = gmap.means - gmap.means.mean(axis=0)
    X = np.c_[feat, conf["pos_weight"] * xyz].astype(np.float64)
    k1 = min(conf["k1"], max(1, n // 50))
    _, root = kmeans2(X, k1, minit="++", seed=conf["seed"], iter=20)
    leaf = np.full(n, -1, np.int32)
    for r in range(k1):
        idx = np.nonzero(root == r)[0]
        if len(idx) == 0:
            continue
        k2 = min(conf["k2"], max(1, len(idx) // conf["min_leaf_gaussians"]))
        if k2 == 1:
            sub = np.zeros(len(idx), int)
        else:
            _, sub = kmeans2(feat[idx].astype(np.float64), k2, minit="++", seed=conf["seed"] + r + 1, iter=20)
        leaf[idx] = r * conf["k2"] + sub
    ids, counts = np.unique(leaf, return_counts=True)
    leaf[np.isin(leaf, ids[counts < conf["min_leaf_gaussians"]])] = -1
    return leaf


# --------------------------------------------------------------------------- stage


def main(scene, agent: str, conf: dict | str = DEFAULT_CONF, progress: bool = False) -> LocalMap:
    """The local semantic Gaussian map of `agent` of a coquad.dataset.Scene, in its local frame."""
    conf = resolve_conf(confs, conf, DEFAULT_CONF, "mapping conf")
    t0 = time.time()
    n = len(scene.timestamps(agent))
    keyframes = usable_frames(scene, agent, range(0, n, conf["keyframe_stride"]))
    if not keyframes:
        raise MappingError(f"agent {agent}: no keyframe has a pose")
    seed_stats: dict = {}
    if hasattr(scene, "seed_points"):  # the rgb track: no sensor depth, the SfM points instead
        seeded = seed_from_points(*scene.seed_points(agent), conf, f"local_{agent}")
        seed_stats["seeded_from"] = "sfm points"
    else:
        seeded = seed_gaussians(scene, agent, keyframes, conf, seed_stats)
    t1 = time.time()
    gmap, rstats = refine_map(seeded, scene, agent, keyframes, conf, progress)
    t2 = time.time()
    if hasattr(scene, "set_map"):  # the rgb track: lifting's depth test uses this map's rendered depth
        scene.set_map(agent, gmap)
    if conf.get("leaves", "lifted") == "lifted":
        from methods.corefgs import lifting

        gmap.leaf_ids = lifting.main(gmap, scene, agent, conf.get("lifting", "default"))
    else:
        gmap.leaf_ids = cluster_leaves(gmap, conf)
    stats = {
        "seeded": len(seeded),
        "gaussians": len(gmap),
        "keyframes": len(keyframes),
        "leaves": int(len(np.unique(gmap.leaf_ids[gmap.leaf_ids >= 0]))),
        "seconds": {"seed": t1 - t0, "refine": t2 - t1, "leaves": time.time() - t2},
        **seed_stats,
        **rstats,
    }
    return LocalMap(agent, gmap, keyframes, stats)


def agent_maps(scene, agents, conf, progress: bool, save_dir, times: dict, out: dict) -> dict:
    """`main` for each agent: {agent: its LocalMap}; each map's time and stats go into `times`
    and `out` under `map_<agent>`, and its Gaussians into `save_dir/<agent>.npz|.ply` if given."""
    maps = {}
    for ag in agents:
        t = time.time()
        maps[ag] = main(scene, ag, conf, progress)
        times[f"map_{ag}"] = time.time() - t
        out[f"map_{ag}"] = maps[ag].stats
        if save_dir is not None:
            save_dir.mkdir(parents=True, exist_ok=True)
            maps[ag].gmap.save_npz(save_dir / f"{ag}.npz")
            maps[ag].gmap.save_ply(save_dir / f"{ag}.ply")
    return maps
