"""Calibration boards: chessboard and ChArUco detection, PnP, per-frame gates, and rendering.

Pattern frame P (the PnP object frame; docs/CALIBRATION.md, Conventions):
- chessboard: origin at the first inner corner, x along a corner row (index fastest), y along
  the columns, z = x × y into the board (a camera squarely facing the printed face gets R ≈ I);
- ChArUco: origin at the outer board corner, OpenCV's `getChessboardCorners()` (first corner at
  (s, s, 0)), same axis directions.

The chessboard's 180° corner-order ambiguity (the detectors return either order; SB and the
classic detector disagreed in 17/17 views, opencv#22083) is resolved from the image: with an
even × odd square count the board is not 180°-symmetric in colour, so the square diagonally
outside corner 0 must be dark; a mirrored order (wrong handedness) is repaired first. ChArUco ids
make the order unique.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from coquad.errors import CoquadError
from coquad.geometry import make_T, project_points, rotvec_to_matrix, transform_points


class BoardError(CoquadError):
    """A board specification that is invalid, or a detection that cannot be used."""


@dataclass(frozen=True)
class BoardSpec:
    """A printed board: `squares_x` × `squares_y` squares of `square_m` metres."""

    kind: str = "chessboard"  # chessboard | charuco
    squares_x: int = 10
    squares_y: int = 7
    square_m: float = 0.03
    marker_m: float = 0.0  # ChArUco marker side
    dictionary: str = "DICT_4X4_250"

    def __post_init__(self) -> None:
        # the types first: a board.json with "7" or 7.5 squares must be one line, not a TypeError
        for k in ("squares_x", "squares_y"):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool):
                raise BoardError(f"{k} must be an integer, got {v!r}")
        for k in ("square_m", "marker_m"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise BoardError(f"{k} must be a finite number of metres, got {v!r}")
        if not isinstance(self.dictionary, str) or not self.dictionary.startswith("DICT_"):
            raise BoardError(f"dictionary must be an OpenCV ArUco dictionary name (DICT_…), got {self.dictionary!r}")
        if self.kind not in ("chessboard", "charuco"):
            raise BoardError(f"board kind must be 'chessboard' or 'charuco', got {self.kind!r}")
        if self.squares_x < 3 or self.squares_y < 3:
            raise BoardError("a board needs at least 3 × 3 squares")
        if not (self.square_m > 0 and math.isfinite(self.square_m)):
            raise BoardError("square_m must be > 0")
        if self.kind == "charuco" and not (0 < self.marker_m < self.square_m):
            raise BoardError("a ChArUco board needs 0 < marker_m < square_m")

    @property
    def inner(self) -> tuple[int, int]:
        return self.squares_x - 1, self.squares_y - 1

    @property
    def asymmetric(self) -> bool:
        """True when the chessboard colouring is not 180°-symmetric (one side even, one odd)."""
        return (self.squares_x + self.squares_y) % 2 == 1

    def object_points(self) -> np.ndarray:
        """All corner positions in P (m), in the detector's id order, `(n, 3)`."""
        if self.kind == "charuco":
            return np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)
        nx, ny = self.inner
        g = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2).astype(np.float64) * self.square_m
        return np.c_[g, np.zeros(len(g))]

    def cv_board(self):
        import cv2

        if self.kind != "charuco":
            raise BoardError("only a ChArUco board has an OpenCV board object")
        if not isinstance(getattr(cv2.aruco, self.dictionary, None), int):
            raise BoardError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_250)")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)

    def outline_m(self) -> tuple[float, float, float, float]:
        """Printed area in P: (x0, y0, x1, y1), metres."""
        s = self.square_m
        if self.kind == "charuco":
            return 0.0, 0.0, self.squares_x * s, self.squares_y * s
        return -s, -s, (self.squares_x - 1) * s, (self.squares_y - 1) * s

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(obj: dict, where: str = "board") -> BoardSpec:
        if not isinstance(obj, dict):
            raise BoardError(f"{where}: a board must be a JSON object (kind, squares_x, squares_y, square_m, …)")
        unknown = sorted(set(obj) - {f.name for f in fields(BoardSpec)})
        if unknown:
            raise BoardError(f"{where}: unknown board field(s) {', '.join(unknown)}")
        try:
            return BoardSpec(**obj)
        except BoardError as e:
            raise BoardError(f"{where}: {e}") from None

    @staticmethod
    def parse(text: str) -> BoardSpec:
        """`chessboard:10x7:0.03`, `charuco:7x5:0.04:0.03[:DICT_4X4_250]`, or a JSON file path."""
        p = Path(text)
        if p.suffix == ".json" or p.is_file():
            try:
                return BoardSpec.from_json(json.loads(p.read_text(encoding="utf-8")), str(p))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
                raise BoardError(f"{p}: cannot read board file ({e})") from None
        parts = text.split(":")
        try:
            sx, sy = (int(v) for v in parts[1].lower().split("x"))
            if parts[0] == "chessboard" and len(parts) == 3:
                return BoardSpec("chessboard", sx, sy, float(parts[2]))
            if parts[0] == "charuco" and len(parts) in (4, 5):
                return BoardSpec(
                    "charuco", sx, sy, float(parts[2]), float(parts[3]), parts[4] if len(parts) == 5 else "DICT_4X4_250"
                )
        except (IndexError, ValueError):
            pass
        raise BoardError(
            f"board {text!r}: expected chessboard:SXxSY:SQUARE_M or "
            "charuco:SXxSY:SQUARE_M:MARKER_M[:DICT], or a board JSON file"
        )


