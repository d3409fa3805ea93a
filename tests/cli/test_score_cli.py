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
    assert "3 values on the first pose line" in capsys.readouterr().err
    assert (
        main(["score", "--gt", str(tmp_path / "far.txt"), "--est", str(tmp_path / "near.txt")]) == 2
    )
    assert "no timestamps" in capsys.readouterr().err
    assert (
        main(["score", "--gt", str(tmp_path / "near.txt"), "--est", str(tmp_path / "near.txt")])
        == 2
    )
    assert "degenerate" in capsys.readouterr().err


def _moving(n: int, stamps: torch.Tensor | None = None) -> Trajectory:
    tangent = random_se3_tangent(n, seed=5)
    tangent[:, :3] += torch.arange(n, dtype=torch.float64)[:, None]  # a path, not a point
    ts = torch.arange(n, dtype=torch.float64) if stamps is None else stamps
    return Trajectory(ts, SE3.exp(tangent))


def test_index_timestamped_ground_truth_gets_its_times_file(tmp_path, capsys):
    times = torch.arange(20, dtype=torch.float64) * 0.1036
    gt = _moving(20)
    gt.save_kitti(tmp_path / "06.txt")  # KITTI: timestamped by line index
    (tmp_path / "times.txt").write_text("".join(f"{t:.6e}\n" for t in times.tolist()))
    Trajectory(times, gt.T_world_cam).save_tum(tmp_path / "est.txt")
    args = ["score", "--gt", str(tmp_path / "06.txt"), "--est", str(tmp_path / "est.txt")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "same clock" in err and "line index" in err and "--gt-timestamps" in err
    assert "0.000…19.000 s" in err and "0.000…1.968 s" in err
    assert main([*args, "--gt-timestamps", str(tmp_path / "times.txt")]) == 0
    out = capsys.readouterr().out
    assert "matched 20 of 20" in out and "coverage 100%" in out
    assert "rmse 0.0000 m" in out


def test_low_coverage_is_stated_and_warned(tmp_path, capsys):
    gt = _moving(40)
    gt.save_tum(tmp_path / "gt.txt")
    gt.subset(list(range(10))).save_tum(tmp_path / "est.txt")
    gt_long = _moving(40, torch.arange(40, dtype=torch.float64))
    est_part = Trajectory(
        torch.cat([torch.arange(10.0), 100 + torch.arange(30.0)]).double(), gt_long.T_world_cam
    )
    est_part.save_tum(tmp_path / "part.txt")
    # a short estimate matched in full: coverage of the shorter trajectory is 100 %
    args = ["score", "--gt", str(tmp_path / "gt.txt"), "--out", str(tmp_path / "r")]
    assert main([*args, "--est", str(tmp_path / "est.txt")]) == 0
    assert "coverage 100%" in capsys.readouterr().out
    assert main([*args, "--est", str(tmp_path / "part.txt")]) == 0
    captured = capsys.readouterr()
    assert "matched 10 of 40" in captured.out and "coverage 25%" in captured.out
    assert "warning: only 25% of the poses are matched" in captured.err
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    assert results["coverage"] == pytest.approx(0.25) and results["matched_poses"] == 10


def test_tartanair_ground_truth_scores_and_plots(tmp_path, capsys):
    from salientvo.data.tartanair import write_pose_file

    gt = _moving(15)
    write_pose_file(tmp_path / "pose_left.txt", gt.T_world_cam.matrix().numpy())
    gt.save_tum(tmp_path / "est.txt")
    plot = tmp_path / "plot.png"
    args = ["score", "--gt", str(tmp_path / "pose_left.txt"), "--est", str(tmp_path / "est.txt")]
    assert main([*args, "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "matched 15 of 15" in out and "ATE (sim3): rmse 0.0000 m" in out
    assert plot.stat().st_size > 0


def test_unwritable_outputs_are_refused_before_reading(tmp_path, capsys):
    _moving(5).save_tum(tmp_path / "t.txt")
    (tmp_path / "results.json").mkdir(parents=True)  # --out tmp_path: results.json a folder
    args = ["score", "--gt", str(tmp_path / "t.txt"), "--est", str(tmp_path / "t.txt")]
    assert main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "is a folder" in err
    assert main([*args, "--plot", str(tmp_path)]) == 2
    assert "--plot" in capsys.readouterr().err
    (tmp_path / "gt.bin").write_bytes(bytes(range(128, 256)))
    assert main(["score", "--gt", str(tmp_path / "gt.bin"), "--est", str(tmp_path / "t.txt")]) == 2
    assert "not a text file" in capsys.readouterr().err
