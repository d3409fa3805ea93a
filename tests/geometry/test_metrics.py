"""ATE / RPE against hand-computed cases and against evo (GPL; a test-time cross-check only)."""

import math

import numpy as np
import pytest
import torch

from salientvo.geometry.lie import SE3, Sim3
from salientvo.geometry.metrics import (
    AssociationError,
    absolute_trajectory_error,
    associate,
    relative_pose_error,
)
from salientvo.geometry.trajectory import Trajectory
from tests.geometry.test_lie import random_se3_tangent
from tests.helpers import shared_sequence

F64 = torch.float64


def trajectory(ts, T: SE3) -> Trajectory:
    return Trajectory(torch.as_tensor(ts, dtype=F64), T)


# --------------------------------------------------------------------- association


def test_association_takes_the_nearest_within_max_diff():
    ref = trajectory([0.0, 1.0, 2.0, 3.0, 4.0], SE3.identity(5, dtype=F64))
    est = trajectory([0.004, 1.5, 2.009, 3.02], SE3.identity(4, dtype=F64))
    a = associate(ref, est, max_diff=0.01)
    assert a.estimate_index.tolist() == [0, 2]
    assert a.reference_index.tolist() == [0, 2]
    # A tie goes to the earlier stamp; the shorter trajectory drives the matching.
    tie = associate(ref, trajectory([1.5], SE3.identity(1, dtype=F64)), max_diff=0.5)
    assert tie.reference_index.tolist() == [1]
    with pytest.raises(AssociationError, match="no timestamps"):
        associate(ref, trajectory([10.0], SE3.identity(1, dtype=F64)))


# ----------------------------------------------------------------- hand-made cases


def test_ate_is_zero_for_a_similar_copy_and_equals_the_offset_without_alignment():
    gt = trajectory(torch.arange(30.0), SE3.exp(random_se3_tangent(30, seed=1)))
    S = Sim3.exp(torch.tensor([1.0, -2.0, 0.5, 0.3, 0.2, -0.1, 0.7], dtype=F64))
    est = trajectory(gt.timestamps, S.transform_se3(gt.T_world_cam))
    assert absolute_trajectory_error(gt, est, "sim3").translation.rmse < 1e-12
    assert absolute_trajectory_error(gt, est, "se3").translation.rmse > 0.1
    shifted = trajectory(
        gt.timestamps,
        SE3(gt.T_world_cam.data + torch.tensor([0.0, 0.0, 0.3, 0, 0, 0, 0], dtype=F64)),
    )
    result = absolute_trajectory_error(gt, shifted, "none")
    assert result.translation.rmse == pytest.approx(0.3)
    assert result.translation.max == pytest.approx(0.3)


def test_rpe_sees_drift_and_ignores_a_rigid_offset():
    gt = trajectory(torch.arange(20.0), SE3.exp(random_se3_tangent(20, seed=2)))
    moved = SE3.exp(torch.tensor([3.0, 1, 2, 0.5, -1.0, 0.3], dtype=F64)).compose(gt.T_world_cam)
    assert (
        relative_pose_error(gt, trajectory(gt.timestamps, moved), align="none").translation.max
        < 1e-12
    )
    # The trajectory jumps 0.1 m sideways at frame 10 (all later poses shifted in the world):
    # exactly one consecutive pair is off, by 0.1 m.
    bumped = gt.T_world_cam.data.clone()
    bumped[10:, :3] += torch.tensor([0.1, 0.0, 0.0], dtype=F64)
    err = relative_pose_error(gt, trajectory(gt.timestamps, SE3(bumped)), align="none")
    assert err.translation.max == pytest.approx(0.1)
    assert int((torch.tensor([err.translation.min, err.translation.median]) > 1e-9).sum()) == 0
    assert err.rotation_deg.max < 1e-6


# ------------------------------------------------------------------------ versus evo


def to_evo(traj: Trajectory):
    from evo.core.trajectory import PoseTrajectory3D

    q = traj.T_world_cam.quaternion.numpy()
    return PoseTrajectory3D(
        positions_xyz=traj.positions.numpy().copy(),
        orientations_quat_wxyz=np.concatenate([q[:, 3:], q[:, :3]], axis=1),
        timestamps=traj.timestamps.numpy().copy(),
    )


def evo_stats(
    ref: Trajectory, est: Trajectory, align: str, max_diff: float, rpe_delta: int | None = None
):
    from evo.core import metrics, sync

    r, e = sync.associate_trajectories(to_evo(ref), to_evo(est), max_diff=max_diff)
    if align != "none":
        e.align(r, correct_scale=align == "sim3", correct_only_scale=align == "scale")
    if rpe_delta is None:
        metric = metrics.APE(metrics.PoseRelation.translation_part)
    else:
        metric = metrics.RPE(
            metrics.PoseRelation.translation_part, delta=rpe_delta, delta_unit=metrics.Unit.frames
        )
    metric.process_data((r, e))
    return metric.get_all_statistics()


