"""File IO shared by every stage: TUM trajectories, 16-bit PNGs, masks (COCO RLE / PNG), JSON.

Every writer writes to a temporary file in the destination folder and renames it (docs/FORMAT.md §1), so
an interrupted run never leaves a half-written file. Every reader fails with one `IOFormatError`
line that names the file (and the line or field).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import SE3, matrix_to_quat_xyzw, quat_xyzw_to_matrix, quats_xyzw_to_matrices


class IOFormatError(CoquadError):
    """A file that is missing, unreadable or not in the documented format."""


# --------------------------------------------------------------------------- atomic writes

_UMASK = os.umask(0o022)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK
_DIR_MODE = 0o777 & ~_UMASK


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, _FILE_MODE)  # mkstemp makes 0600; a dataset is meant to be shared
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return o.as_posix()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def dumps_json(obj: Any, indent: int | None = 2) -> str:
    """JSON text with numpy values converted; NaN and infinity are refused (not valid JSON)."""
    return json.dumps(obj, indent=indent, default=_json_default, allow_nan=False) + "\n"


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int | None = 2) -> None:
    atomic_write_text(path, dumps_json(obj, indent=indent))


def read_json(path: str | os.PathLike) -> Any:
    """Parse a JSON file; NaN / Infinity literals are refused, errors name the file and line."""
    path = Path(path)

    def _no_constants(name: str) -> Any:
        raise ValueError(f"{name} is not valid JSON")

    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise IOFormatError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise IOFormatError(f"{path}: cannot read ({e})") from None
    try:
        return json.loads(text, parse_constant=_no_constants)
    except json.JSONDecodeError as e:
        raise IOFormatError(f"{path}: invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except ValueError as e:
        raise IOFormatError(f"{path}: {e}") from None


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Build a directory under a temporary name and rename it into place on success.

    On an exception the temporary directory is removed, so `path` is either complete or absent.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise IOFormatError(f"{path}: already exists")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    os.chmod(tmp, _DIR_MODE)  # mkdtemp makes 0700; the result is meant to be shared
    try:
        yield tmp
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


# --------------------------------------------------------------------------- TUM trajectories


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Camera-to-frame poses `T_F_C` with timestamps, as in a TUM file (docs/FORMAT.md §3).

    `positions` are the camera centres in frame F; `quats_xyzw` the orientations (x, y, z, w).
    """

    stamps: np.ndarray  # (N,) float64 seconds
    positions: np.ndarray  # (N, 3)
    quats_xyzw: np.ndarray  # (N, 4)

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def pose(self, i: int) -> SE3:
        return SE3(quat_xyzw_to_matrix(self.quats_xyzw[i]), self.positions[i])

    def poses(self) -> list[SE3]:
        return [self.pose(i) for i in range(len(self))]

    def matrices(self) -> np.ndarray:
        T = np.tile(np.eye(4), (len(self), 1, 1))
        T[:, :3, :3] = quats_xyzw_to_matrices(self.quats_xyzw)
        T[:, :3, 3] = self.positions
        return T

    @staticmethod
    def from_poses(stamps: Any, poses: list[SE3]) -> Trajectory:
        return Trajectory(
            np.asarray(stamps, dtype=np.float64),
            np.array([p.t for p in poses], dtype=np.float64).reshape(-1, 3),
            np.array([matrix_to_quat_xyzw(p.R) for p in poses], dtype=np.float64).reshape(-1, 4),
        )


