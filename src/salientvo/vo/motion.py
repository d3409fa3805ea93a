"""The damped constant-velocity motion model: where a new frame's camera is expected.

The last motion (the twist from the second-to-last pose to the last, in the last camera's
frame) is repeated, scaled by the time since the last frame over the last frame interval,
with its translation and rotation parts damped separately. Damping 0/0 keeps the last pose;
1/1 repeats the last motion exactly.
"""

from __future__ import annotations

from salientvo.geometry.lie import SE3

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
