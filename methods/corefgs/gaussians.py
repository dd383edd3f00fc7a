"""The Gaussian map of one agent: arrays, validation, Sim(3) transform, NPZ and PLY files.

Numpy only (torch lives in `rasterizer.py`). A map holds N anisotropic 3D Gaussians in the
parametrisation of Inria 3DGS (Kerbl et al., SIGGRAPH 2023, §4): mean μ, unit quaternion q in
w, x, y, z order, log scales, opacity logit (opacity = sigmoid), plus an RGB colour (SH degree 0),
OpenGaussian's 6-D instance feature (Wu et al., NeurIPS 2024, §3.1) and a leaf (fine cluster) id.

Frames: `means` are in the frame named by `frame` (an agent's local frame, e.g. "local_A");
`transformed(S, frame)` maps them into another frame with a Sim(3) `x' = s R x + t`.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coquad.errors import CoquadError
from coquad.io import atomic_write_bytes

#: SH degree-0 basis constant Y_0^0 = 1 / (2 sqrt(pi)); colour c = C0 * f_dc + 0.5 (Inria 3DGS).
SH_C0 = 0.28209479177387814
#: A quaternion may be off unit norm by this much (float32 round-off after optimisation).
QUAT_NORM_TOL = 1e-4
INSTANCE_DIM = 6

_FLOAT_FIELDS = {  # name -> trailing shape
    "means": (3,),
    "quats_wxyz": (4,),
    "log_scales": (3,),
    "opacity_logits": (),
    "colors": (3,),
    "instance_feats": (INSTANCE_DIM,),
}
_FIELDS = (*_FLOAT_FIELDS, "leaf_ids")


class GaussianMapError(CoquadError):
    """A Gaussian map that is malformed (shapes, dtypes, non-finite values) or an unreadable file."""


@dataclass(eq=False)
class GaussianMap:
    """N Gaussians in one frame. Arrays are cast to their dtypes on construction and the shapes
    are checked then; `validate()` adds the value checks (finite, unit quaternions)."""

    means: np.ndarray  # (N, 3) float32, metres, in frame `frame`
    quats_wxyz: np.ndarray  # (N, 4) float32, unit
    log_scales: np.ndarray  # (N, 3) float32
    opacity_logits: np.ndarray  # (N,) float32; opacity = sigmoid
    colors: np.ndarray  # (N, 3) float32 RGB in [0, 1]
    instance_feats: np.ndarray  # (N, 6) float32 (zeros when not learned)
    leaf_ids: np.ndarray  # (N,) int32, -1 = unassigned
    frame: str = "local"

    def __post_init__(self) -> None:
        for name in _FLOAT_FIELDS:
            setattr(self, name, _as_array(getattr(self, name), np.float32, name))
        ids = self.leaf_ids
        ids64 = _as_array(ids, np.int64, "leaf_ids")
        if ids64.size and (ids64.min() < -1 or ids64.max() > np.iinfo(np.int32).max):
            raise GaussianMapError("leaf_ids must be -1 (unassigned) or non-negative int32 ids")
        self.leaf_ids = ids64.astype(np.int32)
        if not isinstance(self.frame, str) or not self.frame:
            raise GaussianMapError(f"frame must be a non-empty string, got {self.frame!r}")
        self._check_shapes()

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def empty(cls, frame: str = "local") -> GaussianMap:
        return cls.from_arrays(np.zeros((0, 3), np.float32), frame=frame)

    @classmethod
    def from_arrays(
        cls,
        means: Any,
        *,
        quats_wxyz: Any = None,
        log_scales: Any = None,
        opacity_logits: Any = None,
        colors: Any = None,
        instance_feats: Any = None,
        leaf_ids: Any = None,
        frame: str = "local",
    ) -> GaussianMap:
        """A map from means with defaults for the rest: identity rotation, scale 1 cm,
        opacity 0.5, grey, zero instance features, unassigned leaves."""
        means = _as_array(means, np.float32, "means")
        n = means.shape[0] if means.ndim == 2 else 0
        return cls(
            means=means,
            quats_wxyz=np.tile(np.float32([1, 0, 0, 0]), (n, 1)) if quats_wxyz is None else quats_wxyz,
            log_scales=np.full((n, 3), math.log(0.01), np.float32) if log_scales is None else log_scales,
            opacity_logits=np.zeros(n, np.float32) if opacity_logits is None else opacity_logits,
            colors=np.full((n, 3), 0.5, np.float32) if colors is None else colors,
            instance_feats=np.zeros((n, INSTANCE_DIM), np.float32) if instance_feats is None else instance_feats,
            leaf_ids=np.full(n, -1, np.int32) if leaf_ids is None else leaf_ids,
            frame=frame,
        )

    # ------------------------------------------------------------------ checks
    def __len__(self) -> int:
        return int(self.means.shape[0])

    def _check_shapes(self) -> None:
        if self.means.ndim != 2 or self.means.shape[1] != 3:
            raise GaussianMapError(f"means must have shape (N, 3), got {self.means.shape}")
        n = self.means.shape[0]
        for name, tail in _FLOAT_FIELDS.items():
            a = getattr(self, name)
            if a.shape != (n, *tail):
                raise GaussianMapError(f"{name} must have shape {(n, *tail)} for N={n}, got {a.shape}")
        if self.leaf_ids.shape != (n,):
            raise GaussianMapError(f"leaf_ids must have shape ({n},), got {self.leaf_ids.shape}")

    def validate(self) -> None:
        """Raise GaussianMapError unless shapes, dtypes and values are sound."""
        for name in _FLOAT_FIELDS:
            a = getattr(self, name)
            if not isinstance(a, np.ndarray) or a.dtype != np.float32:
                raise GaussianMapError(
                    f"{name} must be a float32 numpy array, got {getattr(a, 'dtype', type(a).__name__)}"
                )
        if not isinstance(self.leaf_ids, np.ndarray) or self.leaf_ids.dtype != np.int32:
            raise GaussianMapError("leaf_ids must be an int32 numpy array")
        self._check_shapes()
        for name in _FLOAT_FIELDS:
            bad = ~np.isfinite(getattr(self, name))
            if bad.any():
                i = int(np.argwhere(bad)[0][0])
                raise GaussianMapError(f"{name} has {int(bad.sum())} non-finite values (first at Gaussian {i})")
        if len(self):
            norm = np.linalg.norm(self.quats_wxyz.astype(np.float64), axis=1)
            off = np.abs(norm - 1.0)
            if off.max() > QUAT_NORM_TOL:
                i = int(off.argmax())
                raise GaussianMapError(f"quats_wxyz must be unit quaternions; Gaussian {i} has norm {norm[i]:.6g}")
            if self.leaf_ids.min() < -1:
                raise GaussianMapError("leaf_ids must be -1 (unassigned) or non-negative")

    # ------------------------------------------------------------------ selection and frames
    def subset(self, idx: Any) -> GaussianMap:
        """The Gaussians selected by an index array, slice or boolean mask (copies)."""
        if isinstance(idx, np.ndarray) and idx.dtype == bool and idx.shape != (len(self),):
            raise GaussianMapError(f"a boolean mask must have shape ({len(self)},), got {idx.shape}")
        try:
            parts = {name: np.array(getattr(self, name)[idx]) for name in _FIELDS}
        except IndexError as e:
            raise GaussianMapError(f"bad subset index: {e}") from None
        if parts["means"].ndim != 2:  # a scalar index: keep the (1, ...) layout
            parts = {k: v[None] for k, v in parts.items()}
        return GaussianMap(**parts, frame=self.frame)

    def concat(self, *others: GaussianMap) -> GaussianMap:
        """A method: this map followed by `others`, all in the same frame (refused otherwise,
        since mixing frames silently is the bug this field exists to catch)."""
        for o in others:
            if o.frame != self.frame:
                raise GaussianMapError(
                    f"cannot concatenate maps in frames {self.frame!r} and {o.frame!r}; transform one first"
                )
        maps = (self, *others)
        return GaussianMap(
            **{name: np.concatenate([getattr(m, name) for m in maps]) for name in _FIELDS}, frame=self.frame
        )

    def transformed(self, S: Any, frame: str) -> GaussianMap:
        """The map moved by the similarity `S` (a coquad.geometry.Sim3 or SE3) into `frame`.

        μ' = s R μ + t; q' = q_R ⊗ q (so R(q') = R R(q)); log scales + log s, i.e. the
        covariance R Σ Rᵀ s². Opacity, colours, features and leaf ids are unchanged.
        """
        from coquad.geometry import Sim3, matrix_to_quat_wxyz, quat_multiply_wxyz

        if not isinstance(S, Sim3):
            try:
                S = Sim3.from_se3(S)
            except AttributeError:
                raise GaussianMapError(f"transformed needs a Sim3 or SE3, got {type(S).__name__}") from None
        q_R = matrix_to_quat_wxyz(S.R)
        q = quat_multiply_wxyz(q_R[None], self.quats_wxyz.astype(np.float64))
        q /= np.linalg.norm(q, axis=1, keepdims=True).clip(1e-30)
        return GaussianMap(
            means=S.apply(self.means),
            quats_wxyz=q,
            log_scales=self.log_scales.astype(np.float64) + math.log(S.scale),
            opacity_logits=self.opacity_logits.copy(),
            colors=self.colors.copy(),
            instance_feats=self.instance_feats.copy(),
            leaf_ids=self.leaf_ids.copy(),
            frame=frame,
        )

    @property
    def opacities(self) -> np.ndarray:
        return (1.0 / (1.0 + np.exp(-self.opacity_logits.astype(np.float64)))).astype(np.float32)

    # ------------------------------------------------------------------ NPZ (exact)
    def save_npz(self, path: str | Path) -> None:
        """Uncompressed NPZ of every array plus the frame name; loads back bit-exact."""
        self.validate()
        buf = io.BytesIO()
        np.savez(buf, **{name: getattr(self, name) for name in _FIELDS}, frame=np.array(self.frame))
        atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_npz(cls, path: str | Path) -> GaussianMap:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [k for k in (*_FIELDS, "frame") if k not in z.files]
                if missing:
                    raise GaussianMapError(f"{path}: not a Gaussian map (lacks {', '.join(missing)})")
                parts = {k: z[k] for k in _FIELDS}
                frame = str(z["frame"])
        except FileNotFoundError:
            raise GaussianMapError(f"{path}: file not found") from None
        except (OSError, ValueError) as e:
            raise GaussianMapError(f"{path}: unreadable NPZ ({e})") from None
        gmap = cls(**parts, frame=frame)
        gmap.validate()
        return gmap

    # ------------------------------------------------------------------ PLY (Inria / OpenGaussian)
    def save_ply(self, path: str | Path) -> None:
        """Binary little-endian PLY in the Inria 3DGS vertex layout, readable by Inria 3DGS
        (SH degree 0), OpenGaussian and common splat viewers:

        x y z nx ny nz f_dc_0..2 opacity scale_0..2 rot_0..3 ins_feat_r/g/b ins_feat_r2/g2/b2
        (all float32; f_dc = (c − 0.5)/C0, opacity a logit, scales log, rot w x y z) and an
        `int leaf_id`. The frame name travels in a `comment frame <name>` header line.

        Written by hand (header text + one numpy structured array) instead of through plyfile:
        a single fixed binary element needs ~20 lines, not a dependency. Every field loads back
        bit-exact except the colours, which pass through the float32 SH-0 encoding and come back
        within 6e-8 (two float32 roundings; 1.9e-8 measured), the most float32 SH-0 allows.
        """
        self.validate()
        if not (self.frame.isascii() and self.frame.isprintable()) or self.frame != self.frame.strip():
            raise GaussianMapError(f"frame name {self.frame!r} cannot go into a PLY comment line")
        n = len(self)
        rec = np.zeros(n, dtype=_PLY_DTYPE)
        for i, k in enumerate("xyz"):
            rec[k] = self.means[:, i]
        f_dc = ((self.colors.astype(np.float64) - 0.5) / SH_C0).astype(np.float32)
        for i in range(3):
            rec[f"f_dc_{i}"] = f_dc[:, i]
            rec[f"scale_{i}"] = self.log_scales[:, i]
        rec["opacity"] = self.opacity_logits
        for i in range(4):
            rec[f"rot_{i}"] = self.quats_wxyz[:, i]
        for i, k in enumerate(_INS_NAMES):
            rec[k] = self.instance_feats[:, i]
        rec["leaf_id"] = self.leaf_ids
        header = [
            "ply",
            "format binary_little_endian 1.0",
            "comment coquad GaussianMap",
            f"comment frame {self.frame}",
            f"element vertex {n}",
        ]
        header += [f"property {'int' if name == 'leaf_id' else 'float'} {name}" for name in _PLY_NAMES]
        header.append("end_header")
        atomic_write_bytes(path, ("\n".join(header) + "\n").encode("ascii") + rec.tobytes())

    @classmethod
    def load_ply(cls, path: str | Path, frame: str | None = None) -> GaussianMap:
        """Read a binary little-endian 3DGS PLY by property name (any order, any scalar type).

        Our own files and Inria / OpenGaussian ones load: `f_rest_*`, normals and `red green blue`
        are ignored, missing instance features become zeros and a missing `leaf_id` -1. The frame
        comes from the `comment frame` line unless `frame` is given ("local" if neither).
        """
        path = Path(path)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise GaussianMapError(f"{path}: file not found") from None
        except OSError as e:
            raise GaussianMapError(f"{path}: unreadable ({e})") from None
        rec, comments = _read_ply_vertices(data, path)
        names = rec.dtype.names
        need = [
            "x",
            "y",
            "z",
            "f_dc_0",
            "f_dc_1",
            "f_dc_2",
            "opacity",
            "scale_0",
            "scale_1",
            "scale_2",
            "rot_0",
            "rot_1",
            "rot_2",
            "rot_3",
        ]
        missing = [k for k in need if k not in names]
        if missing:
            raise GaussianMapError(f"{path}: not a 3DGS PLY (vertex lacks {', '.join(missing)})")
        n = rec.shape[0]

        def col(*keys: str) -> np.ndarray:
            return np.stack([rec[k].astype(np.float32) for k in keys], axis=1).reshape(n, len(keys))

        f_dc = col("f_dc_0", "f_dc_1", "f_dc_2").astype(np.float64)
        has_ins = all(k in names for k in _INS_NAMES)
        if frame is None:
            frame = next((c.split(None, 1)[1] for c in comments if c.startswith("frame ")), "local")
        quats = col("rot_0", "rot_1", "rot_2", "rot_3")
        if not _is_ours(comments) and n:
            # Inria checkpoints store unnormalised quaternions (normalised at use); we store unit ones.
            quats = (quats / np.linalg.norm(quats.astype(np.float64), axis=1, keepdims=True).clip(1e-30)).astype(
                np.float32
            )
        gmap = cls(
            means=col("x", "y", "z"),
            quats_wxyz=quats,
            log_scales=col("scale_0", "scale_1", "scale_2"),
            opacity_logits=rec["opacity"].astype(np.float32),
            colors=(f_dc * SH_C0 + 0.5).astype(np.float32),
            instance_feats=col(*_INS_NAMES) if has_ins else np.zeros((n, INSTANCE_DIM), np.float32),
            leaf_ids=rec["leaf_id"].astype(np.int64) if "leaf_id" in names else np.full(n, -1, np.int32),
            frame=frame,
        )
        gmap.validate()
        return gmap


# ---------------------------------------------------------------------- PLY internals
_INS_NAMES = ("ins_feat_r", "ins_feat_g", "ins_feat_b", "ins_feat_r2", "ins_feat_g2", "ins_feat_b2")
_PLY_NAMES = (
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "f_dc_0",
    "f_dc_1",
    "f_dc_2",
    "opacity",
    "scale_0",
    "scale_1",
    "scale_2",
    "rot_0",
    "rot_1",
    "rot_2",
    "rot_3",
    *_INS_NAMES,
    "leaf_id",
)
_PLY_DTYPE = np.dtype([(k, "<i4" if k == "leaf_id" else "<f4") for k in _PLY_NAMES])
_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "<i2",
    "int16": "<i2",
    "ushort": "<u2",
    "uint16": "<u2",
    "int": "<i4",
    "int32": "<i4",
    "uint": "<u4",
    "uint32": "<u4",
    "float": "<f4",
    "float32": "<f4",
    "double": "<f8",
    "float64": "<f8",
}


def _is_ours(comments: list[str]) -> bool:
    return "coquad GaussianMap" in comments


def _read_ply_vertices(data: bytes, path: Path) -> tuple[np.ndarray, list[str]]:
    """The `vertex` element of a binary little-endian PLY as a structured array, and the comments."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise GaussianMapError(f"{path}: not a PLY file")
    nl = data.find(b"\n", end)
    body = nl + 1 if nl >= 0 else len(data)
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise GaussianMapError(f"{path}: PLY header is not ASCII") from None
    comments: list[str] = []
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    fmt = None
    for line in lines[1:]:
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else None
        elif tok[0] == "comment":
            comments.append(line.split(None, 1)[1].strip() if len(tok) > 1 else "")
        elif tok[0] == "element" and len(tok) == 3:
            try:
                elements.append((tok[1], int(tok[2]), []))
            except ValueError:
                raise GaussianMapError(f"{path}: bad PLY element line {line!r}") from None
        elif tok[0] == "property" and elements:
            if tok[1] == "list":
                raise GaussianMapError(f"{path}: list properties are not supported in a Gaussian PLY")
            if len(tok) != 3 or tok[1] not in _PLY_TYPES:
                raise GaussianMapError(f"{path}: unsupported PLY property line {line!r}")
            elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
    if fmt != "binary_little_endian":
        raise GaussianMapError(f"{path}: only binary_little_endian PLY is supported, got {fmt!r}")
    if not elements or elements[0][0] != "vertex":
        raise GaussianMapError(f"{path}: the first PLY element must be 'vertex'")
    _, n, props = elements[0]
    dtype = np.dtype(props)
    if len(data) - body < n * dtype.itemsize:
        raise GaussianMapError(
            f"{path}: truncated PLY ({len(data) - body} bytes of data for {n} vertices of {dtype.itemsize} bytes)"
        )
    return np.frombuffer(data, dtype=dtype, count=n, offset=body).copy(), comments


def _as_array(x: Any, dtype: Any, name: str) -> np.ndarray:
    try:
        a = np.ascontiguousarray(np.asarray(x), dtype=dtype)
    except (TypeError, ValueError) as e:
        raise GaussianMapError(f"{name} must be a numeric array ({e})") from None
    return a
