import json

import pytest
import torch

from salientvo.cli.main import main
from salientvo.geometry.lie import SE3, Sim3
from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory
from tests.geometry.test_lie import random_se3_tangent


def test_scores_a_scaled_and_moved_copy_and_writes_results(tmp_path, capsys):
    gt = Trajectory(
        torch.arange(30, dtype=torch.float64) * 0.1, SE3.exp(random_se3_tangent(30, seed=2))
    )
    S = Sim3.exp(torch.tensor([1.0, 2, 3, 0.2, 0.1, 0.3, 0.5], dtype=torch.float64))
    noisy = SE3(
        gt.T_world_cam.data
        + 0.01 * torch.randn(30, 7, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    )
    noisy = SE3.from_translation_quaternion(noisy.translation, noisy.quaternion)
    est = Trajectory(gt.timestamps + 0.002, S.transform_se3(noisy))
    gt.save_tum(tmp_path / "gt.txt")
    est.save_kitti(tmp_path / "est_kitti.txt")  # KITTI too (timestamps = index)
    est.save_tum(tmp_path / "est.txt")
    assert (
        main(
            [
                "score",
                "--gt",
                str(tmp_path / "gt.txt"),
                "--est",
                str(tmp_path / "est.txt"),
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "matched 30 of 30" in out
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    expected = absolute_trajectory_error(gt, est, "sim3").translation.rmse
    assert results["ate_m"]["rmse"] == pytest.approx(expected)
    assert results["scale"] == pytest.approx(1 / float(S.scale), rel=0.05)
    assert set(results["rpe"]) == {"delta_frames", "translation_m", "rotation_deg"}


def test_score_errors_are_one_line(tmp_path, capsys):
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    Trajectory(
        torch.tensor([100.0, 101, 102, 103], dtype=torch.float64),
        SE3.identity(4, dtype=torch.float64),
    ).save_tum(tmp_path / "far.txt")
    Trajectory(
        torch.tensor([0.0, 1, 2, 3], dtype=torch.float64), SE3.identity(4, dtype=torch.float64)
    ).save_tum(tmp_path / "near.txt")
    assert (
        main(["score", "--gt", str(tmp_path / "none.txt"), "--est", str(tmp_path / "near.txt")])
        == 2
    )
    assert "file not found" in capsys.readouterr().err
    assert (
        main(["score", "--gt", str(tmp_path / "bad.txt"), "--est", str(tmp_path / "near.txt")]) == 2
    )
    assert "expected 8 values" in capsys.readouterr().err
    assert (
        main(["score", "--gt", str(tmp_path / "far.txt"), "--est", str(tmp_path / "near.txt")]) == 2
    )
    assert "no timestamps" in capsys.readouterr().err
    assert (
        main(["score", "--gt", str(tmp_path / "near.txt"), "--est", str(tmp_path / "near.txt")])
        == 2
    )
    assert "degenerate" in capsys.readouterr().err
