"""GaussianMap (methods/corefgs/gaussians.py): checks, Sim(3) transforms, NPZ and PLY files, and
the rendering identity between a map moved by a Sim(3) and a camera moved by it."""

from __future__ import annotations

import numpy as np
import pytest

from coquad.errors import CoquadError
from coquad.geometry import SE3, Sim3, axis_angle_rotation, quats_xyzw_to_matrices, random_rotation
from methods.corefgs.gaussians import SH_C0, GaussianMap, GaussianMapError


def random_map(n=200, seed=0, frame="local_B", centre=(0.0, 0.0, 3.0)):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return GaussianMap(
        means=rng.normal(size=(n, 3)) * 0.7 + np.asarray(centre),
        quats_wxyz=q,
        log_scales=np.log(rng.uniform(0.02, 0.15, (n, 3))),
        opacity_logits=rng.normal(size=n) * 1.5,
        colors=rng.uniform(0, 1, (n, 3)),
        instance_feats=rng.normal(size=(n, 6)),
        leaf_ids=rng.integers(-1, 50, n),
        frame=frame,
    )


def random_sim3(seed=0, scale=1.6):
    rng = np.random.default_rng(seed)
    return Sim3(scale, random_rotation(rng), rng.normal(size=3))


def covariances(g: GaussianMap) -> np.ndarray:
    q = g.quats_wxyz.astype(np.float64)
    R = quats_xyzw_to_matrices(q[:, [1, 2, 3, 0]])  # the core's xyzw formula, independent of ours
    S = np.exp(2 * g.log_scales.astype(np.float64))
    return np.einsum("nij,nj,nkj->nik", R, S, R)


def assert_maps_equal(a: GaussianMap, b: GaussianMap) -> None:
    for k in ("means", "quats_wxyz", "log_scales", "opacity_logits", "colors", "instance_feats", "leaf_ids"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y), f"{k} differs"
    assert a.frame == b.frame


# ---------------------------------------------------------------------------- structure


def test_construction_casts_and_validates():
    g = random_map(50)
    assert len(g) == 50 and g.means.dtype == np.float32 and g.leaf_ids.dtype == np.int32
    g.validate()
    d = GaussianMap.from_arrays(np.zeros((4, 3)), frame="A")
    d.validate()
    assert np.allclose(d.opacities, 0.5) and (d.leaf_ids == -1).all() and d.instance_feats.shape == (4, 6)
    assert len(GaussianMap.empty()) == 0


def test_bad_inputs_raise_clear_errors():
    g = random_map(10)
    parts = {
        k: getattr(g, k)
        for k in ("means", "quats_wxyz", "log_scales", "opacity_logits", "colors", "instance_feats", "leaf_ids")
    }
    with pytest.raises(GaussianMapError, match=r"means must have shape \(N, 3\)"):
        GaussianMap(**{**parts, "means": parts["means"][:, :2]})
    with pytest.raises(GaussianMapError, match=r"colors must have shape \(10, 3\)"):
        GaussianMap(**{**parts, "colors": parts["colors"][:7]})
    with pytest.raises(GaussianMapError, match="instance_feats"):
        GaussianMap(**{**parts, "instance_feats": np.zeros((10, 5))})
    with pytest.raises(GaussianMapError, match="leaf_ids"):
        GaussianMap(**{**parts, "leaf_ids": np.full(10, -3)})
    with pytest.raises(GaussianMapError, match="numeric"):
        GaussianMap(**{**parts, "colors": [["a", "b", "c"]] * 10})
    bad = random_map(10)
    bad.log_scales[4, 1] = np.nan
    with pytest.raises(GaussianMapError, match="log_scales has 1 non-finite values .first at Gaussian 4"):
        bad.validate()
    bad = random_map(10)
    bad.quats_wxyz[2] *= 1.1
    with pytest.raises(GaussianMapError, match="unit quaternions; Gaussian 2"):
        bad.validate()
    bad = random_map(10)
    bad.colors = bad.colors.astype(np.float64)
    with pytest.raises(GaussianMapError, match="float32"):
        bad.validate()
    with pytest.raises(GaussianMapError, match="frames"):
        random_map(5, frame="A").concat(random_map(5, frame="B"))
    with pytest.raises(GaussianMapError, match="boolean mask"):
        g.subset(np.ones(3, bool))
    assert issubclass(GaussianMapError, CoquadError)


def test_subset_and_concat():
    a, b = random_map(30, seed=1, frame="A"), random_map(20, seed=2, frame="A")
    ab = a.concat(b)
    assert len(ab) == 50 and ab.frame == "A"
    assert_maps_equal(ab.subset(np.arange(30)), a)
    assert_maps_equal(ab.subset(np.arange(50) >= 30), b)
    assert_maps_equal(ab.subset(slice(30, None)), b)
    assert len(ab.subset(3)) == 1 and np.array_equal(ab.subset(3).means[0], a.means[3])


