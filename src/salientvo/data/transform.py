"""Resizing and cropping frames for an evaluation protocol, with the intrinsics that follow.

Applied after undistortion (which keeps the intrinsics). Resizing maps pixel centres
exactly (OpenCV's convention, ``x' = (x + ½)·s − ½``), so the principal point becomes
``(c + ½)·s − ½``; DPVO's and DROID-SLAM's scripts use ``c·s``, half a pixel of the
scale change apart (0.22 px for TUM's 640 → 352). Cropping ``(dx, dy)`` pixels from each
side moves the principal point by ``(−dx, −dy)``. Frames are then cropped at the right
and bottom to multiples of the network's stride, which leaves the intrinsics unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from salientvo.data.folder import SIZE_MULTIPLE

#: the interpolation of resized frames (OpenCV's default, as DPVO and DROID-SLAM use)
RESIZE_INTERPOLATION = cv2.INTER_LINEAR
#: the offset between pixel indices and pixel centres
PIXEL_CENTRE = 0.5

Intrinsics = tuple[float, float, float, float]


@dataclass(frozen=True)
class ResizeCrop:
    #: (width, height) to resize the undistorted frame to; None keeps its size
    size: tuple[int, int] | None = None
    #: (x, y) pixels removed from each side (left and right, top and bottom) after resizing
    crop: tuple[int, int] = (0, 0)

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
            image = cv2.resize(image, self.size, interpolation=RESIZE_INTERPOLATION)
        x0, y0 = self.crop
        return np.ascontiguousarray(image[y0 : y0 + out_h, x0 : x0 + out_w])
