from pathlib import Path

import numpy as np
import pytest
import torch

from salientvo.data.pose_files import PoseFileFormat, read_pose_file_any, read_timestamps
from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError

#: a camera 0.1 m along the body's x axis, turned 90° about the body's z axis
_EUROC_SENSOR = (
    "%YAML:1.0\nT_BS:\n  cols: 4\n  rows: 4\n"
    "  data: [0,-1,0,0.1, 1,0,0,0, 0,0,1,0, 0,0,0,1]\n"
    "intrinsics: [60, 61, 31.5, 23.5]\ndistortion_model: radial-tangential\n"
    "distortion_coefficients: [0, 0, 0, 0]\n"
)
_EUROC_HEADER = "#timestamp,p_x [m],p_y,p_z,q_w,q_x,q_y,q_z," + ",".join(["v"] * 9)


def _euroc_rows() -> str:
    # the body at x = k m, unrotated, at 1.0, 1.005, 1.010 s (17 columns, as EuRoC's)
    rows = [f"{1_000_000_000 + 5_000_000 * k},{k},0,0,1,0,0,0" + ",0" * 9 for k in range(3)]
    return _EUROC_HEADER + "\n" + "\n".join(rows) + "\n"


def test_euroc_ground_truth_in_the_camera_frame_with_its_sensor_yaml(tmp_path: Path) -> None:
    gt = tmp_path / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    gt.parent.mkdir(parents=True)
    gt.write_text(_euroc_rows())
    (tmp_path / "mav0" / "cam0").mkdir()
    (tmp_path / "mav0" / "cam0" / "sensor.yaml").write_text(_EUROC_SENSOR)
    pose_file = read_pose_file_any(gt)
    assert pose_file.format is PoseFileFormat.EUROC and not pose_file.indexed
    trajectory = pose_file.trajectory
    assert trajectory.timestamps.tolist() == pytest.approx([1.0, 1.005, 1.010], abs=1e-12)
    # camera = body · T_BS: 0.1 m ahead along x, and the body's rotation times T_BS's
    assert trajectory.positions[:, 0].tolist() == pytest.approx([0.1, 1.1, 2.1], abs=1e-9)
    R = trajectory.T_world_cam.matrix()[0, :3, :3]
    expected = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=R.dtype)
    assert torch.allclose(R, expected, atol=1e-9)
    assert "T_BS" in pose_file.note


def test_euroc_ground_truth_alone_stays_in_the_body_frame_and_says_so(tmp_path: Path) -> None:
    gt = tmp_path / "data.csv"
    gt.write_text(_euroc_rows())
    pose_file = read_pose_file_any(gt)
    assert pose_file.trajectory.positions[:, 0].tolist() == pytest.approx([0, 1, 2], abs=1e-9)
    assert "body poses" in pose_file.note


def test_tartanair_pose_file_in_the_camera_axes_by_index(tmp_path: Path) -> None:
    # NED position (1, 2, 3) is x right = 2, y down = 3, z forward = 1 in camera axes
    path = tmp_path / "pose_left.txt"
    path.write_text("0 0 0 0 0 0 1\n1 2 3 0 0 0 1\n")
    pose_file = read_pose_file_any(path)
    assert pose_file.format is PoseFileFormat.TARTANAIR and pose_file.indexed
    assert pose_file.trajectory.timestamps.tolist() == [0.0, 1.0]
    assert pose_file.trajectory.positions[1].tolist() == pytest.approx([2.0, 3.0, 1.0])


def test_kitti_poses_take_the_timestamps_of_times_txt(tmp_path: Path) -> None:
    poses = Trajectory(torch.arange(3, dtype=torch.float64), SE3.identity(3, dtype=torch.float64))
    poses.save_kitti(tmp_path / "06.txt")
    (tmp_path / "times.txt").write_text("0.000000e+00\n1.036594e-01\n2.073188e-01\n")
    plain = read_pose_file_any(tmp_path / "06.txt")
    assert plain.format is PoseFileFormat.KITTI and plain.indexed
    timed = read_pose_file_any(tmp_path / "06.txt", tmp_path / "times.txt")
    assert not timed.indexed
    assert timed.trajectory.timestamps.tolist() == pytest.approx([0.0, 0.1036594, 0.2073188])


def test_timestamps_files_are_checked(tmp_path: Path) -> None:
    Trajectory(torch.arange(3.0).double(), SE3.identity(3, dtype=torch.float64)).save_kitti(
        tmp_path / "k.txt"
    )
    Trajectory(torch.arange(3.0).double(), SE3.identity(3, dtype=torch.float64)).save_tum(
        tmp_path / "t.txt"
    )
    (tmp_path / "two.txt").write_text("0\n0.1\n")
    with pytest.raises(TrajectoryFormatError, match="2 timestamps for the 3 poses"):
        read_pose_file_any(tmp_path / "k.txt", tmp_path / "two.txt")
    with pytest.raises(TrajectoryFormatError, match="has its own timestamps"):
        read_pose_file_any(tmp_path / "t.txt", tmp_path / "two.txt")
    (tmp_path / "bad.txt").write_text("0\nabc\n")
    with pytest.raises(TrajectoryFormatError, match=r"bad.txt:2: cannot parse 'abc'"):
        read_timestamps(tmp_path / "bad.txt")


def test_unreadable_files_give_one_clear_error(tmp_path: Path) -> None:
    binary = tmp_path / "gt.bin"
    binary.write_bytes(bytes(np.random.default_rng(0).integers(128, 256, 200, dtype=np.uint8)))
    with pytest.raises(TrajectoryFormatError, match="not a text file"):
        read_pose_file_any(binary)
    with pytest.raises(TrajectoryFormatError, match="is a folder"):
        read_pose_file_any(tmp_path)
    with pytest.raises(TrajectoryFormatError, match="file not found"):
        read_pose_file_any(tmp_path / "none.txt")
    (tmp_path / "five.txt").write_text("1 2 3 4 5\n")
    with pytest.raises(TrajectoryFormatError, match="5 values on the first pose line"):
        read_pose_file_any(tmp_path / "five.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(TrajectoryFormatError, match="no poses found"):
        read_pose_file_any(tmp_path / "empty.txt")
