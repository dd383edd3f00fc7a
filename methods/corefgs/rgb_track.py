"""CoRef-GS on the rgb track (docs/METHOD.md §5.2): a scene seen through structure from motion.

`RgbScene` wraps a `coquad.dataset.Scene` and an SfM per agent (`methods.sfm`) and gives the stages
what they take from a scene, without the sensor depth and the given poses:

- `poses(agent)`: the SfM camera poses in the agent's model frame M, after `normalise_scale`;
  frames that did not register hold their nearest registered neighbour's pose, and every stage
  iterates over `usable_frames` only (so none of them reads a held pose);
- `depth_m(agent, i)`: the agent's own map rendered at that frame, once `set_map` gave one (the
  paper's "rendered depth" in place of a sensor's); NaN everywhere before;
- `seed_points(agent)`: the sparse SfM points and colours, from which `mapping` seeds the map;
- `query_view_poses(agent)`: the query views' SfM poses; `query_view_registered` says which.

The SfM scale is arbitrary, while the stages' thresholds (voxels, depth tolerances, gaps) are in
metres. Each model is therefore rescaled once so that the median depth of its points seen from its
registered cameras is `NOMINAL_MEDIAN_DEPTH_M`, an indoor prior (not read from any truth). The
rescaled frame is still an arbitrary similarity of the world, as the rgb track allows.
"""

from __future__ import annotations

import numpy as np

from coquad.dataset import view_name
from coquad.geometry import SE3, transform_points
from coquad.io import Trajectory
from coquad.metrics import fill_unregistered

#: Median camera-to-point depth that each SfM model is rescaled to (a typical room's, metres).
NOMINAL_MEDIAN_DEPTH_M = 2.5
#: Rendered depth for lifting and embeddings: at this fraction of the image width, then enlarged
#: (nearest), with splat footprints capped at DEPTH_MAX_RADIUS_PX: a depth test with centimetre
#: tolerances needs neither. Measured on sim/S1's map of A (13k Gaussians from SfM points): 4.6 s
#: per frame uncapped, 0.32 s capped (90 % of the pixels still covered against 100 %).
DEPTH_RENDER_FACTOR = 0.5
DEPTH_MAX_RADIUS_PX = 8


def usable_frames(scene, agent: str, frames) -> list[int]:
    """The frames of `frames` that have a pose: all of them for a dataset scene, the registered
    ones for an `RgbScene`."""
    frames = [int(i) for i in frames]
    reg = getattr(scene, "registered_frames", None)
    if reg is None:
        return frames
    ok = set(reg(agent))
    return [i for i in frames if i in ok]