# ---------------------------------------------------------------------------- transforms


def test_transform_then_inverse_is_identity():
    g = random_map(300, seed=3)
    S = random_sim3(1, scale=2.3)
    back = g.transformed(S, "local_A").transformed(S.inverse(), "local_B")
    assert back.frame == "local_B"
    assert np.abs(back.means - g.means).max() < 1e-5
    assert np.abs(back.log_scales - g.log_scales).max() < 1e-6
    # quaternions come back up to sign (q and −q are one rotation)
    dots = np.abs(np.sum(back.quats_wxyz.astype(np.float64) * g.quats_wxyz, axis=1))
    assert np.abs(dots - 1).max() < 1e-6
    for k in ("opacity_logits", "colors", "instance_feats", "leaf_ids"):
        assert np.array_equal(getattr(back, k), getattr(g, k))


def test_transform_moves_means_and_covariances_like_the_similarity():
    g = random_map(100, seed=4)
    S = random_sim3(2, scale=0.7)
    h = g.transformed(S, "A")
    h.validate()
    assert np.allclose(h.means, S.scale * g.means.astype(np.float64) @ S.R.T + S.t, atol=1e-5)
    want = S.scale**2 * np.einsum("ij,njk,lk->nil", S.R, covariances(g), S.R)
    assert np.allclose(covariances(h), want, rtol=1e-5, atol=1e-9)
    # a rigid SE3 is accepted too and leaves the scales alone
    r = g.transformed(SE3(S.R, S.t), "A")
    assert np.allclose(r.log_scales, g.log_scales)


def test_render_is_invariant_when_map_and_camera_move_together():
    """Map B moved by S = (s, R, t) into frame A, seen from the camera pose moved by S
    (T_A_C = S.apply_to_pose(T_B_C): R_A = R R_B, c_A = s R c_B + t), renders the same colours
    and alpha as the original map from the original camera, and depths s times larger.

    Why: x_C^A = R_Aᵀ(s R μ + t − c_A) = s R_Bᵀ(μ − c_B) = s x_C^B, and scaling every
    camera-frame point and every Gaussian's extent by s leaves u = f x/z and the EWA Σ2 (J ∝ 1/s,
    Σ ∝ s²) unchanged; only z scales. Equivalently T_cam_A = T_cam_B ∘ S⁻¹ up to that factor s.
    """
    pytest.importorskip("torch")
    from methods.corefgs.rasterizer import Camera, render_map

    g = random_map(300, seed=5)
    T_B_C = SE3(axis_angle_rotation([0.3, -1.0, 0.2], 8.0), [0.05, -0.1, 0.2])  # content stays in view
    S = random_sim3(3, scale=1.8)
    T_A_C = S.apply_to_pose(T_B_C)
    K = dict(fx=40.0, fy=42.0, cx=24.0, cy=20.0, width=48, height=40)
    bg = np.array([0.1, 0.2, 0.3], np.float32)
    ref = render_map(
        g, Camera(**K, T_cam_world=T_B_C.inverse().matrix()), background=bg, with_median_depth=True, near=0.01
    )
    moved = render_map(
        g.transformed(S, "local_A"),
        Camera(**K, T_cam_world=T_A_C.inverse().matrix()),
        background=bg,
        with_median_depth=True,
        near=0.01 * S.scale,
    )
    assert ref.alpha.max() > 0.9 and ref.n_pairs > 5000
    assert (moved.features - ref.features).abs().max() < 1e-4
    assert (moved.alpha - ref.alpha).abs().max() < 1e-4
    assert (moved.depth - S.scale * ref.depth).abs().max() < 1e-4 * S.scale * 4
    assert (moved.median_depth - S.scale * ref.median_depth).abs().max() < 1e-4 * S.scale * 4
    # and the naive camera T_cam_B ∘ S⁻¹ (rigid part only, no 1/s) does NOT give the same image
    naive = SE3(T_B_C.inverse().R @ S.R.T, T_B_C.inverse().t - T_B_C.inverse().R @ S.R.T @ S.t)
    wrong = render_map(g.transformed(S, "local_A"), Camera(**K, T_cam_world=naive.matrix()))
    assert (wrong.alpha - ref.alpha).abs().max() > 0.1


# ---------------------------------------------------------------------------- files


def test_npz_round_trip_is_exact(tmp_path):
    g = random_map(123, seed=6, frame="local_A")
    g.save_npz(tmp_path / "m.npz")
    assert_maps_equal(GaussianMap.load_npz(tmp_path / "m.npz"), g)
    assert (tmp_path / "m.npz").stat().st_mode & 0o777 != 0o600
    with pytest.raises(GaussianMapError, match="file not found"):
        GaussianMap.load_npz(tmp_path / "nope.npz")
    np.savez(tmp_path / "other.npz", means=g.means)
    with pytest.raises(GaussianMapError, match="lacks"):
        GaussianMap.load_npz(tmp_path / "other.npz")


