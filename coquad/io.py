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

from coquad import limits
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


class _DuplicateKey(ValueError):
    pass


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    """JSON objects with a key twice are refused: which value is meant is not ours to guess."""
    out = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(f"duplicate key {k!r}")
        out[k] = v
    return out


def _parse_int(s: str) -> int:
    if len(s.lstrip("-")) > limits.MAX_INT_DIGITS:
        raise ValueError(f"integer with {len(s.lstrip('-'))} digits (limit {limits.MAX_INT_DIGITS})")
    return int(s)


def _parse_float(s: str) -> float:
    if len(s) > limits.MAX_FLOAT_CHARS:
        raise ValueError(f"number literal of {len(s)} characters (limit {limits.MAX_FLOAT_CHARS})")
    v = float(s)
    if not math.isfinite(v):  # 1e999: Python reads it as infinity
        raise ValueError(f"number {s} is beyond the range of a double")
    return v


def _parse_float_lenient(s: str) -> float:
    if len(s) > limits.MAX_FLOAT_CHARS:
        raise ValueError(f"number literal of {len(s)} characters (limit {limits.MAX_FLOAT_CHARS})")
    return float(s)


def _depth_exceeds(obj: Any, limit: int) -> bool:
    """True when arrays / objects nest deeper than `limit` (iterative: no recursion to exhaust)."""
    stack = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, (list, dict)):
            if d > limit:
                return True
            stack.extend((v, d + 1) for v in (o.values() if isinstance(o, dict) else o))
    return False


def parse_json_text(text: str | bytes, where: str, allow_nan: bool = False) -> Any:
    """Parse JSON under the limits of docs/FORMAT.md §1.2, or raise IOFormatError naming `where`.

    Refused: invalid JSON, NaN / Infinity (unless `allow_nan`, for a validator that wants to say
    where they are), duplicate keys, integers over MAX_INT_DIGITS digits, nesting deeper than
    MAX_JSON_DEPTH, more than MAX_JSON_BYTES."""
    if len(text) > limits.MAX_JSON_BYTES:
        raise IOFormatError(f"{where}: {len(text)} bytes, more than the limit {limits.MAX_JSON_BYTES} for a JSON file")
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as e:
            raise IOFormatError(f"{where}: not UTF-8 text ({e.reason} at byte {e.start})") from None

    def _no_constants(name: str) -> Any:
        raise ValueError(f"{name} is not valid JSON")

    kw: dict[str, Any] = {} if allow_nan else {"parse_constant": _no_constants}
    try:
        obj = json.loads(
            text,
            object_pairs_hook=_no_duplicates,
            parse_int=_parse_int,
            parse_float=_parse_float_lenient if allow_nan else _parse_float,
            **kw,
        )
    except json.JSONDecodeError as e:
        raise IOFormatError(f"{where}: invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise IOFormatError(f"{where}: nested deeper than the limit {limits.MAX_JSON_DEPTH}") from None
    except ValueError as e:
        raise IOFormatError(f"{where}: {e}") from None
    if _depth_exceeds(obj, limits.MAX_JSON_DEPTH):
        raise IOFormatError(f"{where}: nested deeper than the limit {limits.MAX_JSON_DEPTH}")
    return obj


class ReadLedger:
    """The sha256 of every file a reader took its data from, as it read it (the evaluator records
    what it scored against, not what the folder holds later)."""

    def __init__(self) -> None:
        self.sha256: dict[str, str] = {}

    def record(self, path: str | os.PathLike, data: bytes) -> None:
        self.sha256[os.fspath(path)] = hashlib.sha256(data).hexdigest()


def read_bytes(path: str | os.PathLike, ledger: ReadLedger | None = None, limit: int | None = None) -> bytes:
    """A file's bytes (recorded in `ledger`); missing, unreadable or over `limit` bytes: IOFormatError."""
    path = Path(path)
    try:
        if limit is not None and path.stat().st_size > limit:
            raise IOFormatError(f"{path}: {path.stat().st_size} bytes, more than the limit {limit}")
        data = path.read_bytes()
    except FileNotFoundError:
        raise IOFormatError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise IOFormatError(f"{path}: is a folder, expected a file") from None
    except OSError as e:
        raise IOFormatError(f"{path}: cannot read ({e.strerror or e})") from None
    if ledger is not None:
        ledger.record(path, data)
    return data


def read_json(path: str | os.PathLike, ledger: ReadLedger | None = None) -> Any:
    """Parse a JSON file under the limits of `parse_json_text`; errors name the file and line."""
    return parse_json_text(read_bytes(path, ledger, limits.MAX_JSON_BYTES), str(path))


def read_text(path: str | os.PathLike, ledger: ReadLedger | None = None) -> str:
    """A UTF-8 text file (recorded in `ledger`); errors name the file."""
    data = read_bytes(path, ledger, limits.MAX_JSON_BYTES)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise IOFormatError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux `renameat2(RENAME_EXCHANGE)`); False where unsupported.

    Python has no binding for it; without it, replacing a folder would leave a moment in which
    neither the old nor the new one is there."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    r = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), ctypes.c_uint(rename_exchange))
    if r == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: the file system cannot, fall back
        return False
    raise OSError(err, os.strerror(err), str(b))


