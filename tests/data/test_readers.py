"""EuRoC, TUM RGB-D and KITTI readers: the real samples, fixtures, and their errors."""

import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch

from salientvo.data.euroc import read_euroc
from salientvo.data.kitti import read_kitti
from salientvo.data.sequence import DatasetFormatError
from salientvo.data.tum import TUM_CAMERAS, read_tum, tum_camera
from salientvo.geometry.trajectory import Trajectory
from tests.data.synthetic.test_render_exactness import check_epipolar_geometry
from tests.helpers import shared_sequence


def test_euroc_sample_with_body_to_camera_extrinsics():
    root = shared_sequence("euroc_v1_01_easy_first95")
    seq = read_euroc(root)
    assert len(seq) == 95 and seq.image(0).shape == (480, 752, 3)
    assert seq.calibration.intrinsics == (458.654, 457.296, 367.215, 248.375)
    assert seq.calibration.distortion[:2] == (-0.28340811, 0.07395907)
    gt = seq.ground_truth
    # The ground truth starts at 1403715274.31 s: the first ~21 frames have none.
    assert gt.timestamps[0] == pytest.approx(1403715274.312143, abs=1e-6)
    assert int((seq.timestamps < float(gt.timestamps[0]) - 1e-3).sum()) in range(19, 24)
    # T_BS applied: camera and body positions differ by the lever arm (~7 cm).
    body = read_euroc(root, apply_T_BS=False).ground_truth
    offset = (gt.positions - body.positions).norm(dim=1)
    assert 0.05 < float(offset.mean()) < 0.1
    assert float(offset.std()) < 1e-9
    # The drone hardly moves in this clip: 14 cm from start to end over 4.65 s (measured;
    # the data README's "1.5 cm" does not match its ground-truth file).
    assert float((gt.positions[-1] - gt.positions[0]).norm()) < 0.2


def test_tum_sample_and_cameras():
    root = shared_sequence("tum_fr3_long_office_household_17")
    seq = read_tum(root)
    assert len(seq) == 17 and seq.calibration == TUM_CAMERAS["fr3"]
    assert tum_camera("rgbd_dataset_freiburg1_desk") == TUM_CAMERAS["fr1"]
    with pytest.raises(DatasetFormatError, match="cannot tell the Freiburg camera"):
        tum_camera("my_kinect")


def test_kitti_sample():
    root = shared_sequence("kitti_odometry_06_first51")
    seq = read_kitti(root / "sequences" / "06")
    assert len(seq) == 51 and len(seq.ground_truth) == 51
    assert seq.calibration.intrinsics == (707.0912, 707.0912, 601.8873, 183.1104)
    np.testing.assert_allclose(seq.timestamps[:3], [0.0, 0.1036, 0.2072])


def test_kitti_ground_truth_agrees_with_the_images():
    """Matched features satisfy the ground truth's epipolar geometry; inverted or
    axis-swapped poses fail. KITTI's ground truth fits within 0.25-0.65 px (seen); for
    forward driving an inverted pose has nearly the same epipolar lines (only the small
    rotations tell them apart: seen 2.9-5 px), hence the lower control factor."""
    kitti = read_kitti(shared_sequence("kitti_odometry_06_first51") / "sequences" / "06")
    check_epipolar_geometry(kitti, [(20, 24), (30, 35)], bound=1.0, control_factor=2.5)


def test_tum_ground_truth_agrees_with_the_images():
    """TUM frames here are ~1 s apart; the ground truth is sampled at the frame times
    (nearest pose): seen 1.4-2 px on correct poses (timing and rolling shutter), 13-60 px
    inverted or axis-swapped."""
    seq = read_tum(shared_sequence("tum_fr3_long_office_household_17"))
    gt = seq.ground_truth
    nearest = [int(np.argmin(np.abs(gt.timestamps.numpy() - t))) for t in seq.timestamps]
    per_frame = replace(
        seq,
        ground_truth=Trajectory(
            torch.as_tensor(seq.timestamps), gt.T_world_cam[torch.tensor(nearest)]
        ),
    )
    check_epipolar_geometry(per_frame, [(7, 8), (10, 11), (14, 15)], bound=3.0, control_factor=3.0)


