"""Microsoft 7-Scenes: ``frame-NNNNNN.color.jpg`` (or ``.png``), ``frame-NNNNNN.pose.txt``
(a 4×4 camera-to-world matrix, metres) and ``camera-intrinsics.txt`` (the 3×3 K).

The dataset publishes no timestamps: frames are ordered by their number and stamped
``number / SEVENSCENES_FPS`` (its Kinect ran at 30 Hz). A frame whose pose file is missing
or holds non-finite values (the dataset marks tracking failures so) has no ground truth;
the ground truth holds the frames that have one, at their frame's timestamp. A pose whose
rotation is not one (not orthonormal with determinant 1) is an error naming its file.
Without ``camera-intrinsics.txt`` the published approximation of the colour camera is used
(fx = fy = 585, cx = 320, cy = 240); no distortion is given.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import torch

from salientvo.data.sequence import Calibration, DatasetFormatError, ImageSequence
from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory

#: frames per second of the dataset's Kinect (frame timestamps are number / this)
SEVENSCENES_FPS = 30.0
INTRINSICS_FILE = "camera-intrinsics.txt"
#: the colour camera's published approximation, used when the intrinsics file is absent
DEFAULT_CALIBRATION = Calibration(585.0, 585.0, 320.0, 240.0)
#: largest deviation of RᵀR from the identity (and of det R from 1) accepted in a pose
ROTATION_TOLERANCE = 1e-3
_FRAME = re.compile(r"frame-(\d+)\.color\.(?:jpg|png)$")


def is_sevenscenes_sequence(path: Path) -> bool:
    return any(_FRAME.match(p.name) for p in path.glob("frame-*.color.*"))


def _read_matrix(path: Path, shape: tuple[int, int]) -> np.ndarray:
    try:
        values = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        message = f"{path}: cannot read a {shape[0]}×{shape[1]} matrix: {exc}"
        raise DatasetFormatError(message) from None
    if values.shape != shape:
        raise DatasetFormatError(
            f"{path}: expected a {shape[0]}×{shape[1]} matrix, got {values.shape[0]}×"
            f"{values.shape[1] if values.ndim > 1 else 1}"
        )
    return values


def read_intrinsics(path: Path) -> Calibration:
    K = _read_matrix(path, (3, 3))
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DatasetFormatError(f"{path}: not a camera matrix (fx, fy must be positive)")
    return Calibration(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))


def read_pose(path: Path) -> np.ndarray | None:
    """The 4×4 camera-to-world pose, or None for a tracking failure (non-finite values)."""
    M = _read_matrix(path, (4, 4))
    if not np.isfinite(M).all():
        return None
    R = M[:3, :3]
    if (
        np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOLERANCE
        or abs(np.linalg.det(R) - 1) > ROTATION_TOLERANCE
        or np.abs(M[3] - [0, 0, 0, 1]).max() > ROTATION_TOLERANCE
    ):
        raise DatasetFormatError(f"{path}: not a rigid transform (rotation not orthonormal)")
    return M


def read_sevenscenes(path: str | os.PathLike[str]) -> ImageSequence:
    root = Path(path)
    frames = sorted(
        (int(m.group(1)), p)
        for p in root.glob("frame-*.color.*")
        if (m := _FRAME.match(p.name)) is not None
    )
    if not frames:
        raise DatasetFormatError(f"{root}: not a 7-Scenes sequence (no frame-NNNNNN.color.jpg)")
    intrinsics = root / INTRINSICS_FILE
    calibration = read_intrinsics(intrinsics) if intrinsics.is_file() else DEFAULT_CALIBRATION
    stamps, poses = [], []
    for number, image in frames:
        pose_file = image.with_name(f"frame-{number:06d}.pose.txt")
        pose = read_pose(pose_file) if pose_file.is_file() else None
        if pose is not None:
            stamps.append(number / SEVENSCENES_FPS)
            poses.append(pose)
    ground_truth = None
    if poses:
        matrices = torch.as_tensor(np.stack(poses), dtype=torch.float64)
        ground_truth = Trajectory.from_poses(stamps, SE3.from_matrix(matrices))
    return ImageSequence(
        name=root.name,
        image_paths=tuple(p for _, p in frames),
        timestamps=np.asarray([n / SEVENSCENES_FPS for n, _ in frames], dtype=np.float64),
        calibration=calibration,
        ground_truth=ground_truth,
    )
