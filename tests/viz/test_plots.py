import numpy as np
import pytest
import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory
from salientvo.viz.plots import confidence_range, plot_patch_confidence, plot_trajectory


def test_the_patch_picture_spans_the_frames_confidence(tmp_path):
    assert confidence_range(np.array([0.44, 0.46, np.nan])) == (0.44, 0.46)
    assert confidence_range(np.array([0.3, 0.302])) == pytest.approx((0.296, 0.306))
    assert confidence_range(np.array([np.nan])) == (0.0, 1.0)
    image = np.zeros((60, 80, 3), np.uint8)
    centres = np.array([[10.0, 10.0], [40.0, 30.0], [70.0, 50.0]])
    confidence = np.array([0.44, 0.45, np.nan])
    path = plot_patch_confidence(image, centres, confidence, tmp_path / "p.png", patch_px=7)
    assert path.stat().st_size > 0


def test_trajectory_plots_with_and_without_ground_truth(tmp_path):
    poses = SE3.identity(5, dtype=torch.float64)
    data = poses.data.clone()
    data[:, 0] = torch.arange(5.0)
    trajectory = Trajectory(torch.arange(5.0).double(), SE3(data))
    alone = plot_trajectory(trajectory, tmp_path / "a.png", unit="the estimate's units")
    against = plot_trajectory(trajectory, tmp_path / "b.png", reference=trajectory, title="t")
    assert alone.stat().st_size > 0 and against.stat().st_size > 0
