"""The odometry's geometry, isolated from the network: with a flow oracle in place of the
network (true reprojections, Σ = 1, Σ = 0 where occluded), the patch graph, keyframes,
motion model and bundle adjustment must recover synthetic trajectories."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from salientvo.data.sequence import ImageSequence
from salientvo.data.synthetic.effects import LIGHTS_PRESET
from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.eval.oracle import FlowOracle
from salientvo.geometry.lie import SE3
from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.odometry import TrackingStatus, VisualOdometry

#: the bar: ATE (Sim(3)-aligned) below this fraction of the path length
ATE_FRACTION = 0.005
FRAMES = 100


def run(seq: ImageSequence, config=CPU_PRESET):
    vo = VisualOdometry(FlowOracle(seq, config.patches_per_frame), config)
    K = torch.tensor(seq.calibration.intrinsics)
    results = [
        vo.track(torch.from_numpy(seq.image(i)).permute(2, 0, 1), float(seq.timestamps[i]), K)
        for i in range(len(seq))
    ]
    return vo, results, vo.finish()


def render(tmp_path, scene, kind, effects=None, seed=5):
    config = SynthConfig(
        frames=FRAMES, seed=seed, scene=scene, motion=MotionConfig(kind=kind), width=320, height=240
    )
    if effects is not None:
        config = replace(config, effects=effects)
    render_sequence(config, tmp_path / "seq")
    return read_tartanair(tmp_path / "seq")


@pytest.mark.parametrize(
    ("scene", "kind", "effects"),
    [
        (SceneFamily.ROOM, MotionKind.WALK, None),
        (SceneFamily.STREET, MotionKind.DRIVING, None),
        (SceneFamily.CORRIDOR, MotionKind.HANDHELD, LIGHTS_PRESET),
    ],
)
def test_recovers_synthetic_trajectories(tmp_path, scene, kind, effects):
    seq = render(tmp_path, scene, kind, effects)
    vo, results, traj = run(seq)
    assert len(traj) == FRAMES and bool(torch.isfinite(traj.T_world_cam.data).all())
    ate = absolute_trajectory_error(seq.ground_truth, traj, "sim3").translation.rmse
    length = seq.ground_truth.path_length()
    assert ate < ATE_FRACTION * length, f"ATE {ate:.4f} m over {length:.1f} m"
    assert results[-1].status is TrackingStatus.TRACKING
    # The first pose is the identity (the trajectory's origin and orientation).
    torch.testing.assert_close(traj.T_world_cam.data[0], SE3.identity(dtype=torch.float64).data)
    # The graph stays bounded by the removal window.
    assert len(vo.graph) <= CPU_PRESET.removal_window + CPU_PRESET.keyframe_index + 2


def test_a_short_lifetime_graph_recovers_a_trajectory_with_its_keyframe_index(tmp_path):
    # Lifetime 4 with the preset's keyframe index (4) leaves the newest frames without edges
    # to the last kept frame while the keyframe test removes frame after frame (4 % of the
    # path on this sequence, docs/experiments/keyframe-connectivity.md); with keyframe
    # index 2 the graph stays linked and the geometry is as exact as the preset's.
    seq = render(tmp_path, SceneFamily.CORRIDOR, MotionKind.FORWARD)
    config = replace(CPU_PRESET, patch_lifetime=4, keyframe_index=2)
    _, results, traj = run(seq, config)
    ate = absolute_trajectory_error(seq.ground_truth, traj, "sim3").translation.rmse
    length = seq.ground_truth.path_length()
    assert ate < ATE_FRACTION * length, f"ATE {ate:.4f} m over {length:.1f} m"
    assert results[-1].status is TrackingStatus.TRACKING


def test_a_static_start_waits_for_motion(tmp_path):
    moving = render(tmp_path, SceneFamily.ROOM, MotionKind.WALK)
    still = 10
    order = [0] * still + list(range(FRAMES - still))
    T = moving.ground_truth.T_world_cam[torch.tensor(order)]
    seq = ImageSequence(
        name="static-start",
        image_paths=tuple(moving.image_paths[i] for i in order),
        timestamps=np.arange(len(order), dtype=np.float64),
        calibration=moving.calibration,
        ground_truth=Trajectory(torch.arange(len(order), dtype=torch.float64), T),
        depth_paths=tuple(moving.depth_paths[i] for i in order),
    )
    _, results, traj = run(seq)
    statuses = [r.status for r in results[:still]]
    assert statuses[0] is TrackingStatus.INITIALISING
    assert all(s is TrackingStatus.STATIC for s in statuses[1:still])
    # The static frames get the first frame's pose (the identity), not a failure.
    for k in range(still):
        torch.testing.assert_close(
            traj.T_world_cam.data[k], traj.T_world_cam.data[0], atol=1e-6, rtol=0
        )
    ate = absolute_trajectory_error(seq.ground_truth, traj, "sim3").translation.rmse
    assert ate < ATE_FRACTION * seq.ground_truth.path_length()


def test_same_input_gives_a_bit_identical_trajectory(tmp_path):
    seq = render(tmp_path, SceneFamily.ROOM, MotionKind.WALK, seed=8)
    seq = replace(
        seq,
        image_paths=seq.image_paths[:40],
        depth_paths=seq.depth_paths[:40],
        timestamps=seq.timestamps[:40],
        ground_truth=seq.ground_truth.subset(list(range(40))),
    )
    _, _, a = run(seq)
    _, _, b = run(seq)
    assert torch.equal(a.T_world_cam.data, b.T_world_cam.data)


class BlackoutOracle(FlowOracle):
    """No confident flow into the frames of a stretch (as if the lights went out)."""

    def __init__(self, sequence, num_patches, dark: range) -> None:
        super().__init__(sequence, num_patches)
        self.dark = dark

    def predict(self, request):
        out = super().predict(request)
        ids = torch.tensor(request.frame_ids)[request.target]
        dark = torch.tensor([int(i) in self.dark for i in ids])
        out.weight[dark] = 0.0
        return out


def test_lost_frames_are_reported_and_tracking_restarts(tmp_path):
    seq = render(tmp_path, SceneFamily.ROOM, MotionKind.WALK)
    dark = range(40, 50)
    vo = VisualOdometry(BlackoutOracle(seq, CPU_PRESET.patches_per_frame, dark), CPU_PRESET)
    K = torch.tensor(seq.calibration.intrinsics)
    statuses = [
        vo.track(
            torch.from_numpy(seq.image(i)).permute(2, 0, 1), float(seq.timestamps[i]), K
        ).status
        for i in range(len(seq))
    ]
    assert statuses[39] is TrackingStatus.TRACKING
    lost = [i for i, s in enumerate(statuses) if s is TrackingStatus.LOST]
    assert lost[: CPU_PRESET.lost_frames_to_reset] == list(
        range(40, 40 + CPU_PRESET.lost_frames_to_reset)
    )
    assert TrackingStatus.REINITIALISED in statuses[45:]
    assert statuses[-1] is TrackingStatus.TRACKING
    traj = vo.finish()
    assert len(traj) == FRAMES and bool(torch.isfinite(traj.T_world_cam.data).all())
    # Frames that had left the optimisation window before the blackout keep exact poses.
    settled = range(40 - CPU_PRESET.removal_window)
    before = absolute_trajectory_error(
        seq.ground_truth.subset(settled), traj.subset(settled), "sim3"
    )
    assert before.translation.rmse < ATE_FRACTION * seq.ground_truth.subset(settled).path_length()


def test_an_evaluation_run_records_its_lost_frames_and_restarts(tmp_path, monkeypatch):
    import json

    from salientvo.eval import run as eval_run
    from salientvo.eval.config import EvalConfig
    from salientvo.vo.factory import OdometrySetup

    seq = render(tmp_path, SceneFamily.ROOM, MotionKind.WALK)
    dark = range(40, 50)
    tracked: list[TrackingStatus] = []

    class Recording(VisualOdometry):
        def track(self, *args, **kwargs):
            result = super().track(*args, **kwargs)
            tracked.append(result.status)
            return result

    def blackout(config, trial, writer):
        vo = Recording(BlackoutOracle(seq, CPU_PRESET.patches_per_frame, dark), CPU_PRESET)
        return OdometrySetup(vo, "blackout oracle", random_weights=False)

    monkeypatch.setattr(eval_run, "_odometry", blackout)
    record = eval_run.run_sequence(seq, EvalConfig(), 0, tmp_path / "out")
    assert record.status == "ok" and record.frames == len(seq) == len(tracked)
    lost = tracked.count(TrackingStatus.LOST)
    assert lost >= CPU_PRESET.lost_frames_to_reset and record.lost_frames == lost
    assert record.restarts == tracked.count(TrackingStatus.REINITIALISED) >= 1
    stored = json.loads((tmp_path / "out" / "trial_0.json").read_text())
    assert stored["lost_frames"] == lost and stored["restarts"] == record.restarts


def test_patch_confidence_reports_the_last_updates_weights(tmp_path):
    config = SynthConfig(frames=16, seed=3, width=160, height=120, supersample=1)
    render_sequence(config, tmp_path / "seq")
    seq = read_tartanair(tmp_path / "seq")
    vo, _, _ = run(seq)
    picture = vo.patch_confidence(-5)
    M = CPU_PRESET.patches_per_frame
    assert picture.centres.shape == (M, 2) and picture.confidence.shape == (M,)
    # The oracle's Σ is 1 where the patch is visible in the target, 0 where it is not.
    seen = picture.confidence[torch.isfinite(picture.confidence)]
    assert seen.numel() > M // 2 and bool(((seen >= 0) & (seen <= 1)).all())
    assert float(seen.max()) > 0.5  # most targets of a patch see it
    assert picture.centres.min() >= 0 and picture.centres[:, 0].max() < 160
    with pytest.raises(IndexError):
        vo.patch_confidence(100)


class TimidOracle(BlackoutOracle):
    """The blackout oracle with every confidence scaled far below the absolute lost bound:
    a network calibrated lower than the shipped one."""

    SCALE = 0.04

    def predict(self, request):
        out = super().predict(request)
        out.weight.mul_(self.SCALE)
        return out


def test_a_low_confidence_everywhere_is_not_lost_but_a_drop_in_it_is(tmp_path):
    seq = render(tmp_path, SceneFamily.ROOM, MotionKind.WALK)
    assert CPU_PRESET.lost_confidence > TimidOracle.SCALE
    K = torch.tensor(seq.calibration.intrinsics)

    def statuses(dark: range) -> list[TrackingStatus]:
        vo = VisualOdometry(TimidOracle(seq, CPU_PRESET.patches_per_frame, dark), CPU_PRESET)
        image = lambda i: torch.from_numpy(seq.image(i)).permute(2, 0, 1)  # noqa: E731
        return [vo.track(image(i), float(seq.timestamps[i]), K).status for i in range(len(seq))]

    steady = statuses(range(0))
    assert TrackingStatus.LOST not in steady and steady[-1] is TrackingStatus.TRACKING
    dark = range(40, 50)
    dimmed = statuses(dark)
    assert dimmed[39] is TrackingStatus.TRACKING and dimmed[40] is TrackingStatus.LOST
    assert TrackingStatus.REINITIALISED in dimmed[45:]


def test_poses_are_final_once_they_leave_the_optimisation_window(tmp_path):
    """Each frame's pose is reported once, equal to its pose at the end. After every
    tracked frame, the graph frames before the optimisation window have been reported, and
    so has every frame anchored to reported frames only (removed keyframes, static frames)."""
    seq = render(tmp_path, SceneFamily.ROOM, MotionKind.WALK)
    reported: dict[int, torch.Tensor] = {}

    def on_final(frame: int, _t: float, pose: SE3) -> None:
        assert frame not in reported, f"frame {frame} reported twice"
        reported[frame] = pose.data.clone()

    config = CPU_PRESET
    vo = VisualOdometry(FlowOracle(seq, config.patches_per_frame), config, on_final)
    K = torch.tensor(seq.calibration.intrinsics)
    late = []
    for i in range(len(seq)):
        image = torch.from_numpy(seq.image(i)).permute(2, 0, 1)
        status = vo.track(image, float(seq.timestamps[i]), K).status
        if status is not TrackingStatus.TRACKING:
            continue
        g = vo.graph
        fixed = g.frame_ids[: len(g) - config.optimization_window]
        late += [(i, f) for f in fixed if f not in reported]
        for f, anchor in vo.anchors.anchors.items():
            if f not in reported and all(d in reported for d in anchor.dependencies()):
                late.append((i, f))
    assert not late, f"(frame tracked, frame not yet reported): {late[:5]}"
    # by the last frame, all but the frames that depend on the window's are final
    assert len(reported) >= FRAMES - 25, len(reported)
    traj = vo.finish()
    # every reported pose is the one the trajectory ends with, bit for bit
    for frame, pose in reported.items():
        assert torch.equal(pose.to(traj.T_world_cam.data.dtype), traj.T_world_cam.data[frame])
