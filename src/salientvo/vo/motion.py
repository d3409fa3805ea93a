"""The damped constant-velocity motion model: where a new frame's camera is expected.

The last motion (the twist from the second-to-last pose to the last, in the last camera's
frame) is repeated, scaled by the time since the last frame over the last frame interval,
with its translation and rotation parts damped separately. Damping 0/0 keeps the last pose;
1/1 repeats the last motion exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch

from salientvo.geometry.lie import SE3
from salientvo.vo.graph import PatchGraph

#: twist layout of :meth:`SE3.log`: translation part first, then rotation
TRANSLATION_DOF = 3
ROTATION_DOF = 3


def check_damping(translation_damping: float, rotation_damping: float) -> None:
    """Raise ValueError unless both damping factors are in [0, 1]."""
    if not (0 <= translation_damping <= 1 and 0 <= rotation_damping <= 1):
        raise ValueError("the motion model's damping factors must be in [0, 1]")


def predict_pose(
    T_world_before: SE3,
    T_world_last: SE3,
    translation_damping: float,
    rotation_damping: float,
    time_factor: float = 1.0,
) -> SE3:
    """The predicted ``T_world_cam`` of the next frame.

    ``time_factor``: the time from the last frame to the new one over the time between the
    two previous frames (1 for a constant frame rate)."""
    xi = time_factor * T_world_before.inv().compose(T_world_last).log()
    damping = xi.new_tensor(
        [translation_damping] * TRANSLATION_DOF + [rotation_damping] * ROTATION_DOF
    )
    return T_world_last.retract(damping * xi)


def predict_next_pose(
    poses: list[torch.Tensor],
    timestamps: list[float],
    timestamp: float,
    translation_damping: float,
    rotation_damping: float,
) -> torch.Tensor:
    """The (7,) pose of a new frame at ``timestamp`` after frames with these (7,) poses and
    timestamps (at least one): the last pose after one frame, else the damped constant
    velocity of the last two, scaled for an uneven frame rate."""
    if not poses:
        raise ValueError("the motion model needs at least one pose")
    if len(poses) == 1:
        return poses[-1].clone()
    dt_prev = timestamps[-1] - timestamps[-2]
    factor = (timestamp - timestamps[-1]) / dt_prev if dt_prev > 0 else 1.0
    predicted = predict_pose(
        SE3(poses[-2]), SE3(poses[-1]), translation_damping, rotation_damping, factor
    )
    return predicted.data


class PosePrior(Protocol):
    """Where a new frame starts: its (7,) pose from the graph before it is added (with at
    least one frame). The odometry's extension point for other motion models."""

    def __call__(self, graph: PatchGraph, frame_id: int, timestamp: float) -> torch.Tensor: ...


@dataclass(frozen=True)
class DampedVelocityPrior:
    """:func:`predict_next_pose` over the graph's frames."""

    translation_damping: float
    rotation_damping: float

    def __post_init__(self) -> None:
        check_damping(self.translation_damping, self.rotation_damping)

    def __call__(self, graph: PatchGraph, frame_id: int, timestamp: float) -> torch.Tensor:
        return predict_next_pose(
            graph.poses,
            graph.timestamps,
            timestamp,
            self.translation_damping,
            self.rotation_damping,
        )