def median_depth(T_M_C: np.ndarray, points: np.ndarray, max_points: int = 20000) -> float:
    """Median z of `points` in front of the cameras `T_M_C` (n, 4, 4), over the points each sees
    inside a wide frustum (|x/z|, |y/z| < 1)."""
    rng = np.random.default_rng(0)
    P = points if len(points) <= max_points else points[rng.choice(len(points), max_points, replace=False)]
    zs = []
    for T in T_M_C[:: max(1, len(T_M_C) // 40)]:
        X = transform_points(np.linalg.inv(T), P)
        z = X[:, 2]
        ok = (z > 0) & (np.abs(X[:, 0]) < z) & (np.abs(X[:, 1]) < z)
        zs.append(z[ok])
    z = np.concatenate(zs) if zs else np.zeros(0)
    return float(np.median(z)) if len(z) else float("nan")


class RgbScene:
    """A dataset scene seen through SfM (module docstring). `sfm[agent]` is a
    `methods.sfm.run.AgentSfm`; the scale normalisation is applied here."""

    track = "rgb"
    metric_depth = False  # each map has its own scale: the coarse stage and L_CAA estimate it

    def __init__(self, scene, sfm: dict):
        self._scene = scene
        self.sfm = {}
        self.scale = {}
        self._maps: dict = {}
        self._depth_cache: dict = {}
        self._traj: dict[str, Trajectory] = {}
        self._reg: dict[str, np.ndarray] = {}
        for a in scene.agents:
            s = sfm[a]
            T = s.trajectory.matrices()
            z = median_depth(T, s.points_xyz) if len(T) and len(s.points_xyz) else float("nan")
            k = NOMINAL_MEDIAN_DEPTH_M / z if np.isfinite(z) and z > 0 else 1.0
            self.scale[a] = k
            self.sfm[a] = s
            stamps = scene.timestamps(a)
            n = len(stamps)
            reg = np.zeros(n, bool)
            reg[s.frames] = True
            pos = np.zeros((n, 3))
            quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
            pos[s.frames] = k * s.trajectory.positions
            quat[s.frames] = s.trajectory.quats_xyzw
            if reg.any():
                held = fill_unregistered(stamps, reg, np.c_[pos, quat])
                pos, quat = held[:, :3], held[:, 3:]
            self._traj[a] = Trajectory(np.asarray(stamps, float), pos, quat)
            self._reg[a] = reg

    # ------------------------------------------------------------------ the Scene interface
    def __getattr__(self, name):  # everything not overridden is the dataset scene's
        return getattr(self._scene, name)

    def poses(self, agent: str) -> Trajectory:
        return self._traj[agent]

    def registered_frames(self, agent: str) -> list[int]:
        return [int(i) for i in np.flatnonzero(self._reg[agent])]

    def registered_trajectory(self, agent: str) -> Trajectory:
        """The registered frames' poses in the normalised model frame (what the submission holds)."""
        t = self._traj[agent]
        r = self._reg[agent]
        return Trajectory(t.stamps[r], t.positions[r], t.quats_xyzw[r])

    def seed_points(self, agent: str) -> tuple[np.ndarray, np.ndarray]:
        """Sparse points (n, 3) in the normalised frame and their colours (n, 3) in [0, 1]."""
        s = self.sfm[agent]
        return self.scale[agent] * s.points_xyz, s.points_rgb.astype(np.float32) / 255.0

    def set_map(self, agent: str, gmap) -> None:
        """Use `gmap` (the agent's map, in its frame) for `depth_m` from now on."""
        self._maps[agent] = gmap
        self._depth_cache = {k: v for k, v in self._depth_cache.items() if k[0] != agent}

    def depth_m(self, agent: str, i: int) -> np.ndarray:
        H, W = self._scene.size
        gmap = self._maps.get(agent)
        if gmap is None or not self._reg[agent][i]:
            return np.full((H, W), np.nan, np.float32)
        key = (agent, int(i))
        if key not in self._depth_cache:
            import cv2

            from methods.corefgs.rasterizer import Camera, render_map

            cam = self._scene.camera(agent)
            T_C_L = np.linalg.inv(self._traj[agent].pose(int(i)).matrix())
            c = Camera.from_opencv(cam.K, cam.width, cam.height, T_C_L).scaled(DEPTH_RENDER_FACTOR)
            out = render_map(gmap, c, max_radius_px=DEPTH_MAX_RADIUS_PX)
            d = out.depth.numpy().astype(np.float32)
            d[(out.alpha.numpy() < 0.5) | (d <= 0)] = np.nan
            self._depth_cache[key] = cv2.resize(d, (W, H), interpolation=cv2.INTER_NEAREST)
        return self._depth_cache[key]

    def query_view_registered(self, agent: str, view: str) -> bool:
        return view in self.sfm[agent].query_views

    def query_view_poses(self, agent: str) -> Trajectory:
        """Every query view's pose (an unregistered one: the identity; check
        `query_view_registered` first)."""
        n = self._scene.info.agents[agent].num_query_views
        k = self.scale[agent]
        poses = []
        for j in range(n):
            T = self.sfm[agent].query_views.get(view_name(j))
            poses.append(SE3(np.eye(3), np.zeros(3)) if T is None else SE3(T[:3, :3], k * T[:3, 3]))
        return Trajectory.from_poses(np.arange(n, dtype=float), poses)
