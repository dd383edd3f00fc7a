"""Registration adapters: a `T_<X>_to_A` from what RegGS and PhotoReg write (docs/BASELINES.md §2).

Neither method saves the map-to-map transform, so both recover it from point sets the method
moved: camera centres (RegGS) or Gaussian means (PhotoReg), fitted with Umeyama's Sim(3)
(`coquad.geometry.umeyama_alignment`).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from coquad.dataset import Scene
from coquad.geometry import GeometryError, Sim3, umeyama_alignment
from interop.adapters.base import Adapter, AdapterError, AdapterOutput, as_path


def torch_load(path: Path, what: str):
    """`torch.load(path, map_location="cpu", weights_only=True)` with one-line errors.

    weights_only=True accepts tensors, nn.Parameter, dicts, lists, tuples, ints, floats, strings
    and None; that covers RegGS's [N,4,4] tensor and an Inria-3DGS checkpoint
    `(capture_tuple, iteration)` including its Adam `state_dict()` (verified with torch 2.13 in
    tests/test_interop_adapters.py), so no `add_safe_globals` is needed. A file holding other pickled
    objects is refused rather than executed.
    """
    import pickle

    try:
        import torch
    except ImportError:
        raise AdapterError(f"reading {what} needs torch: pip install 'coquad[method]'") from None

    path = Path(path)
    if not path.is_file():
        raise AdapterError(f"{path}: {what} not found")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError, AttributeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise AdapterError(f"{path}: not a readable torch file for {what} ({first})") from None


# --------------------------------------------------------------------------- RegGS


def read_frame_list(path: Path, scene: Scene) -> list[tuple[str, int]]:
    """RegGS row → (agent, frame index): one line per row of `estimated_c2w.ckpt`, `A 000012`
    (agent letter and our frame name, or `A/000012`); `#` comments and blank lines skipped."""
    path = Path(path)
    if not path.is_file():
        raise AdapterError(f"{path}: frame list not found (one line 'AGENT FRAME' per RegGS frame)")
    out = []
    for ln, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        m = re.fullmatch(r"([A-Z])[\s/,]+(\d+)(?:\.png)?", s)
        if not m:
            raise AdapterError(f"{path}:{ln}: expected 'AGENT FRAME' (e.g. 'A 000012'), got {s!r}")
        a, i = m.group(1), int(m.group(2))
        if a not in scene.info.agents:
            raise AdapterError(f"{path}:{ln}: scene {scene.key} has no agent {a}")
        if i >= scene.info.agents[a].num_frames:
            raise AdapterError(f"{path}:{ln}: agent {a} has {scene.info.agents[a].num_frames} frames, no frame {i}")
        out.append((a, i))
    return out


def reggs_transforms(c2w: np.ndarray, frames: list[tuple[str, int]], scene: Scene) -> dict[str, Sim3]:
    """`T_<X>_to_A = S_A ∘ S_X⁻¹`, S_X the Umeyama Sim(3) from RegGS's camera centres of X's
    frames onto X's local centres (poses.txt) of the same frames (maps RegGS's frame into L_X)."""
    S = {}
    for a in scene.agents:
        rows = [k for k, (b, _) in enumerate(frames) if b == a]
        if len(rows) < 3:
            raise AdapterError(
                f"{scene.key}: the frame list has {len(rows)} frame(s) of agent {a}; "
                "at least 3 (not collinear) are needed to fit its Sim(3)"
            )
        local = scene.poses(a).positions[[frames[k][1] for k in rows]]
        try:
            S[a] = umeyama_alignment(c2w[rows, :3, 3], local, with_scale=True)
        except GeometryError as e:
            raise AdapterError(f"{scene.key}: agent {a}: {e}") from None
    return {a: S["A"] @ S[a].inverse() for a in scene.agents if a != "A"}


def _reggs_poses(native: Path, frames_path: Path | None, scene: Scene) -> tuple[np.ndarray, list[tuple[str, int]]]:
    native = Path(native)
    ckpt = native / "estimated_c2w.ckpt" if native.is_dir() else native
    c2w = torch_load(ckpt, "RegGS estimated_c2w.ckpt")
    import torch

    if not isinstance(c2w, torch.Tensor) or c2w.ndim != 3 or tuple(c2w.shape[1:]) != (4, 4):
        shape = tuple(c2w.shape) if isinstance(c2w, torch.Tensor) else type(c2w).__name__
        raise AdapterError(f"{ckpt}: expected a [N, 4, 4] tensor of camera-to-world poses, got {shape}")
    c2w = c2w.detach().double().numpy()
    if not np.all(np.isfinite(c2w)):
        raise AdapterError(f"{ckpt}: non-finite poses")
    if frames_path is None:
        frames_path = (native if native.is_dir() else native.parent) / "coquad_frames.txt"
    frames = read_frame_list(frames_path, scene)
    if len(frames) != len(c2w):
        raise AdapterError(f"{frames_path}: {len(frames)} frames listed, {ckpt.name} has {len(c2w)} poses")
    return c2w, frames


def load_reggs(native: Path, frames_path: Path | None, scene: Scene) -> tuple[dict[str, Sim3], dict]:
    c2w, frames = _reggs_poses(native, frames_path, scene)
    T = reggs_transforms(c2w, frames, scene)
    return T, {"poses": len(c2w)}


# --------------------------------------------------------------------------- PhotoReg


def _capture_xyz(obj, path: Path) -> np.ndarray:
    """The means of an Inria-3DGS checkpoint `(capture, iteration)`, capture[1] = _xyz [N, 3]."""
    import torch

    if not (
        isinstance(obj, (tuple, list))
        and len(obj) == 2
        and isinstance(obj[0], (tuple, list))
        and len(obj[0]) >= 2
        and isinstance(obj[0][1], torch.Tensor)
    ):
        raise AdapterError(
            f"{path}: expected torch.save((gaussians.capture(), iteration)) with the means "
            "as capture[1] (Inria 3DGS checkpoint layout)"
        )
    xyz = obj[0][1].detach().double().numpy()
    if xyz.ndim != 2 or xyz.shape[1] != 3 or len(xyz) < 3 or not np.all(np.isfinite(xyz)):
        raise AdapterError(f"{path}: capture[1] must be a finite [N, 3] tensor of means, got {tuple(xyz.shape)}")
    return xyz


def photoreg_transform(xyz1: np.ndarray, xyz2: np.ndarray, xyz_new: np.ndarray) -> Sim3:
    """`T_{1←2} = S1⁻¹ ∘ S2`: gnew's means are cat(S1(g1), S2(g2)) (PhotoReg gsMerge.py), so the
    Umeyama fits of g1 → gnew[:N1] and g2 → gnew[N1:] are exact."""
    n1, n2 = len(xyz1), len(xyz2)
    if len(xyz_new) != n1 + n2:
        raise AdapterError(
            f"gnew.pth has {len(xyz_new)} Gaussians, the two sources {n1} + {n2} = {n1 + n2}; "
            "give the checkpoints PhotoReg was run with (--start_checkpoint, --start_checkpoint2)"
        )
    try:
        S1 = umeyama_alignment(xyz1, xyz_new[:n1], with_scale=True)
        S2 = umeyama_alignment(xyz2, xyz_new[n1:], with_scale=True)
    except GeometryError as e:
        raise AdapterError(f"PhotoReg: {e}") from None
    return S1.inverse() @ S2


def load_photoreg(
    native: Path, source1: Path, source2: Path, scene: Scene, agent1: str, agent2: str
) -> tuple[dict[str, Sim3], dict]:
    native = Path(native)
    gnew = native / "gnew.pth" if native.is_dir() else native
    if agent1 not in scene.info.agents or agent2 not in scene.info.agents or agent1 == agent2:
        raise AdapterError(f"--agent1/--agent2 must be two different agents of {scene.key} ({', '.join(scene.agents)})")
    x_new = _capture_xyz(torch_load(gnew, "PhotoReg gnew.pth"), gnew)
    x1 = _capture_xyz(torch_load(source1, "PhotoReg first source checkpoint"), Path(source1))
    x2 = _capture_xyz(torch_load(source2, "PhotoReg second source checkpoint"), Path(source2))
    T_1_2 = photoreg_transform(x1, x2, x_new)  # maps L_agent2 into L_agent1
    if agent1 == "A":
        T = {agent2: T_1_2}
    elif agent2 == "A":
        T = {agent1: T_1_2.inverse()}
    else:
        raise AdapterError("one of --agent1/--agent2 must be A (the reference frame)")
    return T, {"gaussians": [len(x1), len(x2)]}


# --------------------------------------------------------------------------- the adapters


def _output(name: str, native: Path, scene: Scene, T: dict[str, Sim3]) -> AdapterOutput:
    body = {"registration": {f"T_{a}_to_A": S.to_json() for a, S in T.items()}}
    line = f"{name} → {scene.key}: " + ", ".join(
        f"T_{a}_to_A scale {S.scale:.4g}, |t| {float((S.t**2).sum() ** 0.5):.4g}" for a, S in T.items()
    )
    return AdapterOutput(body, [f"{name} native output ({Path(native).name})"], [line])


def reggs_rgb_track(c2w: np.ndarray, frames: list[tuple[str, int]], scene: Scene) -> AdapterOutput:
    """The rgb track from RegGS's own poses (docs/BASELINES.md §2): every agent's trajectory is
    its rows of `estimated_c2w` (stamped with the frames' times): A's in RegGS's frame, every
    other agent's in the frame of its first camera, with `T_<X>_to_A` that camera's RegGS pose
    (one frame for all would make T the identity, with no translation whose direction could be
    scored). No `poses.txt` is read."""
    from coquad.geometry import SE3, project_to_so3
    from coquad.io import Trajectory, format_tum

    files, trajs, T = {}, {}, {}
    for a in scene.agents:
        rows = sorted((i, k) for k, (b, i) in enumerate(frames) if b == a)
        if len(rows) < 3:
            raise AdapterError(
                f"{scene.key}: the frame list has {len(rows)} frame(s) of agent {a}; at least 3 are needed"
            )
        st = scene.timestamps(a)
        poses = [SE3(project_to_so3(c2w[k, :3, :3]), c2w[k, :3, 3]) for _, k in rows]
        if a != "A":
            G = poses[0].matrix()
            inv = np.linalg.inv(G)
            poses = [SE3.from_matrix(inv @ p.matrix()) for p in poses]
            T[a] = Sim3(1.0, G[:3, :3], G[:3, 3])
        rel = f"trajectories/{scene.key}/{a}.txt"
        files[rel] = format_tum(
            Trajectory.from_poses(st[[i for i, _ in rows]], poses), f"RegGS camera-to-world of agent {a}"
        )
        trajs[a] = rel
    body = {"registration": {"trajectories": trajs, **{f"T_{a}_to_A": S.to_json() for a, S in T.items()}}}
    line = f"RegGS → {scene.key}: rgb track, " + ", ".join(
        f"{a}: {files[trajs[a]].count(chr(10)) - 1} poses" for a in trajs
    )
    return AdapterOutput(body, ["RegGS native output (estimated_c2w.ckpt)"], [line], "rgb", files)


def read_reggs(
    native: str | Path, scene: Scene, frames: str | Path | None = None, track: str = "rgbd-posed"
) -> AdapterOutput:
    """RegGS's `estimated_c2w.ckpt` (folder or file) and its frame list (default
    NATIVE/coquad_frames.txt) → `T_<X>_to_A` (rgbd-posed: fitted onto each agent's `poses.txt`) or,
    with `track="rgb"`, RegGS's own trajectories (`reggs_rgb_track`)."""
    if track == "rgb":
        c2w, frames_list = _reggs_poses(Path(native), as_path(frames), scene)
        return reggs_rgb_track(c2w, frames_list, scene)
    T, _ = load_reggs(Path(native), as_path(frames), scene)
    return _output("RegGS", Path(native), scene, T)


def read_photoreg(
    native: str | Path,
    scene: Scene,
    source1: str | Path,
    source2: str | Path,
    agent1: str = "A",
    agent2: str = "B",
    sfm: str | Path | None = None,
) -> AdapterOutput:
    """PhotoReg's `gnew.pth` (or its folder) and the two source checkpoints → `T_<X>_to_A`. With
    `sfm` (a `coquad run sfm` output whose frames the two maps were trained in: the rgb track),
    the transform relates those SfM frames and the submission carries their trajectories."""
    T, _ = load_photoreg(Path(native), Path(source1), Path(source2), scene, agent1, agent2)
    out = _output("PhotoReg", Path(native), scene, T)
    if sfm is None:
        return out
    sub = Path(sfm).parent if Path(sfm).name == "submission.json" else Path(sfm)
    files, trajs = {}, {}
    for a in scene.agents:
        src = sub / "trajectories" / scene.key / f"{a}.txt"
        if not src.is_file():
            raise AdapterError(f"{src}: no trajectory of agent {a} (--sfm takes a `coquad run sfm` output)")
        rel = f"trajectories/{scene.key}/{a}.txt"
        files[rel] = src.read_text(encoding="utf-8")
        trajs[a] = rel
    out.body["registration"]["trajectories"] = trajs
    out.inputs.append(f"SfM trajectories from {sub.name}")
    out.track, out.files = "rgb", files
    return out


def _reggs_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "native", metavar="NATIVE_OUTPUT", help="RegGS output folder (holding estimated_c2w.ckpt) or the file"
    )
    p.add_argument(
        "--frames",
        help="frame list, one 'AGENT FRAME' line per row of estimated_c2w.ckpt "
        "(default: NATIVE_OUTPUT/coquad_frames.txt)",
    )
    p.add_argument(
        "--track",
        choices=("rgbd-posed", "rgb"),
        default="rgbd-posed",
        help="rgbd-posed: T fitted onto each agent's poses.txt; rgb: RegGS's own poses as the "
        "trajectories, T read off RegGS's one frame",
    )


