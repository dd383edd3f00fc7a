"""The CPU Gaussian rasterizer (methods/corefgs/rasterizer.py) against a dense reference,
finite differences and known geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from coquad.geometry import SE3, Sim3, random_rotation  # noqa: E402
from methods.corefgs import rasterizer as rz  # noqa: E402
from methods.corefgs.rasterizer import (  # noqa: E402
    Camera,
    RasterizerError,
    brute_force_render,
    render,  # noqa: E402
    sim3_exp,
    transform_gaussians,
)


def random_gaussians(n, seed=0, dtype=torch.float32, centre=(0.0, 0.0, 3.0), spread=0.8, scale=(0.02, 0.17)):
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g, dtype=dtype) * spread + torch.tensor(centre, dtype=dtype)
    q = torch.randn(n, 4, generator=g, dtype=dtype)
    q = q / q.norm(dim=1, keepdim=True)
    lo, hi = scale
    log_scales = torch.log(torch.rand(n, 3, generator=g, dtype=dtype) * (hi - lo) + lo)
    opacity_logits = torch.randn(n, generator=g, dtype=dtype) * 1.5
    colors = torch.rand(n, 3, generator=g, dtype=dtype)
    return means, q, log_scales, opacity_logits, colors


def pose_camera(W=48, H=40, seed=0):
    """A camera with a generic pose (rotation and translation), looking at (0, 0, 3)-ish content."""
    rng = np.random.default_rng(seed)
    R = SE3(random_rotation(rng), [0, 0, 0]).R
    # rotate slightly only, so the content stays in view
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(Rotation.from_matrix(R).as_rotvec() * 0.05).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.1, -0.05, 0.2]
    return Camera(40.0, 42.0, W / 2 + 0.3, H / 2 - 0.3, W, H, T)


# ---------------------------------------------------------------------------- forward accuracy


def test_forward_matches_dense_reference():
    torch.manual_seed(0)
    params = random_gaussians(300, seed=1)
    # a few behind the near plane and a few far off-screen but large: culling must agree
    params[0][:5, 2] = 0.02
    params[0][5:10, 0] += 3.0
    cam = pose_camera()
    bg = torch.tensor([0.1, 0.2, 0.3])
    out = render(*params, cam, background=bg, with_median_depth=True)
    ref = brute_force_render(*params, cam, background=bg, with_median_depth=True)
    err_c = (out.features - ref.features).abs().max().item()
    err_a = (out.alpha - ref.alpha).abs().max().item()
    err_d = (out.depth - ref.depth).abs().max().item()
    assert err_c <= 1e-4, f"max colour error {err_c:.3g} vs dense reference"
    assert err_a <= 1e-4, f"max alpha error {err_a:.3g} vs dense reference"
    assert err_d <= 1e-4 * 3.0, f"max depth error {err_d:.3g} m at ~3 m vs dense reference"
    assert out.n_pairs == ref.n_pairs > 10_000, "packed and dense disagree on the α ≥ 1/255 pairs"
    assert out.alpha.max() > 0.9 and (out.alpha < 1e-6).any(), "the test scene should have coverage and holes"
    med_same = (out.median_depth == ref.median_depth).float().mean().item()
    assert med_same >= 0.999, f"median depth equal on only {med_same:.4f} of pixels"
    # clamped footprints agree with the dense reference's clamp as well
    out3 = render(*params, cam, max_radius_px=3)
    ref3 = brute_force_render(*params, cam, max_radius_px=3)
    assert (out3.features - ref3.features).abs().max() <= 1e-4
    assert out3.n_pairs == ref3.n_pairs < out.n_pairs


def test_gradients_match_dense_reference():
    params = [p.requires_grad_() for p in random_gaussians(120, seed=2)]
    cam = pose_camera(32, 24, seed=3)
    g = torch.Generator().manual_seed(5)
    wc, wd, wa = (
        torch.randn(24, 32, 3, generator=g),
        torch.randn(24, 32, generator=g),
        torch.randn(24, 32, generator=g),
    )

    def grads(fn):
        out = fn(*params, cam, background=torch.tensor([0.5, 0.5, 0.5]))
        loss = (out.features * wc).sum() + (out.depth * wd).sum() + (out.alpha * wa).sum()
        return torch.autograd.grad(loss, params)

    names = ("means", "quats", "log_scales", "opacity_logits", "colors")
    for name, a, b in zip(names, grads(render), grads(brute_force_render)):
        rel = ((a - b).norm() / b.norm()).item()
        assert rel < 1e-4, f"gradient of {name}: relative error {rel:.3g} against the dense reference"


def _moved_camera(cam, rotvec, dt):
    """`cam` with its pose composed with a small rotation and translation (a tensor pose)."""
    from scipy.spatial.transform import Rotation

    D = np.eye(4)
    D[:3, :3], D[:3, 3] = Rotation.from_rotvec(rotvec).as_matrix(), dt
    return Camera(cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height, D @ np.asarray(cam.T_cam_world))


def test_reused_pairs_at_the_same_camera_are_the_fresh_render():
    params = [p.requires_grad_() for p in random_gaussians(300, seed=11)]
    cam = pose_camera(seed=4)
    pl = rz.enumerate_pairs(*[p.detach() for p in params[:4]], cam)
    fresh = render(*params, cam, with_median_depth=True)
    reused = render(*params, cam, pairs=pl, with_median_depth=True)
    assert pl.n_pairs == fresh.n_pairs > 5_000
    # only the Gaussians some pair uses are kept in the list
    assert 0 < pl.gaussians.numel() < 300
    for a, b in (
        (fresh.features, reused.features),
        (fresh.depth, reused.depth),
        (fresh.alpha, reused.alpha),
        (fresh.median_depth, reused.median_depth),
    ):
        assert torch.equal(a, b)
    ga = torch.autograd.grad(fresh.features.sum() + fresh.depth.sum(), params)
    gb = torch.autograd.grad(reused.features.sum() + reused.depth.sum(), params)
    for a, b in zip(ga, gb):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-7)


def test_reused_pairs_follow_a_small_camera_motion():
    """Pairs enumerated at one camera, composited at a camera moved by ~0.2 px: the image, and the
    gradient of an alignment loss (L_CAA's use) with respect to the camera's rotation, are those
    of a fresh render there, up to pairs at the α = 1/255 boundary."""
    params = random_gaussians(400, seed=12, scale=(0.03, 0.12))
    cam_true = pose_camera(64, 48, seed=5)
    target = render(*params, cam_true)
    cam0 = _moved_camera(cam_true, [2e-3, -1.5e-3, 1e-3], [0.0, 0.0, 0.0])  # a few px off the target
    cam1 = _moved_camera(cam0, [3e-4, -2e-4, 1e-4], [0.012, -0.008, 0.0])  # ~0.2 px from cam0 at 3 m
    pl = rz.enumerate_pairs(*params[:4], cam0)
    fresh, reused = render(*params, cam1), render(*params, cam1, pairs=pl)
    moved = (render(*params, cam0).features - fresh.features).abs().max().item()
    err = (reused.features - fresh.features).abs().max().item()
    assert moved > 0.02, "the motion should change the image"
    assert err < 0.1 * moved, f"reused pairs off by {err:.3g} (the motion itself changes {moved:.3g})"
    assert abs(reused.n_pairs - fresh.n_pairs) < 0.01 * fresh.n_pairs

    def grad_of_rotation(pairs):
        omega = torch.zeros(3, requires_grad=True)
        _, R, _ = sim3_exp(omega, torch.zeros(3), torch.zeros(()))
        D = torch.cat([torch.cat([R, torch.zeros(3, 1)], 1), torch.tensor([[0.0, 0.0, 0.0, 1.0]])], 0)
        T1 = torch.as_tensor(np.asarray(cam1.T_cam_world), dtype=torch.float32)
        out = render(*params, Camera(cam1.fx, cam1.fy, cam1.cx, cam1.cy, cam1.width, cam1.height, D @ T1), pairs=pairs)
        loss = (out.features - target.features).abs().sum() + (out.depth - target.depth).abs().sum()
        return torch.autograd.grad(loss, omega)[0]

    g_fresh, g_reused = grad_of_rotation(None), grad_of_rotation(pl)
    rel = ((g_fresh - g_reused).norm() / g_fresh.norm()).item()
    assert rel < 0.02, f"gradient with reused pairs off by {rel:.3g} (relative)"


def test_reused_pairs_must_fit_the_camera():
    params = random_gaussians(50, seed=13)
    pl = rz.enumerate_pairs(*params[:4], pose_camera(48, 40))
    with pytest.raises(RasterizerError, match="enumerated for 48×40"):
        render(*params, pose_camera(32, 24), pairs=pl)
    with pytest.raises(RasterizerError, match="more Gaussians"):
        render(*random_gaussians(5, seed=13), pose_camera(48, 40), pairs=pl)


# ---------------------------------------------------------------------------- gradients vs finite differences


def _flat(out):
    return torch.cat([out.features.reshape(-1), out.depth.reshape(-1), out.alpha.reshape(-1)])


def test_gradcheck_gaussian_parameters():
    means, q, ls, op, col = random_gaussians(
        4, seed=4, dtype=torch.float64, centre=(0, 0, 2.0), spread=0.25, scale=(0.1, 0.3)
    )
    cam = Camera(8.0, 8.5, 5.1, 4.2, 10, 8, np.eye(4))
    bg = torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    ins = [x.clone().requires_grad_() for x in (means, q, ls, op, col)]
    assert torch.autograd.gradcheck(
        lambda *x: _flat(render(*x, cam, background=bg)), ins, eps=1e-6, atol=1e-6, rtol=1e-4
    )


def test_gradcheck_sim3_parameters_through_transform():
    means, q, ls, op, col = random_gaussians(
        4, seed=6, dtype=torch.float64, centre=(0, 0, 2.0), spread=0.25, scale=(0.1, 0.3)
    )
    cam = Camera(8.0, 8.5, 5.1, 4.2, 10, 8, np.eye(4))
    omega = torch.tensor([0.05, -0.03, 0.02], dtype=torch.float64, requires_grad=True)
    t = torch.tensor([0.05, 0.02, -0.1], dtype=torch.float64, requires_grad=True)
    log_s = torch.tensor(0.1, dtype=torch.float64, requires_grad=True)

    def f(omega, t, log_s):
        s, R, tt = sim3_exp(omega, t, log_s)
        m2, q2, l2 = transform_gaussians(means, q, ls, s, R, tt)
        return _flat(render(m2, q2, l2, op, col, cam))

    assert torch.autograd.gradcheck(f, (omega, t, log_s), eps=1e-6, atol=1e-6, rtol=1e-4)


def test_sim3_exp_and_transform_match_numpy_geometry():
    from scipy.spatial.transform import Rotation

    from methods.corefgs.gaussians import GaussianMap

    omega = np.array([0.4, -1.1, 0.7])
    f64 = dict(dtype=torch.float64)
    s, R, t = sim3_exp(torch.tensor(omega), torch.tensor([1.0, 2.0, 3.0], **f64), torch.tensor(math.log(1.7), **f64))
    assert np.allclose(R.numpy(), Rotation.from_rotvec(omega).as_matrix(), atol=1e-12)
    assert abs(float(s) - 1.7) < 1e-12
    means, q, ls, op, col = random_gaussians(50, seed=7, dtype=torch.float64)
    m2, q2, l2 = transform_gaussians(means, q, ls, s, R, t)
    gm = GaussianMap.from_arrays(means.numpy(), quats_wxyz=q.numpy(), log_scales=ls.numpy())
    ref = gm.transformed(Sim3(1.7, R.numpy(), [1.0, 2.0, 3.0]), "A")
    assert np.allclose(m2.numpy(), ref.means, atol=1e-5)
    # quaternions agree up to sign; compare the rotation matrices they give
    Rt = rz.quats_wxyz_to_matrices(q2).numpy()
    Rn = rz.quats_wxyz_to_matrices(torch.tensor(ref.quats_wxyz, dtype=torch.float64)).numpy()
    assert np.allclose(Rt, Rn, atol=1e-6)
    assert np.allclose(l2.numpy(), ref.log_scales, atol=1e-6)
    # and R(q') = R R(q)
    assert np.allclose(Rt, R.numpy() @ rz.quats_wxyz_to_matrices(q).numpy(), atol=1e-12)
    # every Shepperd branch of the matrix → quaternion conversion
    for rv in ([0.1, 0.2, 0.3], [3.0, 0.1, 0.0], [0.0, 3.0, 0.1], [0.1, 0.0, 3.0]):
        Rm = torch.tensor(Rotation.from_rotvec(rv).as_matrix())
        assert torch.allclose(rz.quats_wxyz_to_matrices(rz.matrix_to_quat_wxyz(Rm)), Rm, atol=1e-12)


# ---------------------------------------------------------------------------- geometry conventions


@pytest.mark.parametrize("u_cv, v_cv", [(17.3, 9.2), (17.7, 9.6), (30.45, 20.55)])
def test_point_lands_in_the_pixel_K_says(u_cv, v_cv):
    """K in the dataset's OpenCV convention (pixel centres at integers): a point projecting to
    (u_cv, v_cv) lies in pixel (round(u_cv), round(v_cv))."""
    W, H = 48, 40
    K = np.array([[50.0, 0, 23.5], [0, 52.0, 19.5], [0, 0, 1]])
    rng = np.random.default_rng(1)
    T_W_C = SE3(random_rotation(rng), rng.normal(size=3))
    z = 2.5
    X_C = np.array([(u_cv - K[0, 2]) / K[0, 0] * z, (v_cv - K[1, 2]) / K[1, 1] * z, z])
    X_W = T_W_C.apply(X_C)
    cam = Camera.from_opencv(K, W, H, T_W_C.inverse().matrix())
    one = lambda *v: torch.tensor([v], dtype=torch.float32)  # noqa: E731
    out = render(one(*X_W), one(1, 0, 0, 0), one(*[math.log(0.002)] * 3), torch.tensor([4.0]), one(1, 1, 1), cam)
    j, i = divmod(int(out.alpha.argmax()), W)
    assert (i, j) == (round(u_cv), round(v_cv)), f"argmax of alpha at {(i, j)}"
    assert abs(out.depth[j, i].item() - z) < 1e-5


def test_camera_scaled_keeps_the_pixel_centre_convention():
    cam = Camera(100.0, 110.0, 80.0, 60.0, 160, 120, np.eye(4))
    half = cam.scaled(0.5)
    assert (half.width, half.height, half.fx, half.cx) == (80, 60, 50.0, 40.0)
    # a point at continuous (u, v) = (101.2, 33.3) at full resolution is at (50.6, 16.65) at half
    z = 2.0
    X = torch.tensor([[(101.2 - 80.0) / 100.0 * z, (33.3 - 60.0) / 110.0 * z, z]])
    args = (torch.tensor([[1.0, 0, 0, 0]]), torch.full((1, 3), math.log(0.001)), torch.tensor([4.0]), torch.ones(1, 1))
    for c, (i, j) in ((cam, (101, 33)), (half, (50, 16))):
        a = render(X, *args, c).alpha
        assert divmod(int(a.argmax()), c.width) == (j, i)
    with pytest.raises(RasterizerError):
        cam.scaled(0.0)


def test_occlusion_front_to_back_and_background():
    cam = Camera(30.0, 30.0, 16.0, 12.0, 32, 24, np.eye(4))
    means = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, 3.0]])
    quats = torch.tensor([[1.0, 0, 0, 0]] * 2)
    log_scales = torch.log(torch.tensor([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3]]))
    logits = torch.tensor([8.0, 8.0])
    red_green = torch.tensor([[1.0, 0, 0], [0, 1.0, 0]])
    bg = torch.tensor([0.0, 0.0, 1.0])
    out = render(means, quats, log_scales, logits, red_green, cam, background=bg)
    centre = out.features[12, 16]
    # by hand at pixel centre (16.5, 12.5): on the axis Σ2 = ((f s / z)² + 0.3) I, d = (0.5, 0.5)
    o = 1 / (1 + math.exp(-8.0))
    a1, a2 = (min(0.99, o * math.exp(-0.5 * 0.5 / ((30 * s / z) ** 2 + 0.3))) for s, z in ((0.1, 2.0), (0.3, 3.0)))
    want = [a1, (1 - a1) * a2, (1 - a1) * (1 - a2)]
    assert np.allclose(centre.numpy(), want, atol=1e-6), f"front-to-back mix {centre} != {want}"
    want_depth = (a1 * 2.0 + (1 - a1) * a2 * 3.0) / (a1 + (1 - a1) * a2)
    assert abs(out.depth[12, 16].item() - want_depth) < 1e-5
    # the input order is irrelevant: only depth decides
    swapped = render(means.flip(0), quats, log_scales.flip(0), logits, red_green.flip(0), cam, background=bg)
    assert torch.allclose(swapped.features, out.features, atol=1e-6)
    # move green in front: now green wins
    means2 = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, 1.0]])
    g = render(means2, quats, log_scales, logits, red_green, cam).features[12, 16]
    assert g[1] > 0.9 and g[0] < 0.01, f"green in front should dominate, got {g}"
    # background exactly where nothing was hit, and colour + T_end·bg is a convex mix
    empty = out.alpha == 0
    assert empty.any() and torch.equal(out.features[empty], bg.expand(int(empty.sum()), 3))
    assert torch.allclose(out.features.sum(-1), torch.ones(24, 32), atol=1e-6)


def test_band_rows_change_nothing(monkeypatch):
    params = random_gaussians(300, seed=8)
    cam = pose_camera(seed=2)
    kw = dict(background=torch.tensor([0.3, 0.3, 0.3]), with_median_depth=True)
    a = render(*params, cam, band_rows=1000, **kw)
    b = render(*params, cam, band_rows=7, **kw)
    monkeypatch.setattr(rz, "MAX_PAIRS_PER_BAND", 500)  # forces recursive band splitting
    c = render(*params, cam, band_rows=40, **kw)
    for o in (b, c):
        assert o.n_pairs == a.n_pairs
        # equal up to float32 rounding of the float64 prefix sums, whose offsets differ per band
        assert (o.features - a.features).abs().max() <= 1e-6
        assert (o.depth - a.depth).abs().max() <= 3e-6
        assert (o.alpha - a.alpha).abs().max() <= 1e-6


def test_features_of_any_width_and_nothing_visible():
    params = random_gaussians(50, seed=9)
    cam = pose_camera(24, 20)
    feats = torch.rand(50, 7)
    out = render(*params[:4], feats, cam)
    assert out.features.shape == (20, 24, 7)
    # channel-wise linearity: rendering one channel alone gives the same channel
    one = render(*params[:4], feats[:, 4:5], cam)
    assert torch.allclose(one.features[..., 0], out.features[..., 4], atol=1e-6)
    # everything behind the camera: background only, and backward still works
    leaves = [p.clone().requires_grad_() for p in params]
    behind = leaves[0] * torch.tensor([1.0, 1.0, -1.0])
    o = render(behind, *leaves[1:], cam, background=torch.tensor([0.2, 0.4, 0.6]))
    assert o.n_pairs == 0 and torch.allclose(o.features, torch.tensor([0.2, 0.4, 0.6]).expand(20, 24, 3))
    (o.features.sum() + o.depth.sum()).backward()
    assert float(leaves[0].grad.abs().sum()) == 0.0


# ---------------------------------------------------------------------------- bad input


def test_bad_inputs_raise_clear_errors():
    means, q, ls, op, col = random_gaussians(10)
    cam = pose_camera(16, 12)
    with pytest.raises(RasterizerError, match="means must have shape"):
        render(means[:, :2], q, ls, op, col, cam)
    with pytest.raises(RasterizerError, match="quats_wxyz must have shape"):
        render(means, q[:5], ls, op, col, cam)
    with pytest.raises(RasterizerError, match="opacity_logits"):
        render(means, q, ls, op[:, None], col, cam)
    bad = means.clone()
    bad[3, 1] = float("nan")
    with pytest.raises(RasterizerError, match="means has 1 non-finite"):
        render(bad, q, ls, op, col, cam)
    with pytest.raises(RasterizerError, match="one dtype"):
        render(means.double(), q, ls, op, col, cam)
    with pytest.raises(RasterizerError, match="background"):
        render(means, q, ls, op, col, cam, background=torch.zeros(4))
    with pytest.raises(RasterizerError, match="zero-norm"):
        render(means, torch.zeros_like(q), ls, op, col, cam)
    with pytest.raises(RasterizerError, match="band_rows"):
        render(means, q, ls, op, col, cam, band_rows=0)
    with pytest.raises(RasterizerError, match="T_cam_world must be 4×4"):
        Camera(10, 10, 5, 5, 10, 10, np.eye(3))
    with pytest.raises(RasterizerError, match="focal"):
        Camera(-1, 10, 5, 5, 10, 10, np.eye(4))
    with pytest.raises(RasterizerError, match="non-finite"):
        Camera(10, 10, 5, 5, 10, 10, np.full((4, 4), np.nan))
    assert issubclass(RasterizerError, rz.CoquadError)
