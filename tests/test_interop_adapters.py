"""Adapters from other methods' native output files, written here with the same library calls the
methods use (torch.save, cv2.imwrite, np.save), scored through the evaluator."""

import json

import cv2
import numpy as np
import pytest
import torch

from coquad.cli import main as coquad_main
from coquad.dataset import Dataset
from coquad.evaluate import Evaluator, evaluate
from coquad.geometry import Sim3, random_rotation
from coquad.io import rle_decode
from coquad.submission import load_submission
from interop.adapters.masks import REASONGROUNDER_BACKGROUND_RGB
from interop.query_views import query_view_index

KEY = "sim/T0"


def _truth(root):
    return Dataset(root).annotations(KEY).truth.T_to_A("B")


def _adapt(*args):
    return coquad_main(["adapt", *map(str, args)])


def _reg(root, sub):
    return evaluate(root, sub, scene_keys=[KEY])["scenes"][KEY]["registration"]


# --------------------------------------------------------------------------- RegGS


def _reggs_output(root, folder, G: Sim3):
    """estimated_c2w.ckpt as RegGS writes it: torch.save of a float tensor [N, 4, 4] of
    camera-to-world poses in its own frame; here that frame is G(L_A) and B's cameras are
    placed through the true T_B_to_A, plus the frame list."""
    sc = Dataset(root).scene(KEY)
    T_gt = _truth(root)
    rows, lines = [], []
    for a, S in (("A", G), ("B", G @ T_gt)):
        M = sc.poses(a).matrices()
        for i in range(0, len(M), 2 if a == "A" else 1):
            c2w = np.eye(4)
            c2w[:3, :3] = S.R @ M[i, :3, :3]
            c2w[:3, 3] = S.apply(M[i, :3, 3])
            rows.append(c2w)
            lines.append(f"{a} {i:06d}")
    folder.mkdir(parents=True)
    torch.save(torch.tensor(np.stack(rows), dtype=torch.float32), folder / "estimated_c2w.ckpt")
    (folder / "coquad_frames.txt").write_text("# RegGS row -> agent frame\n" + "\n".join(lines) + "\n")
    return folder


def test_reggs_recovers_the_transform(toy_root, tmp_path):
    G = Sim3(0.37, random_rotation(np.random.default_rng(2)), [0.5, -1.0, 2.0])  # NoPoSplat-like scale
    native = _reggs_output(toy_root, tmp_path / "output" / "coquad" / "T0", G)
    assert _adapt("reggs", native, "--data", toy_root, "--scene", KEY, "--out", tmp_path / "sub") == 0
    reg = _reg(toy_root, tmp_path / "sub")
    assert reg["rot_deg"] < 1e-3 and reg["tdir_deg"] < 1e-3 and reg["scale_err"] < 1e-5  # float32 poses
    assert reg["ate_rmse"] < 1e-4


def test_reggs_malformed_inputs_are_one_line(toy_root, tmp_path, capsys):
    native = _reggs_output(toy_root, tmp_path / "r", Sim3.identity())
    bad = tmp_path / "bad"
    bad.mkdir()
    torch.save(torch.zeros(5, 3, 3), bad / "estimated_c2w.ckpt")
    assert (
        _adapt(
            "reggs",
            bad,
            "--data",
            toy_root,
            "--scene",
            KEY,
            "--out",
            tmp_path / "s1",
            "--frames",
            native / "coquad_frames.txt",
        )
        == 2
    )
    (tmp_path / "short.txt").write_text("A 000000\nB 000001\n")
    assert (
        _adapt(
            "reggs",
            native,
            "--data",
            toy_root,
            "--scene",
            KEY,
            "--out",
            tmp_path / "s2",
            "--frames",
            tmp_path / "short.txt",
        )
        == 2
    )
    (tmp_path / "junk.ckpt").write_bytes(b"not a torch file")
    assert (
        _adapt(
            "reggs",
            tmp_path / "junk.ckpt",
            "--data",
            toy_root,
            "--scene",
            KEY,
            "--out",
            tmp_path / "s3",
            "--frames",
            native / "coquad_frames.txt",
        )
        == 2
    )
    assert _adapt("reggs", native, "--data", toy_root, "--out", tmp_path / "s4") == 2  # two scenes: --scene
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(e.startswith("coquad adapt: error:") for e in err)
    assert "[N, 4, 4]" in err[0] and "2 frames listed" in err[1] and "--scene" in err[3]
    assert not any((tmp_path / f"s{i}").exists() for i in range(1, 5))


