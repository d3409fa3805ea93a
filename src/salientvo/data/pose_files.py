"""Any trajectory or ground-truth file a user may hold, as a camera-to-world ``Trajectory``.

Told apart by their content (the first pose line) and suffix:

* TUM: ``timestamp tx ty tz qx qy qz qw`` (8 values, spaces or commas);
* KITTI: 12 values per line (a 3×4 camera-to-world matrix), timestamped by line index;
* TartanAir's ``pose_left.txt``: 7 values ``tx ty tz qx qy qz qw`` of the NED camera body,
  timestamped by line index, turned into the project's camera axes;
* EuRoC's ground truth ``state_groundtruth_estimate0/data.csv`` (a ``.csv``: nanoseconds,
  position, quaternion ``w x y z``, then velocities and biases): the body (IMU) poses,
  turned into the camera's by ``T_BS`` of ``cam0/sensor.yaml`` when that file lies beside
  it (``mav0/cam0/sensor.yaml``), else left as body poses (said in the note).

Files timestamped by index can be given timestamps (a file of one value in seconds per
line, e.g. KITTI's ``times.txt``), so that they match an estimate timestamped in seconds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np
import torch

from salientvo.data.euroc import read_body_ground_truth, read_sensor_yaml
from salientvo.data.sequence import DatasetFormatError
from salientvo.data.tartanair import POSE_VALUES_PER_LINE, ned_to_cv, read_pose_file
from salientvo.data.text_files import read_text_file
from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import (
    KITTI_VALUES_PER_LINE,
    TUM_VALUES_PER_LINE,
    Trajectory,
    TrajectoryFormatError,
)

EUROC_SUFFIX = ".csv"
#: where EuRoC keeps the camera's extrinsics, relative to the ground truth's folder
EUROC_SENSOR_YAML = Path("..") / "cam0" / "sensor.yaml"


class PoseFileFormat(StrEnum):
    TUM = "tum"
    KITTI = "kitti"
    TARTANAIR = "tartanair"
    EUROC = "euroc"


@dataclass(frozen=True)
class PoseFile:
    trajectory: Trajectory
    format: PoseFileFormat
    #: whether the timestamps are line indices (KITTI, TartanAir without a timestamps file)
    indexed: bool
    #: what the reader did that the user should know, or None
    note: str | None = None


def _first_fields(path: Path, text: str) -> list[str]:
    for line in text.splitlines():
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            return stripped.replace(",", " ").split()
    raise TrajectoryFormatError(f"{path}: no poses found")


def read_timestamps(path: Path) -> np.ndarray:
    """One timestamp (s) per non-empty line, e.g. KITTI's ``times.txt``."""
    text = read_text_file(path, TrajectoryFormatError)
    values = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        try:
            values.append(float(stripped.split()[0]))
        except ValueError:
            raise TrajectoryFormatError(
                f"{path}:{number}: cannot parse {stripped!r} as a timestamp"
            ) from None
        if not np.isfinite(values[-1]):
            raise TrajectoryFormatError(f"{path}:{number}: non-finite timestamp")
    if not values:
        raise TrajectoryFormatError(f"{path}: no timestamps found")
    return np.asarray(values, dtype=np.float64)


def _euroc(path: Path) -> PoseFile:
    try:
        stamps, T_world_body = read_body_ground_truth(path)
        sensor = (path.parent / EUROC_SENSOR_YAML).resolve()
        if sensor.is_file():
            _, T_BS = read_sensor_yaml(sensor)
            T, note = T_world_body @ T_BS, f"camera poses by T_BS of {sensor}"
        else:
            T, note = T_world_body, f"body poses: no {EUROC_SENSOR_YAML} beside the file"
    except DatasetFormatError as exc:
        raise TrajectoryFormatError(str(exc)) from None
    trajectory = Trajectory(torch.as_tensor(stamps), SE3.from_matrix(torch.as_tensor(T)))
    return PoseFile(trajectory, PoseFileFormat.EUROC, indexed=False, note=note)


def _tartanair(path: Path) -> Trajectory:
    try:
        T = torch.as_tensor(ned_to_cv(read_pose_file(path)))
    except DatasetFormatError as exc:
        raise TrajectoryFormatError(str(exc)) from None
    return Trajectory(torch.arange(T.shape[0], dtype=torch.float64), SE3.from_matrix(T))


def _with_timestamps(path: Path, trajectory: Trajectory, timestamps: Path) -> Trajectory:
    stamps = read_timestamps(timestamps)
    if len(stamps) != len(trajectory):
        raise TrajectoryFormatError(
            f"{timestamps}: {len(stamps)} timestamps for the {len(trajectory)} poses of {path}"
        )
    return Trajectory(torch.as_tensor(stamps), trajectory.T_world_cam)


def read_pose_file_any(
    path: str | os.PathLike[str], timestamps: str | os.PathLike[str] | None = None
) -> PoseFile:
    """The trajectory in ``path`` (a format of the module docstring); ``timestamps``: a
    file of timestamps for a file timestamped by line index (refused for the others)."""
    path = Path(path)
    text = read_text_file(path, TrajectoryFormatError)
    fields = _first_fields(path, text)
    if path.suffix.lower() == EUROC_SUFFIX and len(fields) >= TUM_VALUES_PER_LINE:
        pose_file = _euroc(path)
    elif len(fields) == TUM_VALUES_PER_LINE:
        pose_file = PoseFile(Trajectory.load_tum(path), PoseFileFormat.TUM, indexed=False)
    elif len(fields) == KITTI_VALUES_PER_LINE:
        pose_file = PoseFile(Trajectory.load_kitti(path), PoseFileFormat.KITTI, indexed=True)
    elif len(fields) == POSE_VALUES_PER_LINE:
        pose_file = PoseFile(_tartanair(path), PoseFileFormat.TARTANAIR, indexed=True)
    else:
        raise TrajectoryFormatError(
            f"{path}: {len(fields)} values on the first pose line: expected 8 (TUM), 12 "
            "(KITTI), 7 (TartanAir) or a EuRoC ground-truth .csv"
        )
    if timestamps is None:
        return pose_file
    if not pose_file.indexed:
        raise TrajectoryFormatError(
            f"{path}: a {pose_file.format.value.upper()} file has its own timestamps; "
            "a timestamps file is only for KITTI and TartanAir poses"
        )
    timed = _with_timestamps(path, pose_file.trajectory, Path(timestamps))
    return PoseFile(timed, pose_file.format, indexed=False, note=f"timestamps from {timestamps}")
