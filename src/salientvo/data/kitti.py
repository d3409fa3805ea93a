"""KITTI odometry: ``ROOT/sequences/XX/image_0/*.png``, ``calib.txt`` (P0 gives the left
grey camera), ``times.txt`` (seconds), and ``ROOT/poses/XX.txt`` (3×4 camera-to-world
of the left camera, one line per frame; sequences 00-10 only)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from salientvo.data.sequence import Calibration, DatasetFormatError, ImageSequence
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError

PROJECTION_VALUES = 12


def read_kitti_calib(path: Path, camera: str = "P0") -> Calibration:
    if not path.is_file():
        raise DatasetFormatError(f"{path}: calibration file not found")
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        key, _, rest = line.partition(":")
        if key.strip() != camera:
            continue
        try:
            P = [float(v) for v in rest.split()]
        except ValueError:
            raise DatasetFormatError(f"{path}:{number}: cannot parse {camera}") from None
        if len(P) != PROJECTION_VALUES:
            raise DatasetFormatError(f"{path}:{number}: {camera} needs 12 values, got {len(P)}")
        fx, cx, fy, cy = P[0], P[2], P[5], P[6]
        if fx <= 0 or fy <= 0:
            raise DatasetFormatError(f"{path}:{number}: focal lengths must be positive")
        return Calibration(fx, fy, cx, cy)
    raise DatasetFormatError(f"{path}: no {camera} line")


def read_kitti(path: str | os.PathLike[str]) -> ImageSequence:
    """One sequence folder ``ROOT/sequences/XX`` (its poses at ``ROOT/poses/XX.txt``)."""
    seq = Path(path)
    images_dir = seq / "image_0"
    if not images_dir.is_dir():
        raise DatasetFormatError(f"{seq}: not a KITTI odometry sequence (no image_0/)")
    images = tuple(sorted(images_dir.glob("*.png")))
    if not images:
        raise DatasetFormatError(f"{images_dir}: no images found")
    calibration = read_kitti_calib(seq / "calib.txt")
    times_file = seq / "times.txt"
    if not times_file.is_file():
        raise DatasetFormatError(f"{times_file}: file not found")
    times = []
    for number, line in enumerate(times_file.read_text().splitlines(), start=1):
        if line.strip():
            try:
                times.append(float(line))
            except ValueError:
                raise DatasetFormatError(
                    f"{times_file}:{number}: cannot parse {line.strip()!r}"
                ) from None
    if len(times) != len(images):
        raise DatasetFormatError(f"{times_file}: {len(times)} timestamps for {len(images)} images")
    ground_truth = None
    pose_file = seq.parent.parent / "poses" / f"{seq.name}.txt"
    if pose_file.is_file():
        try:
            ground_truth = Trajectory.load_kitti(
                pose_file, timestamps=times[: _count_lines(pose_file)]
            )
        except TrajectoryFormatError as exc:
            raise DatasetFormatError(str(exc)) from None
    return ImageSequence(seq.name, images, np.asarray(times), calibration, ground_truth)


def _count_lines(path: Path) -> int:
    return sum(1 for line in path.read_text().splitlines() if line.strip())
