"""The 7-Scenes reader on small folders written here, with hand-computed values."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from salientvo.data.datasets import Dataset, find_sequences
from salientvo.data.images import write_png
from salientvo.data.sequence import DatasetFormatError
from salientvo.data.sevenscenes import SEVENSCENES_FPS, read_sevenscenes

K = "5.2e+02 0 3.1e+02\n0 5.3e+02 2.4e+02\n0 0 1\n"


def _pose(yaw_deg: float, t: tuple[float, float, float]) -> np.ndarray:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    M = np.eye(4)
    M[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    M[:3, 3] = t
    return M


def _write(root: Path, poses: dict[int, np.ndarray | None], intrinsics: str | None = K) -> Path:
    root.mkdir(parents=True)
    for number, pose in poses.items():
        write_png(root / f"frame-{number:06d}.color.png", np.full((8, 12, 3), number, np.uint8))
        if pose is not None:
            np.savetxt(root / f"frame-{number:06d}.pose.txt", pose)
    if intrinsics is not None:
        (root / "camera-intrinsics.txt").write_text(intrinsics)
    return root


def test_frames_poses_timestamps_and_intrinsics(tmp_path: Path) -> None:
    failed = np.full((4, 4), -np.inf)
    poses = {0: _pose(0, (0, 0, 0)), 1: _pose(90, (1.0, 2.0, 3.0)), 2: failed, 3: None}
    seq = read_sevenscenes(_write(tmp_path / "kitchen", poses))
    assert len(seq) == 4 and seq.name == "kitchen"
    assert seq.timestamps.tolist() == pytest.approx([0, 1 / 30, 2 / 30, 3 / 30])
    assert seq.calibration.intrinsics == (520.0, 530.0, 310.0, 240.0)
    # frames 2 (tracking failure) and 3 (no pose file) have no ground truth
    gt = seq.ground_truth
    assert gt.timestamps.tolist() == pytest.approx([0, 1 / SEVENSCENES_FPS])
    assert gt.positions[1].tolist() == pytest.approx([1.0, 2.0, 3.0])
    # a 90° turn about y: the quaternion (0, sin 45°, 0, cos 45°) in TUM order
    assert gt.T_world_cam.quaternion[1].abs().tolist() == pytest.approx(
        [0, math.sqrt(0.5), 0, math.sqrt(0.5)], abs=1e-12
    )


def test_dataset_discovery_and_the_default_camera(tmp_path: Path) -> None:
    _write(tmp_path / "root" / "seq-01", {0: _pose(0, (0, 0, 0))}, intrinsics=None)
    _write(tmp_path / "root" / "seq-02", {0: _pose(0, (0, 0, 0))})
    found = find_sequences(Dataset.SEVENSCENES, tmp_path / "root")
    assert [s.name for s in found] == ["seq-01", "seq-02"]
    assert found[0].calibration.intrinsics == (585.0, 585.0, 320.0, 240.0)


def test_bad_files_name_themselves(tmp_path: Path) -> None:
    sheared = _pose(0, (0, 0, 0))
    sheared[0, 1] = 0.3
    root = _write(tmp_path / "a", {0: _pose(0, (0, 0, 0)), 1: sheared})
    with pytest.raises(DatasetFormatError, match=r"frame-000001\.pose\.txt: not a rigid"):
        read_sevenscenes(root)
    root = _write(tmp_path / "b", {0: _pose(0, (0, 0, 0))}, intrinsics="1 2\n3 4\n")
    with pytest.raises(DatasetFormatError, match=r"camera-intrinsics\.txt: expected a 3×3"):
        read_sevenscenes(root)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetFormatError, match="not a 7-Scenes sequence"):
        read_sevenscenes(tmp_path / "empty")
