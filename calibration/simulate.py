"""Synthetic calibration captures with known truth: the tests' and the benchmark's answer key.

A marker-equipped board (rigid body `Board`, pattern-to-body `Y = T_B_P`) stands still in the
MoCap world; one or two hand-held cameras (rigid bodies `Cam<X>`, extrinsic `X = T_C_O`) move in
front of it with smooth multi-axis rotations (sums of sinusoids, 0.1–1.2 Hz) so hand-eye and
clock offset are both well excited. The MoCap log is 100 Hz in the MoCap clock, with Gaussian
noise, dropped rows, occlusion blanks (some long enough to invalidate frames) and written as a
Motive CSV; RGB is 30 Hz in the camera clock with `t_mocap = t_camera + δ` and stamp jitter.
Images are rendered by warping a board image (`boards.render_view`), or, faster, only the corner
detections are synthesised (projection + Gaussian pixel noise).

Corruptions (`corrupt_fraction`): chosen frames get a wrong stamp (off by 0.2–0.6 s) in the
written capture, or, in synthetic detections, a 180°-reversed corner order, the two failure
modes a real capture has.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from calibration.boards import BoardSpec, Detection, render_board, render_view
from calibration.readers import PoseSeries, clean_series, write_motive_csv
from calibration.transforms import T_to_json
from coquad.errors import CoquadError
from coquad.geometry import (
    invert_T,
    make_T,
    matrix_to_quat_xyzw,
    matrix_to_rotvec,
    project_points,
    random_rotation,
    rotvec_to_matrix,
    transform_points,
)


class SimulateError(CoquadError):
    """Invalid settings for a synthetic capture."""


@dataclass
class SimConfig:
    seed: int = 0
    duration_s: float = 20.0
    fps: float = 30.0
    mocap_hz: float = 100.0
    delta_s: float | None = None  # per camera δ; None: drawn in [−80, 80] ms
    cameras: int = 1
    width: int = 960
    height: int = 540
    fx: float = 690.0  # at 960 px width; scaled with the width
    board: BoardSpec = field(default_factory=lambda: BoardSpec("charuco", 7, 5, 0.04, 0.03))
    distance_m: float = 0.6
    motion_scale: float = 1.0  # scales every rotation amplitude
    single_axis: bool = False  # degenerate motion: rotations about one axis only
    mocap_noise_mm: float = 0.5  # per axis, Gaussian
    mocap_noise_deg: float = 0.1  # rotation-vector per axis, Gaussian
    dropout_rate: float = 0.01  # fraction of MoCap rows missing from the log
    occlusions: int = 4  # bursts of blank cells on each camera body
    stamp_jitter_s: float = 0.001
    corrupt_fraction: float = 0.0
    image_noise_grey: float = 2.0
    units: str = "Millimeters"

    def __post_init__(self) -> None:
        if self.cameras not in (1, 2):
            raise SimulateError("cameras must be 1 or 2")
        # NaN passes every comparison below unless each is written to fail on it
        if not (3 <= self.duration_s <= 3600) or not (0 < self.fps <= 1000) or not (0 < self.mocap_hz <= 10000):
            raise SimulateError("need 3 s ≤ duration ≤ 3600 s and rates in (0, 1000] fps / (0, 10000] Hz")
        if self.delta_s is not None and not abs(self.delta_s) <= 3600:
            raise SimulateError("the clock offset δ must be a finite number of seconds (|δ| ≤ 3600)")
        for k in ("mocap_noise_mm", "mocap_noise_deg", "stamp_jitter_s", "image_noise_grey"):
            if not 0 <= getattr(self, k) < 1e6:
                raise SimulateError(f"{k} must be a finite number ≥ 0")
        if not (self.width >= 16 and self.height >= 16):
            raise SimulateError(f"resolution {self.width}×{self.height}: need at least 16×16 pixels")
        if not 0 <= self.corrupt_fraction < 0.5:
            raise SimulateError("corrupt_fraction must be in [0, 0.5)")

    def to_json(self) -> dict:
        d = asdict(self)
        d["board"] = self.board.to_json()
        return d


@dataclass
class CameraTruth:
    agent: str
    body: str
    X: np.ndarray  # T_C_O
    delta_s: float  # t_mocap = t_camera + δ
    K: np.ndarray
    stamps: np.ndarray  # camera clock, as recorded (corrupted frames included)
    true_mocap_times: np.ndarray  # mocap-clock time each image was really taken
    T_O_P: np.ndarray  # (N, 4, 4) true board poses at the images
    corrupted: np.ndarray  # indices of corrupted frames
    params: dict = field(default_factory=dict)  # trajectory phases (for T_P_O_at)


@dataclass
class SyntheticCapture:
    config: SimConfig
    Y: np.ndarray  # T_B_P
    T_M_B: np.ndarray  # board body in the MoCap world (static)
    cameras: dict[str, CameraTruth]
    mocap: dict[str, PoseSeries]  # noisy logged series, MoCap clock
    mocap_stamps: np.ndarray

    def board_body(self) -> str:
        return "Board"


def _random_T(rng: np.random.Generator, t_scale: float, rot_deg: float = 180.0) -> np.ndarray:
    rv = matrix_to_rotvec(random_rotation(rng))  # a uniformly random axis
    rv = rv / max(np.linalg.norm(rv), 1e-9) * math.radians(rng.uniform(0.3, 1.0) * rot_deg)
    return make_T(rotvec_to_matrix(rv), rng.normal(0, t_scale, 3))


def _trajectory_params(rng: np.random.Generator) -> dict:
    return {"ph": rng.uniform(0, 2 * math.pi, 8).tolist(), "f": (rng.uniform(0.9, 1.1, 8)).tolist()}


def T_P_O_at(t: np.ndarray, prm: dict, cfg: SimConfig) -> np.ndarray:
    """Camera pose in the pattern frame at MoCap-clock times t: orbit about the board centre,
    distance breathing, roll and a small look-around wiggle (all smooth)."""
    t = np.asarray(t, dtype=np.float64)
    ph, f = prm["ph"], prm["f"]
    s = cfg.motion_scale
    w = lambda k, hz: np.sin(2 * math.pi * hz * f[k] * t + ph[k])  # noqa: E731
    x0, y0, x1, y1 = cfg.board.outline_m()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    d = cfg.distance_m * (1 + 0.15 * w(0, 0.17))
    if cfg.single_axis:
        a = s * (0.5 * w(1, 0.13) + 0.2 * w(2, 0.71))
        R = rotvec_to_matrix(np.c_[np.zeros_like(t), a, np.zeros_like(t)])
        p = centre + R[:, :, 2] * (-d)[:, None]  # the optical axis, d back from the centre
        return make_T(R, p)
    a = s * (0.45 * w(1, 0.13) + 0.15 * w(2, 0.71))  # orbit about y_P
    b = s * (0.35 * w(3, 0.19) + 0.12 * w(4, 0.97))  # orbit about x_P
    r = s * (0.45 * w(5, 0.23) + 0.15 * w(6, 1.13))  # roll about the optical axis
    wig = s * 0.06 * w(7, 0.61)
    R_orbit = rotvec_to_matrix(np.c_[np.zeros_like(t), a, np.zeros_like(t)]) @ rotvec_to_matrix(
        np.c_[b, np.zeros_like(t), np.zeros_like(t)]
    )
    R = R_orbit @ rotvec_to_matrix(np.c_[wig, -wig, r])
    p = centre + R_orbit[:, :, 2] * (-d)[:, None]
    return make_T(R, p)


def make_capture(cfg: SimConfig) -> SyntheticCapture:
    """Truth and noisy MoCap log of a synthetic capture (no images; see `write_capture`)."""
    from scipy.spatial.transform import Rotation  # Euler angles only: the kernel has none

    ss = np.random.SeedSequence(cfg.seed)
    r_geo, r_moc, r_cam = (np.random.default_rng(s) for s in ss.spawn(3))
    Y = _random_T(r_geo, 0.1)  # the Motive body frame of the board is arbitrary
    T_M_B = make_T(
        Rotation.from_euler("xyz", r_geo.uniform(-0.3, 0.3, 3)).as_matrix()
        @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]]),
        r_geo.uniform(-1, 1, 3) + [0, 0, 1.0],
    )
    K = np.array(
        [
            [cfg.fx * cfg.width / 960, 0, cfg.width / 2 - 0.5],
            [0, cfg.fx * cfg.width / 960, cfg.height / 2 - 0.5],
            [0, 0, 1.0],
        ]
    )
    n_moc = int(round((cfg.duration_s + 1.0) * cfg.mocap_hz)) + 1
    tm = np.arange(n_moc) / cfg.mocap_hz
    cams, series = {}, {}
    truth_T_M = {}
    for k in range(cfg.cameras):
        agent = "AB"[k]
        X = make_T(random_rotation(r_geo), r_geo.uniform(-0.06, 0.06, 3))
        delta = cfg.delta_s if cfg.delta_s is not None else float(r_geo.uniform(-0.08, 0.08))
        if k and cfg.delta_s is not None:
            delta = cfg.delta_s + 0.0123 * k
        prm = _trajectory_params(r_geo)
        n = int(cfg.duration_s * cfg.fps)
        t_true = 0.5 + np.arange(n) / cfg.fps + r_cam.normal(0, cfg.stamp_jitter_s, n) * (cfg.stamp_jitter_s > 0)
        t_true = np.sort(t_true)
        stamps = t_true - delta
        n_bad = int(round(cfg.corrupt_fraction * n))
        bad = np.sort(r_cam.choice(np.arange(5, n - 5), n_bad, replace=False)) if n_bad else np.zeros(0, int)
        T_P_O = T_P_O_at(t_true, prm, cfg)
        cams[agent] = CameraTruth(
            agent, f"Cam{agent}", X, delta, K, stamps, t_true, invert_T(T_P_O), bad, {"trajectory": prm}
        )
        truth_T_M[f"Cam{agent}"] = T_M_B @ Y @ T_P_O_at(tm, prm, cfg) @ invert_T(X)
    truth_T_M["Board"] = np.repeat(T_M_B[None], n_moc, axis=0)
    keep = r_moc.random(n_moc) >= cfg.dropout_rate
    keep[[0, -1]] = True
    for name, T in truth_T_M.items():
        rv_noise = r_moc.normal(0, math.radians(cfg.mocap_noise_deg), (n_moc, 3))
        T_noisy = T @ make_T(rotvec_to_matrix(rv_noise), np.zeros((n_moc, 3)))
        T_noisy[:, :3, 3] += r_moc.normal(0, cfg.mocap_noise_mm * 1e-3, (n_moc, 3))
        valid = np.ones(n_moc, bool)
        if name.startswith("Cam"):
            for _ in range(cfg.occlusions):
                i0 = int(r_moc.integers(50, n_moc - 50))
                valid[i0 : i0 + int(r_moc.integers(2, 12))] = False
        series[name] = (T_noisy, valid)
    mocap = {}
    for name, (T, valid) in series.items():
        T, valid = T[keep], valid[keep]
        p = np.where(valid[:, None], T[:, :3, 3], np.nan)
        mocap[name] = clean_series(name, tm[keep], p, matrix_to_quat_xyzw(T[:, :3, :3]), valid, name)
    return SyntheticCapture(cfg, Y, T_M_B, cams, mocap, tm[keep])


def synthetic_detections(
    cap: SyntheticCapture, agent: str, noise_px: float, rng: np.random.Generator, flip_corrupted: bool = True
) -> list[Detection | None]:
    """Corner detections without rendering: true projections + Gaussian noise; corrupted frames
    (if `flip_corrupted`) get the 180°-reversed order a chessboard detector can return."""
    cam = cap.cameras[agent]
    spec = cap.config.board
    obj = spec.object_points()
    out: list[Detection | None] = []
    bad = set(cam.corrupted.tolist()) if flip_corrupted else set()
    for i, T in enumerate(cam.T_O_P):
        uv = project_points(cam.K, transform_points(T, obj))
        inside = (
            (uv[:, 0] > 0) & (uv[:, 0] < cap.config.width - 1) & (uv[:, 1] > 0) & (uv[:, 1] < cap.config.height - 1)
        )
        if inside.sum() < 6:
            out.append(None)
            continue
        uv = uv + rng.normal(0, noise_px, uv.shape)
        ids = np.nonzero(inside)[0]
        o = obj[ids]
        if i in bad:
            x0, y0, x1, y1 = spec.outline_m()
            c = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
            # a 180° turn of the grid about the board centre: the order a flipped detector gives
            o = 2 * c - o
            o[:, 2] = 0.0
        out.append(Detection(uv[ids], o, ids))
    return out


def mocap_truth_json(cap: SyntheticCapture) -> dict:
    return {
        "format": "coquad-sim-truth/1",
        "Y_T_B_P": T_to_json(cap.Y),
        "T_M_B": T_to_json(cap.T_M_B),
        "cameras": {
            a: {
                "body": c.body,
                "X_T_C_O": T_to_json(c.X),
                "delta_s": c.delta_s,
                "corrupted_frames": c.corrupted.tolist(),
            }
            for a, c in cap.cameras.items()
        },
        "config": cap.config.to_json(),
    }


def replaceable_capture(path: str | Path) -> str | None:
    """Why an existing folder must not be replaced by a new capture (None: it may be): only an
    empty folder or an earlier capture (its capture.json) is, so `--out` pointed at a dataset
    or a home folder never erases it."""
    path = Path(path)
    if not path.is_dir() or not any(path.iterdir()):
        return None
    c = path / "capture.json"
    try:
        import json

        ok = c.is_file() and json.loads(c.read_text(encoding="utf-8")).get("format") == "coquad-capture/1"
    except (OSError, UnicodeDecodeError, ValueError, AttributeError):
        ok = False
    return None if ok else "it is not empty and not a capture (no capture.json of format coquad-capture/1)"


def write_capture(cap: SyntheticCapture, out: str | Path, render: bool = True, progress: bool = False) -> Path:
    """Write a capture folder as a real recording would look (and `truth.json` beside it):

    capture.json             what is where (read by `coquad calibrate` / `coquad import`)
    mocap.csv                Motive CSV, bodies Board and CamA (CamB)
    board.json               the board
    agent_<X>/rgb/NNNNNN.png agent_<X>/timestamps.txt agent_<X>/camera.json
    truth.json               X, Y, δ and the settings (not part of a real capture)
    """
    from coquad.dataset import Camera
    from coquad.io import atomic_directory, atomic_write_json, atomic_write_text, write_png

    out = Path(out)
    cfg = cap.config
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 7]))
    with atomic_directory(out, overwrite=True, replaceable=replaceable_capture) as tmp:
        write_motive_csv(
            tmp / "mocap.csv",
            cap.mocap,
            units=cfg.units,
            rate_hz=cfg.mocap_hz,
            frames=np.rint(cap.mocap_stamps * cfg.mocap_hz).astype(int),
        )
        atomic_write_json(tmp / "board.json", cfg.board.to_json())
        atomic_write_json(tmp / "truth.json", mocap_truth_json(cap))
        board_img, S = render_board(cfg.board)
        agents = {}
        for a, cam in cap.cameras.items():
            d = tmp / f"agent_{a}"
            atomic_write_json(d / "camera.json", Camera(cam.K, cfg.width, cfg.height).to_json())
            stamps = cam.stamps.copy()
            for i in cam.corrupted:
                # a wrong stamp that keeps the order (a glitching driver), 0.2–0.6 s off
                stamps[i] = stamps[i] + rng.choice([-1, 1]) * rng.uniform(0.2, 0.6)
            names = [f"{i:06d}.png" for i in range(len(stamps))]
            atomic_write_text(
                d / "timestamps.txt",
                "# image camera_time_s\n" + "".join(f"{n} {float(t)!r}\n" for n, t in zip(names, stamps)),
            )
            if render:
                it = range(len(stamps))
                if progress:
                    from tqdm import tqdm

                    it = tqdm(it, desc=f"render {a}", unit="img", leave=False)
                for i in it:
                    img = render_view(
                        board_img, S, cam.K, cam.T_O_P[i], cfg.width, cfg.height, rng, cfg.image_noise_grey
                    )
                    write_png(d / "rgb" / names[i], img)
            agents[a] = {
                "images": f"agent_{a}/rgb",
                "timestamps": f"agent_{a}/timestamps.txt",
                "intrinsics": f"agent_{a}/camera.json",
                "camera_body": cam.body,
            }
        atomic_write_json(
            tmp / "capture.json",
            {
                "format": "coquad-capture/1",
                "mocap": {"path": "mocap.csv", "format": "motive"},
                "board": "board.json",
                "board_body": "Board",
                "agents": agents,
            },
        )
    return out
