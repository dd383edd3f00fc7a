"""End to end through the CLI: simulate → extrinsic → sync → poses → import capture → check,
then query masks from a COCO export → import annotations → check."""

import json

import numpy as np
import pytest

from calibration.transforms import T_from_json, pose_errors
from coquad.cli import main as coquad_main
from coquad.dataset import Dataset, check_dataset


def calibrate_main(argv):
    return coquad_main(["calibrate", *argv])


def import_main(argv):
    return coquad_main(["import", *argv])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("e2e")
    cap = d / "cap"
    assert (
        calibrate_main(
            [
                "simulate",
                "--out",
                str(cap),
                "--duration",
                "5",
                "--cameras",
                "2",
                "--delta-ms",
                "37.3",
                "--resolution",
                "480x270",
                "--seed",
                "2",
                "--quiet",
            ]
        )
        == 0
    )
    for a in "AB":
        assert calibrate_main(["extrinsic", "--capture", str(cap), "--agent", a, "--out", str(d / a), "--quiet"]) == 0
    (d / "ev_cam.txt").write_text("1.0\n2.5\n")
    (d / "ev_moc.txt").write_text("1.0373\n2.5473\n")
    assert (
        calibrate_main(
            [
                "sync",
                "--capture",
                str(cap),
                "--agent",
                "A",
                "--out",
                str(d / "A"),
                "--quiet",
                "--events-camera",
                str(d / "ev_cam.txt"),
                "--events-mocap",
                str(d / "ev_moc.txt"),
            ]
        )
        == 0
    )
    assert (
        calibrate_main(
            [
                "poses",
                "--capture",
                str(cap),
                "--agent",
                "A",
                "--extrinsic",
                str(d / "A" / "extrinsic.json"),
                "--sync",
                str(d / "A" / "sync.json"),
                "--out",
                str(d / "A"),
            ]
        )
        == 0
    )
    assert (
        import_main(
            [
                "capture",
                str(cap),
                "--calib",
                f"A={d / 'A'}",
                "--calib",
                f"B={d / 'B'}",
                "--out",
                str(d / "ds"),
                "--scene",
                "R01",
                "--query-every",
                "8",
                "--quiet",
            ]
        )
        == 0
    )
    return d


def test_calibration_outputs_match_truth(run):
    truth = json.loads((run / "cap" / "truth.json").read_text())
    for a in "AB":
        e = json.loads((run / a / "extrinsic.json").read_text())
        t = truth["cameras"][a]
        dt, dr = pose_errors(T_from_json(e["X_T_C_O"], "x"), T_from_json(t["X_T_C_O"], "x"))
        assert dt < 3e-3 and np.degrees(dr) < 0.3
        assert abs(e["delta_s"] - t["delta_s"]) < 2e-3
        for f in ("extrinsic.md", "extrinsic_residuals.png"):
            assert (run / a / f).stat().st_size > 100
    s = json.loads((run / "A" / "sync.json").read_text())
    assert abs(s["delta_s"] - truth["cameras"]["A"]["delta_s"]) < 2e-3 and s["trigger"]["passed"]
    for f in ("sync.md", "sync_xcorr.png", "sync_traces.png"):
        assert (run / "A" / f).stat().st_size > 100
    poses = (run / "A" / "poses.txt").read_text().splitlines()
    val = (run / "A" / "poses_validity.csv").read_text().splitlines()
    assert len(val) == 151 and len([p for p in poses if not p.startswith("#")]) == sum(
        l.split(",")[2] == "1" for l in val[1:]
    )


def test_imported_scene_checks_and_matches_mocap(run):
    rep = check_dataset(run / "ds")
    assert rep.ok, rep.summary()
    assert coquad_main(["check", str(run / "ds"), "--quiet"]) == 0
    sc = Dataset(run / "ds").scene("real/R01")
    assert sc.info.source == "real" and sc.info.tracks == ["rgb"] and set(sc.agents) == {"A", "B"}
    assert sc.info.agents["A"].num_query_views > 0
    # world poses = reference poses of `calibrate poses` at the same stamps
    ann = Dataset(run / "ds").annotations("real/R01")
    W = ann.world_poses("A")
    ref = {
        float(l.split()[0]): np.array(l.split()[1:4], float)
        for l in (run / "A" / "poses.txt").read_text().splitlines()
        if not l.startswith("#")
    }
    for t, p in zip(W.stamps, W.positions):
        assert np.allclose(ref[float(t)], p, atol=1e-4)  # extrinsic vs sync δ differ by < 1 ms


