"""Export one agent of a scene to what 3DGS-style methods read: a COLMAP text model (`sparse/0`) or a
nerfstudio `transforms.json`, optionally with the query views as evaluation cameras.

Only the public rgbd-posed input is read, and the export lives in the agent's local frame `L<X>`, in
metres. The conventions converted (pixel centres, pose directions, camera axes) and the layout of
the query-view cameras are in docs/BASELINES.md §2.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coquad import __version__
from coquad.dataset import Camera, Dataset, DatasetError, Query, Scene, frame_name
from coquad.errors import CoquadError
from coquad.geometry import Sim3, matrix_to_quat_wxyz, quats_wxyz_to_matrices, transform_points, unproject
from coquad.io import (
    IOFormatError,
    atomic_directory,
    check_output_folder,
    dumps_json,
    read_png,
    sha256_file,
    write_depth_mm,
)
from interop.query_views import (
    QUERY_VIEWS_DIR,
    QUERY_VIEWS_FORMAT,
    QUERY_VIEWS_MANIFEST,
    VIEW_ORDER_FILE,
    QueryViewCamera,
    QueryViewError,
    query_view_cameras,
    query_view_source,
    transform_between,
    write_view_order,
)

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
    query_views: bool = False,
    T_to_A: dict[str, Sim3] | None = None,
    transform_source: str | None = None,
) -> Path:
    """Write a COLMAP text model of `agent`'s frames of `scene` to `out`; returns `out`.

    Layout: `images/NNNNNN.png` (the RGB frames), `sparse/0/{cameras,images,points3D}.txt` (one
    PINHOLE camera with cx, cy + 0.5; every frame registered with the world-to-camera inverse of
    its `T_L_C`, quaternion w x y z; `points_per_frame` depth pixels per frame back-projected into
    `L`, with empty tracks), `depth/NNNNNN.png` (uint16 millimetres, z-depth), `masks2d/NNNNNN.png`
    (uint16 segment ids), `poses_T_L_C.txt` and `timestamps.txt` (copies), `README.txt`. `out` must
    not exist or be an empty folder; it is built in a temporary sibling folder and renamed into
    place, so nothing half-written is left on error. With `hardlink=True` the images are hard links
    to the dataset's files where possible (do not edit them then).

    With `query_views=True` it also writes the evaluation cameras of the query views answered
    with this map (docs/BASELINES.md §2): `query_views/{images,sparse/0}`, `query_views.json`,
    `view_order.txt`. `T_to_A` (agent → `T_<Y>_to_A`, e.g. from `load_transforms`) brings in the
    other agents' views; `transform_source` names where it came from, for the manifest.
    """
    return _export(
        "colmap",
        scene,
        agent,
        out,
        points_per_frame,
        rng_seed,
        hardlink,
        command,
        query_views,
        T_to_A,
        transform_source,
    ).path


def export_nerfstudio(
    scene: Scene,
    agent: str,
    out: Path,
    *,
    points_per_frame: int = 2000,
    rng_seed: int = 0,
    hardlink: bool = False,
    command: str | None = None,
    query_views: bool = False,
    T_to_A: dict[str, Sim3] | None = None,
    transform_source: str | None = None,
) -> Path:
    """Write a nerfstudio dataset (`transforms.json`) of `agent`'s frames of `scene`; returns `out`.

    Layout: `images/`, `depth/` (uint16 mm, `depth_unit_scale_factor` 0.001), `masks2d/`,
    `transforms.json` (shared OPENCV intrinsics with zero distortion and cx, cy + 0.5, one frame
    per image with the OpenGL camera-to-L `transform_matrix` = `T_L_C · diag(1, -1, -1, 1)`),
    `sparse_pc.ply` (the back-projected depth points, named by `ply_file_path`, which splatfacto
    uses to initialise), `poses_T_L_C.txt`, `timestamps.txt`, `README.txt`. Same rules for `out`
    as `export_colmap`.

    With `query_views=True` the query views' cameras are added to `transforms.json` as the
    `val`/`test` split (the mapping frames are `train_filenames`), their images in
    `query_views/images/`, all-zero depth in `query_views/depth/`, and `query_views.json`,
    `view_order.txt` beside them; `T_to_A` as for `export_colmap`.
    """
    return _export(
        "nerfstudio",
        scene,
        agent,
        out,
        points_per_frame,
        rng_seed,
        hardlink,
        command,
        query_views,
        T_to_A,
        transform_source,
    ).path


def load_transforms(submission: str | os.PathLike, scene: Scene) -> dict[str, Sim3]:
    """`T_<Y>_to_A` of every agent Y of `scene` from a coquad submission (A: identity), for
    `--transform SUBMISSION`.

    Only an rgbd-posed submission is accepted: in the rgb track a method's transforms relate its
    own, arbitrarily scaled map frames, not the local frames of `poses.txt`.
    """
    from coquad.submission import SubmissionError, load_submission, read_transforms

    try:
        with load_submission(submission) as sub:
            if sub.method.track != "rgbd-posed":
                raise ExportError(
                    f"{submission}: track {sub.method.track!r}; only an rgbd-posed submission's transforms "
                    "relate the local frames of poses.txt"
                )
            if scene.key not in sub.scenes:
                have = ", ".join(sub.scenes) or "none"
                raise ExportError(f"{submission}: no scene {scene.key} (it has: {have})")
        given = read_transforms(submission, [scene.key], option="--transform")[scene.key]
    except SubmissionError as e:
        raise ExportError(str(e)) from None
    out = {"A": Sim3.identity()}
    for a in scene.agents:
        if a == "A":
            continue
        if a not in given:
            raise ExportError(
                f"{submission}: scenes.{scene.key}.registration: no T_{a}_to_A, needed to place agent {a}'s query views"
            )
        out[a] = given[a]
    return out


@dataclass(frozen=True)
class ExportResult:
    """What `main` wrote: the folder, and what it holds."""

    path: Path
    fmt: str
    scene_key: str
    agent: str
    num_frames: int
    num_points: int
    query_views: bool = False
    num_query_views: int = 0
    num_queries_covered: int = 0
    num_queries: int = 0

    def summary(self) -> str:
        """The one line `coquad export` prints."""
        qv = ""
        if self.query_views:
            qv = (
                f", {self.num_query_views} query-view camera(s) for {self.num_queries_covered}/"
                f"{self.num_queries} queries in {self.path / QUERY_VIEWS_DIR}"
            )
        return (
            f"wrote {self.fmt} export of {self.scene_key} agent {self.agent} to {self.path} "
            f"({self.num_frames} frames, {self.num_points} points, frame L{self.agent}, metres{qv})"
        )


def main(
    dataset: str | os.PathLike,
    scene_key: str,
    agent: str,
    fmt: str,
    out: str | os.PathLike,
    query_views: bool = False,
    transform: str | os.PathLike | None = None,
) -> ExportResult:
    """`coquad export DATASET --scene KEY --agent X --format colmap|nerfstudio --out DIR
    [--query-views [--transform SUBMISSION]]` as a function: export `scene_key` (split/scene)
    and return what was written.

    Bad input raises `ExportError` (a `CoquadError`: one line from the CLI, exit code 2); nothing
    is written then.
    """
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r} (use one of: {', '.join(FORMATS)})")
    check_output(dataset, out, transform)
    if transform is not None and not query_views:
        raise ExportError("--transform places the other agents' query views: it needs --query-views")
    try:
        scene = Dataset(dataset).scene(scene_key)
    except DatasetError as e:
        raise ExportError(str(e)) from None
    T_to_A = load_transforms(transform, scene) if transform is not None else None
    command = f"coquad export {dataset} --scene {scene_key} --agent {agent} --format {fmt} --out {out}"
    if query_views:
        command += " --query-views" + (f" --transform {transform}" if transform is not None else "")
    source = None if transform is None else str(transform)
    res = _export(fmt, scene, agent, Path(out), 2000, 0, False, command, query_views, T_to_A, source)
    return ExportResult(
        res.path,
        fmt,
        scene.key,
        agent,
        res.num_frames,
        res.num_points,
        query_views,
        res.num_query_views,
        res.num_queries_covered,
        len(scene.queries()),
    )


# --------------------------------------------------------------------------- internals


@dataclass
class _Result:
    path: Path
    num_frames: int
    num_points: int
    num_query_views: int = 0
    num_queries_covered: int = 0


def _export(
    fmt: str,
    scene: Scene,
    agent: str,
    out: Path,
    points_per_frame: int,
    rng_seed: int,
    hardlink: bool,
    command: str | None,
    query_views: bool = False,
    T_to_A: dict[str, Sim3] | None = None,
    transform_source: str | None = None,
) -> _Result:
    out = Path(out)
    _check_out(out, (scene.root,))  # before any work
    if (
        isinstance(points_per_frame, bool)
        or not isinstance(points_per_frame, (int, np.integer))
        or points_per_frame < 1
    ):
        raise ExportError(f"points_per_frame must be a positive integer, got {points_per_frame!r}")
    if T_to_A is not None and not query_views:
        raise ExportError("a transform places the other agents' query views: it needs query_views=True")
    try:
        cam = _check_inputs(scene, agent)
        qv = _QueryViews(*query_view_cameras(scene, agent, T_to_A), T_to_A, transform_source) if query_views else None
        if qv is not None:
            _check_query_views(scene, agent, qv)
        # built in a hidden sibling and renamed into place only on success; only an empty `out`
        # may be replaced (checked again here: it may have filled since the first check)
        with atomic_directory(out, overwrite=True, replaceable=_not_empty) as tmp:
            n_frames, n_points = _write(
                fmt, scene, agent, cam, tmp, int(points_per_frame), rng_seed, hardlink, command, qv
            )
    except (DatasetError, IOFormatError, QueryViewError) as e:
        raise ExportError(str(e)) from None
    except OSError as e:
        raise ExportError(f"{out}: cannot write the export ({e.strerror or e})") from None
    if qv is None:
        return _Result(out, n_frames, n_points)
    return _Result(out, n_frames, n_points, len(qv.cameras), sum(len(c.queries) for c in qv.cameras))


@dataclass
class _QueryViews:
    cameras: list[QueryViewCamera]
    left_out: list[Query]  # queries whose view has no camera here (other agents', no transform)
    T_to_A: dict[str, Sim3] | None
    source: str | None  # where T_to_A came from (the submission path), for the manifest


def _check_query_views(scene: Scene, agent: str, qv: _QueryViews) -> None:
    """Before anything is written: there are cameras, each camera is usable, each image is there."""
    if not qv.cameras:
        others = "" if qv.T_to_A is not None else " (and no transform to bring in the other agents')"
        raise ExportError(f"{scene.key}: agent {agent} has no query views{others}")
    for a in sorted({c.agent for c in qv.cameras}):
        if a != agent:
            _check_camera(scene, a, scene.camera(a))
    for c in qv.cameras:
        src = query_view_source(scene, c.agent, c.view)
        img = read_png(src)  # decoded once to check that it is an image of the camera's size
        if img.shape[:2] != (c.camera.height, c.camera.width):
            raise ExportError(
                f"{src}: is {img.shape[1]}×{img.shape[0]}, the camera is {c.camera.width}×{c.camera.height}"
            )


def _check_inputs(scene: Scene, agent: str) -> Camera:
    if agent not in scene.info.agents:
        raise ExportError(f"{scene.key}: no agent {agent!r} (agents: {', '.join(scene.agents)})")
    if "rgbd-posed" not in scene.info.tracks:
        raise ExportError(f"{scene.key}: the scene has no rgbd-posed track, so its poses may not be used")
    if scene.info.agents[agent].num_frames < 1:
        raise ExportError(f"{scene.key}: agent {agent} has no mapping frames")
    return _check_camera(scene, agent, scene.camera(agent))


def _check_camera(scene: Scene, agent: str, cam: Camera) -> Camera:
    if any(float(d) != 0.0 for d in cam.distortion):
        raise ExportError(
            f"{scene.key}: agent {agent}'s camera has distortion {list(cam.distortion)}; "
            "the export writes an undistorted PINHOLE camera, so undistort the images first"
        )
    if abs(float(cam.K[0, 1])) > 1e-12:
        raise ExportError(f"{scene.key}: agent {agent}'s K has a skew term; PINHOLE cannot hold it")
    return cam


def check_output(
    dataset: str | os.PathLike, out: str | os.PathLike, transform: str | os.PathLike | None = None
) -> None:
    """Refuse, before anything is read, an output folder that is a file, cannot be written, is not
    empty, or lies on, inside or around the dataset or the `--transform` submission (one
    ExportError line)."""
    _check_out(Path(out), (dataset, transform))


def _not_empty(out: Path) -> str | None:
    return "it is not empty; choose a new output folder" if any(out.iterdir()) else None


def _check_out(out: Path, inputs=()) -> None:
    try:
        check_output_folder(out, inputs, option="--out")
    except IOFormatError as e:
        raise ExportError(str(e)) from None
    if out.is_symlink():  # replacing it would replace the link, not the folder it names
        raise ExportError(f"--out {out}: is a link, not a folder")
    if out.is_dir() and any(out.iterdir()):
        raise ExportError(f"--out {out}: exists and is not empty; choose a new output folder")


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


def _colmap_poses(T_L_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP's world-to-camera quaternions (N×4, w x y z, w ≥ 0) and translations (N×3) of
    camera-to-L poses (N×4×4).

    The translation is computed with the rotation of the written quaternion, so `-R^T t` gives
    back the camera centre to rounding.
    """
    T_L_C = np.asarray(T_L_C, dtype=np.float64).reshape(-1, 4, 4)
    q_wxyz = matrix_to_quat_wxyz(np.swapaxes(T_L_C[:, :3, :3], -1, -2))
    R_C_L = quats_wxyz_to_matrices(q_wxyz)
    return q_wxyz, -np.einsum("nij,nj->ni", R_C_L, T_L_C[:, :3, 3])


