"""Readers: Motive / Vicon / TUM-CSV / bags / image folders, stamp hygiene and malformed input."""

import math

import numpy as np
import pytest

from calibration.readers import (
    ReaderError,
    clean_series,
    iter_bag_images,
    read_bag_imu,
    read_bag_poses,
    read_image_folder,
    read_motive_csv,
    read_pose_csv,
    read_vicon_csv,
    write_motive_csv,
)


def _series(name, n=50, seed=0, valid=None):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    q = Rotation.random(n, random_state=rng).as_quat()
    p = rng.uniform(-2, 2, (n, 3))
    v = np.ones(n, bool) if valid is None else valid
    return clean_series(name, t, p, q, v, name)


@pytest.mark.parametrize("units", ["Millimeters", "Meters", "Centimeters"])
def test_motive_roundtrip_units_and_blanks(tmp_path, units):
    v = np.ones(50, bool)
    v[10:14] = False
    cam, board = _series("CamA", valid=v), _series("Board", seed=1)
    write_motive_csv(tmp_path / "m.csv", {"CamA": cam, "Board": board}, units=units)
    got = read_motive_csv(tmp_path / "m.csv", "CamA")
    assert np.array_equal(got.valid, v)
    assert got.report.n_invalid == 4
    ok = got.valid
    assert np.allclose(got.positions[ok], cam.positions[ok], atol=2e-6)
    # q and −q are the same rotation
    d = np.minimum(
        np.abs(got.quats_xyzw[ok] - cam.quats_xyzw[ok]).max(1), np.abs(got.quats_xyzw[ok] + cam.quats_xyzw[ok]).max(1)
    )
    assert d.max() < 1e-8
    b = read_motive_csv(tmp_path / "m.csv", "Board")
    assert b.valid.all() and np.allclose(b.positions, board.positions, atol=2e-6)


def _one_line_error(fn, match):
    with pytest.raises(ReaderError, match=match) as e:
        fn()
    assert "\n" not in str(e.value)


def test_motive_malformed(tmp_path):
    cam = _series("CamA")
    write_motive_csv(tmp_path / "m.csv", {"CamA": cam})
    text = (tmp_path / "m.csv").read_text()
    _one_line_error(lambda: read_motive_csv(tmp_path / "m.csv", "Nope"), r"no rigid body named 'Nope'.*CamA")
    lines = text.splitlines()
    lines[-1] = ",".join(lines[-1].split(",")[:5])  # an interrupted export
    (tmp_path / "t.csv").write_text("\n".join(lines) + "\n")
    _one_line_error(lambda: read_motive_csv(tmp_path / "t.csv", "CamA"), r"t.csv:\d+: truncated row")
    (tmp_path / "u.csv").write_text(text.replace("Length Units,Millimeters", "Length Units,Furlongs"))
    _one_line_error(lambda: read_motive_csv(tmp_path / "u.csv", "CamA"), "unknown Length Units 'Furlongs'")
    # millimetre numbers under a Meters header: caught by plausibility
    (tmp_path / "w.csv").write_text(text.replace("Length Units,Millimeters", "Length Units,Meters"))
    _one_line_error(lambda: read_motive_csv(tmp_path / "w.csv", "CamA"), "units are wrong")
    (tmp_path / "e.csv").write_text(text.replace("Rotation Type,Quaternion", "Rotation Type,XYZ"))
    _one_line_error(lambda: read_motive_csv(tmp_path / "e.csv", "CamA"), "Rotation Type")
    (tmp_path / "n.csv").write_text("Frame,Time\n1,2\n")
    _one_line_error(lambda: read_motive_csv(tmp_path / "n.csv", "CamA"), "not a Motive CSV")


