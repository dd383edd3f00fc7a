import shutil

import numpy as np
import pytest
from conftest import run_cli

from coquad.dataset import Dataset, DatasetError, check_dataset
from coquad.io import read_json


def test_toy_dataset_checks_clean(toy_root):
    rep = check_dataset(toy_root)
    assert rep.ok, rep.problems
    assert rep.checked_files > 100
    man = read_json(toy_root / "coquad.json")
    assert man["scenes"] == ["sim/T0", "sim/T1"]
    assert all(k.startswith("annotations/") for k in man["annotation_files"])
    assert not any(k.startswith("annotations/") for k in man["files"])


def test_local_poses_map_to_world_poses_by_stored_transform(toy_root):
    ds = Dataset(toy_root)
    for sc in ds.scenes():
        ann = ds.annotations(sc.key)
        for a in sc.agents:
            S = ann.truth.S_W_L[a]
            local, world = sc.poses(a), ann.world_poses(a)
            assert np.array_equal(local.stamps, world.stamps)
            for i in range(len(local)):
                T = S.apply_to_pose(local.pose(i))
                assert np.allclose(T.matrix(), world.pose(i).matrix(), atol=1e-9)
        T_gt = ann.truth.T_to_A("B")
        assert np.linalg.norm(T_gt.t) > 1.0  # never near identity: every error term is defined
        assert np.degrees(np.arccos((np.trace(T_gt.R) - 1) / 2)) > 10


def test_depth_back_projects_onto_the_instance_box(toy_root):
    """Depth, intrinsics, local poses and S_W_L agree: a pixel's 3D point lies on its box."""
    ds = Dataset(toy_root)
    sc = ds.scene("sim/T0")
    ann = ds.annotations(sc.key)
    boxes = {i.id: i for i in ann.truth.instances}
    cam = sc.camera("A")
    K = cam.K
    checked = 0
    for i in range(3):
        d, ids = sc.depth_m("A", i), ann.instance_map("A", i)
        T_W_C = ann.truth.S_W_L["A"].apply_to_pose(sc.poses("A").pose(i))
        vs, us = np.nonzero(ids > 0)
        for v, u in list(zip(vs, us))[::37]:
            z = float(d[v, u])
            p_C = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
            p_W = T_W_C.apply(p_C)
            b = boxes[int(ids[v, u])]
            c, s = np.cos(b.yaw), np.sin(b.yaw)
            p_box = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ (p_W - np.asarray(b.center))
            # inside the box grown by the mm quantisation of depth, and on its surface
            assert np.all(np.abs(p_box) <= np.asarray(b.size) / 2 + 3e-3)
            assert np.min(np.asarray(b.size) / 2 - np.abs(p_box)) < 3e-3
            checked += 1
    assert checked > 10


def test_masks2d_ids_are_shuffled_but_partition_like_instances(toy_root):
    ds = Dataset(toy_root)
    sc = ds.scene("sim/T0")
    ann = ds.annotations(sc.key)
    m, ids = sc.masks2d("A", 0), ann.instance_map("A", 0)
    assert np.array_equal(m > 0, ids > 0)
    for seg in np.unique(m[m > 0]):
        assert len(np.unique(ids[m == seg])) == 1  # one segment ↔ one instance


def test_check_reports_corrupt_missing_and_unlisted(toy_copy):
    rgb = toy_copy / "sim/T0/agent_A/rgb/000001.png"
    b = bytearray(rgb.read_bytes())
    b[-20] ^= 0xFF
    rgb.write_bytes(bytes(b))
    (toy_copy / "sim/T1/agent_B/depth/000002.png").unlink()
    (toy_copy / "sim/T1/agent_B/stray.txt").write_text("x")
    rep = check_dataset(toy_copy)
    assert not rep.ok
    text = "\n".join(rep.problems)
    assert "corrupt (sha256 differs): sim/T0/agent_A/rgb/000001.png" in text
    assert "missing: sim/T1/agent_B/depth/000002.png" in text
    assert "not in manifest: sim/T1/agent_B/stray.txt" in text
    r = run_cli("check", toy_copy, "--quiet")
    assert r.returncode == 1 and "FAILED" in r.stdout and "Traceback" not in r.stderr


def test_public_copy_without_annotations_checks_clean(toy_copy):
    shutil.rmtree(toy_copy / "annotations")
    rep = check_dataset(toy_copy)
    assert rep.ok, rep.problems
    assert not rep.annotations_present
    with pytest.raises(DatasetError, match="public copy"):
        Dataset(toy_copy).annotations("sim/T0")


def test_check_finds_format_errors_even_with_matching_checksums(toy_copy):
    # a scene.json edited and re-listed in the manifest still fails the format checks
    from coquad.dataset import write_manifest

    p = toy_copy / "sim/T0/scene.json"
    obj = read_json(p)
    obj["agents"]["A"]["num_frames"] += 1
    import json

    p.write_text(json.dumps(obj))
    write_manifest(toy_copy)
    rep = check_dataset(toy_copy)
    assert any("poses" in x or "expected" in x for x in rep.problems), rep.problems


def test_check_cli_ok_and_bad_root(toy_root, tmp_path):
    r = run_cli("check", toy_root, "--quiet")
    assert r.returncode == 0 and r.stdout.startswith("OK")
    r = run_cli("check", tmp_path / "nope")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "not a directory" in r.stderr