def _backproject(
    scene: Scene, agent: str, cam: Camera, T: np.ndarray, points_per_frame: int, rng_seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(N×3 float64 points in L, N×3 uint8 colours): a random subsample of each frame's valid depth."""
    rng = np.random.default_rng(rng_seed)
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
        xyz.append(transform_points(T[i], unproject(u, v, z, cam.K)))
        rgb.append(colour.reshape(-1, 3)[pick])
    if not xyz:
        raise ExportError(f"{scene.key}: agent {agent} has no valid depth pixel in any frame")
    return np.concatenate(xyz), np.concatenate(rgb).astype(np.uint8)


def _write(
    fmt: str,
    scene: Scene,
    agent: str,
    cam: Camera,
    tmp: Path,
    points_per_frame: int,
    rng_seed: int,
    hardlink: bool,
    command: str | None,
    qv: _QueryViews | None = None,
) -> tuple[int, int]:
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
    fx, fy, cx, cy = _pinhole(cam)

    if fmt == "colmap":
        sp = tmp / "sparse" / "0"
        sp.mkdir(parents=True)
        _write_colmap_text(sp, cam, fx, fy, cx, cy, T, names, xyz, rgb)
        if qv is not None:
            _write_query_views(tmp, scene, agent, qv, hardlink)
            _write_query_views_colmap(tmp, qv)
    else:
        _write_ply(tmp / "sparse_pc.ply", xyz, rgb)
        frames = []
        for i, name in enumerate(names):
            frames.append(
                {
                    "file_path": f"images/{name}.png",
                    "transform_matrix": (T[i] @ CV_TO_GL).tolist(),
                    "depth_file_path": f"depth/{name}.png",
                    # Not `mask_path`: nerfstudio reads that as a binary keep-mask (0 = ignore the
                    # pixel), and these are segment ids with 0 = no segment. Ignored by nerfstudio.
                    "masks2d_path": f"masks2d/{name}.png",
                    "timestamp": float(stamps[i]),
                    "coquad_frame": name,
                }
            )
        meta = {
            "camera_model": "OPENCV",
            "fl_x": fx,
            "fl_y": fy,
            "cx": cx,
            "cy": cy,
            "w": int(cam.width),
            "h": int(cam.height),
            "k1": 0.0,
            "k2": 0.0,
            "p1": 0.0,
            "p2": 0.0,
            "depth_unit_scale_factor": 0.001,
            "ply_file_path": "sparse_pc.ply",
            "frames": frames,
            "coquad": {
                "scene": scene.key,
                "agent": agent,
                "frame": f"L{agent}",
                "units": "metres",
                "camera_convention": "OpenGL camera-to-world (x right, y up, z back) = T_L_C · diag(1,-1,-1,1)",
                "pixel_convention": "pixel centres at +0.5 (cx = cx_opencv + 0.5)",
                "K_opencv": np.asarray(cam.K, dtype=float).tolist(),
                "coquad_version": __version__,
            },
        }
        if qv is not None:
            _write_query_views(tmp, scene, agent, qv, hardlink)
            _add_query_views_nerfstudio(tmp, meta, qv)
        (tmp / "transforms.json").write_text(dumps_json(meta), encoding="utf-8")

    readme = _readme(fmt, scene, agent, cam, fx, fy, cx, cy, n, len(xyz), points_per_frame, rng_seed, command)
    if qv is not None:
        readme += _readme_query_views(fmt, scene, agent, qv)
    (tmp / "README.txt").write_text(readme, encoding="utf-8")
    return n, len(xyz)


# --------------------------------------------------------------------------- query views


def _pinhole(cam: Camera) -> tuple[float, float, float, float]:
    """fx, fy, cx, cy with the centre of the top-left pixel at (0.5, 0.5) (COLMAP, nerfstudio)."""
    K = np.asarray(cam.K, dtype=np.float64)
    return (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]) + PIXEL_CENTRE_SHIFT, float(K[1, 2]) + PIXEL_CENTRE_SHIFT)


