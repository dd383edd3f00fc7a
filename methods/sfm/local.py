"""Structure from motion of one image sequence with pycolmap (docs/METHOD.md §5.1).

`reconstruct(images, camera, work_dir, conf)`: SIFT extraction with the intrinsics fixed, matching
of an explicit pair list (sequential neighbours + an exhaustive loop set over keyframes + extra
images such as query views against keyframes: no vocabulary tree, whose file pycolmap would
download), incremental mapping, then `merge_models` when the mapper split the sequence. The
result is in the reconstruction's own frame `M`: an unknown similarity of the world.

pycolmap does the extraction, matching, two-view geometry, mapping and bundle adjustment; what is
written here is the pair list, the merge of disjoint sub-models (COLMAP's model merger needs
images common to both models, which incremental sub-models never share) and the read-out.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import Sim3, invert_T

confs = {
    "default": {
        "max_num_features": 8192,
        "sequential_overlap": 10,  # frame i is matched with i+1 … i+10
        "loop_keyframes": 25,  # evenly spaced frames matched exhaustively (loop closure)
        "extra_keyframes": 50,  # frames each extra image (query view) is matched with
        "cross_keyframes": 30,  # joint SfM: evenly spaced frames of each agent, matched pairwise
        "num_threads": 2,
        "min_model_size": 5,
        # the incremental mapper's start and registration: COLMAP's defaults. Relaxed (6°, 50,
        # 15, 0.15) on a 320×240 walk of 120 frames it registered 93 frames instead of 41, but
        # its largest model's centres were 95 mm RMS off the truth instead of 26 mm
        "init_min_tri_angle": 16.0,
        "init_min_num_inliers": 100,
        "abs_pose_min_num_inliers": 30,
        "abs_pose_min_inlier_ratio": 0.25,
        # a sub-model is merged into the largest when ≥ this many 3D–3D correspondences of their
        # cross-model matches agree on one Sim(3) (LO-RANSAC, threshold relative to the model size)
        "merge_min_inliers": 100,
        "merge_min_inlier_ratio": 0.3,
        "merge_threshold": 0.01,  # × the median distance of the largest model's points to their centroid
        "seed": 0,
    },
}
confs["fast"] = {**confs["default"], "max_num_features": 4096, "sequential_overlap": 6, "loop_keyframes": 15}
DEFAULT_CONF = "default"


class SfmError(CoquadError):
    """Structure from motion could not run or registered nothing."""


@dataclass
class SfmModel:
    """One sequence reconstructed: `T_M_C` (camera-to-model, 4×4) per registered image name, the
    sparse points in M (xyz, colour 0–255, mean reprojection error px) and the statistics."""

    T_M_C: dict[str, np.ndarray]
    points_xyz: np.ndarray
    points_rgb: np.ndarray
    points_error: np.ndarray
    names: list[str]  # every input image, registered or not, in input order
    stats: dict = field(default_factory=dict)

    @property
    def registered(self) -> list[str]:
        return [n for n in self.names if n in self.T_M_C]

    @property
    def unregistered(self) -> list[str]:
        return [n for n in self.names if n not in self.T_M_C]


def _pycolmap():
    os.environ.setdefault("GLOG_minloglevel", "2")  # before import: pycolmap's per-image logging
    import pycolmap

    return pycolmap


def robust_sim3(src: np.ndarray, dst: np.ndarray, threshold: float, seed: int = -1) -> tuple[Sim3, np.ndarray] | None:
    """LO-RANSAC Sim(3) with dst ≈ s R src + t over 3D–3D correspondences
    (`pycolmap.estimate_sim3d_robust`, inlier threshold in dst's units) and its inlier mask; None
    when it finds none. `seed` ≥ 0 makes a run repeat (−1: pycolmap's random seed)."""
    pycolmap = _pycolmap()
    opts = pycolmap.RANSACOptions()
    opts.max_error = float(threshold)
    opts.random_seed = int(seed)
    res = pycolmap.estimate_sim3d_robust(np.asarray(src, float), np.asarray(dst, float), opts)
    if res is None:
        return None
    s = res["tgt_from_src"]
    S = Sim3(float(s.scale), np.asarray(s.rotation.matrix()), np.asarray(s.translation))
    return S, np.asarray(res["inlier_mask"], bool)


def colmap_camera(K: np.ndarray, width: int, height: int, distortion=(0.0,) * 5) -> tuple[str, list[float]]:
    """The COLMAP camera model and parameters of an OpenCV-convention camera (docs/FORMAT.md §2).

    COLMAP puts the centre of pixel (0, 0) at (0.5, 0.5), OpenCV at (0, 0): cx, cy shift by +0.5."""
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]) + 0.5, float(K[1, 2]) + 0.5
    d = [float(x) for x in distortion] + [0.0] * (5 - len(distortion))
    if not any(d):
        return "PINHOLE", [fx, fy, cx, cy]
    if d[4] == 0.0:
        return "OPENCV", [fx, fy, cx, cy, *d[:4]]
    return "FULL_OPENCV", [fx, fy, cx, cy, *d[:4], d[4], 0.0, 0.0, 0.0]


