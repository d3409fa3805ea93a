"""Which frames of a sequence have a pose for training, and which pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from salientvo.data.sequence import Calibration, DatasetFormatError, ImageSequence
from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory
from salientvo.train.clips import DataSource, posed_frames, resize_with_intrinsics


def _sequence(frame_stamps, gt_stamps, gt_x=None) -> ImageSequence:
    gt_x = np.arange(len(gt_stamps), dtype=np.float64) if gt_x is None else np.asarray(gt_x)
    xi = torch.zeros(len(gt_stamps), 6, dtype=torch.float64)
    xi[:, 0] = torch.as_tensor(gt_x)
    gt = Trajectory.from_poses(gt_stamps, SE3.exp(xi)) if len(gt_stamps) else None
    return ImageSequence(
        name="s",
        image_paths=tuple(Path(f"{i}.png") for i in range(len(frame_stamps))),
        timestamps=np.asarray(frame_stamps, dtype=np.float64),
        calibration=Calibration(100.0, 100.0, 50.0, 40.0),
        ground_truth=gt,
    )


def test_one_pose_per_frame_keeps_every_frame() -> None:
    posed = posed_frames(_sequence([0.0, 0.1, 0.2], [0.0, 0.1, 0.2]))
    assert posed.frames == (0, 1, 2) and len(posed) == 3


def test_poses_are_associated_by_the_nearest_timestamp_within_the_tolerance() -> None:
    # frames at 0, 0.05, 0.10, 0.15, 0.20; ground truth at 200 Hz from 0.049 to 0.161
    gt_stamps = 0.049 + 0.005 * np.arange(23)
    seq = _sequence(np.arange(5) * 0.05, gt_stamps, gt_x=gt_stamps)
    posed = posed_frames(seq, max_diff=0.003)
    # frame 0 (0.0) and frame 4 (0.20) are farther than 3 ms from any pose
    assert posed.frames == (1, 2, 3)
    # each takes the nearest pose: 0.049, 0.099, 0.149 (their x is their timestamp)
    x = posed.T_world_cam.translation[:, 0]
    assert x.tolist() == pytest.approx([0.049, 0.099, 0.149], abs=1e-12)


def test_a_sequence_without_poses_is_refused_with_its_name() -> None:
    with pytest.raises(DatasetFormatError, match="s: the sequence has no ground-truth poses"):
        posed_frames(_sequence([0.0, 0.1], []))


def test_a_source_is_a_path_with_an_optional_weight() -> None:
    assert DataSource.parse("data/synth") == DataSource(Path("data/synth"), 1.0)
    assert DataSource.parse("data/7scenes:0.25") == DataSource(Path("data/7scenes"), 0.25)
    assert DataSource.parse("C:odd") == DataSource(Path("C:odd"), 1.0)  # not a number
    with pytest.raises(ValueError, match="weight must be positive"):
        DataSource.parse("data:0")


def test_a_frame_of_another_aspect_is_scaled_to_cover_and_cropped_evenly() -> None:
    # 400×200 → 160×120: scale 0.6 (to cover the height), 240×120, 40 columns cropped a side
    rgb = np.zeros((200, 400, 3), np.uint8)
    rgb[:, 200:] = 255  # the right half white
    out, K = resize_with_intrinsics(rgb, (300.0, 300.0, 199.5, 99.5), 120, 160)
    assert out.shape == (120, 160, 3)
    # pixel centres map exactly: c' = (c + ½)·0.6 − ½ − 40, f' = 0.6 f
    assert pytest.approx((180.0, 180.0, (199.5 + 0.5) * 0.6 - 0.5 - 40, 59.5)) == K
    # the edge between the halves (x = 200 → 200·0.6 − 40 = 80) stays at the middle
    assert out[60, 78].max() == 0 and out[60, 82].min() == 255
    same, K2 = resize_with_intrinsics(rgb, (300.0, 300.0, 199.5, 99.5), 100, 200)
    assert same.shape == (100, 200, 3) and pytest.approx((150.0, 150.0, 99.5, 49.5)) == K2