def _vicon_text(rv_deg, t_mm, rate=100):
    rows = ["Segments", str(rate), ",,Rig:Cam,,,,,", "Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ", ",,deg,deg,deg,mm,mm,mm"]
    for k, (r, t) in enumerate(zip(rv_deg, t_mm)):
        cells = [f"{v:.9f}" for v in (*r, *t)] if np.all(np.isfinite(r)) else [""] * 6
        rows.append(",".join([str(k + 1), "0", *cells]))
    return "\n".join(rows) + "\n\nTrajectories\n100\n"


def test_vicon_helical_mm_deg(tmp_path):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    R = Rotation.random(20, random_state=rng)
    t = rng.uniform(-1000, 1000, (20, 3))
    rv = np.degrees(R.as_rotvec())
    rv[5] = np.nan
    (tmp_path / "v.csv").write_text(_vicon_text(rv, t))
    s = read_vicon_csv(tmp_path / "v.csv", "Cam")
    assert s.valid.sum() == 19 and not s.valid[5]
    assert np.allclose(s.stamps, np.arange(20) / 100)
    assert np.allclose(s.positions[s.valid], t[s.valid] / 1000)
    Rg = Rotation.from_quat(s.quats_xyzw[s.valid])
    assert np.degrees((Rg.inv() * R[s.valid]).magnitude()).max() < 1e-6
    _one_line_error(lambda: read_vicon_csv(tmp_path / "v.csv", "Other"), "no segment named 'Other'.*Rig:Cam")
    (tmp_path / "u.csv").write_text(_vicon_text(rv, t).replace(",mm,mm,mm", ",in,in,in"))
    _one_line_error(lambda: read_vicon_csv(tmp_path / "u.csv", "Cam"), "unknown translation unit 'in'")
    lines = _vicon_text(rv, t).splitlines()
    lines[8] = lines[8][:12]
    (tmp_path / "t.csv").write_text("\n".join(lines))
    _one_line_error(lambda: read_vicon_csv(tmp_path / "t.csv", "Cam"), r"t.csv:9: truncated row")


def test_pose_csv_hygiene_and_errors(tmp_path):
    rows = [
        "0.02, 0, 0, 0, 0, 0, 0, 1",
        "0.01, 1, 0, 0, 0, 0, 0, 1",
        "0.01, 1, 0, 0, 0, 0, 0, 1",
        "0.03, 2, 0, 0, 0, 0, 1, 0",
        "0.03, 5, 0, 0, 0, 0, 1, 0",
        "0.20, 3, 0, 0, 0, 0, 0, 1",
    ]
    (tmp_path / "p.csv").write_text("\n".join(rows))
    s = read_pose_csv(tmp_path / "p.csv")
    r = s.report
    assert list(s.stamps) == [0.01, 0.02, 0.03, 0.20]
    assert (r.n_input, r.n_out_of_order, r.n_duplicates_identical, r.n_duplicates_conflicting) == (6, 1, 1, 1)
    assert s.positions[2, 0] == 2.0  # first of the conflicting pair kept
    assert len(r.gaps) == 1 and math.isclose(r.gaps[0][1], 0.17)
    assert any("different values" in ln for ln in r.lines("x"))
    (tmp_path / "tum.txt").write_text("# t x y z qx qy qz qw\n0.0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 0 1\n")
    assert len(read_pose_csv(tmp_path / "tum.txt")) == 2
    (tmp_path / "bad.csv").write_text("0.0,1,2,3,0,0,0,1\n0.1,1,2\n")
    _one_line_error(lambda: read_pose_csv(tmp_path / "bad.csv"), r"bad.csv:2: expected 8 fields")
    (tmp_path / "wq.csv").write_text("0.0,1,2,3,1,1,1,1\n")
    _one_line_error(lambda: read_pose_csv(tmp_path / "wq.csv"), "quaternion norm")
    (tmp_path / "mm.csv").write_text("0.0,1500,2,3,0,0,0,1\n")
    _one_line_error(lambda: read_pose_csv(tmp_path / "mm.csv"), "units are wrong")
    _one_line_error(lambda: read_pose_csv(tmp_path / "none.csv"), "file not found")


