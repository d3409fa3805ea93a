"""The pose unroll's initial poses: DPVO's identity with each added frame at a copy or the
odometry's motion model, or the disturbed ground truth."""

import math
from dataclasses import replace

import pytest
import torch

from salientvo.geometry.lie import SE3
from salientvo.train.config import PerturbedStart
from salientvo.train.recipes import MICRO_RECIPE
from salientvo.train.unroll import MEAN_INITIAL_INV_DEPTH, perturbed_start, start_added_frame
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.graph import PatchGraph
from salientvo.vo.odometry import VisualOdometry

FIRST = SE3.exp(torch.tensor([0.2, -0.4, 1.0, 0.1, 0.0, -0.2], dtype=torch.float64))
MOTION = SE3.exp(torch.tensor([0.3, -0.1, 0.8, 0.05, -0.2, 0.1], dtype=torch.float64))
SECOND = FIRST.compose(MOTION)


def _graph(poses: torch.Tensor) -> PatchGraph:
    """A graph of these (n, 7) poses at timestamps 0, 1, …, one patch per frame."""
    graph = PatchGraph(hidden_dim=0, dtype=poses.dtype)
    for i, pose in enumerate(poses):
        graph.add_frame(i, float(i), pose, torch.ones(4), torch.zeros(1, 2), torch.ones(1))
    return graph


def _poses() -> torch.Tensor:
    return torch.stack([SE3.identity(dtype=torch.float64).data, FIRST.data, SECOND.data])


UNUSED = torch.full((7,), float("nan"), dtype=torch.float64)


def test_without_damping_factors_the_new_frame_starts_at_the_previous_pose():
    assert MICRO_RECIPE.pose.translation_damping == MICRO_RECIPE.pose.rotation_damping == 0
    predicted = start_added_frame(_graph(_poses()), UNUSED, MICRO_RECIPE.pose)
    torch.testing.assert_close(predicted, SECOND.data, atol=1e-12, rtol=0)


def test_undamped_prior_repeats_the_last_motion():
    config = replace(MICRO_RECIPE.pose, translation_damping=1.0, rotation_damping=1.0)
    predicted = start_added_frame(_graph(_poses()), UNUSED, config)
    torch.testing.assert_close(predicted, SECOND.compose(MOTION).data, atol=1e-9, rtol=0)


def test_damped_prior_predicts_as_the_cpu_odometry_does():
    config = replace(
        MICRO_RECIPE.pose,
        translation_damping=CPU_PRESET.translation_damping,
        rotation_damping=CPU_PRESET.rotation_damping,
    )
    vo = VisualOdometry(predictor=None, config=CPU_PRESET)  # the motion model needs no network
    vo.graph = _graph(_poses()[1:].to(torch.float32))
    expected = vo.predicted_pose(2, 2.0)
    predicted = start_added_frame(_graph(_poses()[1:]), UNUSED, config)
    torch.testing.assert_close(predicted.float(), expected, atol=1e-6, rtol=0)


FX_FEATURE = 40.0


def _trajectory(n: int) -> SE3:
    xi = torch.zeros(n, 6, dtype=torch.float64)
    xi[:, 2] = torch.linspace(0.0, 3.0, n)  # forward 3 m in all
    xi[:, 4] = torch.linspace(0.0, 0.6, n)  # turning 0.6 rad in all
    return FIRST.compose(SE3.exp(xi))  # not starting at the origin


def test_undisturbed_start_is_the_truth_relative_to_the_first_frame_in_its_units():
    T = _trajectory(6)
    start = perturbed_start(T, FX_FEATURE, PerturbedStart(0.0, 0.0, 2.0), torch.Generator())
    relative = SE3(T.data[:1]).inv().compose(T)
    torch.testing.assert_close(start.quaternion, relative.quaternion, atol=1e-12, rtol=0)
    # One mean step gives 2 feature pixels at the mean initial inverse depth.
    unit = 2.0 / (FX_FEATURE * MEAN_INITIAL_INV_DEPTH)
    t = start.translation
    assert float((t[1:] - t[:-1]).norm(dim=-1).mean()) == pytest.approx(unit, rel=1e-12)
    step = float((relative.translation[1:] - relative.translation[:-1]).norm(dim=-1).mean())
    torch.testing.assert_close(t, relative.translation * unit / step, atol=1e-12, rtol=0)