def load_shared_ground_truths() -> dict[str, Trajectory]:
    out: dict[str, Trajectory] = {}
    tum = shared_sequence("tum_fr3_long_office_household_17")
    out["tum"] = Trajectory.load_tum(tum / "groundtruth.txt")
    kitti = shared_sequence("kitti_odometry_06_first51")
    times = [float(x) for x in (kitti / "sequences/06/times.txt").read_text().split()]
    out["kitti"] = Trajectory.load_kitti(kitti / "poses/06.txt", timestamps=times)
    euroc = np.loadtxt(shared_sequence("euroc_v1_01_easy_first95") / "V1_01_easy_groundtruth.txt")
    wxyz = torch.as_tensor(euroc[:, 4:8])
    q = torch.cat([wxyz[:, 1:], wxyz[:, :1]], dim=1)
    out["euroc"] = trajectory(
        euroc[:, 0] * 1e-9, SE3.from_translation_quaternion(torch.as_tensor(euroc[:, 1:4]), q)
    )
    tartan = np.loadtxt(shared_sequence("tartanair_hospital_p000") / "pose_left.txt")
    t = torch.as_tensor(tartan)
    out["tartanair"] = trajectory(
        np.arange(len(tartan)) / 10.0, SE3.from_translation_quaternion(t[:, :3], t[:, 3:])
    )
    return out


def perturbed_copy(gt: Trajectory, seed: int) -> Trajectory:
    """A plausible estimate: another frame and scale, drift, noise, jittered and dropped stamps."""
    g = torch.Generator().manual_seed(seed)
    n = len(gt)
    steps = 0.01 * torch.randn(n, 6, generator=g, dtype=F64)
    drift = SE3.exp(torch.cumsum(steps, 0) * torch.tensor([1, 1, 1, 0.2, 0.2, 0.2], dtype=F64))
    S = Sim3.exp(torch.tensor([2.0, -1.0, 0.5, 0.4, -0.3, 1.2, -0.7], dtype=F64))
    T = S.transform_se3(gt.T_world_cam.compose(drift))
    keep = torch.rand(n, generator=g) > 0.2
    dt = float(torch.median(gt.timestamps[1:] - gt.timestamps[:-1]))
    jitter = 0.3 * dt * (torch.rand(n, generator=g, dtype=F64) - 0.5)
    return trajectory((gt.timestamps + jitter)[keep], T[keep])


STAT_KEYS = {
    "rmse": "rmse",
    "mean": "mean",
    "median": "median",
    "max": "max",
    "min": "min",
    "std": "std",
}


@pytest.mark.parametrize("align", ["sim3", "se3", "scale", "none"])
def test_ate_and_rpe_equal_evo_on_the_shared_ground_truths(align):
    pytest.importorskip("evo")
    for name, gt in load_shared_ground_truths().items():
        dt = float(torch.median(gt.timestamps[1:] - gt.timestamps[:-1]))
        max_diff = 0.4 * dt
        for seed in (0, 1):
            est = perturbed_copy(gt, seed)
            ours = absolute_trajectory_error(gt, est, align, max_diff=max_diff)
            theirs = evo_stats(gt, est, align, max_diff)
            for key in STAT_KEYS:
                assert getattr(ours.translation, key) == pytest.approx(theirs[key], abs=1e-6), (
                    name,
                    seed,
                    key,
                )
            for delta in (1, 5):
                ours_rpe = relative_pose_error(gt, est, delta=delta, align=align, max_diff=max_diff)
                theirs_rpe = evo_stats(gt, est, align, max_diff, rpe_delta=delta)
                for key in STAT_KEYS:
                    assert getattr(ours_rpe.translation, key) == pytest.approx(
                        theirs_rpe[key], abs=1e-6
                    ), (name, seed, delta, key)
        # The ground truth against itself: zero error.
        assert absolute_trajectory_error(gt, gt, align, max_diff=max_diff).translation.max < 1e-9


def test_ate_equals_the_evo_ape_command_on_tum_files(tmp_path):
    """The same figure as the evo_ape tool itself, reading the files we write."""
    import shutil
    import subprocess

    evo_ape = shutil.which("evo_ape")
    if evo_ape is None:
        pytest.skip("evo_ape is not installed")
    gt = load_shared_ground_truths()["tum"]
    est = perturbed_copy(gt, seed=3)
    gt.save_tum(tmp_path / "gt.txt")
    est.save_tum(tmp_path / "est.txt")
    for flags, align in ((["-as"], "sim3"), (["-a"], "se3")):
        proc = subprocess.run(
            [
                evo_ape,
                "tum",
                str(tmp_path / "gt.txt"),
                str(tmp_path / "est.txt"),
                *flags,
                "--t_max_diff",
                "0.004",
                "--no_warnings",
            ],
            capture_output=True,
            text=True,
            check=True,
            env={"MPLBACKEND": "Agg", "HOME": str(tmp_path)},
        )
        rmse = next(
            float(line.split()[1])
            for line in proc.stdout.splitlines()
            if line.strip().startswith("rmse")
        )
        ours = absolute_trajectory_error(gt, est, align, max_diff=0.004).translation.rmse
        assert ours == pytest.approx(rmse, abs=1e-6)


def test_rotation_over_window_is_zero_for_the_truth_and_the_motion_for_a_still_estimate():
    from salientvo.geometry.metrics import rotation_over_window

    xi = torch.zeros(12, 6, dtype=torch.float64)
    xi[:, 4] = torch.linspace(0, 1.1, 12)  # 0.1 rad a frame about y
    truth = Trajectory(torch.arange(12, dtype=torch.float64), SE3.exp(xi))
    exact = rotation_over_window(truth, truth, 5)
    assert exact.error_deg < 1e-9 and exact.motion_deg == pytest.approx(math.degrees(0.5))
    still = Trajectory(truth.timestamps, SE3.identity(12, dtype=torch.float64))
    assert rotation_over_window(truth, still, 5).error_deg == pytest.approx(exact.motion_deg)
