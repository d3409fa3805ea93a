"""The form every dataset reader returns: frames, calibration and ground truth."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np

from salientvo.data.images import read_rgb
from salientvo.geometry.trajectory import Trajectory


class DatasetFormatError(ValueError):
    """A dataset folder does not have the expected layout; the message names the file."""


@dataclass(frozen=True)
class Calibration:
    """Pinhole intrinsics in pixels and radial-tangential distortion ``k1 k2 p1 p2 k3``."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        return (self.fx, self.fy, self.cx, self.cy)


class GroundTruthKind(StrEnum):
    """What a sequence's ground truth measures."""

    #: full camera poses (position and orientation)
    POSES = "poses"
    #: positions only (e.g. a laser tracker): orientations are identity placeholders, so
    #: only position metrics (ATE) are meaningful, not RPE
    POSITIONS = "positions"


@dataclass(frozen=True)
class ImageSequence:
    """What every dataset reader returns: frames, calibration, ground truth."""

    name: str
    image_paths: tuple[Path, ...]
    timestamps: np.ndarray  # (N,) seconds (here: frame index)
    calibration: Calibration
    ground_truth: Trajectory | None
    #: per-frame depth maps where the dataset has them (for tests; training must not use them)
    depth_paths: tuple[Path, ...] | None = None
    ground_truth_kind: GroundTruthKind = GroundTruthKind.POSES

    def __len__(self) -> int:
        return len(self.image_paths)

    def image(self, index: int) -> np.ndarray:
        return read_rgb(self.image_paths[index])

    def depth(self, index: int) -> np.ndarray:
        if self.depth_paths is None:
            raise FileNotFoundError(f"sequence {self.name} has no depth maps")
        return np.load(self.depth_paths[index])
