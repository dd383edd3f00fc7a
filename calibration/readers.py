"""Readers for what a capture is recorded in: MoCap logs, trajectories, bags, image folders.

Every pose reader returns a `PoseSeries` in metres, quaternions x, y, z, w, stamps in seconds,
sorted, with identical duplicate stamps merged and conflicting ones resolved (first kept) —
each of these counted in its `StampReport`, so nothing is dropped without a line saying so.
Occluded samples (blank Motive cells, zero / NaN quaternions) stay in the series with
`valid = False`: interpolation must know where the gaps are.

Formats (docs/CALIBRATION.md, Readers): OptiTrack Motive CSV (multi-row header, rigid-body
quaternion X,Y,Z,W then position X,Y,Z, "Length Units" from the header), Vicon Nexus/Tracker CSV
(segment blocks, mm and deg, helical or Euler rotation), ROS 1 / ROS 2 bags through `rosbags`
(PoseStamped, TransformStamped, Image, CompressedImage, Imu; header stamps), image folders with
a timestamps file, TUM and plain `t,x,y,z,qx,qy,qz,qw` CSV (ETH hand_eye_calibration layout),
stamp-only files and event-time files. Every reader fails with one `ReaderError` line naming the
file (and the line where it applies).
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import make_T, matrix_to_quat_xyzw, quats_xyzw_to_matrices, rotvec_to_matrix

#: Positions beyond this (after unit conversion) mean the units are wrong: no MoCap hall is 100 m.
MAX_PLAUSIBLE_POSITION_M = 100.0
LENGTH_UNITS = {
    "meters": 1.0,
    "metres": 1.0,
    "m": 1.0,
    "millimeters": 1e-3,
    "millimetres": 1e-3,
    "mm": 1e-3,
    "centimeters": 1e-2,
    "centimetres": 1e-2,
    "cm": 1e-2,
}


class ReaderError(CoquadError):
    """A recording file that is missing, truncated or not in the expected format."""


# --------------------------------------------------------------------------- series + hygiene


@dataclass
class StampReport:
    """What stamp hygiene did to a series (so nothing is dropped silently)."""

    n_input: int = 0
    n_out_of_order: int = 0  # rows whose stamp is below the previous row's
    n_duplicates_identical: int = 0  # repeated stamp, same values: merged
    n_duplicates_conflicting: int = 0  # repeated stamp, different values: first kept
    n_invalid: int = 0  # occluded / untracked samples (kept, flagged)
    gaps: list[tuple[float, float]] = field(default_factory=list)  # (start, length s) over max_gap
    median_period_s: float = float("nan")

    def lines(self, what: str) -> list[str]:
        out = [f"{what}: {self.n_input} samples, median period {self.median_period_s * 1000:.2f} ms"]
        if self.n_out_of_order:
            out.append(f"{what}: {self.n_out_of_order} out-of-order stamps (sorted)")
        if self.n_duplicates_identical:
            out.append(f"{what}: {self.n_duplicates_identical} duplicate stamps with identical values (merged)")
        if self.n_duplicates_conflicting:
            out.append(f"{what}: {self.n_duplicates_conflicting} duplicate stamps with different values (first kept)")
        if self.n_invalid:
            out.append(f"{what}: {self.n_invalid} occluded / untracked samples (marked invalid)")
        if self.gaps:
            longest = max(g[1] for g in self.gaps)
            out.append(f"{what}: {len(self.gaps)} gaps longer than the gap limit (longest {longest * 1000:.0f} ms)")
        return out

    def to_json(self) -> dict:
        return {
            "n_input": self.n_input,
            "n_out_of_order": self.n_out_of_order,
            "n_duplicates_identical": self.n_duplicates_identical,
            "n_duplicates_conflicting": self.n_duplicates_conflicting,
            "n_invalid": self.n_invalid,
            "n_gaps": len(self.gaps),
            "longest_gap_s": max((g[1] for g in self.gaps), default=0.0),
            "median_period_s": self.median_period_s,
        }


@dataclass
class PoseSeries:
    """Poses `T_F_body(t)` of one body: stamps (s), positions (m), quaternions xyzw, validity."""

    name: str
    stamps: np.ndarray
    positions: np.ndarray
    quats_xyzw: np.ndarray
    valid: np.ndarray
    report: StampReport = field(default_factory=StampReport)

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def matrices(self) -> np.ndarray:
        """`(N, 4, 4)`; invalid samples get the identity (use `valid` to mask them)."""
        q = np.where(self.valid[:, None], self.quats_xyzw, [0.0, 0.0, 0.0, 1.0])
        p = np.where(self.valid[:, None], self.positions, 0.0)
        return make_T(quats_xyzw_to_matrices(q), p)

    def subset(self, mask: np.ndarray) -> PoseSeries:
        return PoseSeries(
            self.name, self.stamps[mask], self.positions[mask], self.quats_xyzw[mask], self.valid[mask], self.report
        )

    @staticmethod
    def from_matrices(name: str, stamps: np.ndarray, T: np.ndarray) -> PoseSeries:
        T = np.asarray(T, dtype=np.float64)
        return clean_series(
            name,
            np.asarray(stamps, dtype=np.float64),
            T[:, :3, 3],
            matrix_to_quat_xyzw(T[:, :3, :3]),
            np.ones(len(T), bool),
            where=name,
        )


def clean_series(
    name: str,
    stamps: np.ndarray,
    positions: np.ndarray,
    quats: np.ndarray,
    valid: np.ndarray,
    where: str,
    max_gap_s: float = 0.025,
) -> PoseSeries:
    """Stamp hygiene: stable sort, merge identical duplicates, keep the first of conflicting ones,
    normalise quaternions, flag zero / non-finite ones invalid, list gaps over `max_gap_s`."""
    stamps = np.asarray(stamps, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    quats = np.asarray(quats, dtype=np.float64).reshape(-1, 4)
    valid = np.asarray(valid, bool).copy()
    rep = StampReport(n_input=int(stamps.size))
    if stamps.size == 0:
        raise ReaderError(f"{where}: no samples")
    if not np.all(np.isfinite(stamps)):
        raise ReaderError(f"{where}: non-finite timestamps")
    rep.n_out_of_order = int(np.sum(np.diff(stamps) < 0))
    order = np.argsort(stamps, kind="stable")
    stamps, positions, quats, valid = stamps[order], positions[order], quats[order], valid[order]
    qn = np.linalg.norm(quats, axis=1)
    valid &= np.isfinite(qn) & (qn > 1e-6) & np.all(np.isfinite(positions), axis=1)
    quats = np.where(valid[:, None], quats / np.where(qn > 1e-6, qn, 1.0)[:, None], np.nan)
    positions = np.where(valid[:, None], positions, np.nan)
    keep = np.ones(stamps.size, bool)
    dup = np.nonzero(np.diff(stamps) == 0)[0] + 1
    for i in dup:
        j = i - 1
        while not keep[j]:
            j -= 1
        same_vals = (valid[i] == valid[j]) and (
            not valid[i]
            or (
                np.allclose(positions[i], positions[j], atol=1e-9)
                and min(np.abs(quats[i] - quats[j]).max(), np.abs(quats[i] + quats[j]).max()) < 1e-9
            )
        )
        if same_vals:
            rep.n_duplicates_identical += 1
        else:
            rep.n_duplicates_conflicting += 1
        keep[i] = False
    stamps, positions, quats, valid = stamps[keep], positions[keep], quats[keep], valid[keep]
    rep.n_invalid = int(np.sum(~valid))
    if stamps.size > 1:
        rep.median_period_s = float(np.median(np.diff(stamps)))
    ts = stamps[valid]
    if ts.size > 1:
        d = np.diff(ts)
        rep.gaps = [(float(ts[k]), float(d[k])) for k in np.nonzero(d > max_gap_s)[0]]
    return PoseSeries(name, stamps, positions, quats, valid, rep)


def _check_units(where: str, positions: np.ndarray, unit_name: str) -> None:
    fin = positions[np.all(np.isfinite(positions), axis=1)]
    if fin.size and float(np.abs(fin).max()) > MAX_PLAUSIBLE_POSITION_M:
        raise ReaderError(
            f"{where}: positions reach {float(np.abs(fin).max()):.4g} m with units '{unit_name}': "
            "the units are wrong (millimetres read as metres?)"
        )


def _read_lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8-sig").splitlines()
    except FileNotFoundError:
        raise ReaderError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ReaderError(f"{path}: cannot read ({e})") from None


def _num(cell: str, where: str) -> float:
    cell = cell.strip()
    if cell == "":
        return math.nan
    try:
        return float(cell)
    except ValueError:
        raise ReaderError(f"{where}: not a number: {cell!r}") from None


# --------------------------------------------------------------------------- Motive CSV


def motive_bodies(path: str | Path) -> list[str]:
    """Names of the rigid bodies in a Motive CSV export."""
    return sorted(_motive_header(Path(path))[1])


def _motive_header(path: Path) -> tuple[dict, dict[str, dict[tuple[str, str], int]], int, list[list[str]]]:
    lines = _read_lines(path)
    rows = list(csv.reader(lines))
    if not rows or not rows[0] or rows[0][0].strip() != "Format Version":
        raise ReaderError(f"{path}: not a Motive CSV export (line 1 must start with 'Format Version')")
    meta = {rows[0][i].strip(): rows[0][i + 1].strip() for i in range(0, len(rows[0]) - 1, 2)}
    # the header block: Type / Name / ID / (Rotation|Position) / (Frame, Time, X, Y, Z, W)
    idx = {}
    for k, r in enumerate(rows[:12]):
        if len(r) > 1 and r[1].strip() in ("Type", "Name", "ID") and r[1].strip() not in idx:
            idx[r[1].strip()] = k
        if r and r[0].strip() == "Frame":
            idx["axis"] = k
    if "Type" not in idx or "Name" not in idx or "axis" not in idx:
        raise ReaderError(
            f"{path}: Motive header lacks the Type / Name / 'Frame,Time' rows (export with the header rows enabled)"
        )
    ax = idx["axis"]
    kind_row = rows[ax - 1]
    types, names, axes = rows[idx["Type"]], rows[idx["Name"]], rows[ax]
    bodies: dict[str, dict[tuple[str, str], int]] = {}
    for c in range(2, len(axes)):
        if c >= len(types) or c >= len(names) or types[c].strip() != "Rigid Body":
            continue
        kind = kind_row[c].strip() if c < len(kind_row) else ""
        bodies.setdefault(names[c].strip(), {})[(kind, axes[c].strip())] = c
    return meta, bodies, ax, rows


def read_motive_csv(path: str | Path, body: str, max_gap_s: float = 0.025) -> PoseSeries:
    """One rigid body of an OptiTrack Motive CSV export (format 1.2x–3.x), as `T_M_body`.

    Units from the header's "Length Units" (Meters / Millimeters / Centimeters); the rotation
    type must be Quaternion (X, Y, Z, W order). Blank cells (occlusion) give invalid samples;
    a row with fewer cells than the header (a truncated export) is an error.
    """
    path = Path(path)
    meta, bodies, ax, rows = _motive_header(path)
    rot = meta.get("Rotation Type", "Quaternion")
    if rot.lower() != "quaternion":
        raise ReaderError(f"{path}: Rotation Type is {rot!r}; export with Rotation Type = Quaternion")
    unit_name = meta.get("Length Units", "Meters")
    if unit_name.lower() not in LENGTH_UNITS:
        raise ReaderError(f"{path}: unknown Length Units {unit_name!r} (Meters, Millimeters or Centimeters)")
    scale = LENGTH_UNITS[unit_name.lower()]
    if body not in bodies:
        have = ", ".join(sorted(bodies)) or "none"
        raise ReaderError(f"{path}: no rigid body named {body!r} (rigid bodies in the file: {have})")
    cols = bodies[body]
    need = [("Rotation", a) for a in "XYZW"] + [("Position", a) for a in "XYZ"]
    missing = [f"{k} {a}" for k, a in need if (k, a) not in cols]
    if missing:
        raise ReaderError(f"{path}: rigid body {body!r} lacks columns {', '.join(missing)}")
    ci = [cols[k] for k in need]
    width = len(rows[ax])
    stamps, vals = [], []
    for lineno in range(ax + 1, len(rows)):
        r = rows[lineno]
        if not r or all(not c.strip() for c in r):
            continue
        where = f"{path}:{lineno + 1}"
        if len(r) < min(width, max(ci) + 1):
            raise ReaderError(f"{where}: truncated row ({len(r)} cells, the header has {width})")
        stamps.append(_num(r[1], where))
        vals.append([_num(r[c], where) for c in ci])
    if not stamps:
        raise ReaderError(f"{path}: no data rows")
    t = np.asarray(stamps)
    if np.any(np.isnan(t)):
        raise ReaderError(f"{path}: a data row has no time value")
    v = np.asarray(vals)
    valid = np.all(np.isfinite(v), axis=1)
    pos = v[:, 4:7] * scale
    _check_units(str(path), pos, unit_name)
    return clean_series(body, t, pos, v[:, 0:4], valid, str(path), max_gap_s)


def write_motive_csv(
    path: str | Path,
    series: dict[str, PoseSeries],
    units: str = "Millimeters",
    rate_hz: float = 100.0,
    frames: np.ndarray | None = None,
) -> None:
    """Write rigid bodies as a Motive 1.23-style CSV (blank cells where a sample is invalid).

    All series must share stamps. Used by the simulator and the tests; the layout follows a real
    export (metadata line, blank line, Type / Name / ID / kind / axis rows).
    """
    from coquad.io import atomic_write_text

    names = list(series)
    t = series[names[0]].stamps
    scale = LENGTH_UNITS[units.lower()]
    frames = np.arange(t.size) if frames is None else frames
    meta = [
        "Format Version",
        "1.23",
        "Take Name",
        "coquad_sim",
        "Take Notes",
        "",
        "Capture Frame Rate",
        f"{rate_hz:.6f}",
        "Export Frame Rate",
        f"{rate_hz:.6f}",
        "Capture Start Time",
        "2024-01-01 12.00.00.000 PM",
        "Total Frames in Take",
        str(t.size),
        "Total Exported Frames",
        str(t.size),
        "Rotation Type",
        "Quaternion",
        "Length Units",
        units,
        "Coordinate Space",
        "Global",
    ]
    rows = [meta, [], ["", "Type"], ["", "Name"], ["", "ID"], ["", ""], ["Frame", "Time (Seconds)"]]
    for k, n in enumerate(names):
        for kind, axes in (("Rotation", "XYZW"), ("Position", "XYZ")):
            for a in axes:
                rows[2].append("Rigid Body")
                rows[3].append(n)
                rows[4].append(str(k + 1))
                rows[5].append(kind)
                rows[6].append(a)
        rows[2].append("Rigid Body")
        rows[3].append(n)
        rows[4].append(str(k + 1))
        rows[5].append("Mean Marker Error")
        rows[6].append("")
    for i in range(t.size):
        r = [str(int(frames[i])), f"{t[i]:.6f}"]
        for n in names:
            s = series[n]
            if s.valid[i]:
                r += [f"{v:.9f}" for v in s.quats_xyzw[i]] + [f"{v / scale:.6f}" for v in s.positions[i]] + ["0.000100"]
            else:
                r += [""] * 8
        rows.append(r)
    atomic_write_text(path, "\n".join(",".join(r) for r in rows) + "\n")


# --------------------------------------------------------------------------- Vicon CSV


def read_vicon_csv(path: str | Path, segment: str, rotation: str = "helical", max_gap_s: float = 0.025) -> PoseSeries:
    """One segment of a Vicon Nexus / Tracker CSV export ("Segments" or "Objects" block).

    Layout: block name line, rate line (Hz), a line naming `Subject:Segment` above its columns,
    `Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ`, a units line (`deg`/`rad`, `mm`/`m`), data. Stamps are
    `(frame − first frame + sub_frame) / rate`. `rotation`: "helical" (RX RY RZ = axis × angle,
    the global segment export) or "euler-xyz". Empty cells = occluded.
    """
    path = Path(path)
    rows = list(csv.reader(_read_lines(path)))
    start = next((k for k, r in enumerate(rows) if r and r[0].strip() in ("Segments", "Objects")), None)
    if start is None or start + 4 >= len(rows):
        raise ReaderError(f"{path}: not a Vicon CSV export (no 'Segments' or 'Objects' block)")
    try:
        rate = float(rows[start + 1][0])
    except (IndexError, ValueError):
        raise ReaderError(f"{path}:{start + 2}: expected the frame rate (Hz) below '{rows[start][0]}'") from None
    subj, head, units = rows[start + 2], rows[start + 3], rows[start + 4]
    if not head or head[0].strip() != "Frame":
        raise ReaderError(f"{path}:{start + 4}: expected the 'Frame,Sub Frame,RX,…' header")
    names = {}
    for c, cell in enumerate(subj):
        cell = cell.strip()
        if cell:
            names[cell] = c
            names.setdefault(cell.split(":")[-1], c)
    if segment not in names:
        have = ", ".join(sorted(k for k in names if ":" in k)) or ", ".join(sorted(names)) or "none"
        raise ReaderError(f"{path}: no segment named {segment!r} (segments in the file: {have})")
    c0 = names[segment]
    labels = [h.strip().upper() for h in head[c0 : c0 + 6]]
    if labels[:3] == ["TX", "TY", "TZ"]:
        ti, ri = c0, c0 + 3
    elif labels[:3] == ["RX", "RY", "RZ"]:
        ri, ti = c0, c0 + 3
    else:
        raise ReaderError(f"{path}:{start + 4}: segment {segment!r} columns are {labels}, expected RX,RY,RZ,TX,TY,TZ")
    tu = units[ti].strip().lower() if ti < len(units) else ""
    ru = units[ri].strip().lower() if ri < len(units) else ""
    if tu not in LENGTH_UNITS:
        raise ReaderError(f"{path}:{start + 5}: unknown translation unit {tu!r} (mm, cm or m)")
    if ru not in ("deg", "rad"):
        raise ReaderError(f"{path}:{start + 5}: unknown rotation unit {ru!r} (deg or rad)")
    frames, vals = [], []
    width = c0 + 6
    for lineno in range(start + 5, len(rows)):
        r = rows[lineno]
        if not r or all(not c.strip() for c in r):
            if frames:
                break  # the block ends at a blank line (a Trajectories block may follow)
            continue
        where = f"{path}:{lineno + 1}"
        if len(r) < width:
            raise ReaderError(f"{where}: truncated row ({len(r)} cells, segment {segment!r} needs {width})")
        f = _num(r[0], where)
        sub = _num(r[1], where) if len(r) > 1 and r[1].strip() else 0.0
        frames.append(f + sub)
        vals.append([_num(r[ri + k], where) for k in range(3)] + [_num(r[ti + k], where) for k in range(3)])
    if not frames:
        raise ReaderError(f"{path}: no data rows")
    fr = np.asarray(frames)
    v = np.asarray(vals)
    valid = np.all(np.isfinite(v), axis=1)
    rv = np.where(valid[:, None], v[:, :3], 0.0)
    if ru == "deg":
        rv = np.radians(rv)
    if rotation == "helical":
        q = matrix_to_quat_xyzw(rotvec_to_matrix(rv))
    elif rotation == "euler-xyz":
        from scipy.spatial.transform import Rotation  # Euler angles: no kernel function, Vicon's convention only

        q = matrix_to_quat_xyzw(Rotation.from_euler("xyz", rv).as_matrix())
    else:
        raise ReaderError(f"rotation must be 'helical' or 'euler-xyz', got {rotation!r}")
    pos = v[:, 3:6] * LENGTH_UNITS[tu]
    _check_units(str(path), pos, tu)
    return clean_series(segment, (fr - fr[0]) / rate, pos, q, valid, str(path), max_gap_s)


# --------------------------------------------------------------------------- TUM / plain CSV


def read_pose_csv(path: str | Path, name: str | None = None, max_gap_s: float = 0.025, units: str = "m") -> PoseSeries:
    """TUM (`t x y z qx qy qz qw`, spaces, `#` comments) or plain CSV `t,x,y,z,qx,qy,qz,qw`
    (commas, optional one-line text header), as ETH hand_eye_calibration writes it.

    Unlike coquad.io.read_tum this accepts unsorted and duplicated stamps and reports them.
    """
    path = Path(path)
    if units not in LENGTH_UNITS:
        raise ReaderError(f"unknown units {units!r} (m, cm or mm)")
    stamps, vals = [], []
    for lineno, line in enumerate(_read_lines(path), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f for f in re.split(r"[,\s]+", s) if f]
        where = f"{path}:{lineno}"
        if len(fields) != 8:
            if not stamps and not re.match(r"^[-+.\d]", fields[0]):
                continue  # a text header line
            raise ReaderError(f"{where}: expected 8 fields 't x y z qx qy qz qw', got {len(fields)} (truncated row?)")
        nums = [_num(f, where) for f in fields]
        stamps.append(nums[0])
        vals.append(nums[1:])
    if not stamps:
        raise ReaderError(f"{path}: no poses")
    v = np.asarray(vals)
    pos = v[:, :3] * LENGTH_UNITS[units]
    _check_units(str(path), pos, units)
    qn = np.linalg.norm(v[:, 3:], axis=1)
    bad = np.nonzero(np.isfinite(qn) & (qn > 1e-6) & (np.abs(qn - 1) > 1e-2))[0]
    if bad.size:
        raise ReaderError(
            f"{path}: quaternion norm {qn[bad[0]]:.4g} on pose {int(bad[0]) + 1}: "
            "not x,y,z,w unit quaternions (wrong column order?)"
        )
    return clean_series(
        name or path.stem, np.asarray(stamps), pos, v[:, 3:], np.ones(len(stamps), bool), str(path), max_gap_s
    )


def read_stamps(path: str | Path) -> np.ndarray:
    """Sorted stamps (s) of a timestamps file without images: `name seconds` or `seconds` per
    line (the last field is the time; commas count as spaces), `#` comments."""
    path = Path(path)
    vals = []
    for lineno, line in enumerate(_read_lines(path), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        f = s.replace(",", " ").split()
        try:
            vals.append(float(f[-1]))
        except ValueError:
            raise ReaderError(f"{path}:{lineno}: not a time: {s!r}") from None
        if not math.isfinite(vals[-1]):  # float() takes "nan" and "inf"
            raise ReaderError(f"{path}:{lineno}: not a finite time: {s!r}")
    if not vals:
        raise ReaderError(f"{path}: no timestamps")
    return np.sort(np.asarray(vals))


def read_event_times(path: str | Path) -> np.ndarray:
    """Event times (s), one per line in file order (the first field; `#` comments), e.g. the
    trigger events of `coquad calibrate sync`."""
    path = Path(path)
    vals = []
    for lineno, line in enumerate(_read_lines(path), start=1):
        s = line.split("#")[0].strip().split(",")[0].split()
        if not s:
            continue
        try:
            vals.append(float(s[0]))
        except ValueError:
            raise ReaderError(f"{path}:{lineno}: not a time in seconds: {line.strip()!r}") from None
        if not math.isfinite(vals[-1]):  # float() takes "nan" and "inf"
            raise ReaderError(f"{path}:{lineno}: not a finite time in seconds: {line.strip()!r}")
    if not vals:
        raise ReaderError(f"{path}: no event times")
    return np.asarray(vals)


def read_poses(
    path: str | Path, fmt: str = "auto", body: str | None = None, max_gap_s: float = 0.025, **kw
) -> PoseSeries:
    """Dispatch on format: motive | vicon | tum | csv | bag (auto: by extension and first line)."""
    path = Path(path)
    if fmt == "auto":
        if path.is_dir() or path.suffix in (".bag", ".db3", ".mcap"):
            fmt = "bag"
        else:
            first = next((ln for ln in _read_lines(path) if ln.strip()), "")
            fmt = (
                "motive"
                if first.startswith("Format Version")
                else "vicon"
                if first.split(",")[0].strip() in ("Segments", "Objects")
                else "csv"
            )
    if fmt == "motive":
        if not body:
            bodies = ", ".join(motive_bodies(path))
            raise ReaderError(f"{path}: a Motive file needs a rigid-body name (bodies: {bodies})")
        return read_motive_csv(path, body, max_gap_s)
    if fmt == "vicon":
        if not body:
            raise ReaderError(f"{path}: a Vicon file needs a segment name")
        return read_vicon_csv(path, body, max_gap_s=max_gap_s, **kw)
    if fmt in ("tum", "csv"):
        return read_pose_csv(path, body, max_gap_s, **kw)
    if fmt == "bag":
        if not body:
            raise ReaderError(f"{path}: a bag needs a topic (or a part of its name)")
        return read_bag_poses(path, body, max_gap_s)
    raise ReaderError(f"unknown pose format {fmt!r} (motive, vicon, tum, csv, bag)")


# --------------------------------------------------------------------------- ROS bags


POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
IMU_TYPES = ("sensor_msgs/msg/Imu",)


def _open_bag(path: Path):
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ReaderError("reading bags needs the 'rosbags' package (pip install 'coquad[calib]')") from None
    if not path.exists():
        raise ReaderError(f"{path}: file not found")
    # ROS 1 bags need the ROS 1 typestore (rosbags issue #110); ROS 2 bags carry their own types
    store = Stores.ROS1_NOETIC if path.is_file() and path.suffix == ".bag" else Stores.ROS2_HUMBLE
    try:
        r = AnyReader([path], default_typestore=get_typestore(store))
        r.open()
    except Exception as e:  # rosbags raises its own reader errors for damaged files
        raise ReaderError(f"{path}: cannot open bag ({type(e).__name__}: {e})") from None
    return r


def _connections(r, path: Path, topic: str, types: tuple[str, ...]):
    conns = [c for c in r.connections if c.msgtype in types and c.topic == topic] or [
        c for c in r.connections if c.msgtype in types and topic in c.topic
    ]  # an exact name wins
    if not conns:
        have = ", ".join(f"{c.topic} ({c.msgtype})" for c in r.connections) or "none"
        raise ReaderError(f"{path}: no topic matching {topic!r} of type {' or '.join(types)} (topics: {have})")
    topics = {c.topic for c in conns}
    if len(topics) > 1:
        raise ReaderError(f"{path}: {topic!r} matches several topics ({', '.join(sorted(topics))}); give the full name")
    return conns


def _stamp(msg) -> float:
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


def read_bag_poses(path: str | Path, topic: str, max_gap_s: float = 0.025) -> PoseSeries:
    """PoseStamped / TransformStamped messages of one topic (header stamps, not record times)."""
    path = Path(path)
    r = _open_bag(path)
    try:
        conns = _connections(r, path, topic, POSE_TYPES)
        t, p, q = [], [], []
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            if c.msgtype.endswith("PoseStamped"):
                pp, qq = m.pose.position, m.pose.orientation
            else:
                pp, qq = m.transform.translation, m.transform.rotation
            t.append(_stamp(m))
            p.append([pp.x, pp.y, pp.z])
            q.append([qq.x, qq.y, qq.z, qq.w])
    finally:
        r.close()
    if not t:
        raise ReaderError(f"{path}: topic {topic!r} has no messages")
    pos = np.asarray(p)
    _check_units(str(path), pos, "m")
    return clean_series(conns[0].topic, np.asarray(t), pos, np.asarray(q), np.ones(len(t), bool), str(path), max_gap_s)


def iter_bag_images(path: str | Path, topic: str) -> Iterator[tuple[float, np.ndarray]]:
    """(stamp, RGB uint8 image) for each Image / CompressedImage message of a topic."""
    import cv2

    path = Path(path)
    r = _open_bag(path)
    try:
        conns = _connections(r, path, topic, IMAGE_TYPES)
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            if c.msgtype.endswith("CompressedImage"):
                img = cv2.imdecode(np.frombuffer(bytes(m.data), np.uint8), cv2.IMREAD_COLOR)
                if img is None:
                    raise ReaderError(f"{path}: a CompressedImage on {c.topic} does not decode ({m.format})")
                img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
            else:
                enc = m.encoding.lower()
                buf = np.frombuffer(bytes(m.data), np.uint8)
                ch = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4}.get(enc)
                if ch is None:
                    raise ReaderError(f"{path}: image encoding {m.encoding!r} on {c.topic} is not supported")
                if buf.size < m.height * m.step:
                    raise ReaderError(f"{path}: truncated image on {c.topic} ({buf.size} of {m.height * m.step} bytes)")
                img = (
                    buf[: m.height * m.step].reshape(m.height, m.step)[:, : m.width * ch].reshape(m.height, m.width, ch)
                )
                if enc == "bgr8":
                    img = img[..., ::-1]
                elif enc == "mono8":
                    img = np.repeat(img, 3, axis=2)
                elif enc == "rgba8":
                    img = img[..., :3]
                elif enc == "bgra8":
                    img = img[..., 2::-1]
            yield _stamp(m), np.ascontiguousarray(img)
    finally:
        r.close()


def read_bag_imu(path: str | Path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """Imu messages of a topic: sorted stamps (s) and angular velocities (rad/s, sensor frame)."""
    path = Path(path)
    r = _open_bag(path)
    try:
        conns = _connections(r, path, topic, IMU_TYPES)
        t, w = [], []
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            t.append(_stamp(m))
            w.append([m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z])
    finally:
        r.close()
    if not t:
        raise ReaderError(f"{path}: topic {topic!r} has no messages")
    t_arr, w_arr = np.asarray(t), np.asarray(w)
    order = np.argsort(t_arr, kind="stable")
    t_arr, w_arr = t_arr[order], w_arr[order]
    keep = np.r_[True, np.diff(t_arr) > 0]
    return t_arr[keep], w_arr[keep]


# --------------------------------------------------------------------------- image folders


@dataclass
class ImageFolder:
    """Images of one camera with their capture times (camera clock), sorted by time."""

    root: Path
    names: list[str]
    stamps: np.ndarray
    report: StampReport

    def path(self, i: int) -> Path:
        return self.root / self.names[i]

    def read(self, i: int, size: tuple[int, int] | None = None, grey: bool = False) -> np.ndarray:
        """RGB uint8 image i (with `grey`: a grey image stays (h, w), what the board detectors
        take, without the copy to three channels); with `size` (h, w) another size is an error
        (the intrinsics are for one size). 16-bit images are refused: the detectors take 8-bit
        pixels only."""
        from coquad.io import IOFormatError, read_png

        p = self.path(i)
        if p.suffix.lower() == ".png":
            try:
                img = read_png(p, dtype=np.uint8, size=size)
            except IOFormatError as e:
                raise ReaderError(str(e)) from None
        else:
            import cv2

            bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if bgr is None:
                raise ReaderError(f"{p}: cannot read image")
            img = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            if size is not None and img.shape[:2] != tuple(size):
                raise ReaderError(f"{p}: image is {img.shape[0]}×{img.shape[1]} (h×w), expected {size[0]}×{size[1]}")
        if img.ndim == 3 and img.shape[2] == 2:  # grey + alpha
            img = img[..., 0]
        if img.ndim == 2 and grey:
            return np.ascontiguousarray(img)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        return np.ascontiguousarray(img[..., :3])

    def __len__(self) -> int:
        return len(self.names)


IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def read_image_folder(folder: str | Path, timestamps: str | Path | None = None) -> ImageFolder:
    """An image folder and its timestamps file.

    The file (default `<folder>/../timestamps.txt`, else `<folder>/timestamps.txt`) has one line
    per image, `name seconds` (as dataset format 1 writes it; the name with or without
    extension), or just `seconds` per line for the images in sorted name order. `#` comments.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ReaderError(f"{folder}: image folder not found")
    files = sorted(p.name for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXT)
    if not files:
        raise ReaderError(f"{folder}: no images ({', '.join(IMAGE_EXT)})")
    if timestamps is None:
        cands = [folder.parent / "timestamps.txt", folder / "timestamps.txt"]
        timestamps = next((c for c in cands if c.is_file()), None)
        if timestamps is None:
            raise ReaderError(f"{folder}: no timestamps.txt beside or inside the folder (give one)")
    tpath = Path(timestamps)
    by_stem = {Path(f).stem: f for f in files}
    names, stamps = [], []
    for lineno, line in enumerate(_read_lines(tpath), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = re.split(r"[,\s]+", s)
        where = f"{tpath}:{lineno}"
        if len(fields) == 1:
            names.append(None)
            stamps.append(_num(fields[0], where))
        elif len(fields) == 2:
            n = fields[0]
            f = n if n in files else by_stem.get(n) or by_stem.get(Path(n).stem)
            if f is None:
                raise ReaderError(f"{where}: image {n!r} is not in {folder}")
            names.append(f)
            stamps.append(_num(fields[1], where))
        else:
            raise ReaderError(f"{where}: expected 'name seconds' or 'seconds', got {len(fields)} fields")
        if not math.isfinite(stamps[-1]):
            raise ReaderError(f"{where}: missing or non-finite time")
    if not stamps:
        raise ReaderError(f"{tpath}: no timestamps")
    if any(n is None for n in names):
        if not all(n is None for n in names):
            raise ReaderError(f"{tpath}: mixes 'name seconds' and 'seconds' lines")
        if len(stamps) != len(files):
            raise ReaderError(f"{tpath}: {len(stamps)} stamps for {len(files)} images in {folder}")
        names = files
    elif len(set(names)) != len(names):
        raise ReaderError(f"{tpath}: an image is listed twice")
    t = np.asarray(stamps)
    rep = StampReport(n_input=t.size, n_out_of_order=int(np.sum(np.diff(t) < 0)))
    order = np.argsort(t, kind="stable")
    t = t[order]
    names = [names[i] for i in order]
    if np.any(np.diff(t) == 0):
        k = int(np.nonzero(np.diff(t) == 0)[0][0])
        raise ReaderError(f"{tpath}: images {names[k]} and {names[k + 1]} have the same time {t[k]!r}")
    if t.size > 1:
        d = np.diff(t)
        rep.median_period_s = float(np.median(d))
        rep.gaps = [(float(t[k]), float(d[k])) for k in np.nonzero(d > 1.5 * rep.median_period_s)[0]]
    unlisted = len(files) - len(names)
    if unlisted:
        rep.n_invalid = unlisted  # images without a stamp are reported, not used
    return ImageFolder(folder, names, t, rep)