def read_tum(path: str | os.PathLike, allow_unsorted: bool = False) -> Trajectory:
    """Strict TUM reader: `timestamp tx ty tz qx qy qz qw` per line, `#` comments, blank lines.

    Errors name the file and line: wrong field count, a non-number, a non-finite value, a
    non-unit quaternion, and duplicate or decreasing timestamps. With `allow_unsorted=True`,
    unsorted rows are sorted by stamp (duplicates are always an error: which one is right is
    not ours to guess).
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise IOFormatError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise IOFormatError(f"{path}: cannot read ({e})") from None
    rows, linenos = [], []
    for lineno, line in enumerate(lines, start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = s.split()
        if len(fields) != 8:
            raise IOFormatError(
                f"{path}:{lineno}: expected 8 fields 'timestamp tx ty tz qx qy qz qw', got {len(fields)}"
            )
        try:
            vals = [float(f) for f in fields]
        except ValueError:
            raise IOFormatError(f"{path}:{lineno}: not a number in {s!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise IOFormatError(f"{path}:{lineno}: non-finite value")
        qn = math.sqrt(sum(v * v for v in vals[4:]))
        if abs(qn - 1.0) > 1e-3:
            raise IOFormatError(f"{path}:{lineno}: quaternion norm is {qn:.6g}, not 1")
        rows.append(vals)
        linenos.append(lineno)
    if not rows:
        raise IOFormatError(f"{path}: no poses")
    a = np.asarray(rows, dtype=np.float64)
    stamps = a[:, 0]
    d = np.diff(stamps)
    if not allow_unsorted:
        bad = np.nonzero(d <= 0)[0]
        if bad.size:
            i = int(bad[0])
            kind = "duplicate" if d[i] == 0 else "decreasing"
            raise IOFormatError(
                f"{path}:{linenos[i + 1]}: {kind} timestamp {stamps[i + 1]!r} "
                f"(previous line {linenos[i]}: {stamps[i]!r}); {int(bad.size)} such line(s) in all"
            )
    else:
        order = np.argsort(stamps, kind="stable")
        a, linenos = a[order], [linenos[i] for i in order]
        stamps = a[:, 0]
        dup = np.nonzero(np.diff(stamps) == 0)[0]
        if dup.size:
            i = int(dup[0])
            raise IOFormatError(
                f"{path}:{linenos[i + 1]}: duplicate timestamp {stamps[i + 1]!r} "
                f"(also line {linenos[i]}); {int(dup.size)} duplicate(s) in all"
            )
    q = a[:, 4:8] / np.linalg.norm(a[:, 4:8], axis=1, keepdims=True)
    return Trajectory(stamps.copy(), a[:, 1:4].copy(), q)


def format_tum(traj: Trajectory, header: str | None = None) -> str:
    """TUM text with single spaces and 17 significant digits, so evo reads it unchanged."""
    out = []
    if header:
        out.extend(f"# {h}" for h in header.splitlines())
    for t, p, q in zip(traj.stamps, traj.positions, traj.quats_xyzw):
        out.append(" ".join(repr(float(v)) for v in (t, *p, *q)))
    return "\n".join(out) + "\n"


def write_tum(path: str | os.PathLike, traj: Trajectory, header: str | None = None) -> None:
    atomic_write_text(path, format_tum(traj, header))


# --------------------------------------------------------------------------- images


def _cv2():
    import cv2  # local import: only the image paths need OpenCV

    return cv2


def write_png(path: str | os.PathLike, img: np.ndarray) -> None:
    """Lossless PNG of a uint8 (H×W or H×W×3 RGB) or uint16 (H×W) image, written atomically."""
    cv2 = _cv2()
    img = np.asarray(img)
    if img.dtype not in (np.uint8, np.uint16):
        raise IOFormatError(f"{path}: PNG images must be uint8 or uint16, got {img.dtype}")
    if img.ndim == 3:
        img = img[..., ::-1]  # RGB → BGR for OpenCV
    # zlib level 1 (measured here: 2× faster than 3 for 1–10 % larger files); for colour images
    # the RLE strategy is both faster and smaller, for 16-bit maps the default filtering wins
    params = [cv2.IMWRITE_PNG_COMPRESSION, 1]
    if img.ndim == 3:
        params += [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img), params)
    if not ok:
        raise IOFormatError(f"{path}: PNG encoding failed")
    atomic_write_bytes(path, buf.tobytes())


def read_png(path: str | os.PathLike, dtype: Any = None, channels: int | None = None) -> np.ndarray:
    """Read a PNG unchanged (RGB order for colour); check dtype and channel count if given."""
    cv2 = _cv2()
    path = Path(path)
    if not path.is_file():
        raise IOFormatError(f"{path}: file not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise IOFormatError(f"{path}: not a readable image")
    if img.ndim == 3:
        img = img[..., 2::-1] if img.shape[2] >= 3 else img
    if dtype is not None and img.dtype != np.dtype(dtype):
        raise IOFormatError(f"{path}: expected {np.dtype(dtype)} pixels, got {img.dtype}")
    if channels is not None:
        c = 1 if img.ndim == 2 else img.shape[2]
        if c != channels:
            raise IOFormatError(f"{path}: expected {channels} channel(s), got {c}")
    return np.ascontiguousarray(img)


def write_depth_mm(path: str | os.PathLike, depth_m: np.ndarray) -> None:
    """uint16 PNG of z-depth in millimetres; invalid (non-finite, ≤ 0, > 65.535 m) → 0."""
    d = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0) & (d * 1000.0 <= 65535.0)
    mm = np.zeros(d.shape, dtype=np.uint16)
    mm[valid] = np.round(d[valid] * 1000.0).astype(np.uint16)
    write_png(path, mm)


def read_depth_m(path: str | os.PathLike, depth_scale: float = 0.001) -> np.ndarray:
    """z-depth in metres (float32) from a uint16 PNG; 0 (invalid) becomes NaN."""
    mm = read_png(path, dtype=np.uint16, channels=1)
    d = mm.astype(np.float32) * np.float32(depth_scale)
    d[mm == 0] = np.nan
    return d


def write_instance_png(path: str | os.PathLike, ids: np.ndarray) -> None:
    a = np.asarray(ids)
    if a.ndim != 2 or a.min(initial=0) < 0 or a.max(initial=0) > 65535:
        raise IOFormatError(f"{path}: instance ids must be a 2-D array in 0..65535")
    write_png(path, a.astype(np.uint16))


def read_instance_png(path: str | os.PathLike) -> np.ndarray:
    return read_png(path, dtype=np.uint16, channels=1)


# --------------------------------------------------------------------------- masks


def rle_encode(mask: np.ndarray) -> dict:
    """COCO RLE `{"size": [h, w], "counts": str}` of a boolean H×W mask (pycocotools)."""
    from pycocotools import mask as mask_utils

    m = np.asfortranarray(np.asarray(mask).astype(np.uint8))
    if m.ndim != 2:
        raise IOFormatError("a mask must be 2-D")
    rle = mask_utils.encode(m)
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": rle["counts"].decode("ascii")}


def rle_to_coco(rle: Any, where: str = "mask", check_cover: bool = True) -> dict:
    """Validate a JSON RLE and return the compressed form pycocotools takes (counts as bytes).

    Accepts compressed (`counts` a string) and uncompressed (`counts` a list of run lengths
    summing to h·w) RLE, as COCO does. `check_cover=False` skips the run-length sum for trusted
    masks (a dataset's own, verified by `coquad check`); never for a submission's.
    """
    from pycocotools import mask as mask_utils

    if not isinstance(rle, dict) or "size" not in rle or "counts" not in rle:
        raise IOFormatError(f"{where}: an RLE mask needs 'size' and 'counts'")
    size = rle["size"]
    if (
        not isinstance(size, (list, tuple))
        or len(size) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)
    ):
        raise IOFormatError(f"{where}: 'size' must be [height, width] positive integers")
    h, w = int(size[0]), int(size[1])
    counts = rle["counts"]
    if isinstance(counts, str):
        coco = {"size": [h, w], "counts": counts.encode("ascii", errors="replace")}
        try:
            area = int(mask_utils.area(coco))
        except Exception:  # pycocotools raises bare exceptions on garbage
            raise IOFormatError(f"{where}: undecodable RLE counts") from None
        # A corrupt string can decode to runs longer than the image; pycocotools does not check.
        if area < 0 or area > h * w or (check_cover and _rle_total(coco) != h * w):
            raise IOFormatError(f"{where}: RLE counts do not cover {h}×{w} pixels")
        return coco
    if isinstance(counts, list):
        if not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts):
            raise IOFormatError(f"{where}: uncompressed RLE counts must be non-negative integers")
        if sum(counts) != h * w:
            raise IOFormatError(f"{where}: RLE counts sum to {sum(counts)}, not {h}×{w}")
        return mask_utils.frPyObjects({"size": [h, w], "counts": counts}, h, w)
    raise IOFormatError(f"{where}: 'counts' must be a string or a list")


def _rle_total(coco: dict) -> int:
    """Sum of the run lengths of a compressed COCO RLE string, or -1 if it is malformed.

    The decoding mirrors pycocotools' `rleFrString` (6-bit groups, sign bit, each count after
    the second stored as a difference to the count two places back). pycocotools itself does
    not check that the runs cover exactly h·w pixels, so a corrupt string would score silently.
    """
    # Vectorised with numpy: the per-character loop costs ~100 µs per 640×480 mask in Python.
    c = np.frombuffer(coco["counts"], dtype=np.uint8).astype(np.int64) - 48
    if c.size == 0:
        return 0
    if c.min() < 0 or c.max() > 63 or (c[-1] & 0x20):
        return -1
    last = (c & 0x20) == 0  # the last character of each count
    group = np.concatenate(([0], np.cumsum(last)[:-1]))
    starts = np.concatenate(([0], np.nonzero(last)[0][:-1] + 1))
    k = np.arange(c.size) - starts[group]
    if k.max() > 11:
        return -1
    x = np.bincount(group, weights=((c & 0x1F) << (5 * k)).astype(np.float64)).astype(np.int64)
    ends = np.nonzero(last)[0]
    neg = (c[ends] & 0x10) != 0
    x[neg] -= np.left_shift(1, 5 * (k[ends][neg] + 1))
    cnts = x.copy()
    # counts after the second are stored as differences to the count two places back
    cnts[3::2] = np.cumsum(x[1::2])[1:] if x.size > 3 else cnts[3::2]
    cnts[2::2] = np.cumsum(x[2::2]) if x.size > 2 else cnts[2::2]
    if (cnts < 0).any():
        return -1
    return int(cnts.sum())


def rle_decode(rle: Any, where: str = "mask") -> np.ndarray:
    from pycocotools import mask as mask_utils

    return mask_utils.decode(rle_to_coco(rle, where)).astype(bool)


def write_mask_png(path: str | os.PathLike, mask: np.ndarray) -> None:
    write_png(path, np.where(np.asarray(mask, dtype=bool), 255, 0).astype(np.uint8))


def read_mask_png(path: str | os.PathLike) -> np.ndarray:
    """A binary mask from an 8-bit PNG, foreground = value > 127 (docs/FORMAT.md §11.4)."""
    img = read_png(path)
    if img.dtype != np.uint8:
        raise IOFormatError(f"{path}: a mask PNG must be 8-bit, got {img.dtype}")
    if img.ndim == 3:
        img = img[..., 0]
    return img > 127
