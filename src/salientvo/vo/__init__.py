"""The online odometry: patch graph, update step, policies, and the odometry itself.

``vo.graph`` (the patch graph and the rules for growing it) and ``vo.step`` (one update:
reprojection, the predictor's δ and Σ, weighted BA) are shared with training; the online
odometry (``vo.odometry``) composes them with its policies: ``vo.motion`` (pose prior),
``vo.static`` (static-start probe), ``vo.keyframes``, ``vo.retirement``, ``vo.lost`` and
``vo.anchors`` (poses of frames outside the graph).
"""

from salientvo.vo.config import (
    CPU_PRESET,
    DPVO_PRESET,
    PAPER_PRESET,
    PRESETS,
    PatchSelectionMode,
    VOConfig,
)
from salientvo.vo.factory import build_odometry
from salientvo.vo.graph import PatchGraph
from salientvo.vo.odometry import FrameResult, TrackingStatus, VisualOdometry
from salientvo.vo.step import StepResult, update_step

__all__ = [
    "CPU_PRESET",
    "DPVO_PRESET",
    "PAPER_PRESET",
    "PRESETS",
    "FrameResult",
    "PatchGraph",
    "PatchSelectionMode",
    "StepResult",
    "TrackingStatus",
    "VOConfig",
    "VisualOdometry",
    "build_odometry",
    "update_step",
]
