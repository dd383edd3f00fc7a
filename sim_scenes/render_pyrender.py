"""Headless rendering of scanned meshes with pyrender: the same interface as `SceneRenderer`.

`MeshRenderer` renders a `ScannedScene` from OpenCV camera poses `T_W_C`: RGB from the visual
scene (unlit where the lighting is baked in, as in Replica's vertex colours and HM3D's
textures; a head light and ambient light for glTF PBR), planar z-depth in metres from the same
pass, and instance ids and amodal masks from the semantic mesh (one node per instance, drawn
with `RenderFlags.SEG`: flat colours, no multisampling, so ids are exact). Facts this relies on
(docs/GENERATION.md, "pyrender facts the code relies on"): pyrender's camera looks along −z with
y up like MuJoCo's; its `IntrinsicsCamera` puts pixel i's centre at i + 0.5, so the OpenCV
principal point is passed + 0.5; depth reads 0 where nothing was hit; `SEG` draws only the nodes
in its colour map, which is how the amodal pass isolates one instance.
"""

from __future__ import annotations

import numpy as np

from coquad.geometry import unproject
from sim_scenes.render import T_MJCAM_CV, RenderError, intrinsics, select_gl_backend

#: Near and far clip planes in metres (as the MuJoCo build's).
ZNEAR_M, ZFAR_M = 0.05, 40.0
_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV camera axes → OpenGL camera axes (T_MJCAM_CV, 4×4)
assert np.allclose(_FLIP[:3, :3], T_MJCAM_CV)


def _pyrender():
    select_gl_backend()  # sets PYOPENGL_PLATFORM before OpenGL is imported
    from coquad.clikit import require

    require("pyrender")
    import pyrender

    return pyrender


def _delete_renderer(r) -> None:
    """`OffscreenRenderer.delete()` without its `eglTerminate`: a process has one EGL default
    display, which MuJoCo's renderer initialises once and shares; pyrender's delete terminates it,
    and every MuJoCo renderer made after that fails (EGL_NOT_INITIALIZED). So the context is
    destroyed and the display left initialised (MuJoCo terminates it at exit). Other platforms
    (OSMesa) have no shared display: pyrender's own delete."""
    plat = getattr(r, "_platform", None)
    if plat is None or not hasattr(plat, "_egl_display"):
        r.delete()
        return
    from OpenGL.EGL import eglDestroyContext

    plat.make_current()
    r._renderer.delete()
    if plat._egl_context is not None:
        eglDestroyContext(plat._egl_display, plat._egl_context)
        plat._egl_context = None
    plat._egl_display = None
    r._renderer = r._platform = None


def _id_colour(i: int) -> np.ndarray:
    return np.array([i & 255, (i >> 8) & 255, (i >> 16) & 255], dtype=np.uint8)


