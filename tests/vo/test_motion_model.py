"""The damped constant-velocity motion model, on poses with a known answer."""

from dataclasses import replace

import pytest
import torch

from salientvo.geometry.lie import SE3
from salientvo.vo.config import CPU_PRESET, PAPER_PRESET, VOConfig
from salientvo.vo.odometry import VisualOdometry


def _predict(config: VOConfig, T_world_cam: list[SE3], timestamps: list[float], t: float) -> SE3:
    vo = VisualOdometry(predictor=None, config=config)  # the motion model needs no network
    vo.graph.poses.extend(T.data.to(torch.float32) for T in T_world_cam)
    vo.graph.timestamps.extend(timestamps)
    vo.graph.frame_ids.extend(range(len(timestamps)))
    return SE3(vo.predicted_pose(len(timestamps), t))


def _pose(translation, axis_angle) -> SE3:
    xi = torch.tensor([*translation, *axis_angle], dtype=torch.float64)
    return SE3.exp(xi)


MOTION = _pose([0.3, -0.1, 0.8], [0.05, -0.2, 0.1])


def test_undamped_prediction_repeats_the_last_motion():
    T2 = _pose([1.0, 2.0, 0.5], [0.1, 0.2, -0.3])
    T1 = T2.compose(MOTION)
    config = replace(PAPER_PRESET, translation_damping=1.0, rotation_damping=1.0)
    predicted = _predict(config, [T2, T1], [0.0, 0.1], 0.2)
    expected = T1.compose(MOTION)
    torch.testing.assert_close(predicted.data, expected.data.float(), atol=1e-5, rtol=0)


def test_damping_scales_each_part_of_the_twist():
    T2 = SE3.identity(dtype=torch.float64)
    xi = MOTION.log()
    config = replace(PAPER_PRESET, translation_damping=0.9, rotation_damping=0.25)
    # Twice the time since the last frame: twice the last twist, then damped per part.
    predicted = _predict(config, [T2, MOTION], [0.0, 0.1], 0.3)
    step = torch.cat([0.9 * 2 * xi[:3], 0.25 * 2 * xi[3:]])
    torch.testing.assert_close(
        predicted.data, MOTION.compose(SE3.exp(step)).data.float(), atol=1e-5, rtol=0
    )


def test_fully_damped_prediction_stays_at_the_last_pose():
    config = replace(CPU_PRESET, translation_damping=0.0, rotation_damping=0.0)
    predicted = _predict(config, [SE3.identity(dtype=torch.float64), MOTION], [0.0, 0.1], 0.2)
    torch.testing.assert_close(predicted.data, MOTION.data.float(), atol=1e-6, rtol=0)


@pytest.mark.parametrize("field", ["translation_damping", "rotation_damping"])
def test_damping_outside_zero_one_is_refused(field):
    with pytest.raises(ValueError, match="damping"):
        replace(PAPER_PRESET, **{field: 1.5})