# --------------------------------------------------------------------------- PhotoReg


def _checkpoint(xyz: np.ndarray, path, iteration: int):
    """An Inria-3DGS checkpoint: torch.save((gaussians.capture(), iteration)), with parameters as
    nn.Parameter and a real Adam state_dict, as GaussianModel.capture() returns them."""
    n = len(xyz)
    P = lambda a: torch.nn.Parameter(torch.tensor(a, dtype=torch.float32))  # noqa: E731
    params = [
        P(xyz),
        P(np.zeros((n, 1, 3))),
        P(np.zeros((n, 15, 3))),
        P(np.full((n, 3), -4.0)),
        P(np.tile([1.0, 0, 0, 0], (n, 1))),
        P(np.zeros((n, 1))),
    ]
    opt = torch.optim.Adam(
        [
            {"params": [p], "lr": 1e-3, "name": nm}
            for p, nm in zip(params, ["xyz", "f_dc", "f_rest", "scaling", "rotation", "opacity"])
        ]
    )
    sum(p.sum() for p in params).backward()
    opt.step()
    capture = (3, *params, torch.zeros(n), torch.zeros(n, 1), torch.zeros(n, 1), opt.state_dict(), 4.2)
    torch.save((capture, iteration), path)


def test_photoreg_recovers_the_transform(toy_root, tmp_path):
    rng = np.random.default_rng(3)
    T_gt = _truth(toy_root)
    g1, g2 = rng.normal(size=(300, 3)) * 2, rng.normal(size=(200, 3)) * 2  # means in L_A, L_B
    S1 = Sim3(1.0, random_rotation(rng), rng.normal(size=3))  # into PhotoReg's camera-1 frame
    S2 = S1 @ T_gt  # a perfect PhotoReg: g2 moved by S1 ∘ T_B_to_A
    _checkpoint(g1, tmp_path / "chkpnt30000.pth", 30000)
    _checkpoint(g2, tmp_path / "chkpnt30000_b.pth", 30000)
    _checkpoint(np.concatenate([S1.apply(g1), S2.apply(g2)]), tmp_path / "gnew.pth", 10000)
    assert (
        _adapt(
            "photoreg",
            tmp_path / "gnew.pth",
            "--source1",
            tmp_path / "chkpnt30000.pth",
            "--source2",
            tmp_path / "chkpnt30000_b.pth",
            "--data",
            toy_root,
            "--scene",
            KEY,
            "--out",
            tmp_path / "sub",
        )
        == 0
    )
    reg = _reg(toy_root, tmp_path / "sub")
    assert reg["rot_deg"] < 1e-3 and reg["tdir_deg"] < 1e-3 and reg["scale_err"] < 1e-5
    # PhotoReg run with B's map as the first source: gnew = cat(S2(g2), S1(g1)), --agent1 B
    _checkpoint(np.concatenate([S2.apply(g2), S1.apply(g1)]), tmp_path / "gnew_ba.pth", 10000)
    assert (
        _adapt(
            "photoreg",
            tmp_path / "gnew_ba.pth",
            "--source1",
            tmp_path / "chkpnt30000_b.pth",
            "--source2",
            tmp_path / "chkpnt30000.pth",
            "--agent1",
            "B",
            "--agent2",
            "A",
            "--data",
            toy_root,
            "--scene",
            KEY,
            "--out",
            tmp_path / "sub2",
        )
        == 0
    )
    reg2 = _reg(toy_root, tmp_path / "sub2")
    assert reg2["rot_deg"] < 1e-3 and reg2["tdir_deg"] < 1e-3 and reg2["scale_err"] < 1e-5
    # an imperfect PhotoReg (its Sscale off by 1.25): the adapter reports what PhotoReg did
    T_off = T_gt @ Sim3(1.25, np.eye(3), [0.1, 0.0, 0.0])
    _checkpoint(np.concatenate([S1.apply(g1), (S1 @ T_off).apply(g2)]), tmp_path / "gnew_off.pth", 10000)
    assert (
        _adapt(
            "photoreg",
            tmp_path / "gnew_off.pth",
            "--source1",
            tmp_path / "chkpnt30000.pth",
            "--source2",
            tmp_path / "chkpnt30000_b.pth",
            "--data",
            toy_root,
            "--scene",
            KEY,
            "--out",
            tmp_path / "sub_off",
        )
        == 0
    )
    got = Sim3.from_json(
        json.loads((tmp_path / "sub_off" / "submission.json").read_text())["scenes"][KEY]["registration"]["T_B_to_A"]
    )
    assert got.scale == pytest.approx(1.25, abs=1e-6) and np.allclose(got.R, T_off.R, atol=1e-5)
    assert np.allclose(got.t, T_off.t, atol=5e-3)  # float32 means ~10 m from the origin
    # a gnew.pth from other sources is refused with one line
    _checkpoint(g1[:10], tmp_path / "small.pth", 1)
    assert (
        _adapt(
            "photoreg",
            tmp_path / "gnew.pth",
            "--source1",
            tmp_path / "small.pth",
            "--source2",
            tmp_path / "chkpnt30000_b.pth",
            "--data",
            toy_root,
            "--scene",
            KEY,
            "--out",
            tmp_path / "sub3",
        )
        == 2
    )


