import math

import pytest
import torch

from salientvo.nn.structure import (
    StructureTensor,
    patch_axes,
    principal_axes,
    structure_map,
)


def _tensor_of(angle: float, strong: float, weak: float) -> StructureTensor:
    """S = strong · u uᵀ + weak · v vᵀ with u at ``angle`` and v ⟂ u (float64)."""
    u = torch.tensor([math.cos(angle), math.sin(angle)], dtype=torch.float64)
    v = torch.tensor([-u[1], u[0]], dtype=torch.float64)
    S = strong * torch.outer(u, u) + weak * torch.outer(v, v)
    return StructureTensor(S[0, 0].reshape(1), S[0, 1].reshape(1), S[1, 1].reshape(1))


@pytest.mark.parametrize("angle", [0.0, 0.3, 1.2, -0.7, math.pi / 2])
def test_principal_axes_recover_a_tensor_built_from_its_eigenvectors(angle: float) -> None:
    principal = principal_axes(_tensor_of(angle, strong=5.0, weak=0.5))
    axes = principal.axes[0]
    u = torch.tensor([math.cos(angle), math.sin(angle)], dtype=torch.float64)
    # the strongest direction first (up to sign), the weakest second, orthonormal rows
    assert float(abs(axes[0] @ u)) == pytest.approx(1.0, abs=1e-12)
    assert float(axes[1] @ u) == pytest.approx(0.0, abs=1e-12)
    assert torch.allclose(axes @ axes.T, torch.eye(2, dtype=torch.float64), atol=1e-12)
    assert principal.eigenvalues[0].tolist() == pytest.approx([5.0, 0.5], abs=1e-12)


def test_principal_axes_of_an_isotropic_or_empty_tensor_are_x_and_y() -> None:
    for value in (0.0, 2.0):
        principal = principal_axes(_tensor_of(0.9, strong=value, weak=value))
        assert torch.allclose(principal.axes[0], torch.eye(2, dtype=torch.float64), atol=1e-12)
        assert principal.eigenvalues[0].tolist() == pytest.approx([value, value], abs=1e-12)


def _straight_edge(angle: float, size: int = 64) -> torch.Tensor:
    """(1, 3, size, size) uint8-valued: dark on one side of a line through the centre
    whose normal is at ``angle``, bright on the other, a linear ramp 4 px wide between
    (constant, without gradient, beyond it)."""
    y, x = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    c = (size - 1) / 2
    across = (x - c) * math.cos(angle) + (y - c) * math.sin(angle)
    grey = 255.0 * (across.double() / 4 + 0.5).clamp(0, 1)
    return grey.float().expand(1, 3, size, size).clone()


@pytest.mark.parametrize("angle", [0.0, 0.4, 1.0, 2.3])
def test_patch_axes_on_a_straight_edge_point_across_it(angle: float) -> None:
    image = _straight_edge(angle)
    centre = torch.tensor([[[7.5, 7.5]]])  # feature pixel (8, 8) after rounding: on the line
    axes = patch_axes(image, centre, stride=4, footprint=3)[0, 0]
    normal = torch.tensor([math.cos(angle), math.sin(angle)])
    # within 1.5° of the line's normal (central differences of a sampled oblique line)
    assert math.asin(min(1.0, float(abs(axes[1] @ normal)))) < math.radians(1.5)
    assert float(abs(axes[0] @ normal)) > math.cos(math.radians(1.5))
    # the eigenvalues there: almost all the gradient across
    tensor = structure_map(image, stride=4, footprint=3)
    large, small = principal_axes(
        StructureTensor(tensor.xx[:, 8, 8], tensor.xy[:, 8, 8], tensor.yy[:, 8, 8])
    ).eigenvalues[0]
    assert float(small) < 0.01 * float(large)


def test_patch_axes_read_each_image_at_its_own_centres() -> None:
    images = torch.cat([_straight_edge(0.0), _straight_edge(math.pi / 2)])
    centres = torch.tensor([[[8.0, 8.0], [8.0, 2.0]], [[8.0, 8.0], [30.0, -3.0]]])
    axes = patch_axes(images, centres, stride=4, footprint=3)
    assert axes.shape == (2, 2, 2, 2)
    # image 0, a vertical line (normal x): across is x; image 1, a horizontal one: across is y
    assert float(abs(axes[0, 0, 0, 0])) == pytest.approx(1.0, abs=1e-3)
    assert float(abs(axes[1, 0, 0, 1])) == pytest.approx(1.0, abs=1e-3)
    # away from the line there is no gradient: x and y; centres off the map are clamped
    assert torch.allclose(axes[0, 1], torch.eye(2), atol=1e-6)
    assert torch.allclose(axes[1, 1], torch.eye(2), atol=1e-6)


def test_patch_axes_refuse_centres_for_other_images() -> None:
    with pytest.raises(ValueError, match="2 images but patch centres for 1"):
        patch_axes(torch.zeros(2, 3, 16, 16), torch.zeros(1, 4, 2), stride=4, footprint=3)
