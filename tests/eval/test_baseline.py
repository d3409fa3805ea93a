"""The constant-pose baseline, the scoring of coincident estimates, and what the runner
hands the odometry (frames after the protocol's transform, every stride-th frame)."""

import json
from dataclasses import dataclass, replace

import numpy as np
import pytest
import torch

from salientvo.data.sequence import Calibration
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.eval import run
from salientvo.eval.config import CONFIG_FILE, RESOLVED_KEY, EvalConfig, Method
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark
from salientvo.eval.score import TrialAlignment, trajectory_errors
from salientvo.geometry.lie import SE3
from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory
from salientvo.nn.precision import Precision
from salientvo.vo.config import PatchSelectionMode
from salientvo.vo.odometry import FrameResult, TrackingStatus


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "walk"
    render_sequence(SynthConfig(frames=12, seed=3, width=96, height=72), root)
    return read_tartanair(root)


def random_trajectory(n: int, seed: int, scale: float = 1.0) -> Trajectory:
    g = torch.Generator().manual_seed(seed)
    xi = torch.randn(n, 6, generator=g, dtype=torch.float64) * scale
    return Trajectory(torch.arange(n, dtype=torch.float64), SE3.exp(xi))


def spread_rms(positions: np.ndarray) -> float:
    return float(np.sqrt(((positions - positions.mean(0)) ** 2).sum(1).mean()))


def test_coincident_limit_is_the_ground_truth_spread_and_bounds_every_estimate():
    gt = random_trajectory(40, seed=1)
    constant = Trajectory(gt.timestamps, SE3.identity(40, dtype=torch.float64))
    errors = trajectory_errors(gt, constant, 0.01, with_rpe=True)
    limit, rpe = errors.ate_m, errors.rpe_translation_m
    assert errors.alignment is TrialAlignment.COINCIDENT_LIMIT
    assert limit == pytest.approx(spread_rms(gt.positions.numpy()), rel=1e-12)
    # No motion against the ground truth's relative motions (consecutive pairs).
    steps = np.linalg.norm(np.diff(gt.positions.numpy(), axis=0), axis=1)
    assert rpe == pytest.approx(float(np.sqrt((steps**2).mean())), rel=1e-9)
    for seed in range(2, 7):
        est = random_trajectory(40, seed=seed)
        ate = absolute_trajectory_error(gt, est, "sim3", max_diff=0.01).translation.rmse
        assert ate <= limit + 1e-12
    # Nearly coincident positions, uncorrelated with the ground truth, approach the limit.
    tiny = random_trajectory(40, seed=9, scale=1e-6)
    near = absolute_trajectory_error(gt, tiny, "sim3", max_diff=0.01).translation.rmse
    assert 0.8 * limit < near <= limit


def test_constant_pose_baseline_is_scored_like_any_method(sequence, tmp_path):
    config = EvalConfig(method=Method.CONSTANT_POSE.value, trials=2)
    run_benchmark([sequence], config, tmp_path)
    est = Trajectory.load_tum(tmp_path / "walk" / "trial_1.txt")
    assert len(est) == len(sequence)
    assert torch.equal(est.T_world_cam.data, SE3.identity(len(sequence), dtype=torch.float64).data)
    (score,) = score_and_report(tmp_path)
    gt = sequence.ground_truth.positions.numpy()
    assert [t.ate_m for t in score.trials] == pytest.approx([spread_rms(gt)] * 2, rel=1e-9)
    assert all(t.alignment is TrialAlignment.COINCIDENT_LIMIT for t in score.trials)
    assert score.trials[0].posed_fraction == 1.0
    table = (tmp_path / "results.md").read_text()
    assert f"| walk | {spread_rms(gt):.3f}‡ |" in table and "Method constant-pose" in table
    assert (tmp_path / "walk.png").is_file()
    csv = (tmp_path / "results.csv").read_text().splitlines()[1]
    assert csv.startswith(f"walk,{spread_rms(gt):.3f},") and "‡" not in csv


def test_the_odometry_never_scores_worse_than_the_constant_pose(sequence, tmp_path):
    run_benchmark([sequence], EvalConfig(), tmp_path / "odometry")
    run_benchmark([sequence], EvalConfig(method=Method.CONSTANT_POSE.value), tmp_path / "constant")
    (odometry,) = score_and_report(tmp_path / "odometry")
    (constant,) = score_and_report(tmp_path / "constant")
    assert odometry.trials[0].status == "ok"
    assert odometry.ate_mean <= constant.ate_mean + 1e-9


@dataclass
class RecordingOdometry:
    frames: list

    def track(self, image, timestamp, K):
        self.frames.append((tuple(image.shape), timestamp, K.clone()))
        return FrameResult(len(self.frames) - 1, timestamp, SE3.identity(), TrackingStatus.TRACKING)

    def finish(self):
        stamps = torch.tensor([f[1] for f in self.frames], dtype=torch.float64)
        return Trajectory(stamps, SE3.identity(len(stamps), dtype=torch.float64))