def _same_camera(a: Camera, b: Camera) -> bool:
    return (a.width, a.height) == (b.width, b.height) and np.array_equal(np.asarray(a.K), np.asarray(b.K))


def _settings_served(scene: Scene, agent: str, qv: _QueryViews) -> list[str]:
    """The `coquad adapt --setting` values these cameras serve: the agent's map and, for A with
    every agent's views in A's frame, the fused map (which lives in A's frame)."""
    every = {c.agent for c in qv.cameras} == set(scene.agents)
    return [agent, "fused"] if agent == "A" and every and len(scene.agents) > 1 else [agent]


def _write_query_views(tmp: Path, scene: Scene, agent: str, qv: _QueryViews, hardlink: bool) -> None:
    """The images (exact copies), `query_views.json` and `view_order.txt` of both formats."""
    d = tmp / QUERY_VIEWS_DIR
    (d / "images").mkdir(parents=True)
    for c in qv.cameras:
        _place(query_view_source(scene, c.agent, c.view), d / "images" / f"{c.name}.png", hardlink)
    transform = None
    if qv.T_to_A is not None:
        transform = {
            "submission": qv.source,
            "note": "S_<Y>_to_<X> = T_<X>_to_A^-1 o T_<Y>_to_A; a camera of Y: centre s R c + t, rotation R R_C",
            **{f"T_{a}_to_A": qv.T_to_A[a].to_json() for a in scene.agents if a != "A" and a in qv.T_to_A},
            **{
                f"S_{a}_to_{agent}": transform_between(scene, qv.T_to_A, a, agent).to_json()
                for a in scene.agents
                if a != agent
            },
        }
    cameras = []
    for c in qv.cameras:
        cameras.append(
            {
                "name": c.name,
                "image": f"images/{c.name}.png",
                "index": c.index,
                "agent": c.agent,
                "view": c.view,
                "source": query_view_source(scene, c.agent, c.view).relative_to(scene.root).as_posix(),
                "T_L_C": c.T_L_C.matrix().tolist(),
                "moved_by_transform": c.moved,
                "K_opencv": np.asarray(c.camera.K, dtype=float).tolist(),
                "width": int(c.camera.width),
                "height": int(c.camera.height),
                "queries": [{"query_id": q.query_id, "text": q.text} for q in c.queries],
            }
        )
    manifest = {
        "format": QUERY_VIEWS_FORMAT,
        "scene": scene.key,
        "map_agent": agent,
        "frame": f"L{agent}",
        "units": "metres",
        "camera_convention": "T_L_C camera-to-map, OpenCV axes (x right, y down, z forward)",
        "settings": _settings_served(scene, agent, qv),
        "complete": not qv.left_out,
        "naming": "frame_<j+1:05d>, j = index (query_view_index order: A's v000, v001, ..., then B's)",
        "view_order": VIEW_ORDER_FILE,
        "transform": transform,
        "cameras": cameras,
        "queries_without_camera": [
            {
                "query_id": q.query_id,
                "agent": q.agent,
                "view": q.view,
                "text": q.text,
                "reason": f"agent {q.agent}'s views need a transform into L{agent} (--transform)",
            }
            for q in qv.left_out
        ],
        "coquad_version": __version__,
    }
    (d / QUERY_VIEWS_MANIFEST).write_text(dumps_json(manifest), encoding="utf-8")
    write_view_order(d / VIEW_ORDER_FILE, scene.key, [(c.agent, c.view) for c in qv.cameras])


