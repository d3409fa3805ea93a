"""TartanAir: the pose convention, and a reader for both of its layouts.

Layouts:

* training: ``SEQ/image_left/NNNNNN_left.png|jpg``, ``SEQ/depth_left/NNNNNN_left_depth.npy``,
  ``SEQ/pose_left.txt``;
* the monocular test split of the paper's table: ``ROOT/mono/ME000/*.png`` with the ground
  truth in ``ROOT/mono_gt/ME000.txt``.

``intrinsics.txt`` (``fx fy cx cy``), when present, overrides TartanAir's camera
(320, 320, 320, 240 at 640×480). Pose files hold ``tx ty tz qx qy qz qw`` per line: the
camera body (x forward, y right, z down) in a NED world. The reader turns them into the
project's convention, camera-to-world with camera axes x right, y down, z forward, by the
change of axes ``P`` (cv = P · ned), applied to the world and to the camera:
``T_world_cam = P · T_ned · Pᵀ``. Frames are timestamped by their index.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from salientvo.data.images import IMAGE_SUFFIXES
from salientvo.data.sequence import Calibration, DatasetFormatError, ImageSequence
from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory, atomic_write_text

#: cv axes from NED axes: x_cv = y_ned (right), y_cv = z_ned (down), z_cv = x_ned (forward)
NED_TO_CV = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
TARTANAIR_INTRINSICS = (320.0, 320.0, 320.0, 240.0)
POSE_VALUES_PER_LINE = 7


def ned_to_cv(T_world_body: np.ndarray) -> np.ndarray:
    """(N, 4, 4) NED body poses → project-convention ``T_world_cam``."""
    P = np.eye(4)
    P[:3, :3] = NED_TO_CV
    return P @ T_world_body @ P.T


def cv_to_ned(T_world_cam: np.ndarray) -> np.ndarray:
    P = np.eye(4)
    P[:3, :3] = NED_TO_CV
    return P.T @ T_world_cam @ P


def read_pose_file(path: str | os.PathLike[str]) -> np.ndarray:
    """TartanAir pose file → (N, 4, 4) NED camera-body-to-world matrices."""
    path = Path(path)
    if not path.is_file():
        raise DatasetFormatError(f"{path}: pose file not found")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split()
        if len(fields) != POSE_VALUES_PER_LINE:
            raise DatasetFormatError(
                f"{path}:{number}: expected {POSE_VALUES_PER_LINE} values "
                f"(tx ty tz qx qy qz qw), got {len(fields)}"
            )
        try:
            row = [float(f) for f in fields]
        except ValueError:
            raise DatasetFormatError(
                f"{path}:{number}: cannot parse a number in {line.strip()!r}"
            ) from None
        if not all(np.isfinite(row)):
            raise DatasetFormatError(f"{path}:{number}: non-finite value in {line.strip()!r}")
        rows.append(row)
    if not rows:
        raise DatasetFormatError(f"{path}: no poses found")
    values = torch.tensor(rows, dtype=torch.float64)
    norms = values[:, 3:].norm(dim=-1)
    if bool(((norms - 1).abs() > 1e-2).any()):
        line = int(torch.nonzero((norms - 1).abs() > 1e-2)[0]) + 1
        raise DatasetFormatError(
            f"{path}: pose {line} has a quaternion of norm {float(norms[line - 1]):.4g}"
        )
    return SE3.from_translation_quaternion(values[:, :3], values[:, 3:]).matrix().numpy()


def write_pose_file(path: str | os.PathLike[str], T_world_cam: np.ndarray) -> None:
    """Write project-convention poses (N, 4, 4) as a TartanAir (NED) pose file, atomically."""
    T_ned = cv_to_ned(np.asarray(T_world_cam, dtype=np.float64))
    data = SE3.from_matrix(torch.as_tensor(T_ned)).data.numpy()
    atomic_write_text(Path(path), "".join(" ".join(f"{v:.9e}" for v in row) + "\n" for row in data))


def read_intrinsics_file(path: Path) -> Calibration:
    fields = path.read_text().split()
    if len(fields) != 4:
        raise DatasetFormatError(f"{path}: expected 4 values (fx fy cx cy), got {len(fields)}")
    try:
        fx, fy, cx, cy = (float(f) for f in fields)
    except ValueError:
        raise DatasetFormatError(f"{path}: cannot parse the intrinsics {fields}") from None
    if fx <= 0 or fy <= 0:
        raise DatasetFormatError(f"{path}: focal lengths must be positive")
    return Calibration(fx, fy, cx, cy)


def _images_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def _trajectory(T_world_body: np.ndarray) -> Trajectory:
    T = torch.as_tensor(ned_to_cv(T_world_body))
    return Trajectory(torch.arange(T.shape[0], dtype=torch.float64), SE3.from_matrix(T))


def read_tartanair(path: str | os.PathLike[str]) -> ImageSequence:
    """Read one TartanAir sequence: a training-layout folder or a ``mono/MEXXX`` folder."""
    path = Path(path)
    if not path.is_dir():
        raise DatasetFormatError(f"{path}: sequence folder not found")
    if (path / "image_left").is_dir():
        images = _images_in(path / "image_left")
        pose_file = path / "pose_left.txt"
        depth_dir = path / "depth_left"
        calib_file = path / "intrinsics.txt"
    elif path.parent.name == "mono":
        images = _images_in(path)
        pose_file = path.parent.parent / "mono_gt" / f"{path.name}.txt"
        depth_dir = None
        calib_file = path.parent.parent / "intrinsics.txt"
    else:
        raise DatasetFormatError(
            f"{path}: not a TartanAir sequence (expected image_left/ and pose_left.txt, "
            "or a mono/ME000 folder)"
        )
    if not images:
        raise DatasetFormatError(f"{path}: no images found")
    calibration = (
        read_intrinsics_file(calib_file)
        if calib_file.is_file()
        else Calibration(*TARTANAIR_INTRINSICS)
    )
    ground_truth = _trajectory(read_pose_file(pose_file)) if pose_file.is_file() else None
    if ground_truth is not None and len(ground_truth) != len(images):
        raise DatasetFormatError(f"{pose_file}: {len(ground_truth)} poses for {len(images)} images")
    depth_paths = None
    if depth_dir is not None and depth_dir.is_dir():
        depth_paths = tuple(depth_dir / f"{p.stem}_depth.npy" for p in images)
        missing = [d for d in depth_paths if not d.is_file()]
        depth_paths = None if missing else depth_paths
    return ImageSequence(
        name=path.name,
        image_paths=tuple(images),
        timestamps=np.arange(len(images), dtype=np.float64),
        calibration=calibration,
        ground_truth=ground_truth,
        depth_paths=depth_paths,
    )


def find_tartanair_sequences(root: str | os.PathLike[str]) -> list[Path]:
    """Every TartanAir sequence under ``root`` (either layout), sorted; ``root`` if it is one."""
    root = Path(root)
    if (root / "image_left").is_dir() or root.parent.name == "mono":
        return [root]
    if (root / "mono").is_dir():
        return sorted(p for p in (root / "mono").iterdir() if p.is_dir())
    return sorted(p.parent for p in root.rglob("image_left") if p.is_dir())