# --------------------------------------------------------------------------- rendering


def render_board(spec: BoardSpec, px_per_square: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """The printed board as a grey image and `S`, the 3×3 map from image pixels to P (x, y, 1).

    Pixel-centre convention: square edges lie on pixel boundaries (k·pps − 0.5), so a corner
    is at a half-integer pixel coordinate and warping with `H = K [r1 r2 t] S` is unbiased.
    """
    pps = int(px_per_square)
    m = pps  # white margin of one square
    sx, sy = spec.squares_x, spec.squares_y
    W, H = sx * pps + 2 * m, sy * pps + 2 * m
    if spec.kind == "charuco":
        img = spec.cv_board().generateImage((W, H), marginSize=m, borderBits=1)
    else:
        img = np.full((H, W), 255, np.uint8)
        for j in range(sy):
            for i in range(sx):
                if (i + j) % 2 == 0:  # square (0, 0), outside inner corner 0, is black
                    img[m + j * pps : m + (j + 1) * pps, m + i * pps : m + (i + 1) * pps] = 0
    # pixel (u, v) ↔ P: x = (u − u0) / ppm with the P origin at pixel u0
    ppm = pps / spec.square_m
    x0, y0 = (0.0, 0.0) if spec.kind == "charuco" else (-spec.square_m, -spec.square_m)
    u0 = m - 0.5 - x0 * ppm
    v0 = m - 0.5 - y0 * ppm
    S = np.array([[1 / ppm, 0, -u0 / ppm], [0, 1 / ppm, -v0 / ppm], [0, 0, 1.0]])
    return img, S


def render_view(
    board_img: np.ndarray,
    S: np.ndarray,
    K: np.ndarray,
    T_O_P: np.ndarray,
    width: int,
    height: int,
    rng: np.random.Generator | None = None,
    noise_grey: float = 2.0,
    background: int = 110,
    supersample: int = 2,
) -> np.ndarray:
    """RGB image of the board seen from pose `T_O_P` (pinhole K, no distortion).

    Warps at `supersample`× and area-averages down (anti-aliasing), adds Gaussian grey noise.
    """
    import cv2

    ss = int(supersample)
    # supersampled pixel centre (U, V) ↔ original (u, v) = ((U + 0.5) / ss − 0.5, …)
    A = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1.0]])
    Rt = np.c_[T_O_P[:3, 0], T_O_P[:3, 1], T_O_P[:3, 3]]
    Hm = A @ K @ Rt @ S
    big = cv2.warpPerspective(
        board_img,
        Hm,
        (width * ss, height * ss),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=background,
    )
    img = cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA).astype(np.float32)
    if rng is not None and noise_grey > 0:
        img += rng.normal(0.0, noise_grey, img.shape).astype(np.float32)
    g = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=2)


# --------------------------------------------------------------------------- detection


@dataclass
class Detection:
    """Board corners found in one image: pixel positions and their P coordinates."""

    image_points: np.ndarray  # (n, 2) px
    object_points: np.ndarray  # (n, 3) m, in P
    ids: np.ndarray  # (n,) corner ids (index into spec.object_points())
    reordered: str = ""  # "", "rotated-180", "mirrored", "mirrored+rotated-180"