def _write_query_views_colmap(tmp: Path, qv: _QueryViews) -> None:
    """`query_views/sparse/0`: a COLMAP text model of the evaluation cameras in the map's frame.

    Its `points3D.txt` is the map's (hard link or copy), since the 3DGS loaders read one from
    every model they open; one PINHOLE camera per distinct set of intrinsics.
    """
    sp = tmp / QUERY_VIEWS_DIR / "sparse" / "0"
    sp.mkdir(parents=True)
    cams: list[Camera] = []
    ids = []
    for c in qv.cameras:
        k = next((i for i, o in enumerate(cams) if _same_camera(o, c.camera)), None)
        if k is None:
            cams.append(c.camera)
            k = len(cams) - 1
        ids.append(k + 1)
    r = repr
    cam_lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(cams)}",
    ]
    for i, cm in enumerate(cams):
        params = " ".join(r(v) for v in _pinhole(cm))
        cam_lines.append(f"{i + 1} PINHOLE {int(cm.width)} {int(cm.height)} {params}")
    (sp / "cameras.txt").write_text("\n".join(cam_lines) + "\n", encoding="utf-8")
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(qv.cameras)}, mean observations per image: 0",
    ]
    quats, ts = _colmap_poses(np.stack([c.T_L_C.matrix() for c in qv.cameras]))
    for c, cid, q, t in zip(qv.cameras, ids, quats, ts):
        lines.append(
            " ".join(
                [str(c.index + 1), *(r(float(v)) for v in q), *(r(float(v)) for v in t), str(cid), f"{c.name}.png"]
            )
        )
        lines.append("")
    (sp / "images.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    _place(tmp / "sparse" / "0" / "points3D.txt", sp / "points3D.txt", hardlink=True)


def _add_query_views_nerfstudio(tmp: Path, meta: dict, qv: _QueryViews) -> None:
    """Add the evaluation cameras to `transforms.json` as its val/test split.

    nerfstudio's dataparser takes `train_filenames`/`val_filenames`/`test_filenames` over its
    `eval_mode`, computes its orientation and scale over all frames before splitting (so the
    query views stay consistent with the map), and needs `depth_file_path` on every frame or
    none: the query views get all-zero depth (0 = invalid), unused for training. Intrinsics move
    into the frames when the cameras differ (top-level values would override the frames').
    """
    d = tmp / QUERY_VIEWS_DIR
    (d / "depth").mkdir()
    train = [fr["file_path"] for fr in meta["frames"]]
    evals = []
    for c in qv.cameras:
        zero = np.zeros((c.camera.height, c.camera.width), dtype=np.float64)
        write_depth_mm(d / "depth" / f"{c.name}.png", zero)
        fr = {
            "file_path": f"{QUERY_VIEWS_DIR}/images/{c.name}.png",
            "transform_matrix": (c.T_L_C.matrix() @ CV_TO_GL).tolist(),
            "depth_file_path": f"{QUERY_VIEWS_DIR}/depth/{c.name}.png",
            "coquad_query_view": {"name": c.name, "agent": c.agent, "view": c.view},
        }
        meta["frames"].append(fr)
        evals.append(fr["file_path"])
    K_map = meta["coquad"]["K_opencv"]
    if any(
        not np.array_equal(np.asarray(c.camera.K, dtype=float), np.asarray(K_map))
        or (c.camera.width, c.camera.height) != (meta["w"], meta["h"])
        for c in qv.cameras
    ):
        shared = {k: meta.pop(k) for k in ("fl_x", "fl_y", "cx", "cy", "w", "h")}
        per_view = {fr["file_path"]: c.camera for fr, c in zip(meta["frames"][len(train) :], qv.cameras)}
        for fr in meta["frames"]:
            cm = per_view.get(fr["file_path"])
            if cm is None:
                fr.update(shared)
            else:
                fx, fy, cx, cy = _pinhole(cm)
                fr.update({"fl_x": fx, "fl_y": fy, "cx": cx, "cy": cy, "w": int(cm.width), "h": int(cm.height)})
    meta["train_filenames"] = train
    meta["val_filenames"] = evals
    meta["test_filenames"] = list(evals)
    meta["coquad"]["query_views"] = f"{QUERY_VIEWS_DIR}/{QUERY_VIEWS_MANIFEST}"


def _readme_query_views(fmt: str, scene: Scene, agent: str, qv: _QueryViews) -> str:
    served = _settings_served(scene, agent, qv)
    agents = sorted({c.agent for c in qv.cameras})
    how = (
        f"the other agents' views moved with the T_<Y>_to_A of\n{qv.source}: S_Y->{agent} = "
        f"T_{agent}_to_A^-1 o T_Y_to_A, camera centre s R c + t, orientation R R_C"
        if qv.T_to_A is not None
        else "no transform given: only its own views"
    )
    where = (
        "query_views/sparse/0 (COLMAP text, same conventions as sparse/0, points3D.txt = the map's);\n"
        "render a model trained on this export at them with `render.py -m MODEL -s <this folder>/query_views`"
        if fmt == "colmap"
        else "transforms.json as the val and test split (train_filenames = the mapping frames), images\n"
        "query_views/images/, depth query_views/depth/ all 0 (invalid: query views have no public depth)"
    )
    left = (
        f"\n{len(qv.left_out)} queries have no camera here (views of agents not placed in L{agent}; "
        "give --transform).\n"
        if qv.left_out
        else ""
    )
    return f"""
Query views (--query-views): {len(qv.cameras)} evaluation cameras, the query views of agent(s)
{", ".join(agents)} answered with agent {agent}'s map, posed in L{agent} ({how}).
Names frame_00001, frame_00002, ... (j + 1, in the order A's v000, v001, ..., then B's), images
query_views/images/frame_NNNNN.png (copies of agent_<Y>/query_views/rgb/vNNN.png). Cameras in
{where}.
query_views/query_views.json: each camera's name, agent, view, pose T_L_C and the queries asked
there (ids and texts); query_views/view_order.txt: its 'AGENT VIEW' per camera, for
`coquad adapt METHOD OUT --data DATA --scene {scene.key} --setting {"|".join(served)} --view-order
query_views/view_order.txt`. Map settings served: {", ".join(served)}.{left}
"""


def _write_colmap_text(
    sp: Path,
    cam: Camera,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    T: np.ndarray,
    names: list[str],
    xyz: np.ndarray,
    rgb: np.ndarray,
) -> None:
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
    quats, ts = _colmap_poses(T)
    for i, (name, q, t) in enumerate(zip(names, quats, ts)):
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
                    ids[s : s + chunk].tolist(), xyz[s : s + chunk].tolist(), rgb[s : s + chunk].tolist()
                )
            )