def test_the_odometry_gets_transformed_frames_every_stride_th_frame(
    sequence, tmp_path, monkeypatch
):
    recorded, configs = [], []

    def fake_build(vo_config, weights, **_kwargs):
        configs.append(vo_config)
        setup = {"odometry": RecordingOdometry(recorded), "training_size": (320, 240)}
        return type("Setup", (), setup)()

    monkeypatch.setattr(run, "build_odometry", fake_build)
    calibration = Calibration(80.0, 81.0, 47.5, 35.5)
    seq = replace(sequence, calibration=calibration)
    config = EvalConfig(stride=3, resize=(352, 256), crop=(16, 8), nms_radius=1, removal_window=18)
    record = run.run_sequence(seq, config, trial=1, folder=tmp_path)
    assert record.status == "ok" and record.frames == 4
    assert [f[1] for f in recorded] == [0.0, 3.0, 6.0, 9.0]
    assert {f[0] for f in recorded} == {(3, 240, 320)}
    sx, sy = 352 / 96, 256 / 72
    want = [80.0 * sx, 81.0 * sy, (47.5 + 0.5) * sx - 0.5 - 16, (35.5 + 0.5) * sy - 0.5 - 8]
    torch.testing.assert_close(recorded[0][2], torch.tensor(want))  # the split's, not auto
    (vo,) = configs
    assert (vo.nms_radius, vo.removal_window, vo.seed) == (1, 18, 1)


def test_configs_read_back_and_older_files_get_defaults():
    config = EvalConfig(split="paper", resize=(352, 256), crop=(16, 8), nms_radius=1)
    data = json.loads(json.dumps(config.to_dict()))
    assert EvalConfig.from_dict(data) == config
    assert data["resolved"]["vo_config_trial_0"]["nms_radius"] == 1
    old = {"preset": "cpu", "weights": None, "trials": 1, "stride": 1, "seed": 0}
    assert EvalConfig.from_dict(old) == EvalConfig()
    with pytest.raises(ValueError, match="fly"):
        EvalConfig(method="fly")
    # The choices are stored as their strings and read back as the enums.
    chosen = EvalConfig(method="constant-pose", selection="random", precision="bfloat16")
    stored = json.loads(json.dumps(chosen.to_dict()))
    assert (stored["method"], stored["selection"], stored["precision"]) == (
        "constant-pose",
        "random",
        "bfloat16",
    )
    back = EvalConfig.from_dict(stored)
    assert back == chosen and back.method is Method.CONSTANT_POSE
    assert back.selection is PatchSelectionMode.RANDOM and back.precision is Precision.BFLOAT16


def test_results_of_another_resolved_preset_are_not_resumed(tmp_path):
    config = EvalConfig(preset="cpu")
    run_benchmark([], config, tmp_path)  # writes the configuration file only
    run_benchmark([], config, tmp_path)  # the same settings resume
    path = tmp_path / CONFIG_FILE
    stored = json.loads(path.read_text())
    # The same preset name, resolved by another version of the preset:
    stored[RESOLVED_KEY]["vo_config_trial_0"]["translation_damping"] = 0.5
    path.write_text(json.dumps(stored))
    with pytest.raises(FileExistsError, match="another configuration"):
        run_benchmark([], config, tmp_path)
    # An older file without the resolved settings is judged by its settings.
    del stored[RESOLVED_KEY]
    path.write_text(json.dumps(stored))
    run_benchmark([], config, tmp_path)
    with pytest.raises(FileExistsError, match="another configuration"):
        run_benchmark([], replace(config, trials=2), tmp_path)


def test_graph_overrides_reach_the_odometry_and_bad_ones_are_refused():
    vo = EvalConfig(patch_lifetime=3, keyframe_index=1, image_margin_px=0.0).vo_config(trial=2)
    assert (vo.patch_lifetime, vo.keyframe_index, vo.ba.image_margin_px, vo.seed) == (3, 1, 0.0, 2)
    default = EvalConfig().vo_config()
    assert default == replace(
        vo,
        patch_lifetime=default.patch_lifetime,
        keyframe_index=default.keyframe_index,
        ba=default.ba,
        seed=0,
    )
    with pytest.raises(ValueError, match="patch_lifetime"):
        EvalConfig(patch_lifetime=0)
    with pytest.raises(ValueError, match="at least keyframe_index"):
        EvalConfig(patch_lifetime=3)  # the CPU preset's keyframe index is 4
    with pytest.raises(ValueError, match="image_margin"):
        EvalConfig(image_margin_px=-1.0)