def replace_directory(tmp: str | os.PathLike, path: str | os.PathLike) -> None:
    """Put the finished folder `tmp` at `path`, replacing what is there as one step.

    With a folder already at `path` the two are exchanged atomically and the old one (now at
    `tmp`) removed, so a reader or a kill sees either the old folder or the new one, whole
    (docs/FORMAT.md §1.1). Where the exchange is not supported, the old folder is first renamed
    aside (a dot-name, never read as data) and then removed."""
    tmp, path = Path(tmp), Path(path)
    if not path.exists() and not path.is_symlink():
        os.replace(tmp, path)
        return
    if _exchange(tmp, path):
        shutil.rmtree(tmp, ignore_errors=True)
        return
    aside = path.with_name(f".{path.name}.old-{os.getpid()}")
    os.replace(path, aside)
    os.replace(tmp, path)
    shutil.rmtree(aside, ignore_errors=True)


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike, overwrite: bool = False, replaceable: Any = None) -> Iterator[Path]:
    """Build a directory under a temporary name and put it in place on success (`replace_directory`).

    On an exception (a kill, Ctrl-C, SIGTERM included) the temporary directory is removed, so
    `path` is its old self or the new one, whole. An existing `path` is an error unless
    `overwrite`; `replaceable(path) -> str | None` may refuse (the reason) a folder that is not
    an earlier output of the same kind, so that `--out` pointed at a dataset never erases it.
    """
    path = Path(path)
    if path.is_symlink():  # replace the folder it points to, not the link
        path = path.resolve()
    if path.exists() and not path.is_dir():
        raise IOFormatError(f"{path}: exists and is not a folder")
    if path.exists() and not overwrite:
        raise IOFormatError(f"{path}: already exists")
    if path.is_dir() and replaceable is not None:
        why = replaceable(path)
        if why:
            raise IOFormatError(f"{path}: will not replace it: {why}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as e:
        raise IOFormatError(f"{path}: cannot write there ({e.strerror or e})") from None
    os.chmod(tmp, _DIR_MODE)  # mkdtemp makes 0700; the result is meant to be shared
    try:
        yield tmp
        replace_directory(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _inside(child: Path, parent: Path) -> bool:
    try:
        child.resolve().relative_to(parent.resolve())
        return True
    except (ValueError, OSError):
        return False


def _check_writable_from(start: Path, path: Path, option: str) -> None:
    """The nearest existing folder at or above `start` must be a folder we may write in."""
    parent = start
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise IOFormatError(f"{option} {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise IOFormatError(f"{option} {path}: {parent} is not writable")


def check_output_file(path: str | os.PathLike, inputs: Any = (), option: str = "--out") -> Path:
    """Refuse, before any work, an output file that cannot be written or would destroy an input.

    One line naming `option`: `path` is a folder, its parent is a file, it is one of `inputs`
    (the same file by inode, so links and `./x` count), or its folder is not writable
    (docs/FORMAT.md §1.1)."""
    path = Path(path)
    if path.is_dir():
        raise IOFormatError(f"{option} {path}: is a folder, expected a file name")
    for q in inputs or ():
        if q is not None and _same_file(path, Path(q)):
            raise IOFormatError(f"{option} {path}: is an input of this command; it would be overwritten")
    _check_writable_from(path.parent, path, option)
    return path


def check_output_folder(path: str | os.PathLike, inputs: Any = (), option: str = "--out") -> Path:
    """Refuse, before any work, an output folder that cannot be made or would hold or be an input.

    One line naming `option`: `path` is a file, an ancestor is a file, it is an input folder or
    lies inside / contains one of `inputs`, or the nearest existing folder is not writable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise IOFormatError(f"{option} {path}: exists and is not a folder")
    for q in inputs or ():
        if q is None:
            continue
        q = Path(q)
        if q.exists() and (_same_file(path, q) or _inside(q, path) or (q.is_dir() and _inside(path, q))):
            raise IOFormatError(f"{option} {path}: overlaps the input {q}; choose a folder of its own")
    _check_writable_from(path, path, option)
    return path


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


def read_tum(path: str | os.PathLike, allow_unsorted: bool = False, ledger: ReadLedger | None = None) -> Trajectory:
    """Strict TUM reader: `timestamp tx ty tz qx qy qz qw` per line, `#` comments, blank lines.

    Errors name the file and line: wrong field count, a non-number, a non-finite value, a
    non-unit quaternion, and duplicate or decreasing timestamps. With `allow_unsorted=True`,
    unsorted rows are sorted by stamp (duplicates are always an error: which one is right is
    not ours to guess).
    """
    path = Path(path)
    lines = read_text(path, ledger).splitlines()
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
        if max(abs(v) for v in vals[1:4]) > limits.MAX_POSITION_M:
            raise IOFormatError(f"{path}:{lineno}: a position beyond ±{limits.MAX_POSITION_M:g} m")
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


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class PngInfo:
    width: int
    height: int
    bit_depth: int
    channels: int


def png_info(data: bytes, where: str) -> PngInfo:
    """The header of a PNG, after checking its whole chunk structure (signature, every chunk's
    CRC, IHDR first, IEND last) and the size limits, without decoding a pixel.

    Written by hand (the PNG spec, §5): OpenCV decodes first and reports a truncated or
    corrupt file only on standard error, and a 30000×30000 file costs gigabytes before any
    check of ours could run."""
    import struct
    import zlib

    if not data.startswith(_PNG_SIGNATURE):
        raise IOFormatError(f"{where}: not a PNG file")
    pos, first, ihdr = 8, True, None
    inflate = zlib.decompressobj()
    while True:
        if pos + 8 > len(data):
            raise IOFormatError(f"{where}: truncated PNG (no IEND chunk)")
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        ctype = data[pos + 4 : pos + 8]
        end = pos + 12 + length
        if end > len(data):
            raise IOFormatError(f"{where}: truncated PNG (chunk {ctype!r} runs past the end)")
        (crc,) = struct.unpack(">I", data[end - 4 : end])
        if zlib.crc32(data[pos + 4 : end - 4]) != crc:
            raise IOFormatError(f"{where}: corrupt PNG (CRC of chunk {ctype!r} fails)")
        if first:
            if ctype != b"IHDR" or length != 13:
                raise IOFormatError(f"{where}: corrupt PNG (IHDR is not the first chunk)")
            ihdr = struct.unpack(">IIBB", data[pos + 8 : pos + 18])
            w, h = ihdr[0], ihdr[1]
            # filtered rows: one filter byte plus ≤ 8 bytes a pixel (16-bit RGBA); Adam7 adds rows
            max_raw, inflated = 2 * h * (1 + 8 * w) + (1 << 20), 0
            if (
                not (0 < w <= limits.MAX_IMAGE_SIDE and 0 < h <= limits.MAX_IMAGE_SIDE)
                or w * h > limits.MAX_IMAGE_PIXELS
            ):
                raise IOFormatError(
                    f"{where}: PNG of {w}×{h} pixels, beyond the limit ({limits.MAX_IMAGE_SIDE} a side, "
                    f"{limits.MAX_IMAGE_PIXELS} pixels)"
                )
            first = False
        if ctype == b"IDAT":
            # the compressed pixels must inflate cleanly: libpng would print its complaint on
            # standard error; the output is discarded in pieces, so memory stays bounded
            try:
                inflated += len(inflate.decompress(data[pos + 8 : end - 4], 1 << 20))
                while inflate.unconsumed_tail and inflated <= max_raw:
                    inflated += len(inflate.decompress(inflate.unconsumed_tail, 1 << 20))
            except zlib.error:
                raise IOFormatError(f"{where}: corrupt PNG (its compressed pixel data does not inflate)") from None
            if inflated > max_raw:
                raise IOFormatError(f"{where}: corrupt PNG (its pixel data inflates beyond its {w}×{h} header)")
        if ctype == b"IEND":
            if not inflate.eof:
                raise IOFormatError(f"{where}: corrupt PNG (its compressed pixel data ends early)")
            break
        pos = end
    w, h, depth, color = ihdr
    channels = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}.get(color)
    if channels is None:
        raise IOFormatError(f"{where}: corrupt PNG (colour type {color})")
    return PngInfo(w, h, depth, channels)


def read_png(
    path: str | os.PathLike,
    dtype: Any = None,
    channels: int | None = None,
    size: tuple[int, int] | None = None,
    ledger: ReadLedger | None = None,
) -> np.ndarray:
    """Read a PNG unchanged (RGB order for colour); check dtype, channel count and (h, w) size if
    given — from the header (`png_info`), before any pixel is decoded."""
    cv2 = _cv2()
    path = Path(path)
    data = read_bytes(path, ledger)
    info = png_info(data, str(path))
    if size is not None and (info.height, info.width) != tuple(size):
        raise IOFormatError(f"{path}: image is {info.height}×{info.width} (h×w), expected {size[0]}×{size[1]}")
    want_depth = {np.dtype(np.uint8): 8, np.dtype(np.uint16): 16}.get(np.dtype(dtype)) if dtype is not None else None
    if want_depth is not None and info.bit_depth != want_depth and not (want_depth == 8 and info.bit_depth < 8):
        raise IOFormatError(f"{path}: expected {np.dtype(dtype)} pixels, got a {info.bit_depth}-bit PNG")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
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


def read_depth_m(
    path: str | os.PathLike, depth_scale: float = 0.001, size: tuple[int, int] | None = None
) -> np.ndarray:
    """z-depth in metres (float32) from a uint16 PNG; 0 (invalid) becomes NaN."""
    mm = read_png(path, dtype=np.uint16, channels=1, size=size)
    d = mm.astype(np.float32) * np.float32(depth_scale)
    d[mm == 0] = np.nan
    return d


def write_instance_png(path: str | os.PathLike, ids: np.ndarray) -> None:
    a = np.asarray(ids)
    if a.ndim != 2 or a.min(initial=0) < 0 or a.max(initial=0) > 65535:
        raise IOFormatError(f"{path}: instance ids must be a 2-D array in 0..65535")
    write_png(path, a.astype(np.uint16))


def read_instance_png(path: str | os.PathLike, size: tuple[int, int] | None = None) -> np.ndarray:
    return read_png(path, dtype=np.uint16, channels=1, size=size)


# --------------------------------------------------------------------------- masks


def rle_encode(mask: np.ndarray) -> dict:
    """COCO RLE `{"size": [h, w], "counts": str}` of a boolean H×W mask (pycocotools)."""
    from pycocotools import mask as mask_utils

    m = np.asfortranarray(np.asarray(mask).astype(np.uint8))
    if m.ndim != 2:
        raise IOFormatError("a mask must be 2-D")
    rle = mask_utils.encode(m)
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": rle["counts"].decode("ascii")}


def rle_to_coco(
    rle: Any, where: str = "mask", check_cover: bool = True, expected_size: tuple[int, int] | None = None
) -> dict:
    """Validate a JSON RLE and return the compressed form pycocotools takes (counts as bytes).

    Accepts compressed (`counts` a string) and uncompressed (`counts` a list of run lengths
    summing to h·w) RLE, as COCO does. `check_cover=False` skips the run-length sum for trusted
    masks (a dataset's own, verified by `coquad check`); never for a submission's. With
    `expected_size` (h, w), another size is refused before anything is decoded.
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
    if max(h, w) > limits.MAX_IMAGE_SIDE or h * w > limits.MAX_IMAGE_PIXELS:
        raise IOFormatError(f"{where}: 'size' {h}×{w} is beyond the image limit ({limits.MAX_IMAGE_SIDE} a side)")
    if expected_size is not None and (h, w) != tuple(expected_size):
        raise IOFormatError(f"{where}: mask is {h}×{w} (h×w), the view is {expected_size[0]}×{expected_size[1]}")
    counts = rle["counts"]
    # every run of a valid RLE takes ≤ 6 characters (h·w ≤ 2³⁰) and there are ≤ h·w + 1 runs
    if isinstance(counts, (str, list)) and len(counts) > 6 * (h * w + 1):
        raise IOFormatError(f"{where}: RLE counts longer than any {h}×{w} mask needs")
    if isinstance(counts, str):
        coco = {"size": [h, w], "counts": counts.encode("ascii", errors="replace")}
        # the run lengths first: pycocotools reads whatever a corrupt string says
        if check_cover and _rle_total(coco) != h * w:
            raise IOFormatError(f"{where}: RLE counts do not cover {h}×{w} pixels")
        try:
            area = int(mask_utils.area(coco))
        except Exception:  # pycocotools raises bare exceptions on garbage
            raise IOFormatError(f"{where}: undecodable RLE counts") from None
        # A corrupt string can decode to runs longer than the image; pycocotools does not check.
        if area < 0 or area > h * w:
            raise IOFormatError(f"{where}: RLE counts do not cover {h}×{w} pixels")
        return coco
    if isinstance(counts, list):
        if not all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= h * w for c in counts):
            raise IOFormatError(f"{where}: uncompressed RLE counts must be integers in 0..{h * w}")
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


def read_mask_png(path: str | os.PathLike, size: tuple[int, int] | None = None) -> np.ndarray:
    """A binary mask from an 8-bit PNG, foreground = value > 127 (docs/FORMAT.md §11.4); with
    `size` (h, w), a PNG of another size is refused from its header, before decoding."""
    img = read_png(path, size=size)
    if img.dtype != np.uint8:
        raise IOFormatError(f"{path}: a mask PNG must be 8-bit, got {img.dtype}")
    if img.ndim == 3:
        img = img[..., 0]
    return img > 127