# --------------------------------------------------------------------------- masks


def _truth_masks(root):
    ds = Dataset(root)
    sc, ann = ds.scene(KEY), ds.annotations(KEY)
    return sc, {q.query_id: rle_decode(ann.query_masks_rle(q.query_id)["amodal"]) for q in sc.queries()}


def _write_native(method, root_dir, sc, masks, picks):
    """Native files for the queries in `picks`, as each method's own code writes them."""
    vidx = query_view_index(sc)
    qs = {q.query_id: q for q in sc.queries()}
    for j, qid in enumerate(picks):
        q, m = qs[qid], masks[qid]
        n = vidx[(q.agent, q.view)] + 1
        prompt = q.text if j % 2 else qid  # both keys must work
        u8 = np.where(m, 255, 0).astype(np.uint8)
        if method == "opengaussian":
            p = root_dir / "renders_cluster_silhouette" / f"frame_{n:05d}_{prompt}.png"
        elif method in ("langsplat", "relags"):
            p = root_dir / f"{n:05d}" / f"chosen_{prompt}.png"
        elif method == "langsplatv2":
            p = root_dir / "pred" / f"frame_{n:05d}" / f"{prompt}.png"
        elif method == "refersplat":
            p = root_dir / "renders_npy" / (f"{n:05d}" + f"{prompt}.npy")
            p.parent.mkdir(parents=True, exist_ok=True)
            np.save(p, m[..., None].astype(np.float32))  # H×W×1 float32, sigmoid ≥ 0.5 → 1.0
            continue
        elif method == "reasongrounder":
            p = root_dir / prompt / f"{n - 1:05d}.png"
            rgb = np.empty(m.shape + (3,), np.uint8)
            rgb[:] = REASONGROUNDER_BACKGROUND_RGB
            rgb[m] = (230, 210, 0)  # a colour of the map for similarity > 0.5
            p.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(p), rgb[..., ::-1])
            cv2.imwrite(str(p.with_name(f"{n - 1:05d}_gt.png")), rgb[..., ::-1])  # ignored
            continue
        p.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(p), u8)