def _write_ply(path: Path, xyz: np.ndarray, rgb: np.ndarray) -> None:
    """Binary little-endian PLY, x y z float32 + red green blue uchar (what nerfstudio/open3d read)."""
    v = np.empty(
        len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    )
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


def _readme(
    fmt: str,
    scene: Scene,
    agent: str,
    cam: Camera,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    n_frames: int,
    n_points: int,
    points_per_frame: int,
    rng_seed: int,
    command: str | None,
) -> str:
    manifest = scene.root / "coquad.json"
    sha = sha256_file(manifest) if manifest.is_file() else "(no manifest)"
    K = np.asarray(cam.K, dtype=float)
    if command is None:
        fn = "export_colmap" if fmt == "colmap" else "export_nerfstudio"
        command = (
            f"interop.export.{fn}(Scene({str(scene.root)!r}, {scene.split!r}, {scene.name!r}), "
            f"{agent!r}, out, points_per_frame={points_per_frame}, rng_seed={rng_seed})"
        )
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
        return (
            common
            + """
COLMAP text model: sparse/0/cameras.txt (one PINHOLE camera: fx fy cx cy as above),
sparse/0/images.txt (IMAGE_ID = frame index + 1, world-to-camera QW QX QY QZ TX TY TZ, i.e. the
inverse of T_L_C, camera centre = -R^T t; the POINTS2D line of every image is empty),
sparse/0/points3D.txt (POINT3D_ID X Y Z R G B ERROR with ERROR 0 and no track).
Images are in images/, as COLMAP's and 3DGS's loaders expect (`-s <this folder>`).
Note: the original 3DGS reads only the focal lengths of a PINHOLE camera and assumes the principal
point at the image centre; on first use it writes sparse/0/points3D.ply next to points3D.txt.
"""
        )
    return (
        common
        + """
nerfstudio: transforms.json with shared intrinsics (camera_model OPENCV, zero distortion, fl_x fl_y
cx cy w h as above) and per frame file_path, depth_file_path and transform_matrix = camera-to-L in
the OpenGL/Blender camera axes (x right, y up, z back) = T_L_C * diag(1, -1, -1, 1). No
applied_transform. depth_unit_scale_factor 0.001 is written for information; nerfstudio takes it
from its dataparser option --depth-unit-scale-factor, whose default is 0.001 (millimetres).
sparse_pc.ply (ply_file_path) holds the points for splatfacto's initialisation. masks2d are listed
as masks2d_path, not mask_path: nerfstudio would read mask_path as a binary keep-mask.
"""
    )
