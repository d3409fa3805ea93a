"""OIVIO (Kasper, McGuire, Heckman, "A Benchmark for Visual-Inertial Odometry Systems
Employing Onboard Illumination", IROS 2019): frames, calibration, position ground truth.

Layout read here (one sequence, e.g. ``MN_015_GV_01``)::

    SEQ/<platform>/cam0/data.csv      #timestamp [ns],filename   (as EuRoC)
    SEQ/<platform>/cam0/data/*.png    grey 1280×720 frames at 30 Hz (full resolution)
    SEQ/<platform>/cam0/sensor.yaml   intrinsics, radial-tangential distortion, T_BS
    SEQ/<platform>/leica0/data.csv    timestamp, x, y, z: laser-tracker positions (10 Hz)

where ``<platform>`` is ``husky0`` for the ground-vehicle (``GV``) sequences and
``handheld0`` for the hand-held (``HH``) ones (the folder EuRoC calls ``mav0``). ``SEQ``
or the platform folder itself may be given. The camera part is read by the EuRoC reader
(:func:`salientvo.data.euroc.read_asl_camera`).

What was confirmed, and where:

* ASL (EuRoC) format, full-resolution tarballs per sequence, grey 1280×720 stereo from a
  RealSense D435i at 30 Hz, IMU at 100 Hz, Leica TCRP1203 R300 positions at 10 Hz for
  the ground-vehicle sequences; the other sequences start and end at the same place and
  have no tracker data: the dataset page, github.com/HIRO-group/HIRO-group.github.io
  ``oivio.md`` (also arpg/arpg.github.io ``oivio.md``).
* The platform folder names: ``.../LB_100_HH_03/handheld0`` as AirVO's data root
  (sair-lab/AirSLAM, an early ``launch/oivio.launch``), ``MN_050_HH_01/handheld0/cam0/
  data.csv`` with columns ``#timestamp [ns]``, ``filename`` in a user's bag converter,
  and ``OIVIO/MN_050_GV_01/husky0/cam0/`` in a SLAM system's source (found by code search).
* No ``state_groundtruth_estimate0``: the ground truth is ``leica0/data.csv`` with four
  columns per line (timestamp, x, y, z), translation only; AirSLAM's authors fill in
  identity rotations and score translation with evo (sair-lab/AirSLAM issues #84, #176,
  #184).
* cam0 at 1280×720: fx 639.2645, fy 639.5627, cx 635.7686, cy 355.1494, radial-tangential
  k1 -0.0409, k2 0.0301 (sair-lab/AirSLAM ``configs/camera/oivio.yaml``): the reader takes
  them from ``sensor.yaml``, whatever they are.

Not confirmed (no copy of the data could be inspected): the exact keys of OIVIO's
``sensor.yaml`` (assumed EuRoC's: ``intrinsics``, ``distortion_model:
radial-tangential``, ``distortion_coefficients``, ``T_BS``); the delimiter, header and
time unit of ``leica0/data.csv`` (commas or whitespace are accepted; times above
:data:`~salientvo.data.folder.NANOSECOND_THRESHOLD` are read as nanoseconds, as in every
ASL file, smaller ones as seconds); and which point the tracker measures (a prism on the
vehicle, presumably). The positions are used as they are: without orientations the lever
arm between the prism and the camera cannot be applied, so a Sim(3)-aligned ATE carries
an error of the order of that lever arm on turns (as in the published OIVIO tables).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from salientvo.data.euroc import NANOSECONDS, _numbers, _read_rows, read_asl_camera
from salientvo.data.folder import NANOSECOND_THRESHOLD
from salientvo.data.sequence import DatasetFormatError, GroundTruthKind, ImageSequence
from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory

#: the platform folders of OIVIO sequences (``mav0`` too, for EuRoC-style copies)
PLATFORM_FOLDERS = ("husky0", "handheld0", "mav0")
GROUND_TRUTH = Path("leica0") / "data.csv"
#: timestamp, x, y, z
POSITION_COLUMNS = 4
#: the identity rotation as a quaternion (qx qy qz qw)
IDENTITY_QUATERNION = (0.0, 0.0, 0.0, 1.0)
#: the camera rate of OIVIO's RealSense D435i (Hz)
CAMERA_RATE_HZ = 30.0
#: associating 10 Hz tracker positions with 30 Hz frames: the nearest frame is at most
#: half a frame period away
POSITION_MAX_DIFF_S = 0.5 / CAMERA_RATE_HZ


def _has_camera(folder: Path, camera: str) -> bool:
    return (folder / camera / "data.csv").is_file()


def find_platform(path: Path, camera: str = "cam0") -> Path:
    """The platform folder (``husky0``, ``handheld0``, …) of a sequence, or ``path`` itself."""
    if _has_camera(path, camera):
        return path
    known = [path / name for name in PLATFORM_FOLDERS if _has_camera(path / name, camera)]
    if known:
        return known[0]
    others = sorted(p for p in path.iterdir() if p.is_dir() and _has_camera(p, camera))
    if len(others) == 1:
        return others[0]
    if others:
        names = ", ".join(p.name for p in others)
        raise DatasetFormatError(f"{path}: several platform folders with {camera}/ ({names})")
    raise DatasetFormatError(
        f"{path}: not an OIVIO sequence (no {'/'.join(PLATFORM_FOLDERS)} folder with "
        f"{camera}/data.csv)"
    )


def is_oivio_sequence(path: Path, camera: str = "cam0") -> bool:
    try:
        find_platform(path, camera)
    except DatasetFormatError:
        return False
    return True


def read_positions(path: Path) -> Trajectory:
    """``leica0/data.csv`` → positions with identity rotations (see the module docstring)."""
    if not path.is_file():
        raise DatasetFormatError(f"{path}: ground-truth file not found")
    text = path.read_text()
    rows = _read_rows(path, POSITION_COLUMNS, "," if "," in text else None)
    if not rows:
        raise DatasetFormatError(f"{path}: no ground-truth positions")
    values = _numbers(path, rows, POSITION_COLUMNS)
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        line = rows[int(np.nonzero(bad)[0][0])][-1]
        raise DatasetFormatError(f"{path}:{line}: non-finite value")
    t = values[:, 0]
    if t[0] > NANOSECOND_THRESHOLD:
        t = t * NANOSECONDS
    order = np.diff(t)
    if (order <= 0).any():
        line = rows[int(np.nonzero(order <= 0)[0][0]) + 1][-1]
        raise DatasetFormatError(f"{path}:{line}: timestamps must increase")
    q = torch.tensor(IDENTITY_QUATERNION, dtype=torch.float64).expand(len(t), -1)
    positions = torch.as_tensor(values[:, 1:POSITION_COLUMNS])
    return Trajectory(
        torch.as_tensor(t), SE3.from_translation_quaternion(positions, q.contiguous())
    )


def read_oivio(path: str | os.PathLike[str], camera: str = "cam0") -> ImageSequence:
    """One OIVIO sequence: its folder (``MN_015_GV_01``) or its platform folder."""
    given = Path(path)
    if not given.is_dir():
        raise DatasetFormatError(f"{given}: sequence folder not found")
    platform = find_platform(given, camera)
    stamps, images, calibration, _T_BS = read_asl_camera(platform, camera)
    gt_file = platform / GROUND_TRUTH
    ground_truth = read_positions(gt_file) if gt_file.is_file() else None
    name = platform.parent.name if platform == given else given.name
    return ImageSequence(
        name,
        images,
        stamps,
        calibration,
        ground_truth,
        ground_truth_kind=GroundTruthKind.POSITIONS,
    )
