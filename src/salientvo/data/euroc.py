"""EuRoC MAV (and OIVIO, which uses its layout): frames, calibration, ground truth.

Layout: ``SEQ/mav0/cam0/data.csv`` (``timestamp_ns,filename``), ``SEQ/mav0/cam0/data/``,
``SEQ/mav0/cam0/sensor.yaml`` (``intrinsics: [fu, fv, cu, cv]``, radial-tangential
``distortion_coefficients``, ``T_BS``: the camera (sensor) in the body frame). Ground
truth of the body (IMU) frame comes from ``mav0/state_groundtruth_estimate0/data.csv``
(``timestamp, p x y z, q w x y z, …``) or from a DPVO-style text file
``timestamp_ns x y z qw qx qy qz`` beside ``mav0`` (``*groundtruth*.txt``). The reader
returns camera poses: ``T_world_cam = T_world_body · T_BS`` (T_BS applied by default).
Frames outside the ground truth's time span simply have no ground truth pose (the
evaluation's timestamp association leaves them out of the score).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from salientvo.data.calibration import CalibrationError, calibration_from_yaml, read_yaml_mapping
from salientvo.data.sequence import Calibration, DatasetFormatError, ImageSequence
from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory

NANOSECONDS = 1e-9


def read_sensor_yaml(path: Path) -> tuple[Calibration, np.ndarray]:
    """Calibration and the 4×4 T_BS of a EuRoC camera ``sensor.yaml``."""
    try:
        data = read_yaml_mapping(path)
        calibration = calibration_from_yaml(path, data).calibration
    except CalibrationError as exc:
        raise DatasetFormatError(str(exc)) from None
    try:
        T_BS = np.asarray(data["T_BS"]["data"], dtype=np.float64).reshape(4, 4)
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetFormatError(f"{path}: missing or malformed T_BS ({exc})") from None
    return calibration, T_BS


def _read_rows(path: Path, min_columns: int, delimiter: str | None) -> list[list[str]]:
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in (line.split(delimiter) if delimiter else line.split())]
        if len(fields) < min_columns:
            raise DatasetFormatError(
                f"{path}:{number}: expected at least {min_columns} values, got {len(fields)}"
            )
        rows.append([*fields, str(number)])
    return rows


def _numbers(path: Path, rows: list[list[str]], count: int) -> np.ndarray:
    out = np.empty((len(rows), count))
    for r, row in enumerate(rows):
        try:
            out[r] = [float(v) for v in row[:count]]
        except ValueError:
            raise DatasetFormatError(
                f"{path}:{row[-1]}: cannot parse a number in {row[:count]}"
            ) from None
        if not np.isfinite(out[r]).all():
            raise DatasetFormatError(f"{path}:{row[-1]}: non-finite value in {row[:count]}")
    return out


def read_body_ground_truth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps (s) and T_world_body (N, 4, 4) from either ground-truth format."""
    if not path.is_file():
        raise DatasetFormatError(f"{path}: ground-truth file not found")
    csv = path.suffix == ".csv"
    rows = _read_rows(path, 8, "," if csv else None)
    if not rows:
        raise DatasetFormatError(f"{path}: no ground-truth poses")
    values = _numbers(path, rows, 8)
    t = values[:, 0] * NANOSECONDS
    wxyz = torch.as_tensor(values[:, 4:8])
    q = torch.cat([wxyz[:, 1:], wxyz[:, :1]], dim=1)
    norms = q.norm(dim=1)
    if bool(((norms - 1).abs() > 1e-2).any()):
        row = rows[int(torch.nonzero((norms - 1).abs() > 1e-2)[0])]
        raise DatasetFormatError(f"{path}:{row[-1]}: quaternion (w x y z) is not unit length")
    T = SE3.from_translation_quaternion(torch.as_tensor(values[:, 1:4]), q).matrix().numpy()
    return t, T


def _ground_truth_file(root: Path) -> Path | None:
    csv = root / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    if csv.is_file():
        return csv
    texts = sorted(root.glob("*groundtruth*.txt"))
    return texts[0] if texts else None


def read_asl_camera(
    platform: Path, camera: str = "cam0"
) -> tuple[np.ndarray, tuple[Path, ...], Calibration, np.ndarray]:
    """One camera of an ASL-format platform folder (EuRoC's ``mav0``, OIVIO's ``husky0``):
    timestamps (s), image paths, calibration and T_BS, from ``camera/data.csv``,
    ``camera/data/`` and ``camera/sensor.yaml``."""
    cam = platform / camera
    data_csv = cam / "data.csv"
    if not data_csv.is_file():
        raise DatasetFormatError(f"{data_csv}: file not found")
    rows = _read_rows(data_csv, 2, ",")
    if not rows:
        raise DatasetFormatError(f"{data_csv}: no frames listed")
    stamps = _numbers(data_csv, rows, 1)[:, 0] * NANOSECONDS
    images = tuple(cam / "data" / row[1] for row in rows)
    missing = next((p for p in images if not p.is_file()), None)
    if missing is not None:
        raise DatasetFormatError(f"{data_csv}: listed image {missing.name} is missing")
    calibration, T_BS = read_sensor_yaml(cam / "sensor.yaml")
    return stamps, images, calibration, T_BS


def read_euroc(
    path: str | os.PathLike[str], camera: str = "cam0", apply_T_BS: bool = True
) -> ImageSequence:
    root = Path(path)
    if not (root / "mav0" / camera).is_dir():
        raise DatasetFormatError(f"{root}: not a EuRoC sequence (no mav0/{camera}/ folder)")
    stamps, images, calibration, T_BS = read_asl_camera(root / "mav0", camera)
    ground_truth = None
    gt_file = _ground_truth_file(root)
    if gt_file is not None:
        t, T_wb = read_body_ground_truth(gt_file)
        T = T_wb @ T_BS if apply_T_BS else T_wb
        ground_truth = Trajectory(torch.as_tensor(t), SE3.from_matrix(torch.as_tensor(T)))
    return ImageSequence(root.name, images, stamps, calibration, ground_truth)
