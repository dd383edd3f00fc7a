"""Submissions (docs/FORMAT.md §11): reading, writing and validation — from a folder or a `.zip`, against a dataset.

    submission.json = {
      "format": "coquad-submission/1",
      "method": {"name", "version", "url", "track": "rgbd-posed" | "rgb", "inputs": [...]},
      "scenes": {"sim/S1": {
          "registration": {"T_B_to_A": Sim3, "trajectories": {"A": "path.txt", "B": "..."}},
          "referring": {"fused": {query_id: RLE | "mask.png"}, "A": {...}, "B": {...}}}}}

With N agents, one `T_<X>_to_A` per agent X ≠ A and a referring setting per agent letter
(`fused`, `A`, `B`, `C`, …). A mask is a COCO RLE object or the path (inside the submission) of a 0/255 PNG. A `.zip` is
extracted only after every member is checked: no absolute path, no `..`, no link, bounded size.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from coquad import SUBMISSION_FORMAT, limits
from coquad.dataset import Dataset, DatasetError, Scene
from coquad.errors import CoquadError
from coquad.geometry import GeometryError, Sim3
from coquad.io import (
    IOFormatError,
    Trajectory,
    parse_json_text,
    read_bytes,
    read_mask_png,
    read_tum,
    rle_encode,
    rle_to_coco,
)

TRACKS = ("rgbd-posed", "rgb")
FUSED = "fused"
#: A submitted trajectory pose is matched to the frame whose timestamp is within this (s).
STAMP_TOL_S = 0.01


class SubmissionError(CoquadError):
    """A submission that cannot be read, or that does not fit the dataset."""


@dataclass
class MethodInfo:
    name: str
    version: str = ""
    url: str = ""
    track: str = "rgbd-posed"
    inputs: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "version": self.version,
            "url": self.url,
            "track": self.track,
            "inputs": list(self.inputs),
        }


@dataclass
class SceneSubmission:
    transforms: dict[str, Any] = field(default_factory=dict)  # agent → raw Sim3 JSON (T_<X>_to_A)
    trajectories: dict[str, str] = field(default_factory=dict)  # agent → relative TUM path
    referring: dict[str, dict[str, Any]] = field(default_factory=dict)  # setting → qid → mask


@dataclass
class Submission:
    root: Path
    method: MethodInfo
    scenes: dict[str, SceneSubmission]
    _tmp: Path | None = None

    def close(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self) -> Submission:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def resolve(self, rel: str, where: str) -> Path:
        """A path inside the submission; refuses absolute paths and `..`."""
        p = PurePosixPath(rel)
        if not rel or p.is_absolute() or ".." in p.parts or "\\" in rel:
            raise SubmissionError(f"{where}: path {rel!r} must be relative and inside the submission")
        return self.root / p


# --------------------------------------------------------------------------- reading


def _safe_extract(zpath: Path, dest: Path, max_bytes: int | None = None) -> None:
    """Extract a submission archive after checking every member against docs/FORMAT.md §1.2:
    no absolute path, `..`, link, duplicate or over-long name; no member overlapping another's
    data (a zip bomb's trick); declared sizes within the total and the compression-ratio limit;
    then every member read with a running bound and its CRC checked. Any fault of the archive
    is one SubmissionError naming it."""
    import zlib

    max_bytes = limits.MAX_ZIP_BYTES if max_bytes is None else max_bytes
    try:
        zf = zipfile.ZipFile(zpath)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as e:
        raise SubmissionError(f"{zpath}: not a readable zip archive ({e})") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > limits.MAX_ZIP_MEMBERS:
            raise SubmissionError(f"{zpath}: {len(infos)} members, more than the limit {limits.MAX_ZIP_MEMBERS}")
        total, seen, spans = 0, set(), []
        for info in infos:
            name = info.filename
            p = PurePosixPath(name)
            if name.startswith("/") or name.startswith("\\") or re.match(r"^[A-Za-z]:", name):
                raise SubmissionError(f"{zpath}: member {name!r} has an absolute path")
            if ".." in p.parts or "\\" in name or "\x00" in name:
                raise SubmissionError(f"{zpath}: member {name!r} leaves the archive folder ('..')")
            if len(name.encode("utf-8", "replace")) > limits.MAX_ZIP_NAME_BYTES or any(
                len(part.encode("utf-8", "replace")) > limits.MAX_PATH_PART_BYTES for part in p.parts
            ):
                raise SubmissionError(f"{zpath}: member {name[:60]!r}… has an over-long name")
            key = p.as_posix().rstrip("/")
            if key in seen:
                raise SubmissionError(
                    f"{zpath}: member {name!r} appears twice (which one is meant is not ours to guess)"
                )
            seen.add(key)
            mode = info.external_attr >> 16
            if stat.S_ISLNK(mode):
                raise SubmissionError(f"{zpath}: member {name!r} is a symbolic link")
            if info.flag_bits & 0x1:
                raise SubmissionError(f"{zpath}: member {name!r} is encrypted")
            if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                raise SubmissionError(
                    f"{zpath}: member {name!r} uses compression method {info.compress_type} (stored or deflate only)"
                )
            if info.file_size > limits.RATIO_MIN_BYTES and info.file_size > limits.MAX_ZIP_RATIO * max(
                info.compress_size, 1
            ):
                raise SubmissionError(
                    f"{zpath}: member {name!r} expands {info.file_size / max(info.compress_size, 1):.0f}× "
                    f"(limit {limits.MAX_ZIP_RATIO}×): a zip bomb?"
                )
            total += info.file_size
            if total > max_bytes:
                raise SubmissionError(f"{zpath}: uncompressed size exceeds {max_bytes} bytes")
            if not info.is_dir():
                spans.append(
                    (info.header_offset, info.header_offset + 30 + len(info.orig_filename) + info.compress_size, name)
                )
        spans.sort()
        for (_a0, a1, an), (b0, _b1, bn) in zip(spans, spans[1:]):
            if b0 < a1:
                raise SubmissionError(f"{zpath}: members {an!r} and {bn!r} share their data (a zip bomb?)")
        for info in infos:
            target = dest / PurePosixPath(info.filename)
            try:
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(target, "wb") as dst:
                    # copy with a running bound: a member may lie about its size in the directory
                    written = 0
                    while True:
                        b = src.read(1 << 20)
                        if not b:
                            break
                        written += len(b)
                        if written > info.file_size:
                            raise SubmissionError(f"{zpath}: member {info.filename!r} is larger than declared")
                        dst.write(b)
            except (zipfile.BadZipFile, zlib.error, EOFError, RuntimeError, NotImplementedError, ValueError) as e:
                raise SubmissionError(f"{zpath}: member {info.filename!r} is corrupt ({e})") from None
            except OSError as e:
                raise SubmissionError(
                    f"{zpath}: member {info.filename!r} cannot be extracted ({e.strerror or e})"
                ) from None


def load_submission(path: str | os.PathLike) -> Submission:
    """Read a submission folder or `.zip` (its `submission.json` at the top or in one folder)."""
    path = Path(path)
    tmp = None
    if path.is_file() and zipfile.is_zipfile(path):
        tmp = Path(tempfile.mkdtemp(prefix="coquad-sub-"))
        try:
            _safe_extract(path, tmp)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        root = tmp
        if not (root / "submission.json").is_file():
            subs = [d for d in root.iterdir() if d.is_dir() and (d / "submission.json").is_file()]
            if len(subs) == 1:
                root = subs[0]
            elif len(subs) > 1:
                shutil.rmtree(tmp, ignore_errors=True)
                raise SubmissionError(f"{path}: {len(subs)} folders hold a submission.json; one submission per archive")
    elif path.is_dir():
        root = path
    elif path.is_file() and path.name == "submission.json":
        root = path.parent
    elif path.exists():
        raise SubmissionError(f"{path}: not a folder, a .zip or a submission.json")
    else:
        raise SubmissionError(f"{path}: not found")
    try:
        return _parse(root, tmp)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise


def _parse(root: Path, tmp: Path | None) -> Submission:
    sj = root / "submission.json"
    if not sj.is_file():
        raise SubmissionError(f"{root}: no submission.json")
    try:
        # NaN is let through here so that validation can say where it is
        obj = parse_json_text(read_bytes(sj, limit=limits.MAX_JSON_BYTES), str(sj), allow_nan=True)
    except IOFormatError as e:
        raise SubmissionError(str(e)) from None
    if not isinstance(obj, dict):
        raise SubmissionError(f"{sj}: must be a JSON object")
    if obj.get("format") != SUBMISSION_FORMAT:
        raise SubmissionError(f"{sj}: format is {obj.get('format')!r}, expected {SUBMISSION_FORMAT!r}")
    m = obj.get("method")
    if not isinstance(m, dict) or not isinstance(m.get("name"), str) or not m["name"].strip():
        raise SubmissionError(f"{sj}: method.name must be a non-empty string")
    track = m.get("track", "rgbd-posed")
    if track not in TRACKS:
        raise SubmissionError(f"{sj}: method.track must be one of {', '.join(TRACKS)}, got {track!r}")
    inputs = m.get("inputs", [])
    if not isinstance(inputs, list) or not all(isinstance(i, str) for i in inputs):
        raise SubmissionError(f"{sj}: method.inputs must be a list of strings")
    for f in ("version", "url"):
        if not isinstance(m.get(f, ""), str):
            raise SubmissionError(f"{sj}: method.{f} must be a string")
    method = MethodInfo(m["name"], m.get("version", ""), m.get("url", ""), track, inputs)
    scenes_obj = obj.get("scenes")
    if not isinstance(scenes_obj, dict):
        raise SubmissionError(f"{sj}: 'scenes' must be an object keyed by 'split/scene'")
    scenes: dict[str, SceneSubmission] = {}
    for key, so in scenes_obj.items():
        w = f"{sj}: scenes.{key}"
        if not isinstance(so, dict):
            raise SubmissionError(f"{w}: must be an object")
        ss = SceneSubmission()
        reg = so.get("registration", {}) or {}
        if not isinstance(reg, dict):
            raise SubmissionError(f"{w}.registration: must be an object")
        for k, v in reg.items():
            mm = re.match(r"^T_([A-Z])_to_A$", k)
            if mm:
                ss.transforms[mm.group(1)] = v
            elif k == "trajectories":
                if not isinstance(v, dict) or not all(isinstance(p, str) for p in v.values()):
                    raise SubmissionError(f"{w}.registration.trajectories: must map agents to file paths")
                ss.trajectories = dict(v)
            else:
                raise SubmissionError(f"{w}.registration: unknown field {k!r} (expected T_<X>_to_A, trajectories)")
        ref = so.get("referring", {}) or {}
        if not isinstance(ref, dict) or not all(isinstance(v, dict) for v in ref.values()):
            raise SubmissionError(f"{w}.referring: must map settings to objects of query_id → mask")
        ss.referring = {k: dict(v) for k, v in ref.items()}
        scenes[key] = ss
    return Submission(root, method, scenes, tmp)


# --------------------------------------------------------------------------- decoding


def decode_mask(sub: Submission, mask: Any, where: str, size: tuple[int, int]) -> dict:
    """The compressed COCO RLE of one submitted mask, checked against the image size (h, w)."""
    if isinstance(mask, str):
        try:
            # the size from the PNG header, before any pixel is decoded
            m = read_mask_png(sub.resolve(mask, where), size=tuple(size))
        except IOFormatError as e:
            raise SubmissionError(f"{where}: {e}") from None
        return rle_to_coco(rle_encode(m), where)
    try:
        return rle_to_coco(mask, where, expected_size=tuple(size))
    except IOFormatError as e:
        raise SubmissionError(str(e)) from None


def transform(ss: SceneSubmission, agent: str, where: str) -> Sim3 | None:
    raw = ss.transforms.get(agent)
    if raw is None:
        return None
    try:
        return Sim3.from_json(raw)
    except GeometryError as e:
        raise SubmissionError(f"{where}.registration.T_{agent}_to_A: {e}") from None


def associate(traj: Trajectory, frame_stamps: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Match submitted poses to frames by timestamp (|Δt| ≤ 10 ms, one to one).

    Returns (frame indices, pose indices). Unmatched poses are an error; frames without a pose
    are simply absent (dropped and counted by the evaluator, as evo drops them).
    """
    idx = np.searchsorted(frame_stamps, traj.stamps)
    best = np.empty(len(traj), dtype=np.int64)
    for k, (i, t) in enumerate(zip(idx, traj.stamps)):
        cands = [j for j in (i - 1, i) if 0 <= j < len(frame_stamps)]
        best[k] = min(cands, key=lambda j: abs(frame_stamps[j] - t))
    dt = np.abs(frame_stamps[best] - traj.stamps)
    bad = np.nonzero(dt > STAMP_TOL_S)[0]
    if bad.size:
        raise SubmissionError(
            f"{where}: pose at t={traj.stamps[bad[0]]!r} matches no frame within {STAMP_TOL_S} s "
            f"({bad.size} such pose(s)); stamps must be the frames' (timestamps.txt)"
        )
    if len(np.unique(best)) != len(best):
        raise SubmissionError(f"{where}: two poses match the same frame")
    return best, np.arange(len(traj))


def check_trajectory_fit(tr: Trajectory, pose_idx: np.ndarray, where: str) -> None:
    """An rgb-track trajectory must be fittable onto the truth (docs/METRICS.md §1.1): ≥ 3 poses
    matched to frames (`pose_idx`, from `associate`), not all at one point or on one line
    (Umeyama's fit is undefined then). The validator's check, which the evaluator runs first."""
    p = tr.positions[np.asarray(pose_idx, dtype=np.int64)]
    if len(p) < 3:
        raise SubmissionError(f"{where}: {len(p)} pose(s) matched to frames; at least 3 are needed to score it")
    c = p - p.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if not sv[0] > 0 or sv[1] <= 1e-9 * sv[0]:
        raise SubmissionError(
            f"{where}: the positions are all at one point or on one line; a fit to the truth is undefined"
        )


def read_trajectory(sub: Submission, ss: SceneSubmission, agent: str, where: str) -> Trajectory | None:
    rel = ss.trajectories.get(agent)
    if rel is None:
        return None
    try:
        return read_tum(sub.resolve(rel, where))
    except IOFormatError as e:
        raise SubmissionError(f"{where}: {e}") from None


# --------------------------------------------------------------------------- validation


@dataclass
class ValidationReport:
    problems: list[str] = field(default_factory=list)
    missing_predictions: dict[str, int] = field(default_factory=dict)  # setting → count
    missing_transforms: list[str] = field(default_factory=list)  # "<scene>:<agent>", T_<agent>_to_A absent
    #: "<scene>:<setting>" of the map settings (fused, or an agent's own map) without any prediction
    missing_settings: list[str] = field(default_factory=list)
    #: rgb track: agents with fewer than 3 usable poses (no trajectory, or too few / collinear)
    unregistered_agents: list[str] = field(default_factory=list)
    num_masks: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    def missing_summary(self) -> str:
        """What is missing, by name (not problems: scored as identity / 0 and counted), in one
        line; "" when nothing is. E.g. `missing: T_<X>_to_A of sim/T0:C (scored as identity);
        no predictions at all for sim/T0:C; predictions missing per setting: C 42, fused 3`."""
        parts = []
        if self.missing_transforms:
            parts.append(f"T_<X>_to_A of {', '.join(self.missing_transforms)} (scored as identity)")
        if self.missing_settings:
            parts.append(f"no predictions at all for {', '.join(self.missing_settings)}")
        preds = {s: n for s, n in self.missing_predictions.items() if n}
        if preds:
            order = sorted(preds, key=lambda s: (s != FUSED, s))
            parts.append("predictions missing per setting (scored 0): " + ", ".join(f"{s} {preds[s]}" for s in order))
        return "missing: " + "; ".join(parts) if parts else ""


def _settings(scene: Scene) -> list[str]:
    """The map settings of a scene: `fused` and each of its agents' letters (A, B, C, …)."""
    return [FUSED] + scene.agents


def validate_submission(
    sub: Submission, ds: Dataset, scene_keys: list[str] | None = None, check_masks: bool = True
) -> ValidationReport:
    """Every problem of a submission against a dataset, each with its location."""
    rep = ValidationReport()
    keys = scene_keys if scene_keys is not None else ds.scene_keys
    base = "submission.json: scenes"
    for key in sub.scenes:
        if key not in ds.scene_keys:
            rep.problems.append(f"{base}.{key}: unknown scene (dataset has {', '.join(ds.scene_keys)})")
    for key in keys:
        sc = ds.scene(key)
        ss = sub.scenes.get(key)
        w = f"{base}.{key}"
        if ss is None:
            rep.missing_transforms.extend(f"{key}:{a}" for a in sc.agents if a != "A")
            for s in _settings(sc):
                rep.missing_predictions[s] = rep.missing_predictions.get(s, 0) + len(sc.queries())
                rep.missing_settings.append(f"{key}:{s}")
            continue
        for a in ss.transforms:
            if a not in sc.info.agents or a == "A":
                rep.problems.append(
                    f"{w}.registration.T_{a}_to_A: scene has no agent {a} other than the reference A "
                    f"(agents: {', '.join(sc.agents)})"
                )
        for a in sc.agents:
            if a == "A":
                continue
            try:
                if transform(ss, a, w) is None:
                    rep.missing_transforms.append(f"{key}:{a}")
            except SubmissionError as e:
                rep.problems.append(str(e))
        # trajectories are scored in the rgb track only; in rgbd-posed the dataset's poses are used
        for a, _rel in ss.trajectories.items() if sub.method.track == "rgb" else ():
            tw = f"{w}.registration.trajectories.{a}"
            if a not in sc.info.agents:
                rep.problems.append(f"{tw}: scene has no agent {a} (agents: {', '.join(sc.agents)})")
                continue
            try:
                tr = read_trajectory(sub, ss, a, tw)
                _, pose_idx = associate(tr, sc.timestamps(a), tw)
            except (SubmissionError, DatasetError) as e:
                rep.problems.append(str(e))
                continue
            try:
                check_trajectory_fit(tr, pose_idx, tw)
            except SubmissionError as e:
                # a method that registered too few frames has failed on that agent: a result,
                # scored as such (docs/METRICS.md §1.5.1), not a malformed submission
                rep.unregistered_agents.append(f"{key}:{a} ({e})")
        if sub.method.track == "rgb":
            for a in sc.agents:
                if a not in ss.trajectories:
                    rep.unregistered_agents.append(f"{key}:{a} (no trajectory: no frame registered)")
        qids = {q.query_id for q in sc.queries()}
        size = (sc.info.height, sc.info.width)
        settings = _settings(sc)
        for s, preds in ss.referring.items():
            if s not in settings:
                rep.problems.append(f"{w}.referring.{s}: unknown map setting (expected {', '.join(settings)})")
                continue
            for qid, mask in preds.items():
                mw = f"{w}.referring.{s}.{qid}"
                if qid not in qids:
                    rep.problems.append(f"{mw}: unknown query id")
                    continue
                if check_masks:
                    try:
                        decode_mask(sub, mask, mw, size)
                        rep.num_masks += 1
                    except (SubmissionError, IOFormatError) as e:
                        rep.problems.append(str(e))
        for s in settings:
            n = len(qids - set(ss.referring.get(s, {})))
            if n:
                rep.missing_predictions[s] = rep.missing_predictions.get(s, 0) + n
            if qids and not set(ss.referring.get(s, {})) & qids:
                rep.missing_settings.append(f"{key}:{s}")
    return rep


# --------------------------------------------------------------------------- writing


def read_submission_json(out: str | os.PathLike) -> dict | None:
    """The raw body of `out/submission.json` (to add to it), None if there is none; a file that
    is not a submission is a SubmissionError."""
    p = Path(out) / "submission.json"
    if not p.is_file():
        return None
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SubmissionError(f"{p}: cannot add to it, not a readable submission ({e})") from None
    if not isinstance(obj, dict) or obj.get("format") != SUBMISSION_FORMAT or not isinstance(obj.get("scenes"), dict):
        raise SubmissionError(f"{p}: cannot add to it, not a {SUBMISSION_FORMAT} file")
    return obj


def check_submission_writable(out: str | os.PathLike, merge: bool = False, overwrite: bool = False) -> None:
    """Fail before any work when `out` cannot take a submission (`write_submission` checks again).

    An existing `out/submission.json` is an error unless `merge` (add to it) or `overwrite`."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SubmissionError(f"{out}: exists and is not a folder")
    if (out / "submission.json").is_file():
        if merge:
            read_submission_json(out)
        elif not overwrite:
            raise SubmissionError(f"{out}/submission.json exists; choose a new folder or pass --merge to add to it")


def _method_json(method: MethodInfo | dict) -> dict:
    return method.to_json() if isinstance(method, MethodInfo) else dict(method)


def _scene_json(body: dict) -> dict:
    """A scene's body with Sim3 objects turned into their JSON."""
    body = dict(body)
    reg = body.get("registration")
    if isinstance(reg, dict):
        body["registration"] = {
            k: (v.to_json() if k.startswith("T_") and isinstance(v, Sim3) else v) for k, v in reg.items()
        }
    return body


def write_submission(
    out: str | os.PathLike,
    method: MethodInfo | dict,
    scenes: dict[str, dict],
    merge: bool = False,
    overwrite: bool = False,
) -> Path:
    """Write `out/submission.json` atomically; `scenes` is the JSON body per scene (a
    `T_<X>_to_A` may be a Sim3). The one submission writer of coquad.

    An existing submission there is an error, unless `overwrite` (replaced) or `merge`: then it
    keeps everything that `scenes` does not replace; per scene, the registration keys and the
    referring settings given here overwrite its own, the rest stays (so RegGS's transform and
    LangSplat's masks can be put into one submission), and the method names and inputs are joined.
    """
    from coquad.io import atomic_write_json

    out = Path(out)
    check_submission_writable(out, merge, overwrite)
    m = _method_json(method)
    old = read_submission_json(out) if merge and out.is_dir() else None
    if old is None:
        body = {"format": SUBMISSION_FORMAT, "method": m, "scenes": {}}
    else:
        body = old
        bm = body.setdefault("method", {})
        if m.get("name") and m["name"] not in str(bm.get("name", "")):
            bm["name"] = f"{bm.get('name')} + {m['name']}" if bm.get("name") else m["name"]
        bm["inputs"] = list(dict.fromkeys(list(bm.get("inputs", [])) + list(m.get("inputs", []))))
    for key, sc in scenes.items():
        sc = _scene_json(sc)
        if old is None:
            body["scenes"][key] = sc
            continue
        dst: dict[str, Any] = body["scenes"].setdefault(key, {})
        if "registration" in sc:
            dst.setdefault("registration", {}).update(sc["registration"])
        for setting, preds in sc.get("referring", {}).items():
            dst.setdefault("referring", {})[setting] = preds
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "submission.json", body, indent=None)
    except OSError as e:
        raise SubmissionError(f"{out}: cannot write the submission ({e.strerror or e})") from None
    return out


def read_transforms(
    path: str | os.PathLike, scene_keys: list[str] | None = None, option: str = "--init", track: str | None = None
) -> dict[str, dict[str, Sim3]]:
    """`T_<X>_to_A` per scene of a submission: {scene key: {agent: Sim3}} (scenes it lacks: {}).

    For the commands that start from another method's transforms (`--init`, `--transform`);
    `option` prefixes the errors. With `track`, a submission of another track is refused."""
    out: dict[str, dict[str, Sim3]] = {}
    with load_submission(path) as sub:
        if track is not None and sub.method.track != track:
            raise SubmissionError(
                f"{option} {path}: a submission of the {sub.method.track!r} track; this needs the {track!r} track"
            )
        keys = list(sub.scenes) if scene_keys is None else scene_keys
        for k in keys:
            out[k] = {}
            ss = sub.scenes.get(k)
            if ss is None:
                continue
            for a in ss.transforms:
                try:
                    T = transform(ss, a, f"{path}: scenes.{k}")
                except SubmissionError as e:
                    raise SubmissionError(f"{option}: {e}") from None
                if T is not None:
                    out[k][a] = T
    return out
