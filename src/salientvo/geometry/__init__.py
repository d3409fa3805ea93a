"""Geometry: Lie groups, the pinhole camera, reprojection, alignment, trajectories, metrics."""

from salientvo.geometry.align import Alignment, AlignmentError, align_positions, umeyama
from salientvo.geometry.camera import check_intrinsics, project, unproject
from salientvo.geometry.lie import SE3, Sim3
from salientvo.geometry.metrics import (
    ATEResult,
    RPEResult,
    absolute_trajectory_error,
    associate,
    relative_pose_error,
)
from salientvo.geometry.reprojection import Edges, relative_pose, reproject, reproject_patches
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError

__all__ = [
    "SE3",
    "ATEResult",
    "Alignment",
    "AlignmentError",
    "Edges",
    "RPEResult",
    "Sim3",
    "Trajectory",
    "TrajectoryFormatError",
    "absolute_trajectory_error",
    "align_positions",
    "associate",
    "check_intrinsics",
    "project",
    "relative_pose",
    "relative_pose_error",
    "reproject",
    "reproject_patches",
    "umeyama",
    "unproject",
]