class MeshRenderer:
    """Renders a scanned scene (`sim_scenes.scanned.ScannedScene`) like `SceneRenderer` renders a
    MuJoCo room: `set_pose`, `rgb`, `depth_m`, `depth_m_of_camera`, `instances`, `amodal`,
    `ray_cast`, `calls`.

    `instance_of_face[f]` is the global instance id of semantic face f (0: structure, unlabelled);
    by default the scene's own `face_instance`."""

    def __init__(self, scene, width: int, height: int, fovy_deg: float, instance_of_face=None, shadows: bool = True):
        pr = _pyrender()
        self.pr = pr
        self.scene = scene
        self.width, self.height = int(width), int(height)
        self.K = intrinsics(width, height, fovy_deg)
        self.lit = bool(scene.lit)
        self.shadows = shadows and self.lit  # pyrender's shadows need lights; baked scenes have none
        ids = np.asarray(scene.face_instance if instance_of_face is None else instance_of_face, dtype=np.int64)
        self.instance_of_face = ids
        self.calls = {"rgb": 0, "depth": 0, "segmentation": 0, "amodal": 0}
        # the visual scene: what the colour camera sees
        self._vis_nodes: list = []
        vis = pr.Scene(bg_color=[0.0, 0.0, 0.0, 1.0], ambient_light=[0.35, 0.35, 0.35] if self.lit else [1.0, 1.0, 1.0])
        for node in scene.visual.graph.nodes_geometry:
            pose, gname = scene.visual.graph[node]
            geom = scene.visual.geometry[gname]
            if not hasattr(geom, "faces") or len(geom.faces) == 0:
                continue
            self._vis_nodes.append(vis.add(pr.Mesh.from_trimesh(geom, smooth=False), pose=pose))
        self._cam_node = vis.add(self._camera(self.K), pose=np.eye(4))
        if self.lit:
            vis.add(pr.DirectionalLight(color=np.ones(3), intensity=2.5), parent_node=self._cam_node)
        self._vis = vis
        # the semantic mesh in the same pyrender scene, one node per instance id (0 included:
        # structure occludes too), hidden but in the SEG passes: pyrender re-uploads every mesh
        # when it renders another scene than the last, which on a 1.9-million-face mesh cost more
        # than the rendering itself (716 ms a view with two scenes, 282 ms with one)
        mesh = scene.semantic
        self._nodes: dict[int, object] = {}
        V = np.asarray(mesh.vertices, dtype=np.float64)
        F = np.asarray(mesh.faces)
        for i in np.unique(ids):
            f = F[ids == i]
            used, inv = np.unique(f, return_inverse=True)
            prim = pr.Primitive(positions=V[used].astype(np.float32), indices=inv.reshape(-1, 3).astype(np.uint32))
            self._nodes[int(i)] = vis.add(pr.Mesh([prim], is_visible=False))
        self._sem_meshes = [n.mesh for n in self._nodes.values()]
        self._seg_all = {n: _id_colour(i) for i, n in self._nodes.items()}
        self._seg_vis = {n: np.array([255, 255, 255], np.uint8) for n in self._vis_nodes}
        try:
            self.r = pr.OffscreenRenderer(self.width, self.height)
        except Exception as e:  # pyrender raises RuntimeError / ValueError with the GL details
            raise RenderError(f"cannot create a {width}×{height} pyrender renderer: {e}") from None
        # scans are single-sided and often seen from behind (a wall's back face): no culling
        self._flags = (pr.RenderFlags.NONE if self.lit else pr.RenderFlags.FLAT) | pr.RenderFlags.SKIP_CULL_FACES
        if self.shadows:
            self._flags |= pr.RenderFlags.SHADOWS_DIRECTIONAL
        self._cache: dict = {}
        self._rays = None

    def _camera(self, K: np.ndarray):
        # pixel i's centre is at i + 0.5 in pyrender's projection: the OpenCV principal point + 0.5
        return self.pr.IntrinsicsCamera(K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, znear=ZNEAR_M, zfar=ZFAR_M)

    def close(self) -> None:
        if getattr(self, "r", None) is not None:
            _delete_renderer(self.r)
            self.r = None

    def __enter__(self) -> MeshRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_pose(self, T_W_C: np.ndarray) -> None:
        self._vis.set_pose(self._cam_node, np.asarray(T_W_C, dtype=np.float64) @ _FLIP)
        self._cache = {}

    def _render(self, scene, flags, seg_map=None, semantic: bool = False):
        for m in self._sem_meshes:
            m.is_visible = semantic
        try:
            return self.r.render(scene, flags=flags, seg_node_map=seg_map)
        except Exception as e:  # pyrender / PyOpenGL raise ValueError, RuntimeError, GLError
            raise RenderError(f"pyrender failed to render a {self.width}×{self.height} view: {e}") from None

    def rgb(self) -> np.ndarray:
        self.calls["rgb"] += 1
        rgb, _ = self._render(self._vis, self._flags)
        return np.ascontiguousarray(rgb[..., :3])

    def depth_m(self) -> np.ndarray:
        """Planar z-depth in metres, NaN where nothing was hit.

        From a pass without multisampling (`SEG` over the visual nodes): the multisampled colour
        pass resolves depth by taking one sample, off the pixel centre, which on a floor seen at
        a grazing angle is ~0.5 % off at 3 m."""
        self.calls["depth"] += 1
        if "depth" not in self._cache:
            flags = self.pr.RenderFlags.SEG | self.pr.RenderFlags.SKIP_CULL_FACES
            _, d = self._render(self._vis, flags, self._seg_vis)
            d = np.asarray(d, dtype=np.float32).copy()
            d[d <= 0] = np.nan
            self._cache["depth"] = d
        return self._cache["depth"].copy()

    def depth_m_of_camera(self, T_W_C: np.ndarray, width: int, height: int, fovy_deg: float) -> np.ndarray:
        """Planar z-depth (metres, NaN: nothing hit) of another camera of its own size and field of
        view (a sensor's depth imager beside the colour camera); the colour camera is left as it was."""
        self.calls["depth"] += 1
        cam = self._camera(intrinsics(width, height, fovy_deg))
        node = self._vis.add(cam, pose=np.asarray(T_W_C, dtype=np.float64) @ _FLIP)
        main = self._vis.main_camera_node
        # the same renderer at the other size: a scene's meshes live in one GL context only
        r = self.r
        size = (r.viewport_width, r.viewport_height)
        try:
            self._vis.main_camera_node = node
            r.viewport_width, r.viewport_height = int(width), int(height)
            flags = self.pr.RenderFlags.SEG | self.pr.RenderFlags.SKIP_CULL_FACES  # no multisampling (depth_m)
            _, d = self._render(self._vis, flags, self._seg_vis)
        finally:
            r.viewport_width, r.viewport_height = size
            self._vis.main_camera_node = main
            self._vis.remove_node(node)
        d = np.asarray(d, dtype=np.float32).copy()
        d[d <= 0] = np.nan
        return d

    def _seg(self, seg_map) -> np.ndarray:
        flags = self.pr.RenderFlags.SEG | self.pr.RenderFlags.SKIP_CULL_FACES
        col, _ = self._render(self._vis, flags, seg_map, semantic=True)
        c = np.asarray(col[..., :3], dtype=np.int64)
        return c[..., 0] | (c[..., 1] << 8) | (c[..., 2] << 16)

    def instances(self) -> np.ndarray:
        """Global instance id per pixel (uint16, 0 = structure, unlabelled or nothing)."""
        self.calls["segmentation"] += 1
        if "ids" not in self._cache:
            self._cache["ids"] = self._seg(self._seg_all).astype(np.uint16)
        return self._cache["ids"].copy()

    def amodal(self, instance_id: int) -> np.ndarray:
        """The whole projection of one instance, as if nothing occluded it (bool H×W)."""
        node = self._nodes.get(int(instance_id))
        if node is None or int(instance_id) == 0:
            return np.zeros((self.height, self.width), bool)
        self.calls["amodal"] += 1
        return self._seg({node: np.array([255, 255, 255], np.uint8)}) > 0

    def ray_cast(self, T_W_C: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Independent check: (z-depth, instance id) at pixel centres by trimesh ray casts against
        the visual geometry (depth) and the semantic mesh (ids) (slow; for tests)."""
        import trimesh

        if self._rays is None:
            visual = self.scene.visual.to_geometry()
            self._rays = (
                trimesh.ray.ray_triangle.RayMeshIntersector(visual),
                trimesh.ray.ray_triangle.RayMeshIntersector(self.scene.semantic),
            )
        T = np.asarray(T_W_C, dtype=np.float64)
        uv = np.asarray(uv, dtype=np.float64)
        d_C = np.stack([unproject(u, v, 1.0, self.K) for u, v in uv])
        d_W = d_C @ T[:3, :3].T
        o = np.broadcast_to(T[:3, 3], d_W.shape)
        depth = np.full(len(uv), np.nan)
        ids = np.zeros(len(uv), dtype=np.int64)
        for k, inter in enumerate(self._rays):
            loc, ray, tri = inter.intersects_location(o, d_W, multiple_hits=False)
            z = (loc - o[ray]) @ T[:3, 2]  # d_C has z = 1: the distance along the optical axis
            if k == 0:
                depth[ray] = z
            else:
                ids[ray] = self.instance_of_face[tri]
        return depth, ids
