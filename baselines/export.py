"""Export one agent of a scene to what 3DGS-style methods read: COLMAP `sparse/0` or nerfstudio.

Only the public rgbd-posed input of the scene is used (RGB, depth, `masks2d`, intrinsics and the
agent's local poses `T_L_C`); nothing under `annotations/` is read. The exported model lives in the
agent's own local frame `L<X>`, in metres, so a method trained on it gives results in `L<X>` and
its camera poses can be compared with `poses.txt` directly.

Conventions converted here (docs/FORMAT.md §1 on the coquad side):

- **Pixel centres.** coquad's `K` is in the OpenCV convention (centre of the top-left pixel at
  (0, 0)). COLMAP puts that centre at (0.5, 0.5), and nerfstudio shoots the ray of pixel (i, j)
  through (j + 0.5, i + 0.5) with its `cx`, `cy` (`Cameras.get_image_coords`, pixel_offset=0.5),
  so both get `cx + 0.5`, `cy + 0.5`; the focal lengths are unchanged.
- **COLMAP poses.** `images.txt` holds world-to-camera `R_C_L`, `t_C_L` (quaternion w x y z,
  Hamilton); the camera centre is `-R^T t`. The camera axes are OpenCV's (x right, y down, z
  forward), so only the direction of the transform changes.
- **nerfstudio poses.** `transform_matrix` is camera-to-world in the OpenGL/Blender camera axes
  (x right, y up, z back): `T_L_C · diag(1, -1, -1, 1)`.

`points3D.txt` is a subsample of the depth maps back-projected into `L` and coloured from the RGB,
with empty tracks: COLMAP's text reader and pycolmap accept a point with no track, and the 3DGS
loader (`scene/dataset_readers.py`, `read_points3D_text`) reads only x y z r g b error. Each image
line of `images.txt` is followed by an empty POINTS2D line, as the format requires.

Use `main()` for the command line (`coquad export DATASET --scene sim/S1 --agent A --format
colmap|nerfstudio --out DIR`); the export functions take a `Scene`.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from coquad import __version__
from coquad.dataset import Camera, Dataset, DatasetError, Scene, frame_name
from coquad.errors import CoquadError
from coquad.geometry import quats_xyzw_to_matrices
from coquad.io import IOFormatError, atomic_directory, dumps_json, sha256_file, write_depth_mm

FORMATS = ("colmap", "nerfstudio")
#: The OpenCV → OpenGL camera-axis flip (y and z negated), applied on the right of `T_L_C`.
CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])
#: COLMAP and nerfstudio put the centre of the top-left pixel at (0.5, 0.5); coquad/OpenCV at (0, 0).
PIXEL_CENTRE_SHIFT = 0.5


class ExportError(CoquadError):
    """An export that cannot be made: unknown scene or agent, an existing output, unusable data."""


# --------------------------------------------------------------------------- public API


def export_colmap(
    scene: Scene,
    agent: str,
    out: Path,
    points_per_frame: int = 2000,
    rng_seed: int = 0,
    *,
    hardlink: bool = False,
    command: str | None = None,
) -> Path:
    """Write a COLMAP text model of `agent`'s frames of `scene` to `out`; returns `out`.

    Layout: `images/NNNNNN.png` (the RGB frames), `sparse/0/{cameras,images,points3D}.txt` (one
    PINHOLE camera, every frame registered with its pose `T_L_C`, `points_per_frame` depth pixels
    per frame back-projected into `L`), `depth/NNNNNN.png` (uint16 millimetres, z-depth),
    `masks2d/NNNNNN.png` (uint16 segment ids), `poses_T_L_C.txt` and `timestamps.txt` (copies),
    `README.txt`. `out` must not exist or be an empty folder; it is built in a temporary sibling
    folder and renamed into place, so nothing half-written is left on error. With `hardlink=True`
    the images are hard links to the dataset's files where possible (do not edit them then).
    """
    return _export("colmap", scene, agent, out, points_per_frame, rng_seed, hardlink, command).path


def export_nerfstudio(
    scene: Scene,
    agent: str,
    out: Path,
    *,
    points_per_frame: int = 2000,
    rng_seed: int = 0,
    hardlink: bool = False,
    command: str | None = None,
) -> Path:
    """Write a nerfstudio dataset (`transforms.json`) of `agent`'s frames of `scene`; returns `out`.

    Layout: `images/`, `depth/` (uint16 mm, `depth_unit_scale_factor` 0.001), `masks2d/`,
    `transforms.json` (shared OPENCV intrinsics with zero distortion, one frame per image with the
    OpenGL camera-to-L `transform_matrix`), `sparse_pc.ply` (the back-projected depth points, named
    by `ply_file_path`, which splatfacto uses to initialise), `poses_T_L_C.txt`, `timestamps.txt`,
    `README.txt`. Same rules for `out` as `export_colmap`.
    """
    return _export("nerfstudio", scene, agent, out, points_per_frame, rng_seed, hardlink, command).path


def main(dataset: str, scene_key: str, agent: str, fmt: str, out: str) -> int:
    """`coquad export DATASET --scene KEY --agent X --format colmap|nerfstudio --out DIR`.

    Prints one line on success and returns 0. Bad input raises `ExportError` (a `CoquadError`,
    which the CLI prints as one line with exit code 2).
    """
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r} (use one of: {', '.join(FORMATS)})")
    try:
        scene = Dataset(dataset).scene(scene_key)
    except DatasetError as e:
        raise ExportError(str(e)) from None
    command = f"coquad export {dataset} --scene {scene_key} --agent {agent} --format {fmt} --out {out}"
    res = _export(fmt, scene, agent, Path(out), 2000, 0, False, command)
    print(
        f"wrote {fmt} export of {scene_key} agent {agent} to {res.path} "
        f"({res.num_frames} frames, {res.num_points} points, frame L{agent}, metres)"
    )
    return 0


# --------------------------------------------------------------------------- internals


@dataclass
class _Result:
    path: Path
    num_frames: int
    num_points: int


def _export(fmt: str, scene: Scene, agent: str, out: Path, points_per_frame: int, rng_seed: int,
            hardlink: bool, command: str | None) -> _Result:
    out = Path(out)
    if isinstance(points_per_frame, bool) or not isinstance(points_per_frame, (int, np.integer)) \
            or points_per_frame < 1:
        raise ExportError(f"points_per_frame must be a positive integer, got {points_per_frame!r}")
    try:
        cam = _check_inputs(scene, agent)
        _check_out(out)
        # built in a hidden sibling and renamed into place only on success (an empty `out` is replaced)
        with atomic_directory(out, overwrite=True) as tmp:
            n_frames, n_points = _write(fmt, scene, agent, cam, tmp, int(points_per_frame), rng_seed,
                                        hardlink, command)
    except (DatasetError, IOFormatError) as e:
        raise ExportError(str(e)) from None
    except OSError as e:
        raise ExportError(f"{out}: cannot write the export ({e.strerror or e})") from None
    return _Result(out, n_frames, n_points)


def _check_inputs(scene: Scene, agent: str) -> Camera:
    if agent not in scene.info.agents:
        raise ExportError(f"{scene.key}: no agent {agent!r} (agents: {', '.join(scene.agents)})")
    if "rgbd-posed" not in scene.info.tracks:
        raise ExportError(f"{scene.key}: the scene has no rgbd-posed track, so its poses may not be used")
    if scene.info.agents[agent].num_frames < 1:
        raise ExportError(f"{scene.key}: agent {agent} has no mapping frames")
    cam = scene.camera(agent)
    if any(float(d) != 0.0 for d in cam.distortion):
        raise ExportError(
            f"{scene.key}: agent {agent}'s camera has distortion {list(cam.distortion)}; "
            "the export writes an undistorted PINHOLE camera, so undistort the images first"
        )
    if abs(float(cam.K[0, 1])) > 1e-12:
        raise ExportError(f"{scene.key}: agent {agent}'s K has a skew term; PINHOLE cannot hold it")
    return cam


def _check_out(out: Path) -> None:
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ExportError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        raise ExportError(f"{out}: exists and is not empty; choose a new output folder")


def _progress(it: Iterable, total: int, desc: str) -> Iterable:
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, unit="frame", leave=False, disable=None)


def _place(src: Path, dst: Path, hardlink: bool) -> None:
    if not src.is_file():
        raise ExportError(f"{src}: file not found")
    if hardlink:
        try:
            os.link(src, dst)
            return
        except OSError:
            pass  # another file system, or links not allowed: copy
    shutil.copyfile(src, dst)


def _w2c(T_L_C: np.ndarray, q_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP's world-to-camera quaternion (w, x, y, z) and translation of a camera-to-L pose.

    The inverse rotation's quaternion is the conjugate; the translation is computed with the
    rotation of that written quaternion, so `-R^T t` gives back the camera centre to rounding.
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    q = q / np.linalg.norm(q)
    q_cw_xyzw = np.array([-q[0], -q[1], -q[2], q[3]])
    if q_cw_xyzw[3] < 0:
        q_cw_xyzw = -q_cw_xyzw
    R_cw = quats_xyzw_to_matrices(q_cw_xyzw)
    t_cw = -R_cw @ T_L_C[:3, 3]
    return np.array([q_cw_xyzw[3], *q_cw_xyzw[:3]]), t_cw


def _backproject(scene: Scene, agent: str, cam: Camera, T: np.ndarray, points_per_frame: int,
                 rng_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(N×3 float64 points in L, N×3 uint8 colours): a random subsample of each frame's valid depth."""
    rng = np.random.default_rng(rng_seed)
    K_inv = np.linalg.inv(np.asarray(cam.K, dtype=np.float64))
    W, H = cam.width, cam.height
    xyz, rgb = [], []
    n = len(T)
    for i in _progress(range(n), n, "points3D"):
        depth = scene.depth_m(agent, i)
        colour = scene.rgb(agent, i)
        if depth.shape != (H, W) or colour.shape[:2] != (H, W):
            raise ExportError(
                f"{scene.key}: agent {agent} frame {frame_name(i)} is not {W}×{H} "
                f"(depth {depth.shape[::-1]}, rgb {colour.shape[1::-1]})"
            )
        flat = np.flatnonzero(np.isfinite(depth.reshape(-1)) & (depth.reshape(-1) > 0))
        if flat.size == 0:
            continue
        pick = np.sort(rng.choice(flat, size=min(points_per_frame, flat.size), replace=False))
        v, u = np.divmod(pick, W)
        z = depth.reshape(-1)[pick].astype(np.float64)
        p_C = (np.stack([u, v, np.ones_like(u)], axis=1).astype(np.float64) @ K_inv.T) * z[:, None]
        xyz.append(p_C @ T[i, :3, :3].T + T[i, :3, 3])
        rgb.append(colour.reshape(-1, 3)[pick])
    if not xyz:
        raise ExportError(f"{scene.key}: agent {agent} has no valid depth pixel in any frame")
    return np.concatenate(xyz), np.concatenate(rgb).astype(np.uint8)