def pair_list(sequence: list[str], extra: list[str], conf: dict) -> list[tuple[str, str]]:
    """The image pairs to match: each frame with its next `sequential_overlap` frames, every pair
    of `loop_keyframes` evenly spaced frames, and each extra image with `extra_keyframes` evenly
    spaced frames and with the other extra images. Each unordered pair once."""
    n = len(sequence)
    pairs: set[tuple[str, str]] = set()

    def add(a: str, b: str) -> None:
        if a != b:
            pairs.add((a, b) if a < b else (b, a))

    for i in range(n):
        for j in range(i + 1, min(n, i + 1 + int(conf["sequential_overlap"]))):
            add(sequence[i], sequence[j])
    loop = np.unique(np.linspace(0, n - 1, min(n, int(conf["loop_keyframes"]))).round().astype(int)) if n else []
    for i in loop:
        for j in loop:
            add(sequence[i], sequence[j])
    keys = np.unique(np.linspace(0, n - 1, min(n, int(conf["extra_keyframes"]))).round().astype(int)) if n else []
    for e in extra:
        for i in keys:
            add(e, sequence[i])
        for f in extra:
            add(e, f)
    return sorted(pairs)


def _model_arrays(rec) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    T = {}
    for im in rec.images.values():
        if im.has_pose:
            M = np.eye(4)
            M[:3, :4] = im.cam_from_world().matrix()
            T[im.name] = invert_T(M)
    pts = list(rec.points3D.values())
    xyz = np.array([p.xyz for p in pts], dtype=np.float64).reshape(-1, 3)
    rgb = np.array([p.color for p in pts], dtype=np.uint8).reshape(-1, 3)
    err = np.array([p.error for p in pts], dtype=np.float64)
    return T, xyz, rgb, err


def _point_ids(rec, pycolmap) -> dict[str, np.ndarray]:
    """Per registered image name, the point3D id of each keypoint (−1: none)."""
    out = {}
    for im in rec.images.values():
        if not im.has_pose:
            continue
        ids = np.full(im.num_points2D(), -1, dtype=np.int64)
        for k, p2 in enumerate(im.points2D):
            if p2.has_point3D():
                ids[k] = p2.point3D_id
        out[im.name] = ids
    return out


def _shared_images_agree(rec0, reck, S: Sim3, spread: float) -> bool:
    """The images both models registered (COLMAP lets sub-models overlap) must agree once model k
    is moved by S: median rotation difference < 2°, median centre distance < 2 % of model 0's
    spread. A sub-model whose own geometry is wrong (seen: 125 mm RMS on a 100-frame walk) fits
    its shared points to a similarity but not its shared cameras. True when none are shared."""
    from coquad.geometry import rotation_angle_deg

    T0, _, _, _ = _model_arrays(rec0)
    Tk, _, _, _ = _model_arrays(reck)
    common = sorted(set(T0) & set(Tk))
    if not common:
        return True
    rot, dist = [], []
    for n in common:
        rot.append(rotation_angle_deg(S.R @ Tk[n][:3, :3], T0[n][:3, :3]))
        dist.append(float(np.linalg.norm(S.apply(Tk[n][:3, 3][None])[0] - T0[n][:3, 3])))
    return float(np.median(rot)) < 2.0 and float(np.median(dist)) < 0.02 * spread


