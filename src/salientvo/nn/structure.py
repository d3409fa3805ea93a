"""The image's structure tensor on the feature grid: in which directions a patch is sure.

Over a window of the image, the structure tensor S = Σ ∇I ∇Iᵀ is Lucas-Kanade's information
matrix of the window's displacement: the eigenvector of its larger eigenvalue points along
the strongest gradient (across a straight image edge), the other along the direction in
which the window cannot be tracked (the aperture problem). The salient selection's edge test
reads its eigenvalues (:func:`salientvo.nn.salient.image_edges`); a network with an oriented
confidence (``NetworkConfig.orientation_footprint``) weighs each edge's flow on its axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from salientvo.nn.pool import avg_pool2d

#: pixel values of the images the structure tensor is computed on (uint8 range)
PIXEL_MAX = 255.0


@dataclass(frozen=True)
class StructureTensor:
    """The three distinct entries of symmetric 2×2 tensors, each of the same shape."""

    xx: torch.Tensor
    xy: torch.Tensor
    yy: torch.Tensor


@dataclass(frozen=True)
class PrincipalAxes:
    #: (..., 2, 2) two orthonormal rows: the strongest direction, then the weakest
    axes: torch.Tensor
    #: (..., 2) the eigenvalues along them: the larger, then the smaller
    eigenvalues: torch.Tensor


def structure_map(image: torch.Tensor, stride: int, footprint: int) -> StructureTensor:
    """The structure tensor (each entry (B, H // stride, W // stride)) of each feature
    pixel's ``footprint``×``footprint`` neighbourhood (feature pixels; zero beyond the map)
    of the images (B, 3, H, W), pixel values 0 … 255, as the mean of ∇I ∇Iᵀ over it (central
    differences of the grey image in [0, 1]). Feature pixel x covers image pixels
    [stride·x, stride·x + stride), as the encoder's stride does."""
    grey = image.float().mean(dim=1, keepdim=True) / PIXEL_MAX
    padded = F.pad(grey, (1, 1, 1, 1), mode="replicate")
    gx = (padded[..., 1:-1, 2:] - padded[..., 1:-1, :-2]) / 2
    gy = (padded[..., 2:, 1:-1] - padded[..., :-2, 1:-1]) / 2
    products = torch.cat([gx * gx, gx * gy, gy * gy], dim=1)
    cells = avg_pool2d(products, stride, stride=stride)
    xx, xy, yy = avg_pool2d(cells, footprint, stride=1, padding=footprint // 2).unbind(dim=1)
    return StructureTensor(xx, xy, yy)


def principal_axes(tensor: StructureTensor) -> PrincipalAxes:
    """Eigen-decomposition of symmetric 2×2 tensors in closed form: the strongest direction
    at angle ½·atan2(2 S_xy, S_xx − S_yy), eigenvalues ½(S_xx + S_yy) ± √(¼(S_xx − S_yy)² +
    S_xy²). A tensor with equal eigenvalues (no gradient, or the same in every direction)
    gets the image's x and y."""
    xx, xy, yy = tensor.xx, tensor.xy, tensor.yy
    theta = 0.5 * torch.atan2(2 * xy, xx - yy)
    c, s = torch.cos(theta), torch.sin(theta)
    axes = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], -2)
    half_trace = (xx + yy) / 2
    root = torch.sqrt(((xx - yy) / 2) ** 2 + xy * xy)
    return PrincipalAxes(axes, torch.stack([half_trace + root, half_trace - root], -1))


def patch_axes(
    images: torch.Tensor, centres: torch.Tensor, stride: int, footprint: int
) -> torch.Tensor:
    """(N, M, 2, 2) the principal axes (:func:`principal_axes`) of the structure tensor
    (:func:`structure_map`) at each of the patch centres (N, M, 2) (feature pixels, rounded
    and kept on the map) of the images (N, 3, H, W)."""
    if images.shape[0] != centres.shape[0]:
        raise ValueError(f"{images.shape[0]} images but patch centres for {centres.shape[0]}")
    tensor = structure_map(images, stride, footprint)
    N, H, W = tensor.xx.shape
    x = centres[..., 0].round().long().clamp(0, W - 1)
    y = centres[..., 1].round().long().clamp(0, H - 1)
    index = (y * W + x).reshape(N, -1)

    def at_centres(entry: torch.Tensor) -> torch.Tensor:
        return torch.gather(entry.reshape(N, H * W), 1, index)

    return principal_axes(
        StructureTensor(at_centres(tensor.xx), at_centres(tensor.xy), at_centres(tensor.yy))
    ).axes