def _write(fmt: str, scene: Scene, agent: str, cam: Camera, tmp: Path, points_per_frame: int,
           rng_seed: int, hardlink: bool, command: str | None) -> tuple[int, int]:
    traj = scene.poses(agent)
    stamps = scene.timestamps(agent)
    T = traj.matrices()
    names = scene.frame_ids(agent)
    adir = scene.agent_dir(agent)
    n = len(names)

    for sub in ("images", "depth", "masks2d"):
        (tmp / sub).mkdir()
    mm = abs(cam.depth_scale - 0.001) < 1e-15
    for i, name in _progress(enumerate(names), n, "copy frames"):
        _place(adir / "rgb" / f"{name}.png", tmp / "images" / f"{name}.png", hardlink)
        if mm:
            _place(adir / "depth" / f"{name}.png", tmp / "depth" / f"{name}.png", hardlink)
        else:  # the dataset's unit is not millimetres: rewrite (invalid stays 0)
            write_depth_mm(tmp / "depth" / f"{name}.png", scene.depth_m(agent, i))
        _place(adir / "masks2d" / f"{name}.png", tmp / "masks2d" / f"{name}.png", hardlink)
    shutil.copyfile(adir / "poses.txt", tmp / "poses_T_L_C.txt")
    shutil.copyfile(adir / "timestamps.txt", tmp / "timestamps.txt")

    xyz, rgb = _backproject(scene, agent, cam, T, points_per_frame, rng_seed)
    fx, fy = float(cam.K[0, 0]), float(cam.K[1, 1])
    cx, cy = float(cam.K[0, 2]) + PIXEL_CENTRE_SHIFT, float(cam.K[1, 2]) + PIXEL_CENTRE_SHIFT

    if fmt == "colmap":
        sp = tmp / "sparse" / "0"
        sp.mkdir(parents=True)
        _write_colmap_text(sp, cam, fx, fy, cx, cy, T, traj.quats_xyzw, names, xyz, rgb)
    else:
        _write_ply(tmp / "sparse_pc.ply", xyz, rgb)
        frames = []
        for i, name in enumerate(names):
            frames.append({
                "file_path": f"images/{name}.png",
                "transform_matrix": (T[i] @ CV_TO_GL).tolist(),
                "depth_file_path": f"depth/{name}.png",
                # Not `mask_path`: nerfstudio reads that as a binary keep-mask (0 = ignore the
                # pixel), and these are segment ids with 0 = no segment. Ignored by nerfstudio.
                "masks2d_path": f"masks2d/{name}.png",
                "timestamp": float(stamps[i]),
                "coquad_frame": name,
            })
        meta = {
            "camera_model": "OPENCV",
            "fl_x": fx, "fl_y": fy, "cx": cx, "cy": cy,
            "w": int(cam.width), "h": int(cam.height),
            "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0,
            "depth_unit_scale_factor": 0.001,
            "ply_file_path": "sparse_pc.ply",
            "frames": frames,
            "coquad": {
                "scene": scene.key, "agent": agent, "frame": f"L{agent}", "units": "metres",
                "camera_convention": "OpenGL camera-to-world (x right, y up, z back) = T_L_C · diag(1,-1,-1,1)",
                "pixel_convention": "pixel centres at +0.5 (cx = cx_opencv + 0.5)",
                "K_opencv": np.asarray(cam.K, dtype=float).tolist(),
                "coquad_version": __version__,
            },
        }
        (tmp / "transforms.json").write_text(dumps_json(meta), encoding="utf-8")

    (tmp / "README.txt").write_text(
        _readme(fmt, scene, agent, cam, fx, fy, cx, cy, n, len(xyz), points_per_frame, rng_seed, command),
        encoding="utf-8",
    )
    return n, len(xyz)