def merge_models(recs: list, db_path: Path, conf: dict) -> tuple[list[Sim3 | None], list[int]]:
    """Into the largest model (index 0 of `recs`, sorted by size), the Sim(3) of each other model
    (None: not merged) and the number of agreeing correspondences.

    The correspondences are 3D–3D: a verified match between an image of model 0 and an image of
    model k whose two keypoints both have a triangulated point gives (X_k, X_0). LO-RANSAC
    (`pycolmap.estimate_sim3d_robust`) with a threshold of `merge_threshold` × the spread of model
    0's points; merged when ≥ `merge_min_inliers` agree, ≥ `merge_min_inlier_ratio` of those
    proposed, spread over ≥ 5 % of model 0's extent, at a scale within 10⁻²–10²."""
    pycolmap = _pycolmap()
    db = pycolmap.Database.open(str(db_path))
    try:
        id_of = {im.name: im.image_id for im in db.read_all_images()}
        ids = [_point_ids(r, pycolmap) for r in recs]
        xyz0 = np.array([p.xyz for p in recs[0].points3D.values()]).reshape(-1, 3)
        spread = float(np.median(np.linalg.norm(xyz0 - xyz0.mean(axis=0), axis=1))) if len(xyz0) else 1.0
        out: list[Sim3 | None] = [Sim3.identity()]
        counts = [0]
        for k in range(1, len(recs)):
            src, dst, corr = [], [], set()
            for na, pa in ids[0].items():
                for nb, pb in ids[k].items():
                    i, j = id_of[na], id_of[nb]
                    if not db.exists_two_view_geometry(i, j):
                        continue
                    # pycolmap returns the matches oriented as asked (image i's keypoint first)
                    m = np.asarray(db.read_two_view_geometry(i, j).inlier_matches, dtype=np.int64).reshape(-1, 2)
                    m = m[(m[:, 0] < len(pa)) & (m[:, 1] < len(pb))]
                    if not len(m):
                        continue
                    a3, b3 = pa[m[:, 0]], pb[m[:, 1]]
                    ok = (a3 >= 0) & (b3 >= 0)
                    corr.update(zip(a3[ok].tolist(), b3[ok].tolist()))
            # one correspondence per pair of points, however many image pairs saw it (models
            # may share images: COLMAP lets sub-models overlap by max_model_overlap images)
            for u, v in sorted(corr):
                dst.append(recs[0].points3D[int(u)].xyz)
                src.append(recs[k].points3D[int(v)].xyz)
            counts.append(0)
            out.append(None)
            if len(src) < int(conf["merge_min_inliers"]):
                continue
            fit = robust_sim3(np.array(src), np.array(dst), float(conf["merge_threshold"]) * spread)
            if fit is None:
                continue
            S, inl = fit
            n_in = int(inl.sum())
            counts[-1] = n_in
            # a merge must rest on many agreeing points, most of those proposed, spread over a
            # part of the scene (not a cluster that fits any similarity), at a plausible scale
            spread_in = float(np.median(np.linalg.norm(np.array(dst)[inl] - np.array(dst)[inl].mean(0), axis=1)))
            if (
                n_in >= int(conf["merge_min_inliers"])
                and n_in >= float(conf["merge_min_inlier_ratio"]) * len(src)
                and spread_in >= 0.05 * spread
                and 1e-2 < S.scale < 1e2
                and _shared_images_agree(recs[0], recs[k], S, spread)
            ):
                out[-1] = S
        return out, counts
    finally:
        db.close()


@dataclass
class ImageGroup:
    """One camera's images: a sequence in capture order and extra images (e.g. query views),
    each `(name, path)`; intrinsics K (OpenCV convention, fixed), size and distortion."""

    images: list[tuple[str, Path]]
    K: np.ndarray
    width: int
    height: int
    extra: list[tuple[str, Path]] = field(default_factory=list)
    distortion: tuple = (0.0,) * 5


def cross_pairs(a: list[str], b: list[str], k: int) -> list[tuple[str, str]]:
    """Every pair of `k` evenly spaced frames of sequence a with `k` of sequence b (joint SfM)."""
    ia = np.unique(np.linspace(0, len(a) - 1, min(len(a), k)).round().astype(int)) if a else []
    ib = np.unique(np.linspace(0, len(b) - 1, min(len(b), k)).round().astype(int)) if b else []
    return sorted({tuple(sorted((a[i], b[j]))) for i in ia for j in ib})


