"""Headless MuJoCo rendering: RGB, metric z-depth, global instance ids and amodal masks.

One `SceneRenderer` wraps `mujoco.Renderer` for a compiled scene. The OpenGL backend is chosen
automatically before MuJoCo is imported: EGL (Mesa llvmpipe) first, OSMesa as fallback, each
probed in a subprocess because MuJoCo binds its GL backend at import time; if neither works the
error says what to install. Facts this relies on (docs/GENERATION.md, "MuJoCo facts the code
relies on"): depth is planar z-depth in metres; background pixels read as the far plane;
segmentation gives (geom id, object type); intrinsics fx = fy = H / (2 tan(fovy / 2)), OpenCV
principal point ((W − 1) / 2, (H − 1) / 2); a MuJoCo camera looks along −z with y up.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
from functools import lru_cache

import numpy as np

from coquad.clikit import require
from coquad.errors import CoquadError
from coquad.geometry import matrix_to_quat_wxyz, unproject

#: OpenCV camera axes from MuJoCo camera axes (x right; y down instead of up; z forward instead of back).
T_MJCAM_CV = np.diag([1.0, -1.0, -1.0])
#: Group that the amodal pass isolates a target in (MuJoCo has groups 0–5).
AMODAL_GROUP = 5
GL_BACKENDS = ("egl", "osmesa")


class RenderError(CoquadError):
    """No headless OpenGL backend, or a render call that failed."""


_PROBE = (
    "import mujoco, numpy as np\n"
    'm = mujoco.MjModel.from_xml_string(\'<mujoco><worldbody><geom type="box" size="1 1 1"/></worldbody></mujoco>\')\n'
    "r = mujoco.Renderer(m, 8, 8); d = mujoco.MjData(m); mujoco.mj_forward(m, d); r.update_scene(d)\n"
    "assert r.render().shape == (8, 8, 3); r.close()\n"
)


#: True while `select_gl_backend` looks mujoco up (sim_scenes' import finder then leaves it alone)
_choosing = False
#: the backend a process on this host already probed (`adopt_gl_backend`), so no probe is needed
_ADOPTED: str | None = None


def adopt_gl_backend(verified: tuple[str, str] | None) -> None:
    """Take the backend a process on this same host probed, `(host, backend)`, so a
    worker process does not probe again (half a second per worker, docs/SCALING.md). Ignored on
    another host (its GL may differ), when MUJOCO_GL names another backend, or once chosen."""
    global _ADOPTED
    if verified is None or select_gl_backend.cache_info().currsize:
        return
    host, backend = verified
    if host == socket.gethostname() and backend in GL_BACKENDS and os.environ.get("MUJOCO_GL", backend) == backend:
        os.environ["MUJOCO_GL"] = backend
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
        _ADOPTED = backend


@lru_cache(maxsize=1)
def select_gl_backend() -> str:
    """Set MUJOCO_GL to a working headless backend (respecting one the user set) and return it.

    Without mujoco installed this is one MissingExtraError naming `pip install "coquad[sim]"`,
    not a failed probe."""
    global _choosing
    # find_spec("mujoco") consults sim_scenes' finder, which would choose (and probe) again inside
    _choosing = True
    try:
        require("mujoco")
    finally:
        _choosing = False
    if _ADOPTED is not None and os.environ.get("MUJOCO_GL") == _ADOPTED:
        return _ADOPTED
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    wanted = os.environ.get("MUJOCO_GL")
    order = (wanted,) if wanted else GL_BACKENDS
    errors = []
    for b in order:
        env = dict(os.environ, MUJOCO_GL=b, PYOPENGL_PLATFORM=b)
        r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120)
        if r.returncode == 0:
            os.environ["MUJOCO_GL"] = b
            os.environ.setdefault("PYOPENGL_PLATFORM", b)
            return b
        errors.append(f"{b}: {(r.stderr.strip().splitlines() or ['failed'])[-1]}")
    raise RenderError(
        "no headless OpenGL backend works (" + "; ".join(errors) + "). Install Mesa's EGL "
        "(Debian: libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6), and PyOpenGL >= 3.1.7"
    )


def mujoco_module(render: bool = True):
    """`import mujoco` after the GL backend has been chosen: every module of sim_scenes imports
    mujoco through this, so the choice comes first whichever module runs first.

    With `render=False` (physics only) a machine without a working GL backend is not an error;
    rendering later raises the RenderError that says what to install."""
    try:
        select_gl_backend()
    except RenderError:
        if render:
            raise
    import mujoco

    return mujoco


def intrinsics(width: int, height: int, fovy_deg: float) -> np.ndarray:
    """K of a MuJoCo camera in the OpenCV pixel-centre convention."""
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


class SceneRenderer:
    """Renders a compiled scene from OpenCV camera poses `T_W_C` (4×4, camera-to-world).

    `instance_of_geom[g]` is the global instance id of geom g (0 for room structure and robots).
    """

    def __init__(
        self,
        model,
        width: int,
        height: int,
        fovy_deg: float,
        instance_of_geom: np.ndarray,
        camera: str = "render_cam",
        shadows: bool = True,
    ):
        mujoco = mujoco_module()
        self.mujoco = mujoco
        self.model = model
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        self.width, self.height = width, height
        self.cam_id = model.camera(camera).id
        model.cam_fovy[self.cam_id] = fovy_deg
        self.K = intrinsics(width, height, fovy_deg)
        self.instance_of_geom = np.asarray(instance_of_geom, dtype=np.int64)
        self._lut = np.concatenate([[0], self.instance_of_geom]).astype(np.uint16)  # index seg + 1
        self.geoms_of_instance: dict[int, np.ndarray] = {}
        for g, i in enumerate(self.instance_of_geom):
            if i > 0:
                self.geoms_of_instance.setdefault(int(i), []).append(g)  # type: ignore[arg-type]
        self.geoms_of_instance = {k: np.array(v) for k, v in self.geoms_of_instance.items()}
        self._groups = model.geom_group.copy()
        try:
            self.r = mujoco.Renderer(model, height=height, width=width)
        except Exception as e:  # MuJoCo raises ValueError / RuntimeError with GL details
            raise RenderError(f"cannot create a {width}×{height} renderer: {e}") from None
        self.shadows = shadows
        self._aux: dict = {}  # (width, height) → renderer of another camera's depth
        self._amodal_opt = mujoco.MjvOption()
        self._amodal_opt.geomgroup[:] = 0
        self._amodal_opt.geomgroup[AMODAL_GROUP] = 1
        self._far = model.vis.map.zfar * model.stat.extent
        #: render calls made, by kind (for bench/generate.py: overhead = everything but these)
        self.calls = {"rgb": 0, "depth": 0, "segmentation": 0, "amodal": 0}
        self._geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)

    def close(self) -> None:
        if getattr(self, "r", None) is not None:
            self.r.close()
            self.r = None
        for r in self._aux.values():
            r.close()
        self._aux = {}

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_pose(self, T_W_C: np.ndarray) -> None:
        T = np.asarray(T_W_C, dtype=np.float64)
        R_mj = T[:3, :3] @ T_MJCAM_CV
        self.model.cam_pos[self.cam_id] = T[:3, 3]
        self.model.cam_quat[self.cam_id] = matrix_to_quat_wxyz(R_mj)
        self.mujoco.mj_kinematics(self.model, self.data)
        self.mujoco.mj_camlight(self.model, self.data)

    def _update(self, option=None) -> None:
        self.r.update_scene(self.data, camera=self.cam_id, scene_option=option)
        if not self.shadows:
            self.r.scene.flags[self.mujoco.mjtRndFlag.mjRND_SHADOW] = False

    def rgb(self) -> np.ndarray:
        self.calls["rgb"] += 1
        self._update()
        return self.r.render().copy()

    def depth_m(self) -> np.ndarray:
        """Planar z-depth in metres, NaN where nothing was hit (the far plane)."""
        self.calls["depth"] += 1
        self.r.enable_depth_rendering()
        try:
            self._update()
            d = self.r.render().astype(np.float32)
        finally:
            self.r.disable_depth_rendering()
        d[d >= 0.99 * self._far] = np.nan
        return d

    def depth_m_of_camera(self, T_W_C: np.ndarray, width: int, height: int, fovy_deg: float) -> np.ndarray:
        """Planar z-depth (metres, NaN: nothing hit) of another camera, of its own size and field
        of view (a sensor's depth imager beside the colour camera); leaves the colour camera as
        it was. Each size gets its own renderer (the scene's offscreen buffer must hold it)."""
        self.calls["depth"] += 1
        key = (int(width), int(height))
        aux = self._aux
        if key not in aux:
            try:
                aux[key] = self.mujoco.Renderer(self.model, height=key[1], width=key[0])
            except Exception as e:  # MuJoCo raises ValueError / RuntimeError with GL details
                raise RenderError(f"cannot create a {key[0]}×{key[1]} depth renderer: {e}") from None
        r = aux[key]
        pos, quat = self.model.cam_pos[self.cam_id].copy(), self.model.cam_quat[self.cam_id].copy()
        fovy = float(self.model.cam_fovy[self.cam_id])
        try:
            self.set_pose(T_W_C)
            self.model.cam_fovy[self.cam_id] = fovy_deg
            r.enable_depth_rendering()
            r.update_scene(self.data, camera=self.cam_id)
            d = r.render().astype(np.float32)
            r.disable_depth_rendering()
        finally:
            self.model.cam_fovy[self.cam_id] = fovy
            self.model.cam_pos[self.cam_id], self.model.cam_quat[self.cam_id] = pos, quat
            self.mujoco.mj_kinematics(self.model, self.data)
            self.mujoco.mj_camlight(self.model, self.data)
        d[d >= 0.99 * self._far] = np.nan
        return d

    def instances(self) -> np.ndarray:
        """Global instance id per pixel (uint16, 0 = room structure, robots or nothing)."""
        self.calls["segmentation"] += 1
        self.r.enable_segmentation_rendering()
        try:
            self._update()
            seg = self.r.render()
        finally:
            self.r.disable_segmentation_rendering()
        gid = seg[..., 0].astype(np.int64)
        gid[seg[..., 1] != self._geom_type] = -1  # an int: comparing with the enum is per-element Python
        return self._lut[gid + 1]

    def amodal(self, instance_id: int) -> np.ndarray:
        """The whole projection of one instance, as if nothing occluded it (bool H×W)."""
        geoms = self.geoms_of_instance.get(int(instance_id))
        if geoms is None or len(geoms) == 0:
            return np.zeros((self.height, self.width), bool)
        self.calls["amodal"] += 1
        self.model.geom_group[geoms] = AMODAL_GROUP
        self.r.enable_segmentation_rendering()
        try:
            self._update(self._amodal_opt)
            seg = self.r.render()
        finally:
            self.r.disable_segmentation_rendering()
            self.model.geom_group[geoms] = self._groups[geoms]
        return seg[..., 0] >= 0

    def ray_cast(self, T_W_C: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Independent check: (z-depth, instance id) at pixel centres by `mj_ray` (slow; for tests)."""
        mujoco = self.mujoco
        T = np.asarray(T_W_C, dtype=np.float64)
        depths, ids = [], []
        geomid = np.zeros(1, dtype=np.int32)
        for u, v in np.asarray(uv, dtype=np.float64):
            d_C = unproject(u, v, 1.0, self.K)
            d_W = T[:3, :3] @ d_C
            dist = mujoco.mj_ray(self.model, self.data, T[:3, 3], d_W, None, 1, -1, geomid)
            depths.append(dist if dist >= 0 else np.nan)  # d_C has z = 1: the ray parameter is z-depth
            ids.append(int(self.instance_of_geom[geomid[0]]) if dist >= 0 else 0)
        return np.array(depths), np.array(ids)