def _write_colmap_text(sp: Path, cam: Camera, fx: float, fy: float, cx: float, cy: float,
                       T: np.ndarray, quats_xyzw: np.ndarray, names: list[str], xyz: np.ndarray,
                       rgb: np.ndarray) -> None:
    r = repr
    (sp / "cameras.txt").write_text(
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "# Number of cameras: 1\n"
        f"1 PINHOLE {int(cam.width)} {int(cam.height)} {r(fx)} {r(fy)} {r(cx)} {r(cy)}\n",
        encoding="utf-8",
    )
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(names)}, mean observations per image: 0",
    ]
    for i, name in enumerate(names):
        q, t = _w2c(T[i], quats_xyzw[i])
        lines.append(" ".join([str(i + 1), *(r(float(v)) for v in q), *(r(float(v)) for v in t), "1", f"{name}.png"]))
        lines.append("")  # POINTS2D: none (the points have no tracks)
    (sp / "images.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")

    with open(sp / "points3D.txt", "w", encoding="utf-8") as f:
        f.write(
            "# 3D point list with one line of data per point:\n"
            "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
            f"# Number of points: {len(xyz)}, mean track length: 0\n"
        )
        ids = np.arange(1, len(xyz) + 1)
        chunk = 200_000
        for s in range(0, len(xyz), chunk):
            f.writelines(
                f"{k} {x:.9g} {y:.9g} {z:.9g} {cr} {cg} {cb} 0\n"
                for k, (x, y, z), (cr, cg, cb) in zip(
                    ids[s:s + chunk].tolist(), xyz[s:s + chunk].tolist(), rgb[s:s + chunk].tolist()
                )
            )