def write_euroc_fixture(root, rows=3):
    cam = root / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    lines = ["#timestamp [ns],filename"]
    for k in range(rows):
        name = f"{1000 + k}.png"
        (cam / "data" / name).write_bytes(b"")
        lines.append(f"{1000 + k},{name}")
    (cam / "data.csv").write_text("\n".join(lines) + "\n")
    (cam / "sensor.yaml").write_text(
        "%YAML:1.0\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n"
        "intrinsics: [100, 100, 50, 40]\ndistortion_model: radial-tangential\n"
        "distortion_coefficients: [0.1, 0.01, 0, 0]\n"
    )
    gt = root / "mav0" / "state_groundtruth_estimate0"
    gt.mkdir(parents=True)
    (gt / "data.csv").write_text("#t,x,y,z,qw,qx,qy,qz\n1000,0,0,0,1,0,0,0\n1001,1,0,0,1,0,0,0\n")
    return cam


def test_euroc_fixture_and_errors(tmp_path):
    cam = write_euroc_fixture(tmp_path / "seq")
    seq = read_euroc(tmp_path / "seq")
    assert len(seq) == 3 and len(seq.ground_truth) == 2
    torch.testing.assert_close(
        seq.ground_truth.positions[1], torch.tensor([1.0, 0, 0], dtype=torch.float64)
    )
    (cam / "data.csv").write_text("#t,f\n1000,1000.png\n1001,missing.png\n")
    with pytest.raises(DatasetFormatError, match=r"listed image missing\.png is missing"):
        read_euroc(tmp_path / "seq")
    (cam / "data.csv").write_text("#t,f\nabc,1000.png\n")
    with pytest.raises(DatasetFormatError, match=r"data\.csv:2: cannot parse a number"):
        read_euroc(tmp_path / "seq")
    (cam / "data.csv").write_text("1000,1000.png\n")
    (cam / "sensor.yaml").write_text("intrinsics: [100, 100]\n")
    with pytest.raises(
        DatasetFormatError, match=r"sensor\.yaml: intrinsics has 2 values, expected 4"
    ):
        read_euroc(tmp_path / "seq")
    with pytest.raises(DatasetFormatError, match="not a EuRoC sequence"):
        read_euroc(tmp_path)


def test_tum_fixture_errors(tmp_path):
    root = tmp_path / "rgbd_dataset_freiburg2_xyz"
    (root / "rgb").mkdir(parents=True)
    (root / "rgb" / "1.0.png").write_bytes(b"")
    (root / "rgb.txt").write_text("# color images\n1.0 rgb/1.0.png\n")
    (root / "groundtruth.txt").write_text("1.0 0 0 0 0 0 0 1\n")
    seq = read_tum(root)
    assert seq.calibration == TUM_CAMERAS["fr2"] and len(seq.ground_truth) == 1
    (root / "rgb.txt").write_text("1.0 rgb/1.0.png\nx rgb/2.png\n")
    with pytest.raises(DatasetFormatError, match=r"rgb.txt:2: cannot parse the timestamp 'x'"):
        read_tum(root)
    (root / "rgb.txt").write_text("1.0 rgb/1.0.png\n2.0 rgb/2.0.png\n")
    with pytest.raises(DatasetFormatError, match=r"listed image rgb/2.0.png is missing"):
        read_tum(root)
    (root / "rgb.txt").write_text("1.0 rgb/1.0.png\n")
    (root / "groundtruth.txt").write_text("1.0 0 0 0 0 0 0\n")
    with pytest.raises(DatasetFormatError, match=r"groundtruth.txt:1: expected 8 values"):
        read_tum(root)


def test_kitti_fixture_errors(tmp_path):
    kitti = shared_sequence("kitti_odometry_06_first51")
    root = tmp_path / "kitti"
    shutil.copytree(kitti, root)
    seq = root / "sequences" / "06"
    (seq / "times.txt").write_text("0.0\n0.1\n")
    with pytest.raises(DatasetFormatError, match="2 timestamps for 51 images"):
        read_kitti(seq)
    shutil.copy(kitti / "sequences" / "06" / "times.txt", seq / "times.txt")
    (seq / "calib.txt").write_text("P1: 1 2 3\n")
    with pytest.raises(DatasetFormatError, match="no P0 line"):
        read_kitti(seq)
    (seq / "calib.txt").write_text("P0: 1 2 3\n")
    with pytest.raises(DatasetFormatError, match=r"calib.txt:1: P0 needs 12 values"):
        read_kitti(seq)