def test_import_annotations_from_coco(run):
    ds = run / "ds"
    coco = {
        "images": [
            {"id": 1, "file_name": "agent_A/query_views/rgb/v000.png", "width": 480, "height": 270},
            {"id": 2, "file_name": "B_v001.png", "width": 480, "height": 270},
        ],
        "categories": [{"id": 3, "name": "board"}],
        "annotations": [
            {
                "id": 10,
                "image_id": 1,
                "category_id": 3,
                "segmentation": [[100, 50, 300, 50, 300, 200, 100, 200]],
                "attributes": {"text": "the calibration board", "query_id": "A-q1", "instance_id": 1},
            },
            {
                "id": 11,
                "image_id": 1,
                "category_id": 3,
                "segmentation": [[100, 50, 200, 50, 200, 200, 100, 200]],
                "attributes": {"query_id": "A-q1", "mask": "visible", "instance_id": 1},
            },
            {
                "id": 12,
                "image_id": 2,
                "category_id": 3,
                "segmentation": [[10, 10, 60, 10, 60, 60]],
                "attributes": {"text": "the board", "kind": "cooperative", "instance_id": 1},
            },
        ],
    }
    (run / "coco.json").write_text(json.dumps(coco))
    assert import_main(["annotations", str(ds), "--scene", "real/R01", "--coco", str(run / "coco.json")]) == 0
    assert check_dataset(ds).ok
    d = Dataset(ds)
    qs = {q.query_id: q for q in d.scene("real/R01").queries()}
    assert set(qs) == {"A-q1", "B-v001-012"} and qs["A-q1"].text == "the calibration board"
    truth = d.annotations("real/R01").truth.queries
    assert truth["B-v001-012"].kind == "cooperative"
    from coquad.io import rle_decode

    m = d.annotations("real/R01").query_masks_rle("A-q1")
    am, vis = rle_decode(m["amodal"]), rle_decode(m["visible"])
    assert abs(am.sum() - 201 * 151) < 500 and vis.sum() < am.sum() and not (vis & ~am).any()
    assert truth["A-q1"].visible_fraction == pytest.approx(vis.sum() / am.sum())
    # the same queries again: refused (no silent overwrite), nothing changed
    from calibration.cli import import_annotations
    from calibration.importer import CaptureImportError

    args = import_annotations.parser("coquad import annotations").parse_args(
        [str(ds), "--scene", "real/R01", "--coco", str(run / "coco.json")]
    )
    with pytest.raises(CaptureImportError, match="already exists"):
        import_annotations.run(args)
    assert check_dataset(ds).ok


def test_usage_errors_one_line_exit_2(run, capsys):
    assert coquad_main(["calibrate", "extrinsic", "--bogus"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("coquad calibrate extrinsic: error:") and "\n" not in err
    assert (
        coquad_main(
            [
                "calibrate",
                "poses",
                "--capture",
                str(run / "cap"),
                "--extrinsic",
                str(run / "nope.json"),
                "--out",
                str(run / "x"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("coquad calibrate poses: error:") and "nope.json" in err[-1]
    assert (
        coquad_main(
            [
                "import",
                "capture",
                str(run / "cap"),
                "--calib",
                f"A={run / 'A'}",
                "--out",
                str(run / "ds2"),
                "--scene",
                "R02",
            ]
        )
        == 2
    )
    assert "no --calib for agent(s) B" in capsys.readouterr().err
    assert not (run / "ds2").exists() or not any((run / "ds2").rglob("scene.json"))
    for cmd in ("extrinsic", "sync", "poses", "simulate"):
        assert calibrate_main([cmd, "--help"]) == 0
        assert capsys.readouterr().out.startswith(f"usage: coquad calibrate {cmd}")