def _write_ply(path: Path, xyz: np.ndarray, rgb: np.ndarray) -> None:
    """Binary little-endian PLY, x y z float32 + red green blue uchar (what nerfstudio/open3d read)."""
    v = np.empty(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                  ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    v["x"], v["y"], v["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    v["red"], v["green"], v["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(xyz)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "end_header\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(v.tobytes())


def _readme(fmt: str, scene: Scene, agent: str, cam: Camera, fx: float, fy: float, cx: float, cy: float,
            n_frames: int, n_points: int, points_per_frame: int, rng_seed: int, command: str | None) -> str:
    manifest = scene.root / "coquad.json"
    sha = sha256_file(manifest) if manifest.is_file() else "(no manifest)"
    K = np.asarray(cam.K, dtype=float)
    if command is None:
        fn = "export_colmap" if fmt == "colmap" else "export_nerfstudio"
        command = (f"baselines.export.{fn}(Scene({str(scene.root)!r}, {scene.split!r}, {scene.name!r}), "
                   f"{agent!r}, out, points_per_frame={points_per_frame}, rng_seed={rng_seed})")
    common = f"""CoQuad-Ref export ({fmt}) of scene {scene.key}, agent {agent}

Produced by: {command}
coquad {__version__}; dataset {scene.root} (coquad.json sha256 {sha})

Input: the PUBLIC rgbd-posed track of agent {agent} only (rgb, depth, masks2d, camera.json and the
local poses T_L_C of poses.txt). Nothing under annotations/ was read. Use this export only for
the rgbd-posed track: the rgb track may not use the poses.

Frame: everything is in agent {agent}'s own local odometry frame L{agent} (the frame of its
poses.txt), in metres. L{agent} is an unknown rigid transform of the world and of the other
agents' frames; it is not necessarily z-up.

Frames: {n_frames} mapping frames, NNNNNN = 000000 ... (row i of poses_T_L_C.txt and timestamps.txt
belongs to image i; file names are those of the dataset).
Images: images/NNNNNN.png, 8-bit RGB, {cam.width}x{cam.height}.
Depth: depth/NNNNNN.png, uint16, millimetres (metres = value * 0.001), z-depth (along the optical
axis, not along the ray), 0 = invalid.
Segments: masks2d/NNNNNN.png, uint16 class-agnostic segment ids per frame (SAM-like), 0 = none;
ids are unrelated across frames.
Poses: poses_T_L_C.txt, TUM (t tx ty tz qx qy qz qw), camera-to-L, OpenCV camera axes
(x right, y down, z forward); a copy of the dataset's poses.txt.

Intrinsics: dataset K (OpenCV convention, centre of the top-left pixel at (0, 0)):
  fx={float(K[0, 0])!r} fy={float(K[1, 1])!r} cx={float(K[0, 2])!r} cy={float(K[1, 2])!r}
Written here with the centre of the top-left pixel at (0.5, 0.5), i.e. cx + 0.5, cy + 0.5:
  fx={fx!r} fy={fy!r} cx={cx!r} cy={cy!r}
No distortion.

Points: {n_points} points, up to {points_per_frame} valid depth pixels per frame picked at random
(seed {rng_seed}), back-projected into L{agent} and coloured from the RGB.
"""
    if fmt == "colmap":
        return common + f"""
COLMAP text model: sparse/0/cameras.txt (one PINHOLE camera: fx fy cx cy as above),
sparse/0/images.txt (IMAGE_ID = frame index + 1, world-to-camera QW QX QY QZ TX TY TZ, i.e. the
inverse of T_L_C, camera centre = -R^T t; the POINTS2D line of every image is empty),
sparse/0/points3D.txt (POINT3D_ID X Y Z R G B ERROR with ERROR 0 and no track).
Images are in images/, as COLMAP's and 3DGS's loaders expect (`-s <this folder>`).
Note: the original 3DGS reads only the focal lengths of a PINHOLE camera and assumes the principal
point at the image centre; on first use it writes sparse/0/points3D.ply next to points3D.txt.
"""
    return common + """
nerfstudio: transforms.json with shared intrinsics (camera_model OPENCV, zero distortion, fl_x fl_y
cx cy w h as above) and per frame file_path, depth_file_path and transform_matrix = camera-to-L in
the OpenGL/Blender camera axes (x right, y up, z back) = T_L_C * diag(1, -1, -1, 1). No
applied_transform. depth_unit_scale_factor 0.001 is written for information; nerfstudio takes it
from its dataparser option --depth-unit-scale-factor, whose default is 0.001 (millimetres).
sparse_pc.ply (ply_file_path) holds the points for splatfacto's initialisation. masks2d are listed
as masks2d_path, not mask_path: nerfstudio would read mask_path as a binary keep-mask.
"""
