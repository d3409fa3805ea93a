"""The pose unroll's initial pose for a frame it adds: DPVO's copy, or the odometry's
motion model."""

from dataclasses import replace

import torch

from salientvo.geometry.lie import SE3
from salientvo.train.config import MICRO_RECIPE, SMALL_PRIOR_RECIPE
from salientvo.train.unroll import new_frame_pose
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.odometry import VisualOdometry

FIRST = SE3.exp(torch.tensor([0.2, -0.4, 1.0, 0.1, 0.0, -0.2], dtype=torch.float64))
MOTION = SE3.exp(torch.tensor([0.3, -0.1, 0.8, 0.05, -0.2, 0.1], dtype=torch.float64))
SECOND = FIRST.compose(MOTION)


def _poses() -> SE3:
    return SE3(torch.stack([SE3.identity(dtype=torch.float64).data, FIRST.data, SECOND.data]))


def test_without_damping_factors_the_new_frame_starts_at_the_previous_pose():
    assert MICRO_RECIPE.pose.translation_damping == MICRO_RECIPE.pose.rotation_damping == 0
    predicted = new_frame_pose(_poses(), MICRO_RECIPE.pose)
    torch.testing.assert_close(predicted.data, SECOND.data, atol=1e-12, rtol=0)


def test_undamped_prior_repeats_the_last_motion():
    config = replace(MICRO_RECIPE.pose, translation_damping=1.0, rotation_damping=1.0)
    predicted = new_frame_pose(_poses(), config)
    torch.testing.assert_close(predicted.data, SECOND.compose(MOTION).data, atol=1e-9, rtol=0)


def test_small_prior_recipe_predicts_as_the_cpu_odometry_does():
    config = SMALL_PRIOR_RECIPE.pose
    assert (config.translation_damping, config.rotation_damping) == (
        CPU_PRESET.translation_damping,
        CPU_PRESET.rotation_damping,
    )
    vo = VisualOdometry(predictor=None, config=CPU_PRESET)  # the motion model needs no network
    vo.graph.poses.extend([FIRST.data, SECOND.data])
    vo.graph.timestamps.extend([0.0, 0.1])
    vo.graph.frame_ids.extend([0, 1])
    expected = vo._predicted_pose(0.2)
    torch.testing.assert_close(new_frame_pose(_poses(), config).data, expected, atol=1e-9, rtol=0)