def reconstruct(
    groups: list[ImageGroup],
    work_dir: Path,
    conf: dict,
    progress=None,
) -> SfmModel:
    """SfM of the image `groups` together: each group's sequence matched with `pair_list`, and
    with `cross_keyframes` pairs between every two groups (`cross_pairs`; joint SfM), one camera
    per group. `work_dir` (new or empty) receives the database and the image links.
    `progress(stage: str)` is called as each stage starts."""
    pycolmap = _pycolmap()
    t0 = time.time()
    work_dir = Path(work_dir)
    img_dir = work_dir / "images"
    img_dir.mkdir(parents=True, exist_ok=True)
    names_seq = [n for g in groups for n, _ in g.images]
    names_extra = [n for g in groups for n, _ in g.extra]
    all_names = names_seq + names_extra
    if len(set(all_names)) != len(all_names):
        raise SfmError("image names must be unique")
    for g in groups:
        for n, p in [*g.images, *g.extra]:
            dst = img_dir / n
            dst.parent.mkdir(parents=True, exist_ok=True)
            if not dst.exists():
                os.symlink(Path(p).resolve(), dst)
    db = work_dir / "database.db"
    eo = pycolmap.FeatureExtractionOptions()
    eo.num_threads = int(conf["num_threads"])
    eo.sift.max_num_features = int(conf["max_num_features"])
    step = progress or (lambda s: None)
    step("features")
    times = {}
    t = time.time()
    for g in groups:  # one extraction per group: CameraMode.SINGLE gives each its own camera
        model, params = colmap_camera(g.K, g.width, g.height, g.distortion)
        ro = pycolmap.ImageReaderOptions()
        ro.camera_model = model
        ro.camera_params = ",".join(f"{v:.10g}" for v in params)
        pycolmap.extract_features(
            db,
            img_dir,
            image_names=[n for n, _ in [*g.images, *g.extra]],
            camera_mode=pycolmap.CameraMode.SINGLE,
            reader_options=ro,
            extraction_options=eo,
            device=pycolmap.Device.cpu,
        )
    times["features"] = time.time() - t
    step("matching")
    t = time.time()
    pairs = set()
    for g in groups:
        pairs.update(pair_list([n for n, _ in g.images], [n for n, _ in g.extra], conf))
    for i, gi in enumerate(groups):
        for gj in groups[i + 1 :]:
            pairs.update(cross_pairs([n for n, _ in gi.images], [n for n, _ in gj.images], conf["cross_keyframes"]))
    pairs = sorted(pairs)
    pairs_path = work_dir / "pairs.txt"
    pairs_path.write_text("".join(f"{a} {b}\n" for a, b in pairs), encoding="utf-8")
    mo = pycolmap.FeatureMatchingOptions()
    mo.num_threads = int(conf["num_threads"])
    po = pycolmap.ImportedPairingOptions()
    po.match_list_path = str(pairs_path)
    pycolmap.match_image_pairs(db, matching_options=mo, pairing_options=po, device=pycolmap.Device.cpu)
    times["matching"] = time.time() - t
    step("mapping")
    t = time.time()
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = int(conf["num_threads"])
    opts.min_model_size = int(conf["min_model_size"])
    opts.random_seed = int(conf["seed"])
    opts.ba_refine_focal_length = opts.ba_refine_principal_point = opts.ba_refine_extra_params = False
    for k in ("init_min_tri_angle", "init_min_num_inliers", "abs_pose_min_num_inliers", "abs_pose_min_inlier_ratio"):
        if conf.get(k) is not None:
            setattr(opts.mapper, k, type(getattr(opts.mapper, k))(conf[k]))
    out_dir = work_dir / "sparse"
    out_dir.mkdir(exist_ok=True)
    recs = pycolmap.incremental_mapping(db, img_dir, out_dir, options=opts)
    times["mapping"] = time.time() - t
    recs = sorted(recs.values(), key=lambda r: r.num_reg_images(), reverse=True)
    if not recs:
        return SfmModel(
            {},
            np.zeros((0, 3)),
            np.zeros((0, 3), np.uint8),
            np.zeros(0),
            all_names,
            {
                "num_images": len(all_names),
                "registered": 0,
                "registered_fraction": 0.0,
                "sub_models": 0,
                "merged": 0,
                "pairs": len(pairs),
                "seconds": {**times, "total": time.time() - t0},
            },
        )
    step("merging")
    t = time.time()
    sims, counts = merge_models(recs, db, conf) if len(recs) > 1 else ([Sim3.identity()], [0])
    times["merging"] = time.time() - t
    T_all: dict[str, np.ndarray] = {}
    xyz, rgb, err, sizes = [], [], [], []
    for r, S in zip(recs, sims):
        sizes.append(int(r.num_reg_images()))
        if S is None:
            continue
        T, x, c, e = _model_arrays(r)
        G = S.matrix()
        for n, M in T.items():
            if n in T_all:
                continue
            # camera-to-model of the merged frame: rotate and move the pose, keep it rigid (the
            # scale acts on the centre only)
            P = np.eye(4)
            P[:3, :3] = S.R @ M[:3, :3]
            P[:3, 3] = (G @ np.append(M[:3, 3], 1.0))[:3]
            T_all[n] = P
        xyz.append(S.apply(x))
        rgb.append(c)
        err.append(e)
    reproj = float(recs[0].compute_mean_reprojection_error())
    nreg_seq = sum(1 for n in names_seq if n in T_all)
    stats = {
        "num_images": len(all_names),
        "num_frames": len(names_seq),
        "registered": len(T_all),
        "registered_frames": nreg_seq,
        "registered_fraction": nreg_seq / max(1, len(names_seq)),
        "registered_extra": sum(1 for n in names_extra if n in T_all),
        "sub_models": len(recs),
        "sub_model_sizes": sizes,
        "merged": sum(1 for S in sims[1:] if S is not None),
        "merge_inliers": counts[1:],
        "mean_reprojection_error_px": reproj,
        "num_points": int(sum(len(x) for x in xyz)),
        "pairs": len(pairs),
        "seconds": {**times, "total": time.time() - t0},
    }
    return SfmModel(T_all, np.concatenate(xyz), np.concatenate(rgb), np.concatenate(err), all_names, stats)