def test_image_folder(tmp_path):
    from coquad.io import write_png

    d = tmp_path / "rgb"
    for i in range(3):
        write_png(d / f"{i:06d}.png", np.full((4, 5, 3), i, np.uint8))
    (tmp_path / "timestamps.txt").write_text("# name t\n000002 0.2\n000000 0.0\n000001 0.1\n")
    f = read_image_folder(d)
    assert f.names == ["000000.png", "000001.png", "000002.png"] and f.report.n_out_of_order == 1
    assert f.read(2)[0, 0, 0] == 2
    (tmp_path / "timestamps.txt").write_text("000000 0.0\n000009 0.1\n")
    _one_line_error(lambda: read_image_folder(d), "image '000009' is not in")
    (tmp_path / "timestamps.txt").write_text("0.0\n0.1\n")
    _one_line_error(lambda: read_image_folder(d), "2 stamps for 3 images")


def _write_bag(path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    with Writer(path) as w:
        cp = w.add_connection("/vrpn/Cam/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        ci = w.add_connection("/camera/gyro/sample", "sensor_msgs/msg/Imu", typestore=ts)
        cm = w.add_connection("/camera/color/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        cc = w.add_connection("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts)
        V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        for k in (2, 0, 1):  # recorded out of order: the reader sorts by header stamp
            hdr = Header(seq=k, stamp=Time(sec=10, nanosec=k * 10_000_000), frame_id="w")
            pose = T["geometry_msgs/msg/PoseStamped"](
                header=hdr,
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=k, y=0.5, z=0.0), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)
                ),
            )
            w.write(cp, 1000 + k, ts.serialize_ros1(pose, "geometry_msgs/msg/PoseStamped"))
            imu = T["sensor_msgs/msg/Imu"](
                header=hdr,
                orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=V3(x=0.0, y=0.0, z=float(k)),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=V3(x=0.0, y=0.0, z=9.8),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write(ci, 1000 + k, ts.serialize_ros1(imu, "sensor_msgs/msg/Imu"))
        img = np.zeros((4, 6, 3), np.uint8)
        img[..., 0] = 200  # red in RGB
        hdr = Header(seq=0, stamp=Time(sec=11, nanosec=0), frame_id="c")
        m = T["sensor_msgs/msg/Image"](
            header=hdr, height=4, width=6, encoding="bgr8", is_bigendian=0, step=18, data=img[..., ::-1].ravel().copy()
        )
        w.write(cm, 2000, ts.serialize_ros1(m, "sensor_msgs/msg/Image"))
        import cv2

        ok, png = cv2.imencode(".png", img[..., ::-1])
        m2 = T["sensor_msgs/msg/CompressedImage"](header=hdr, format="png", data=png.ravel())
        w.write(cc, 2000, ts.serialize_ros1(m2, "sensor_msgs/msg/CompressedImage"))


def test_ros1_bag(tmp_path):
    p = tmp_path / "x.bag"
    _write_bag(p)
    s = read_bag_poses(p, "Cam/pose")
    assert np.allclose(s.stamps, [10.0, 10.01, 10.02]) and np.allclose(s.positions[:, 0], [0, 1, 2])
    t, w = read_bag_imu(p, "gyro")
    assert np.allclose(w[:, 2], [0, 1, 2]) and np.all(np.diff(t) > 0)
    ((t1, im1),) = list(iter_bag_images(p, "/camera/color/image_raw"))
    ((t2, im2),) = list(iter_bag_images(p, "compressed"))
    assert t1 == 11.0 and im1[0, 0].tolist() == [200, 0, 0] and im2[0, 0].tolist() == [200, 0, 0]
    _one_line_error(lambda: read_bag_poses(p, "nope"), "no topic matching 'nope'")
    _one_line_error(lambda: list(iter_bag_images(p, "image_raw")), "matches several topics")
    (tmp_path / "junk.bag").write_bytes(b"not a bag")
    _one_line_error(lambda: read_bag_poses(tmp_path / "junk.bag", "x"), "cannot open bag")