def test_ply_round_trip_and_layout(tmp_path):
    g = random_map(321, seed=7, frame="local_A")
    g.colors[:4] = [[0, 0, 0], [1, 1, 1], [0.5, 0.5, 0.5], [0.25, 0.75, 1e-9]]
    p = tmp_path / "m.ply"
    g.save_ply(p)
    h = GaussianMap.load_ply(p)
    for k in ("means", "quats_wxyz", "log_scales", "opacity_logits", "instance_feats", "leaf_ids"):
        assert np.array_equal(getattr(h, k), getattr(g, k)), f"{k} not bit-exact through PLY"
    # colours pass through the float32 SH-0 code f_dc = (c − 0.5)/C0: within one rounding
    assert np.abs(h.colors - g.colors).max() <= 6e-8
    assert h.frame == "local_A"
    # the header is the Inria 3DGS / OpenGaussian layout, and the body is what it says
    data = p.read_bytes()
    head, body = data.split(b"end_header\n", 1)
    props = [ln.split()[1:] for ln in head.decode().splitlines() if ln.startswith("property")]
    names = [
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
        "ins_feat_r",
        "ins_feat_g",
        "ins_feat_b",
        "ins_feat_r2",
        "ins_feat_g2",
        "ins_feat_b2",
        "leaf_id",
    ]
    assert props == [["float", k] for k in names[:-1]] + [["int", "leaf_id"]]
    assert b"format binary_little_endian 1.0" in head and b"element vertex 321" in head
    assert len(body) == 321 * (23 * 4 + 4)
    rows = np.frombuffer(body, dtype="<f4").reshape(321, 24)
    assert np.allclose(rows[:, 6:9], (g.colors.astype(np.float64) - 0.5) / SH_C0, atol=1e-6)
    assert np.array_equal(rows[:, 13:17], g.quats_wxyz)
    assert np.array_equal(rows[:, 23].view("<i4"), g.leaf_ids)


def test_load_inria_style_ply(tmp_path):
    """A PLY as Inria 3DGS writes it (normals, SH degree 3 f_rest, unnormalised quaternions, no
    instance features, no leaf ids), in its own property order."""
    n = 40
    rng = np.random.default_rng(8)
    names = (
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
        + [f"f_rest_{i}" for i in range(45)]
        + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    )
    rec = np.zeros(n, dtype=[(k, "<f4") for k in names])
    for k in names:
        rec[k] = rng.normal(size=n)
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n"
    header += "".join(f"property float {k}\n" for k in names) + "end_header\n"
    (tmp_path / "inria.ply").write_bytes(header.encode() + rec.tobytes())
    g = GaussianMap.load_ply(tmp_path / "inria.ply", frame="local_B")
    assert len(g) == n and g.frame == "local_B"
    assert np.allclose(np.linalg.norm(g.quats_wxyz, axis=1), 1, atol=1e-6)
    q = np.stack([rec[f"rot_{i}"] for i in range(4)], 1)
    assert np.allclose(g.quats_wxyz, q / np.linalg.norm(q, axis=1, keepdims=True), atol=1e-6)
    assert np.allclose(g.colors[:, 1], rec["f_dc_1"] * SH_C0 + 0.5, atol=1e-6)
    assert (g.leaf_ids == -1).all() and not g.instance_feats.any()


def test_bad_ply_files(tmp_path):
    g = random_map(20)
    p = tmp_path / "m.ply"
    g.save_ply(p)
    data = p.read_bytes()
    (tmp_path / "trunc.ply").write_bytes(data[:-10])
    with pytest.raises(GaussianMapError, match="truncated"):
        GaussianMap.load_ply(tmp_path / "trunc.ply")
    (tmp_path / "ascii.ply").write_bytes(data.replace(b"binary_little_endian", b"ascii", 1))
    with pytest.raises(GaussianMapError, match="binary_little_endian"):
        GaussianMap.load_ply(tmp_path / "ascii.ply")
    (tmp_path / "junk.ply").write_bytes(b"hello")
    with pytest.raises(GaussianMapError, match="not a PLY"):
        GaussianMap.load_ply(tmp_path / "junk.ply")
    (tmp_path / "noop.ply").write_bytes(data.replace(b"property float opacity", b"property float opaque", 1))
    with pytest.raises(GaussianMapError, match="lacks opacity"):
        GaussianMap.load_ply(tmp_path / "noop.ply")
    bad = random_map(5)
    bad.means[0, 0] = np.inf
    with pytest.raises(GaussianMapError, match="non-finite"):
        bad.save_ply(tmp_path / "bad.ply")
    assert not (tmp_path / "bad.ply").exists()
    with pytest.raises(GaussianMapError, match="file not found"):
        GaussianMap.load_ply(tmp_path / "none.ply")
