"""Resizing and cropping frames (an evaluation protocol's, or the network's working size),
with the intrinsics that follow.

Applied after undistortion (which keeps the intrinsics). Resizing maps pixel centres
exactly (OpenCV's convention, ``x' = (x + ½)·s − ½``), so the principal point becomes
``(c + ½)·s − ½``; DPVO's and DROID-SLAM's scripts use ``c·s``, half a pixel of the
scale change apart (0.22 px for TUM's 640 → 352). Cropping ``(dx, dy)`` pixels from each
side moves the principal point by ``(−dx, −dy)``. Frames are then cropped at the right
and bottom to multiples of the network's stride, which leaves the intrinsics unchanged.

The working size (:func:`working_size`): a network sees its training scale of the scene
only on frames of about its training area, so larger frames are scaled down to that area
(aspect ratio kept, sides multiples of the stride); frames up to
``WORKING_AREA_TOLERANCE`` times the training area are left as they are, and none is
scaled up. :class:`FrameSize` is the user's choice (``auto``, ``none`` or ``WxH``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from enum import StrEnum

import cv2
import numpy as np

#: frame sizes are cropped to multiples of this (the network's stride)
SIZE_MULTIPLE = 4
#: the interpolation of resized frames (OpenCV's default, as DPVO and DROID-SLAM use)
RESIZE_INTERPOLATION = cv2.INTER_LINEAR
#: the interpolation of frames scaled down to the working size (pixel-area averaging: no
#: aliasing at factors of 2 and more)
WORKING_SIZE_INTERPOLATION = cv2.INTER_AREA
#: frames of up to this many times the training area keep their size
WORKING_AREA_TOLERANCE = 1.5
#: the offset between pixel indices and pixel centres
PIXEL_CENTRE = 0.5

Intrinsics = tuple[float, float, float, float]


@dataclass(frozen=True)
class ResizeCrop:
    #: (width, height) to resize the undistorted frame to; None keeps its size
    size: tuple[int, int] | None = None
    #: (x, y) pixels removed from each side (left and right, top and bottom) after resizing
    crop: tuple[int, int] = (0, 0)
    interpolation: int = RESIZE_INTERPOLATION

    def __post_init__(self) -> None:
        if self.size is not None and min(self.size) < 1:
            raise ValueError(f"resize target must be positive, got {self.size}")
        if min(self.crop) < 0:
            raise ValueError(f"crop must be non-negative, got {self.crop}")

    @property
    def is_identity(self) -> bool:
        return self.size is None and self.crop == (0, 0)

    def resized_size(self, width: int, height: int) -> tuple[int, int]:
        return self.size if self.size is not None else (width, height)

    def output_size(self, width: int, height: int) -> tuple[int, int]:
        """(width, height) of a ``width``×``height`` frame after the transform."""
        w, h = self.resized_size(width, height)
        w, h = w - 2 * self.crop[0], h - 2 * self.crop[1]
        if w < SIZE_MULTIPLE or h < SIZE_MULTIPLE:
            raise ValueError(f"cropping {self.crop} leaves no image of a {width}x{height} frame")
        return w - w % SIZE_MULTIPLE, h - h % SIZE_MULTIPLE

    def intrinsics(self, intrinsics: Intrinsics, width: int, height: int) -> Intrinsics:
        """The intrinsics of the transformed frame, given those of the ``width``×``height`` one."""
        fx, fy, cx, cy = intrinsics
        w, h = self.resized_size(width, height)
        sx, sy = w / width, h / height
        cx = (cx + PIXEL_CENTRE) * sx - PIXEL_CENTRE - self.crop[0]
        cy = (cy + PIXEL_CENTRE) * sy - PIXEL_CENTRE - self.crop[1]
        return (fx * sx, fy * sy, cx, cy)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        out_w, out_h = self.output_size(w, h)
        if self.size is not None and self.size != (w, h):
            image = cv2.resize(image, self.size, interpolation=self.interpolation)
        x0, y0 = self.crop
        return np.ascontiguousarray(image[y0 : y0 + out_h, x0 : x0 + out_w])


def _multiple(value: float) -> int:
    return max(SIZE_MULTIPLE, round(value / SIZE_MULTIPLE) * SIZE_MULTIPLE)


def working_size(width: int, height: int, training_size: tuple[int, int]) -> tuple[int, int]:
    """(width, height) a ``width``×``height`` frame is scaled to for a network trained on
    ``training_size`` frames: the same size up to ``WORKING_AREA_TOLERANCE`` times the
    training area, else about the training area with the frame's aspect ratio."""
    area, training_area = width * height, training_size[0] * training_size[1]
    if area <= WORKING_AREA_TOLERANCE * training_area:
        return (width, height)
    scale = math.sqrt(training_area / area)
    return (_multiple(width * scale), _multiple(height * scale))


class FrameSizeMode(StrEnum):
    #: the working size of the weights' training size (native where they do not say)
    AUTO = "auto"
    #: the frames' own size
    NATIVE = "none"
    #: a size the user gives
    FIXED = "fixed"


@dataclass(frozen=True)
class FrameSize:
    """The user's choice of frame size: ``auto``, ``none`` or ``WxH``."""

    mode: FrameSizeMode = FrameSizeMode.AUTO
    size: tuple[int, int] | None = None

    @staticmethod
    def parse(text: str) -> FrameSize:
        text = text.strip().lower()
        if text in (FrameSizeMode.AUTO.value, FrameSizeMode.NATIVE.value):
            return FrameSize(FrameSizeMode(text))
        match = re.fullmatch(r"(\d+)x(\d+)", text)
        if match is None or min(int(match.group(1)), int(match.group(2))) < SIZE_MULTIPLE:
            raise ValueError(f"frame size must be 'auto', 'none' or WIDTHxHEIGHT, got {text!r}")
        return FrameSize(FrameSizeMode.FIXED, (int(match.group(1)), int(match.group(2))))

    def transform(
        self, width: int, height: int, training_size: tuple[int, int] | None
    ) -> ResizeCrop:
        """The transform of ``width``×``height`` frames (``training_size``: the weights')."""
        if self.mode is FrameSizeMode.FIXED and self.size != (width, height):
            return ResizeCrop(self.size, interpolation=WORKING_SIZE_INTERPOLATION)
        if self.mode is FrameSizeMode.AUTO and training_size is not None:
            size = working_size(width, height, training_size)
            if size != (width, height):
                return ResizeCrop(size, interpolation=WORKING_SIZE_INTERPOLATION)
        return ResizeCrop()

    def __str__(self) -> str:
        return f"{self.size[0]}x{self.size[1]}" if self.size is not None else self.mode.value