def _gray(img: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img


def _fix_chessboard_order(gray: np.ndarray, corners: np.ndarray, spec: BoardSpec) -> tuple[np.ndarray, str]:
    """Put detected inner corners in the pattern's order (see the module docstring)."""
    import cv2

    nx, ny = spec.inner
    grid = corners.reshape(ny, nx, 2)
    how = []
    # handedness: x (along a row) × y (down the columns) must point into the image (+z, y down)
    dx = grid[0, -1] - grid[0, 0]
    dy = grid[-1, 0] - grid[0, 0]
    if dx[0] * dy[1] - dx[1] * dy[0] < 0:
        grid = grid[:, ::-1]
        how.append("mirrored")
    if spec.asymmetric:
        obj = spec.object_points()[:, :2] / spec.square_m
        H, _ = cv2.findHomography(obj, grid.reshape(-1, 2))
        if H is not None:
            probe = np.array([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5]], np.float64)
            uv = cv2.perspectiveTransform(probe[None], H)[0]
            vals = []
            for u, v in uv:
                x, y = int(round(u)), int(round(v))
                if not (2 <= x < gray.shape[1] - 2 and 2 <= y < gray.shape[0] - 2):
                    vals = []
                    break
                vals.append(float(gray[y - 1 : y + 2, x - 1 : x + 2].mean()))
            # square (−½, −½) is black, its neighbours (½, −½) and (−½, ½) white
            if vals and vals[0] > 0.5 * (vals[1] + vals[2]):
                grid = grid[::-1, ::-1]
                how.append("rotated-180")
    return grid.reshape(-1, 2), "+".join(how)


#: chessboard detectors of `detect_board`
DETECTORS = ("sb", "sb-exhaustive", "classic")
#: the fast path detects on the image downscaled to at most this width (960×540 → 480×270)
FAST_WIDTH = 480
#: cornerSubPix half-window: 0.2 × the corner spacing, 2–5 px (5 is the classic detector's; on
#: rendered views a wider one, 0.3–0.4 × spacing up to 7–10 px, pulled a slanted view's PnP to 0.11–0.16°)
SUBPIX_FRAC, SUBPIX_MAX = 0.2, 5


def _exhaustive_chessboard(gray: np.ndarray, size: tuple[int, int]):
    import cv2

    return cv2.findChessboardCornersSB(
        gray, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    )


def _fast_chessboard(gray: np.ndarray, size: tuple[int, int], width: int) -> np.ndarray | None:
    """SB detection without the exhaustive / accuracy flags on the image downscaled to `width` px
    (no larger than it is), `cornerSubPix` at full resolution; None if the detection fails or a
    refined corner strays from it by more than a pixel of the detection image. Measured on
    realistic 960×540 frames (docs/CALIBRATION.md "Board detection"): ~14 ms a frame at 480 px
    against ~210–330 ms for the exhaustive detector, with a lower corner error (cornerSubPix fits
    the saddle at full resolution)."""
    import cv2

    H, W = gray.shape
    small = gray
    if width < W:
        small = cv2.resize(gray, (width, round(H * width / W)), interpolation=cv2.INTER_AREA)
    scale = np.array([small.shape[1] / W, small.shape[0] / H])
    ok, c = cv2.findChessboardCornersSB(small, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    coarse = (c.reshape(-1, 2).astype(np.float64) + 0.5) / scale - 0.5  # pixel centres at integers
    grid = coarse.reshape(size[1], size[0], 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=0), axis=2).min(), np.linalg.norm(np.diff(grid, axis=1), axis=2).min()
    )
    half = int(np.clip(SUBPIX_FRAC * spacing, 2, SUBPIX_MAX))  # inside the corner's own four squares
    fine = cv2.cornerSubPix(
        gray,
        coarse.astype(np.float32).reshape(-1, 1, 2),
        (half, half),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3),
    ).reshape(-1, 2)
    if not np.all(np.isfinite(fine)) or np.abs(fine - coarse).max() > 1.0 / scale.min():
        return None
    return fine.astype(np.float64)


