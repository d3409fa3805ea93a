"""The feature grid: the network's maps are 1/``FEATURE_STRIDE`` of the image.

Feature pixel x is centred on image pixel ``4x + offset``, so image pixel u is feature
coordinate ``(u − offset) / 4``. salientvo's networks use offset 1.5 (feature pixel x
covers image pixels ``4x … 4x + 3``: the centre of that block); DPVO's convention, which
its converted weights carry, is offset 0 (feature intrinsics K/4). The offset is an
architecture setting (``NetworkConfig.grid_offset``, stored in the weights file). Patch
centres, reprojections, flow and the bundle adjustment's image bounds are all in feature
pixels; :class:`FeatureGrid` and the functions below convert to and from image pixels (the
functions with salientvo's offset unless told another).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

#: the stride of the feature maps with respect to the image
FEATURE_STRIDE = 4
#: image pixel u ↔ feature coordinate (u − IMAGE_TO_FEATURE_OFFSET) / FEATURE_STRIDE: the
#: offset of salientvo's own networks (the centre of the 4×4 block a feature pixel covers)
IMAGE_TO_FEATURE_OFFSET = (FEATURE_STRIDE - 1) / 2.0
#: DPVO's offset: feature pixel x at image pixel 4x, feature intrinsics K/4
DPVO_GRID_OFFSET = 0.0


def image_to_feature(uv: torch.Tensor, offset: float = IMAGE_TO_FEATURE_OFFSET) -> torch.Tensor:
    return (uv - offset) / FEATURE_STRIDE


def feature_to_image(xy: torch.Tensor, offset: float = IMAGE_TO_FEATURE_OFFSET) -> torch.Tensor:
    return xy * FEATURE_STRIDE + offset


def feature_intrinsics(
    intrinsics: torch.Tensor, offset: float = IMAGE_TO_FEATURE_OFFSET
) -> torch.Tensor:
    """Image intrinsics (..., 4) → intrinsics of the feature grid."""
    fx, fy, cx, cy = intrinsics.unbind(-1)
    s = FEATURE_STRIDE
    return torch.stack([fx / s, fy / s, (cx - offset) / s, (cy - offset) / s], -1)


@dataclass(frozen=True)
class FeatureGrid:
    """Where a network's feature pixels sit on the image (see the module docstring)."""

    #: feature pixel x is centred on image pixel FEATURE_STRIDE · x + offset
    offset: float = IMAGE_TO_FEATURE_OFFSET

    def image_to_feature(self, uv: torch.Tensor) -> torch.Tensor:
        return image_to_feature(uv, self.offset)

    def feature_to_image(self, xy: torch.Tensor) -> torch.Tensor:
        return feature_to_image(xy, self.offset)

    def intrinsics(self, intrinsics: torch.Tensor) -> torch.Tensor:
        """Image intrinsics (..., 4) → intrinsics of the feature grid."""
        return feature_intrinsics(intrinsics, self.offset)


#: salientvo's own feature grid
SALIENTVO_GRID = FeatureGrid()


def feature_size(height: int, width: int) -> tuple[int, int]:
    """(height, width) of the feature grid of an image of that size."""
    return height // FEATURE_STRIDE, width // FEATURE_STRIDE


def check_image_size(height: int, width: int) -> None:
    """ValueError unless both sides are multiples of the stride."""
    if height % FEATURE_STRIDE or width % FEATURE_STRIDE:
        raise ValueError(
            f"image height and width must be multiples of {FEATURE_STRIDE}, got {(height, width)}"
        )