def test_each_later_frame_is_disturbed_by_the_stated_noise():
    T = _trajectory(4000)
    config = PerturbedStart(rotation_noise_deg=2.0, translation_noise_steps=0.5)
    start = perturbed_start(T, FX_FEATURE, config, torch.Generator().manual_seed(3))
    clean = perturbed_start(
        T,
        FX_FEATURE,
        replace(config, rotation_noise_deg=0.0, translation_noise_steps=0.0),
        torch.Generator(),
    )
    xi = clean.inv().compose(start).log()
    torch.testing.assert_close(start.data[0], SE3.identity(dtype=torch.float64).data)
    unit = config.step_parallax_px / (FX_FEATURE * MEAN_INITIAL_INV_DEPTH)
    rho_std = xi[1:, :3].std(0) / unit
    phi_std = torch.rad2deg(xi[1:, 3:].std(0))
    torch.testing.assert_close(
        rho_std, torch.full((3,), 0.5, dtype=torch.float64), rtol=0.06, atol=0
    )
    torch.testing.assert_close(
        phi_std, torch.full((3,), 2.0, dtype=torch.float64), rtol=0.06, atol=0
    )
    assert float(xi[1:].mean(0).abs().max()) < 0.1 * math.radians(2.0)


def _noise_scale(config: PerturbedStart, seed: int, frames: int = 400) -> float:
    """The clip's rotation noise, as a multiple of the configured σ."""
    T = _trajectory(frames)
    start = perturbed_start(T, FX_FEATURE, config, torch.Generator().manual_seed(seed))
    clean = perturbed_start(T, FX_FEATURE, PerturbedStart(0.0, 0.0), torch.Generator())
    xi = clean.inv().compose(start).log()
    return float(torch.rad2deg(xi[1:, 3:].std()) / config.rotation_noise_deg)


def test_a_fixed_noise_scale_multiplies_the_noise():
    assert _noise_scale(PerturbedStart(), 5) == pytest.approx(1.0, rel=0.08)
    assert _noise_scale(PerturbedStart(noise_scale=(0.25, 0.25)), 5) == pytest.approx(
        0.25, rel=0.08
    )


def test_a_noise_scale_range_draws_one_factor_per_clip():
    config = PerturbedStart(noise_scale=(0.0, 1.0))
    scales = [_noise_scale(config, seed) for seed in range(40)]
    assert min(scales) < 0.15 and max(scales) > 0.85  # clips near the truth and far from it
    assert max(scales) < 1.1
    # One factor per clip: within a clip the frames share it (halves of a clip agree).
    T = _trajectory(800)
    start = perturbed_start(T, FX_FEATURE, config, torch.Generator().manual_seed(7))
    clean = perturbed_start(T, FX_FEATURE, PerturbedStart(0.0, 0.0), torch.Generator())
    phi = clean.inv().compose(start).log()[1:, 3:]
    first, second = float(phi[:400].std()), float(phi[400:].std())
    assert first == pytest.approx(second, rel=0.15)


def test_disturbed_start_settings_are_checked():
    with pytest.raises(ValueError, match="non-negative"):
        PerturbedStart(rotation_noise_deg=-1.0)
    with pytest.raises(ValueError, match="positive"):
        PerturbedStart(step_parallax_px=0.0)
    with pytest.raises(ValueError, match="noise_scale"):
        PerturbedStart(noise_scale=(1.0, 0.5))
    with pytest.raises(ValueError, match="noise_scale"):
        PerturbedStart(noise_scale=(-0.1, 1.0))


def _disturbed_clip_start() -> torch.Tensor:
    T = _trajectory(5)
    return perturbed_start(T, FX_FEATURE, PerturbedStart(), torch.Generator().manual_seed(1)).data


def test_an_added_frame_keeps_its_disturbed_start():
    poses = _disturbed_clip_start()
    config = replace(MICRO_RECIPE.pose, start=PerturbedStart())
    started = start_added_frame(_graph(poses[:3]), poses[3], config)
    torch.testing.assert_close(started, poses[3], atol=0, rtol=0)


def test_a_tracked_added_frame_starts_at_the_motion_model_prediction():
    poses = _disturbed_clip_start()
    start = PerturbedStart(added_frames_from_motion_model=True)
    config = replace(MICRO_RECIPE.pose, start=start, translation_damping=0.9, rotation_damping=0.5)
    started = start_added_frame(_graph(poses[:3]), poses[3], config)
    expected = SE3(poses[2]).retract(
        torch.tensor([0.9] * 3 + [0.5] * 3, dtype=poses.dtype)
        * SE3(poses[1]).inv().compose(SE3(poses[2])).log()
    )
    torch.testing.assert_close(started, expected.data, atol=1e-12, rtol=0)
    assert not torch.equal(started, poses[3])


def test_from_the_identity_an_added_frame_starts_at_the_motion_model_prediction():
    started = start_added_frame(_graph(_poses()), UNUSED, MICRO_RECIPE.pose)  # the last pose
    torch.testing.assert_close(started, SECOND.data, atol=1e-12, rtol=0)