def detect_board(img: np.ndarray, spec: BoardSpec, detector: str = "sb") -> Detection | None:
    """Corners of `spec` in an image (RGB or grey), sub-pixel; None if the board is not found.

    Chessboard, `detector="sb"` (default, the fast path): `findChessboardCornersSB` (Duda & Frese
    BMVC 2018) without its exhaustive / accuracy flags on the image downscaled to `FAST_WIDTH`
    px, the corners then refined at full resolution by `cornerSubPix` (window from the corner
    spacing); a frame where that finds nothing, or where the refinement moves a corner by more
    than a pixel of the coarse image, has no detection. `"sb-exhaustive"`:
    `findChessboardCornersSB` with `CALIB_CB_EXHAUSTIVE | CALIB_CB_ACCURACY` at full resolution,
    the detector before the fast path. docs/CALIBRATION.md "Board detection" compares them (on
    realistic frames the exhaustive detector, or a retry at full resolution, finds 2 of the 22
    frames of 150 the fast path misses, at a third of its frame rate or less).
    `"classic"`: the classic detector + `cornerSubPix`. One detector per run (they may return
    opposite orders; the order is fixed from the image below). ChArUco:
    `CharucoDetector.detectBoard` + `matchImagePoints`.
    """
    import cv2

    gray = _gray(img)
    if spec.kind == "charuco":
        det = cv2.aruco.CharucoDetector(spec.cv_board())
        cc, cid, _, _ = det.detectBoard(gray)
        if cid is None or len(cid) < 6:
            return None
        ids = cid.reshape(-1).astype(int)
        obj = spec.object_points()[ids]
        return Detection(cc.reshape(-1, 2).astype(np.float64), obj, ids)
    size = spec.inner
    if detector == "sb":
        corners = _fast_chessboard(gray, size, FAST_WIDTH)
        ok = corners is not None
    elif detector == "sb-exhaustive":
        ok, corners = _exhaustive_chessboard(gray, size)
    elif detector == "classic":
        ok, corners = cv2.findChessboardCorners(
            gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        )
        if ok:
            corners = cv2.cornerSubPix(
                gray, corners, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
            )
    else:
        raise BoardError(f"detector must be one of {', '.join(DETECTORS)}, got {detector!r}")
    if not ok:
        return None
    pts, how = _fix_chessboard_order(gray, corners.reshape(-1, 2).astype(np.float64), spec)
    n = len(pts)
    return Detection(pts, spec.object_points(), np.arange(n), how)


# --------------------------------------------------------------------------- PnP


@dataclass
class PnPResult:
    T_O_P: np.ndarray  # board pattern in the optical frame (4×4)
    rms_px: float
    ambiguity_ratio: float  # RMS of IPPE's second solution / first (planar flip); large = unambiguous
    n_points: int
    ok: bool
    reason: str = ""


def solve_pnp(
    det: Detection, K: np.ndarray, dist: np.ndarray | None = None, max_rms_px: float = 1.0, min_ambiguity: float = 1.5
) -> PnPResult:
    """Planar PnP: IPPE (both solutions, Collins & Bartoli IJCV 2014) + Levenberg–Marquardt.

    Gates: reprojection RMS ≤ `max_rms_px`; IPPE ratio ≥ `min_ambiguity` (otherwise the board
    may be flipped); at least 6 points; board in front of the camera.
    """
    import cv2

    obj = det.object_points.astype(np.float64)
    img = det.image_points.astype(np.float64).reshape(-1, 1, 2)
    dist_cv = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    n = len(obj)
    if n < 6:
        return PnPResult(np.eye(4), math.inf, 0.0, n, False, "fewer than 6 corners")
    # corners on one line (a single ChArUco row) do not fix a plane: IPPE returns NaN poses
    centred = obj - obj.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] < 1e-3 * max(sv[0], 1e-12):
        return PnPResult(np.eye(4), math.inf, 0.0, n, False, "corners on one line")
    nsol, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, dist_cv, flags=cv2.SOLVEPNP_IPPE)
    if not nsol:
        return PnPResult(np.eye(4), math.inf, 0.0, n, False, "PnP failed")
    errs = np.asarray(errs).ravel()
    rv, tv = cv2.solvePnPRefineLM(obj, img, K, dist_cv, rvecs[0].copy(), tvecs[0].copy())
    T = make_T(rotvec_to_matrix(rv.ravel()), tv.ravel())
    r = project_points(K, transform_points(T, obj), dist_cv) - det.image_points
    rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    ratio = float(errs[1] / max(errs[0], 1e-12)) if len(errs) > 1 else math.inf
    reason = ""
    # every gate is written so that NaN fails it (a NaN comparison is False)
    if not (np.all(np.isfinite(T)) and math.isfinite(rms)) or math.isnan(ratio):
        reason = "PnP failed (non-finite pose)"
    elif not T[2, 3] > 0:
        reason = "board behind the camera"
    elif not rms <= max_rms_px:
        reason = f"reprojection RMS {rms:.2f} px > {max_rms_px} px"
    elif not ratio >= min_ambiguity:
        reason = f"planar flip ambiguity (IPPE ratio {ratio:.2f} < {min_ambiguity})"
    return PnPResult(T, rms, ratio, n, not reason, reason)
