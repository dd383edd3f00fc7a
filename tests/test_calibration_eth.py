"""Real captures: the ETH hand_eye_calibration sample sets (tests/data/eth_handeye/README.md).

A hand-held PrimeSense camera tracked by Vicon (100 Hz), with camera-to-target poses from images
(~30 Hz): the README gives residuals of about 8–10 mm / 0.85–1.1° per pose and δ of 20–30 ms
(t_vicon = t_camera + δ); the simulated robot-arm set has unsorted, duplicated stamps.
"""

import zipfile
from pathlib import Path

import numpy as np
import pytest

from calibration.pipeline import calibrate, observations_from_poses
from calibration.poses import RelativeMoCap
from calibration.readers import read_pose_csv

# a copy ships with the tests (BSD-3-Clause, LICENSE and README beside it), so CI runs these anywhere
DATA = Path(__file__).resolve().parent / "data" / "eth_handeye"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason=f"{DATA} not present")


@pytest.fixture(scope="module")
def eth(tmp_path_factory):
    out = tmp_path_factory.mktemp("eth")
    for z in DATA.glob("*.zip"):
        with zipfile.ZipFile(z) as f:
            f.extractall(out)
    return out


@pytest.mark.parametrize("name", ["prime_sense_1", "prime_sense_2"])
def test_prime_sense_residuals_and_delta(eth, name):
    vicon = read_pose_csv(next((eth / name).glob("*_vicon_prime_sense.csv")))
    cam = read_pose_csv(next((eth / name).glob("*_W_camera_rgb_image_raw.csv")), max_gap_s=1.0)
    assert vicon.report.n_duplicates_conflicting > 0  # reported, not silently dropped
    obs = observations_from_poses(cam)
    res, cs = calibrate(obs, RelativeMoCap(vicon, None), methods=("park", "tsai", "horaud", "shah"))
    s = res.report["summary"]
    assert 0.020 <= res.delta_s <= 0.030, res.delta_s
    assert 0.020 <= cs.delta_s <= 0.030, cs.delta_s
    assert 7.0 <= s["trans_mm"]["median"] <= 11.0, s["trans_mm"]
    assert 0.7 <= s["rot_deg"]["median"] <= 1.2, s["rot_deg"]
    assert s["used"] > 0.8 * s["frames"]
    # the standard solvers agree within a few mm (ranked by residual, the best kept)
    med = [c["trans_mm_median"] for c in res.candidates.values()]
    assert max(med) - min(med) < 2.0


def test_robot_arm_sim_unsorted_duplicates(eth):
    d = eth / "robot_arm_w_color_camera_sim"
    hand = read_pose_csv(d / "robot_arm_sim_hand.csv")
    cam = read_pose_csv(d / "robot_arm_sim_camera.csv", max_gap_s=1.0)
    raw = np.loadtxt(d / "robot_arm_sim_hand.csv", delimiter=",")
    r = hand.report
    assert r.n_out_of_order > 0 and r.n_duplicates_identical > 0
    assert len(hand) == len(np.unique(raw[:, 0])) and np.all(np.diff(hand.stamps) > 0)
    assert r.n_input == len(raw) == len(hand) + r.n_duplicates_identical + r.n_duplicates_conflicting
    res, _ = calibrate(
        observations_from_poses(cam), RelativeMoCap(hand, None, max_gap_s=0.1), delta_s=0.0, refine_delta=False
    )
    c = res.candidates
    for m in ("tsai", "park", "horaud"):
        assert c[m]["trans_mm_median"] < 3.0 and c[m]["rot_deg_median"] < 0.3
    assert c["daniilidis"]["trans_mm_median"] > 20.0  # the known failure (docs/CALIBRATION.md, Method 3) ...
    assert res.method != "daniilidis"  # ... is not the one kept
    assert res.report["summary"]["trans_mm"]["median"] < 3.0
