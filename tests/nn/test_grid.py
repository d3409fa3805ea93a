"""The feature grid's conversions for salientvo's offset (1.5) and DPVO's (0: K/4), and the
lookup coordinate of the pooled correlation level."""

import pytest
import torch

from salientvo.nn.config import CPU_NETWORK, DPVO_NETWORK, PAPER_NETWORK, CorrLevelCoords
from salientvo.nn.correlation import level_coordinates
from salientvo.nn.grid import (
    DPVO_GRID_OFFSET,
    IMAGE_TO_FEATURE_OFFSET,
    FeatureGrid,
    feature_intrinsics,
    feature_to_image,
    image_to_feature,
)

K = torch.tensor([320.0, 321.0, 319.5, 241.25], dtype=torch.float64)


def test_dpvo_offset_gives_intrinsics_k_over_4_exactly():
    grid = DPVO_NETWORK.feature_grid
    assert grid.offset == DPVO_GRID_OFFSET == 0.0
    assert torch.equal(grid.intrinsics(K), K / 4)
    uv = torch.tensor([[0.0, 0.0], [4.0, 8.0], [319.5, 241.25]], dtype=torch.float64)
    assert torch.equal(grid.image_to_feature(uv), uv / 4)
    assert torch.equal(grid.feature_to_image(uv / 4), uv)


def test_salientvo_offset_is_the_default_and_unchanged():
    for config in (PAPER_NETWORK, CPU_NETWORK):
        assert config.feature_grid == FeatureGrid() and config.grid_offset == 1.5
    assert IMAGE_TO_FEATURE_OFFSET == 1.5
    expected = torch.stack([K[0] / 4, K[1] / 4, (K[2] - 1.5) / 4, (K[3] - 1.5) / 4])
    assert torch.equal(feature_intrinsics(K), expected)
    assert torch.equal(FeatureGrid().intrinsics(K), expected)
    uv = torch.tensor([[1.5, 5.5], [10.0, 3.0]], dtype=torch.float64)
    assert torch.equal(image_to_feature(uv), (uv - 1.5) / 4)
    assert torch.equal(FeatureGrid().image_to_feature(uv), (uv - 1.5) / 4)
    assert torch.equal(feature_to_image(torch.tensor([[0.0, 1.0]])), torch.tensor([[1.5, 5.5]]))


@pytest.mark.parametrize("offset", [0.0, 1.5])
def test_image_and_feature_coordinates_are_inverse(offset):
    grid = FeatureGrid(offset)
    xy = torch.tensor([[0.0, 0.25], [17.0, 3.5], [-2.0, 40.75]], dtype=torch.float64)
    assert torch.equal(grid.image_to_feature(grid.feature_to_image(xy)), xy)
    # the principal point maps onto the feature grid as a point does
    cx_cy = K[2:]
    torch.testing.assert_close(grid.intrinsics(K)[2:], grid.image_to_feature(cx_cy))


def test_the_pooled_level_is_looked_up_at_coords_over_4_for_dpvo():
    xy = torch.tensor([[0.0, 1.0], [6.5, 13.25], [-3.0, 40.0]], dtype=torch.float64)
    assert DPVO_NETWORK.corr_level_coords is CorrLevelCoords.SCALED
    assert PAPER_NETWORK.corr_level_coords is CorrLevelCoords.CENTRED
    assert torch.equal(level_coordinates(xy, 4, CorrLevelCoords.SCALED), xy / 4)
    assert torch.equal(level_coordinates(xy, 4, CorrLevelCoords.CENTRED), (xy - 1.5) / 4)
    for rule in CorrLevelCoords:
        assert torch.equal(level_coordinates(xy, 1, rule), xy)