def _photoreg_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("native", metavar="NATIVE_OUTPUT", help="gnew.pth (or the folder holding it)")
    p.add_argument("--source1", required=True, help="the checkpoint given as --start_checkpoint (chkpnt*.pth)")
    p.add_argument("--source2", required=True, help="the checkpoint given as --start_checkpoint2")
    p.add_argument("--agent1", default="A", help="agent whose map --source1 is (default: A)")
    p.add_argument("--agent2", default="B", help="agent whose map --source2 is (default: B)")
    p.add_argument(
        "--sfm",
        metavar="SUB",
        help="rgb track: the `coquad run sfm` output whose frames the two maps were trained in "
        "(its trajectories go into the submission)",
    )


REGISTRATION_ADAPTERS: dict[str, Adapter] = {
    "reggs": Adapter(
        "reggs",
        "RegGS",
        "RegGS: estimated_c2w.ckpt of a joint run over both agents' frames",
        _reggs_arguments,
        read_reggs,
        ("frames", "track"),
        ("frames",),
    ),
    "photoreg": Adapter(
        "photoreg",
        "PhotoReg",
        "PhotoReg: gnew.pth and the two source checkpoints",
        _photoreg_arguments,
        read_photoreg,
        ("source1", "source2", "agent1", "agent2", "sfm"),
        ("source1", "source2", "sfm"),
    ),
}
