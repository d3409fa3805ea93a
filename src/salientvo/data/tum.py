"""TUM RGB-D: ``rgb.txt`` (``timestamp filename``), ``groundtruth.txt`` (TUM trajectory),
and the camera of the Freiburg sensor the sequence name says (fr1, fr2 or fr3).

TUM's ground truth is already camera-to-world; timestamps are associated with the
frames by the evaluation (nearest within a maximum difference).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from salientvo.data.sequence import Calibration, DatasetFormatError, ImageSequence
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError

#: the published calibrations of the three Freiburg Kinects (ROS default for fr3: no
#: distortion), fx fy cx cy and k1 k2 p1 p2 k3
TUM_CAMERAS = {
    "fr1": Calibration(517.3, 516.5, 318.6, 255.3, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "fr2": Calibration(520.9, 521.0, 325.1, 249.7, (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "fr3": Calibration(535.4, 539.2, 320.1, 247.6, (0.0, 0.0, 0.0, 0.0, 0.0)),
}


def tum_camera(name: str) -> Calibration:
    match = re.search(r"(?:freiburg|fr)([123])", name.lower())
    if match is None:
        raise DatasetFormatError(
            f"{name}: cannot tell the Freiburg camera (fr1, fr2 or fr3) from the name"
        )
    return TUM_CAMERAS[f"fr{match.group(1)}"]


def read_tum(path: str | os.PathLike[str], calibration: Calibration | None = None) -> ImageSequence:
    root = Path(path)
    rgb = root / "rgb.txt"
    if not rgb.is_file():
        raise DatasetFormatError(f"{root}: not a TUM RGB-D sequence (no rgb.txt)")
    stamps, images = [], []
    for number, line in enumerate(rgb.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 2:
            raise DatasetFormatError(f"{rgb}:{number}: expected 'timestamp filename', got {line!r}")
        try:
            stamps.append(float(fields[0]))
        except ValueError:
            raise DatasetFormatError(
                f"{rgb}:{number}: cannot parse the timestamp {fields[0]!r}"
            ) from None
        images.append(root / fields[1])
    if not images:
        raise DatasetFormatError(f"{rgb}: no frames listed")
    missing = next((p for p in images if not p.is_file()), None)
    if missing is not None:
        raise DatasetFormatError(f"{rgb}: listed image {missing.relative_to(root)} is missing")
    ground_truth = None
    if (root / "groundtruth.txt").is_file():
        try:
            ground_truth = Trajectory.load_tum(root / "groundtruth.txt")
        except TrajectoryFormatError as exc:
            raise DatasetFormatError(str(exc)) from None
    return ImageSequence(
        name=root.name,
        image_paths=tuple(images),
        timestamps=np.asarray(stamps, dtype=np.float64),
        calibration=calibration or tum_camera(root.name),
        ground_truth=ground_truth,
    )
