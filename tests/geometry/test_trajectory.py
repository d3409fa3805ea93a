import os

import pytest
import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError
from tests.geometry.test_lie import random_se3_tangent
from tests.helpers import shared_sequence

F64 = torch.float64


def make_trajectory(n: int = 20, seed: int = 0) -> Trajectory:
    T = SE3.exp(random_se3_tangent(n, seed=seed))
    return Trajectory(1403715274.312143 + 0.05 * torch.arange(n, dtype=F64), T)


def test_tum_round_trip_is_exact(tmp_path):
    traj = make_trajectory()
    path = tmp_path / "traj.txt"
    traj.save_tum(path)
    back = Trajectory.load_tum(path)
    assert torch.equal(back.timestamps, traj.timestamps)
    # Quaternions are renormalised on load: equal to the last bit or two.
    torch.testing.assert_close(back.T_world_cam.data, traj.T_world_cam.data, atol=1e-15, rtol=0)
    first = path.read_text().splitlines()[0].split()
    assert len(first) == 8 and float(first[0]) == float(traj.timestamps[0])


def test_tum_layout_is_t_then_q_xyzw(tmp_path):
    path = tmp_path / "one.txt"
    path.write_text(
        "# timestamp tx ty tz qx qy qz qw\n\n5.0 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n"
    )
    traj = Trajectory.load_tum(path)
    assert traj.timestamps.tolist() == [5.0]
    torch.testing.assert_close(traj.positions[0], torch.tensor([1.0, 2.0, 3.0], dtype=F64))
    # 90° about z: the camera's x axis points along world y.
    R = traj.T_world_cam.rotation_matrix()[0]
    torch.testing.assert_close(
        R[:, 0], torch.tensor([0.0, 1.0, 0.0], dtype=F64), atol=1e-12, rtol=0
    )


def test_kitti_round_trip(tmp_path):
    traj = make_trajectory(seed=1)
    path = tmp_path / "poses.txt"
    traj.save_kitti(path)
    rows = path.read_text().splitlines()
    assert len(rows) == 20 and all(len(r.split()) == 12 for r in rows)
    back = Trajectory.load_kitti(path, timestamps=traj.timestamps.tolist())
    torch.testing.assert_close(
        back.T_world_cam.matrix(), traj.T_world_cam.matrix(), atol=1e-14, rtol=0
    )
    assert Trajectory.load_kitti(path).timestamps.tolist() == list(range(20))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("1 2 3 4 0 0 0 1\n2 2 3 4 0 0 1\n", r":2: expected 8 values .* got 7"),
        ("1 2 3 4 0 0 0 1\n# c\n2 2 x 4 0 0 0 1\n", r":3: cannot parse 'x' as a number"),
        ("1 2 3 4 0 0 0 nan\n", r":1: non-finite value"),
        ("1 2 3 4 0 0 0 2\n", r":1: quaternion norm 2 is not 1"),
        ("# only a comment\n", r"no poses found"),
    ],
)
def test_malformed_tum_files_name_the_file_and_line(tmp_path, content, message):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(TrajectoryFormatError, match=message) as info:
        Trajectory.load_tum(path)
    assert str(path) in str(info.value)


def test_missing_and_malformed_kitti_files(tmp_path):
    with pytest.raises(TrajectoryFormatError, match="file not found"):
        Trajectory.load_tum(tmp_path / "nope.txt")
    path = tmp_path / "k.txt"
    path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n2 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(TrajectoryFormatError, match=r"k.txt:2: the 3x3 part is not a rotation"):
        Trajectory.load_kitti(path)
    path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(TrajectoryFormatError, match="1 poses but 2 timestamps"):
        Trajectory.load_kitti(path, timestamps=[0.0, 1.0])


def test_saving_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "traj.txt"
    make_trajectory(seed=2).save_tum(path)
    before = path.read_text()

    def crash(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="disk full"):
        make_trajectory(seed=3).save_tum(path)
    # The old file is untouched and no temporary file is left behind.
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.txt"]


def test_constructor_checks_shapes_and_values():
    T = SE3.identity(3, dtype=F64)
    with pytest.raises(ValueError, match="one pose per timestamp"):
        Trajectory(torch.zeros(2, dtype=F64), T)
    with pytest.raises(ValueError, match="non-finite"):
        Trajectory(torch.tensor([0.0, 1.0, float("inf")], dtype=F64), T)


def test_reads_the_shared_ground_truth_files():
    tum = Trajectory.load_tum(
        shared_sequence("tum_fr3_long_office_household_17") / "groundtruth.txt"
    )
    assert len(tum) > 1000 and bool((tum.timestamps[1:] > tum.timestamps[:-1]).all())
    kitti_dir = shared_sequence("kitti_odometry_06_first51")
    times = [float(x) for x in (kitti_dir / "sequences/06/times.txt").read_text().split()]
    kitti = Trajectory.load_kitti(kitti_dir / "poses/06.txt", timestamps=times)
    assert len(kitti) == 51
    # KITTI 06 drives forward along the camera's z axis, about 60 m in 51 frames.
    assert 50.0 < kitti.path_length() < 70.0
