import os

import numpy as np
import pytest
from pycocotools import mask as mask_utils

from coquad.geometry import SE3, random_rotation
from coquad.io import (
    IOFormatError,
    Trajectory,
    atomic_directory,
    atomic_write_json,
    read_depth_m,
    read_instance_png,
    read_json,
    read_mask_png,
    read_tum,
    rle_decode,
    rle_encode,
    rle_to_coco,
    write_depth_mm,
    write_instance_png,
    write_mask_png,
    write_tum,
)

GOOD = "# a comment\n0.0 1 2 3 0 0 0 1\n\n0.1 1 2 3.5 0 0 0.7071067811865476 0.7071067811865476\n"


def test_tum_round_trip_exact(tmp_path):
    rng = np.random.default_rng(0)
    poses = [SE3(random_rotation(rng), rng.normal(size=3)) for _ in range(20)]
    tr = Trajectory.from_poses(np.arange(20) * 0.1, poses)
    write_tum(tmp_path / "t.txt", tr, header="test")
    back = read_tum(tmp_path / "t.txt")
    assert np.array_equal(back.stamps, tr.stamps)
    assert np.array_equal(back.positions, tr.positions)
    assert np.allclose(back.matrices(), tr.matrices(), atol=1e-12)
    # evo's reader wants single spaces: no double space anywhere
    assert "  " not in (tmp_path / "t.txt").read_text()


def test_tum_comments_and_blank_lines(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text(GOOD)
    tr = read_tum(p)
    assert len(tr) == 2 and tr.positions[1, 2] == 3.5


@pytest.mark.parametrize(
    "text, msg",
    [
        ("0.0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 1\n", r"t\.txt:2: expected 8 fields"),
        ("0.0 1 2 3 0 0 0 1\nabc 1 2 3 0 0 0 1\n", r"t\.txt:2: not a number"),
        ("0.0 1 2 3 0 0 0 1\n0.1 1 nan 3 0 0 0 1\n", r"t\.txt:2: non-finite"),
        ("0.0 1 2 3 0 0 0 2\n", r"t\.txt:1: quaternion norm"),
        ("# c\n0.0 1 2 3 0 0 0 1\n0.0 1 2 3 0 0 0 1\n", r"t\.txt:3: duplicate timestamp"),
        ("0.2 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 0 1\n", r"t\.txt:2: decreasing timestamp"),
        ("# only a comment\n", r"no poses"),
    ],
)
def test_tum_strict_errors_name_the_line(tmp_path, text, msg):
    p = tmp_path / "t.txt"
    p.write_text(text)
    with pytest.raises(IOFormatError, match=msg):
        read_tum(p)


def test_tum_unsorted_allowed_but_duplicates_never(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("0.2 2 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n")
    tr = read_tum(p, allow_unsorted=True)
    assert list(tr.stamps) == [0.1, 0.2] and list(tr.positions[:, 0]) == [1, 2]
    p.write_text("0.2 2 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n0.2 3 0 0 0 0 0 1\n")
    with pytest.raises(IOFormatError, match="duplicate"):
        read_tum(p, allow_unsorted=True)


def test_depth_png_is_uint16_millimetres(tmp_path):
    d = np.array([[0.5, 1.2341], [np.nan, 70.0]], dtype=np.float32)
    write_depth_mm(tmp_path / "d.png", d)
    raw = read_instance_png(tmp_path / "d.png")
    assert raw.dtype == np.uint16 and raw.tolist() == [[500, 1234], [0, 0]]  # > 65.535 m is invalid
    back = read_depth_m(tmp_path / "d.png")
    assert back[0, 0] == pytest.approx(0.5) and np.isnan(back[1, 0]) and np.isnan(back[1, 1])


def test_instance_png_round_trip_and_type_check(tmp_path):
    ids = np.array([[0, 1, 65535], [300, 2, 0]], dtype=np.uint16)
    write_instance_png(tmp_path / "i.png", ids)
    assert np.array_equal(read_instance_png(tmp_path / "i.png"), ids)
    write_mask_png(tmp_path / "m.png", ids > 1)
    with pytest.raises(IOFormatError, match="uint16"):
        read_instance_png(tmp_path / "m.png")
    assert np.array_equal(read_mask_png(tmp_path / "m.png"), ids > 1)


def test_rle_round_trip_and_counts_checked():
    rng = np.random.default_rng(1)
    for _ in range(30):
        m = rng.random((int(rng.integers(1, 40)), int(rng.integers(1, 40)))) < rng.random()
        r = rle_encode(m)
        assert isinstance(r["counts"], str)
        assert np.array_equal(rle_decode(r), m)
        assert int(mask_utils.area(rle_to_coco(r))) == int(m.sum())
    m = np.zeros((48, 64), bool)
    m[10:20, 5:30] = True
    r = rle_encode(m)
    with pytest.raises(IOFormatError, match="do not cover"):
        rle_to_coco({"size": [48, 64], "counts": r["counts"] + "a2"})
    with pytest.raises(IOFormatError, match="do not cover"):
        rle_to_coco({"size": [49, 64], "counts": r["counts"]})
    # uncompressed RLE (list of runs) is accepted when it covers the image
    assert np.array_equal(rle_decode({"size": [2, 2], "counts": [1, 2, 1]}), np.array([[0, 1], [1, 0]], bool))
    with pytest.raises(IOFormatError, match="sum to"):
        rle_to_coco({"size": [2, 2], "counts": [1, 2]})


def test_atomic_writes_leave_nothing_half_written(tmp_path):
    with pytest.raises(TypeError):
        atomic_write_json(tmp_path / "x.json", {"a": object()})
    assert os.listdir(tmp_path) == []
    with pytest.raises(RuntimeError), atomic_directory(tmp_path / "out") as d:
        (d / "f.txt").write_text("partial")
        raise RuntimeError("interrupted")
    assert os.listdir(tmp_path) == []
    with atomic_directory(tmp_path / "out") as d:
        (d / "f.txt").write_text("done")
    assert (tmp_path / "out" / "f.txt").read_text() == "done"


def test_read_json_refuses_nan_and_names_the_line(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"a": NaN}')
    with pytest.raises(IOFormatError, match="NaN"):
        read_json(p)
    p.write_text('{"a": 1,\n "b": }')
    with pytest.raises(IOFormatError, match="line 2"):
        read_json(p)
