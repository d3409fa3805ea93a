"""The feature grid: the network's maps are 1/``FEATURE_STRIDE`` of the image.

Feature pixel x covers image pixels ``4x … 4x + 3``, so image pixel u is feature coordinate
``(u − 1.5) / 4``. Patch centres, reprojections, flow and the bundle adjustment's image
bounds are all in feature pixels; these functions convert to and from image pixels.
"""

from __future__ import annotations

import torch

#: the stride of the feature maps with respect to the image
FEATURE_STRIDE = 4
#: image pixel u ↔ feature coordinate (u − IMAGE_TO_FEATURE_OFFSET) / FEATURE_STRIDE
IMAGE_TO_FEATURE_OFFSET = (FEATURE_STRIDE - 1) / 2.0


def image_to_feature(uv: torch.Tensor) -> torch.Tensor:
    return (uv - IMAGE_TO_FEATURE_OFFSET) / FEATURE_STRIDE


def feature_to_image(xy: torch.Tensor) -> torch.Tensor:
    return xy * FEATURE_STRIDE + IMAGE_TO_FEATURE_OFFSET


def feature_intrinsics(intrinsics: torch.Tensor) -> torch.Tensor:
    """Image intrinsics (..., 4) → intrinsics of the feature grid."""
    fx, fy, cx, cy = intrinsics.unbind(-1)
    s = FEATURE_STRIDE
    return torch.stack(
        [fx / s, fy / s, (cx - IMAGE_TO_FEATURE_OFFSET) / s, (cy - IMAGE_TO_FEATURE_OFFSET) / s], -1
    )


def feature_size(height: int, width: int) -> tuple[int, int]:
    """(height, width) of the feature grid of an image of that size."""
    return height // FEATURE_STRIDE, width // FEATURE_STRIDE


def check_image_size(height: int, width: int) -> None:
    """ValueError unless both sides are multiples of the stride."""
    if height % FEATURE_STRIDE or width % FEATURE_STRIDE:
        raise ValueError(
            f"image height and width must be multiples of {FEATURE_STRIDE}, got {(height, width)}"
        )