@pytest.mark.parametrize(
    "method", ["opengaussian", "langsplat", "langsplatv2", "refersplat", "reasongrounder", "relags"]
)
def test_mask_adapters_bring_known_masks_through_the_evaluator(toy_root, tmp_path, method, capsys):
    sc, masks = _truth_masks(toy_root)
    qids = [q.query_id for q in sc.queries()]
    picks = qids[: max(3, len(qids) // 2)]
    native = tmp_path / "native"
    _write_native(method, native, sc, masks, picks)
    # a file of no query of this scene
    if method == "refersplat":
        np.save(native / "renders_npy" / "00099nothing here.npy", np.zeros((4, 4, 1), np.float32))
    sub = tmp_path / "sub"
    assert _adapt(method, native, "--data", toy_root, "--scene", KEY, "--setting", "fused", "--out", sub) == 0
    out = capsys.readouterr().out
    assert f"{len(picks)}/{len(qids)} queries matched" in out
    if method == "refersplat":
        assert "files matching no query (1)" in out
    with load_submission(sub) as s:
        ev = Evaluator(Dataset(toy_root), s, [KEY]).evaluate()
    rec = {r.query_id: r for r in ev.query_records if r.setting == "fused" and r.mask == "amodal"}
    for qid in qids:
        if qid in picks:
            assert rec[qid].iou == pytest.approx(1.0) and not rec[qid].missing
        else:
            assert rec[qid].missing


def test_mask_adapter_merges_and_resizes(toy_root, tmp_path, capsys):
    sc, masks = _truth_masks(toy_root)
    q = sc.queries()[0]
    n = query_view_index(sc)[(q.agent, q.view)] + 1
    native = tmp_path / "ls"
    (native / f"{n:05d}").mkdir(parents=True)
    big = cv2.resize(
        np.where(masks[q.query_id], 255, 0).astype(np.uint8), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST
    )
    cv2.imwrite(str(native / f"{n:05d}" / f"chosen_{q.query_id}.png"), big)
    sub = tmp_path / "sub"
    G = Sim3(1.0, np.eye(3), [0, 0, 0])
    native_r = _reggs_output(toy_root, tmp_path / "r", G)
    assert _adapt("reggs", native_r, "--data", toy_root, "--scene", KEY, "--out", sub) == 0
    assert _adapt("langsplat", native, "--data", toy_root, "--scene", KEY, "--setting", "B", "--out", sub) == 2
    assert (
        _adapt("langsplat", native, "--data", toy_root, "--scene", KEY, "--setting", "B", "--out", sub, "--merge") == 0
    )
    assert "1 mask(s) resized" in capsys.readouterr().out
    body = json.loads((sub / "submission.json").read_text())["scenes"][KEY]
    assert "T_B_to_A" in body["registration"] and list(body["referring"]) == ["B"]
    res = evaluate(toy_root, sub, scene_keys=[KEY])
    assert res["scenes"][KEY]["registration"]["rot_deg"] < 1e-3
    assert res["scenes"][KEY]["referring"]["B"]["amodal"]["num_missing"] == len(sc.queries()) - 1


def test_malformed_mask_files_are_one_line(toy_root, tmp_path, capsys):
    sc, _ = _truth_masks(toy_root)
    q = sc.queries()[0]
    n = query_view_index(sc)[(q.agent, q.view)] + 1
    (tmp_path / "og" / "renders_cluster_silhouette").mkdir(parents=True)
    (tmp_path / "og" / "renders_cluster_silhouette" / f"frame_{n:05d}_{q.query_id}.png").write_bytes(b"\x89PNG garbage")
    (tmp_path / "rs").mkdir()
    np.save(tmp_path / "rs" / f"{n:05d}{q.query_id}.npy", np.zeros((2, 3, 4), np.float32))
    (tmp_path / "empty").mkdir()
    assert _adapt("opengaussian", tmp_path / "og", "--data", toy_root, "--scene", KEY, "--out", tmp_path / "s1") == 2
    assert _adapt("refersplat", tmp_path / "rs", "--data", toy_root, "--scene", KEY, "--out", tmp_path / "s2") == 2
    assert _adapt("langsplat", tmp_path / "empty", "--data", toy_root, "--scene", KEY, "--out", tmp_path / "s3") == 2
    assert (
        _adapt(
            "langsplat",
            tmp_path / "empty",
            "--data",
            toy_root,
            "--scene",
            KEY,
            "--setting",
            "C",
            "--out",
            tmp_path / "s4",
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(e.startswith("coquad adapt: error:") for e in err)
    assert "not a readable image" in err[0] and "H×W×1" in err[1] and "no LangSplat mask files" in err[2]
    assert not any((tmp_path / f"s{i}").exists() for i in range(1, 5))


# --------------------------------------------------------------------------- the rgb track


def test_reggs_rgb_track_submits_its_own_poses(toy_root, tmp_path):
    """`--track rgb`: RegGS's poses are the trajectories (A's every second frame, so half of A
    registered), T the identity; no poses.txt is read, and the evaluator finds the truth."""
    G = Sim3(0.37, random_rotation(np.random.default_rng(5)), [0.5, -1.0, 2.0])
    native = _reggs_output(toy_root, tmp_path / "r", G)
    assert _adapt("reggs", native, "--track", "rgb", "--data", toy_root, "--scene", KEY, "--out", tmp_path / "s") == 0
    with load_submission(tmp_path / "s") as sub:
        assert sub.method.track == "rgb" and set(sub.scenes[KEY].trajectories) == {"A", "B"}
    reg = _reg(toy_root, tmp_path / "s")
    assert reg["rot_deg"] < 1e-3 and reg["tdir_deg"] < 1e-2 and reg["scale_err"] < 1e-5
    assert reg["ate_rmse_registered"] < 1e-4
    assert reg["per_agent"]["B"]["registered_fraction"] == 1.0
    n = Dataset(toy_root).scene(KEY).info.agents["A"].num_frames
    assert reg["registered_fraction"] == pytest.approx((len(range(0, n, 2)) / n + 1) / 2)


def test_photoreg_rgb_track_on_sfm_frames(toy_root, tmp_path):
    """`--sfm SUB`: PhotoReg's two maps live in the agents' SfM frames M_A, M_B (arbitrary
    similarities of the local frames); the submission carries SUB's trajectories and the
    transform between those frames."""
    from coquad.io import write_tum

    rng = np.random.default_rng(6)
    sc = Dataset(toy_root).scene(KEY)
    M = {a: Sim3(float(rng.uniform(0.3, 3)), random_rotation(rng), rng.normal(size=3)) for a in "AB"}
    for a in "AB":
        loc = sc.poses(a)
        tr = type(loc).from_poses(loc.stamps, [M[a].apply_to_pose(loc.pose(i)) for i in range(len(loc))])
        write_tum(tmp_path / "sfm" / "trajectories" / KEY / f"{a}.txt", tr)
    T_M = M["A"] @ _truth(toy_root) @ M["B"].inverse()  # M_B → M_A
    g1, g2 = rng.normal(size=(300, 3)) * 2, rng.normal(size=(200, 3)) * 2  # means in M_A, M_B
    S1 = Sim3(1.0, random_rotation(rng), rng.normal(size=3))
    _checkpoint(g1, tmp_path / "c1.pth", 30000)
    _checkpoint(g2, tmp_path / "c2.pth", 30000)
    _checkpoint(np.concatenate([S1.apply(g1), (S1 @ T_M).apply(g2)]), tmp_path / "gnew.pth", 10000)
    args = ["photoreg", tmp_path / "gnew.pth", "--source1", tmp_path / "c1.pth", "--source2", tmp_path / "c2.pth"]
    assert _adapt(*args, "--sfm", tmp_path / "sfm", "--data", toy_root, "--scene", KEY, "--out", tmp_path / "s") == 0
    with load_submission(tmp_path / "s") as sub:
        assert sub.method.track == "rgb"
        T = Sim3.from_json(sub.scenes[KEY].transforms["B"])
    # the checkpoints' Adam step moved every mean by ~1e-3: a few mm at this scale of ~4
    assert np.allclose(T.matrix(), T_M.matrix(), atol=0.02)
    reg = _reg(toy_root, tmp_path / "s")
    assert reg["rot_deg"] < 0.01 and reg["scale_err"] < 1e-4 and reg["tdir_deg"] < 0.2
