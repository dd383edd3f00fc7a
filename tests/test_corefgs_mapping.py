"""Seeding of local maps (methods/corefgs/mapping.py): depth normals and surfels, on an analytic
plane whose depth, normal and appearance from any camera are known in closed form."""

from __future__ import annotations

import numpy as np

from coquad.dataset import Camera
from coquad.geometry import SE3

K = np.array([[160.0, 0, 79.5], [0, 160.0, 59.5], [0, 0, 1]])
W, H = 160, 120


def _look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose (OpenCV axes: x right, y down, z forward) looking from eye at target."""
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    T = np.eye(4)
    T[:3, :3] = np.stack([r, np.cross(f, r), f], axis=1)
    T[:3, 3] = eye
    return T


def _plane_depth(T_W_C: np.ndarray) -> np.ndarray:
    """z-depth of the floor z_W = 0 seen from T_W_C (inf where a ray misses it)."""
    v, u = np.mgrid[0:H, 0:W]
    ray_C = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    ray_W = ray_C @ T_W_C[:3, :3].T
    lam = -T_W_C[2, 3] / ray_W[..., 2]  # distance along the ray in units of z_C
    return np.where(lam > 0, lam, np.inf)


class _FloorScene:
    """The parts of coquad.dataset.Scene that seeding reads, for a checkered floor z = 0."""

    def __init__(self, poses):
        self._poses = poses

    def camera(self, agent):
        return Camera(K, W, H)

    def poses(self, agent):
        class _T:
            def __init__(s, P):
                s.P = P

            def pose(s, i):
                return SE3.from_matrix(s.P[i])

        return _T(self._poses)

    def timestamps(self, agent):
        return np.arange(len(self._poses), dtype=float)

    def depth_m(self, agent, i):
        return _plane_depth(self._poses[i]).astype(np.float32)

    def rgb(self, agent, i):
        return np.full((H, W, 3), 128, np.uint8)


def test_depth_normals_are_the_plane_normal_and_missing_across_a_jump():
    from methods.corefgs.mapping import backproject

    T = _look_at(np.array([0.0, -2.0, 1.5]), [0.0, 0.5, 0.0])
    depth = _plane_depth(T)
    depth[:, 100:] *= 1.5  # a depth jump along the column u = 100 (only the seam loses normals)
    p, z, vu, n = backproject(depth, K, T, 4, 20.0, with_normals=True)
    good = np.all(np.isfinite(n), axis=1)
    assert 0.8 < good.mean() < 1.0
    np.testing.assert_allclose(
        n[good & (vu[:, 1] < 96)], np.tile([0.0, 0.0, 1.0], (int((good & (vu[:, 1] < 96)).sum()), 1)), atol=1e-6
    )
    assert not good[(vu[:, 1] >= 97) & (vu[:, 1] <= 102)].any()
    # the world points lie on the floor where the depth was not altered
    assert np.abs(p[vu[:, 1] < 100][:, 2]).max() < 1e-9


def test_surfels_render_an_oblique_view_of_the_floor_closer_to_its_depth_than_blobs():
    """Seeded from a steep view, rendered from a grazing one: flat splats give the plane's depth,
    isotropic blobs of the same footprint stick out of it towards the camera."""
    from methods.corefgs import mapping
    from methods.corefgs.rasterizer import Camera as RCam
    from methods.corefgs.rasterizer import render_map

    seeds = [_look_at(np.array([x, -1.0, 2.0]), [x, 0.8, 0.0]) for x in (-0.5, 0.0, 0.5)]
    scene = _FloorScene(seeds)
    conf = {**mapping.confs["default"], "pixel_stride": 2, "voxel_m": 0.02}
    blobs = mapping.seed_gaussians(scene, "A", [0, 1, 2], {**conf, "surfel_thickness": None})
    flats = mapping.seed_gaussians(scene, "A", [0, 1, 2], {**conf, "surfel_thickness": 0.1})
    assert len(blobs) == len(flats) > 1000
    flat_axis = np.exp(flats.log_scales[:, 2] - flats.log_scales[:, 0])
    assert np.median(flat_axis) < 0.11
    oblique = _look_at(np.array([0.0, -1.5, 0.6]), [0.0, 1.0, 0.0])
    truth = _plane_depth(oblique)
    cam = RCam.from_opencv(K, W, H, np.linalg.inv(oblique))
    errs = {}
    for name, g in (("blobs", blobs), ("surfels", flats)):
        out = render_map(g, cam)
        ok = (out.alpha.numpy() > 0.9) & np.isfinite(truth)
        assert ok.mean() > 0.2
        errs[name] = float(np.median(np.abs(out.depth.numpy()[ok] - truth[ok])))
    assert errs["surfels"] < 0.5 * errs["blobs"], errs
