"""The static-start probe: has the camera moved since the last frame kept in the graph?

Before the first optimisation, a frame whose image motion since the last kept frame is tiny
is static (it gets the previous frame's pose and does not enter the graph): a start from a
standing camera waits for motion. The motion is the median shift of Shi-Tomasi corners of
the kept frame tracked into the new one by pyramidal Lucas-Kanade (OpenCV), in feature
pixels.

DPVO probes with the network's first δ; a network trained on poses alone has no reason to
calibrate that δ, so the probe reads the images instead.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from salientvo.nn.grid import FEATURE_STRIDE

PROBE_CORNERS = 200
PROBE_CORNER_QUALITY = 0.01
PROBE_CORNER_DISTANCE_PX = 8
PROBE_MIN_TRACKS = 10
PROBE_WINDOW_PX = (21, 21)
PROBE_PYRAMID_LEVELS = 3


def grey(image: torch.Tensor) -> np.ndarray:
    """(3, H, W) uint8 RGB → (H, W) uint8 grey."""
    rgb = image.detach().cpu().permute(1, 2, 0).contiguous().numpy().astype(np.uint8)
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


class StaticProbe:
    """Remembers the last kept frame and measures the motion of a new one against it."""

    def __init__(self) -> None:
        self.kept: torch.Tensor | None = None

    def keep(self, image: torch.Tensor) -> None:
        self.kept = image.clone()  # a caller may reuse its buffer

    def motion(self, image: torch.Tensor) -> float | None:
        """Median image motion (feature pixels) from the kept frame to ``image``, or None
        when the kept frame has too few corners (or tracks) to tell."""
        if self.kept is None or self.kept.shape != image.shape:
            return None
        prev, new = grey(self.kept), grey(image)
        corners = cv2.goodFeaturesToTrack(
            prev, PROBE_CORNERS, PROBE_CORNER_QUALITY, PROBE_CORNER_DISTANCE_PX
        )
        if corners is None or len(corners) < PROBE_MIN_TRACKS:
            return None
        moved, status, _ = cv2.calcOpticalFlowPyrLK(
            prev, new, corners, None, winSize=PROBE_WINDOW_PX, maxLevel=PROBE_PYRAMID_LEVELS
        )
        ok = status.reshape(-1) == 1
        if int(ok.sum()) < PROBE_MIN_TRACKS:
            return None
        shift = np.linalg.norm((moved - corners).reshape(-1, 2)[ok], axis=1)
        return float(np.median(shift)) / FEATURE_STRIDE
