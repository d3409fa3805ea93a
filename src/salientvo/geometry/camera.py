"""Pinhole camera with an inverse-depth point parameterisation.

Intrinsics are tensors (..., 4) ``[fx, fy, cx, cy]`` in pixels. A pixel ``(u, v)`` with
inverse depth ``d`` (1/metres, up to the monocular scale) is the homogeneous point

    X = [(u - cx)/fx, (v - cy)/fy, 1, d]   ~   [x, y, z] = [(u - cx)/fx, (v - cy)/fy, 1] / d,

which stays finite for points at infinity (``d = 0``). Projecting a homogeneous point
``[X, Y, Z, W]`` gives ``(fx X/Z + cx, fy Y/Z + cy)``, independent of ``W``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

# Projection divides by Z clamped to at least this value, so points behind or at the
# camera give finite (if meaningless) pixels; callers mask them with a validity test.
PROJECTION_Z_FLOOR = 0.1


def check_intrinsics(intrinsics: torch.Tensor, name: str = "intrinsics") -> None:
    """Raise a clear error unless ``intrinsics`` is (..., 4) with positive finite focals."""
    if not isinstance(intrinsics, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(intrinsics).__name__}")
    if intrinsics.ndim == 0 or intrinsics.shape[-1] != 4:
        raise ValueError(
            f"{name} must have shape (..., 4) [fx, fy, cx, cy], got {tuple(intrinsics.shape)}"
        )
    if not intrinsics.dtype.is_floating_point:
        raise TypeError(f"{name} must be a floating-point tensor, got {intrinsics.dtype}")
    if not bool(torch.isfinite(intrinsics).all()):
        raise ValueError(f"{name} contains non-finite values")
    if bool((intrinsics[..., :2] <= 0).any()):
        raise ValueError(f"{name}: focal lengths fx, fy must be positive")


@dataclass(frozen=True)
class Projection:
    """Pixels of projected points and, on request, their Jacobians.

    ``jacobian`` is d(u, v)/d(X, Y, Z), shape (..., 2, 3); ``z`` is the (homogeneous) Z.
    """

    uv: torch.Tensor
    z: torch.Tensor
    jacobian: torch.Tensor | None = None


def project(points: torch.Tensor, intrinsics: torch.Tensor, jacobian: bool = False) -> Projection:
    """Project points (..., 3) or homogeneous points (..., 4) with intrinsics (..., 4)."""
    if points.shape[-1] not in (3, 4):
        raise ValueError(f"points must have shape (..., 3) or (..., 4), got {tuple(points.shape)}")
    fx, fy, cx, cy = intrinsics.unbind(-1)
    X, Y, Z = points[..., 0], points[..., 1], points[..., 2]
    inv_z = 1.0 / Z.clamp(min=PROJECTION_Z_FLOOR)
    uv = torch.stack([fx * X * inv_z + cx, fy * Y * inv_z + cy], dim=-1)
    if not jacobian:
        return Projection(uv=uv, z=Z)
    o = torch.zeros_like(X)
    J = torch.stack(
        [fx * inv_z, o, -fx * X * inv_z * inv_z,
         o, fy * inv_z, -fy * Y * inv_z * inv_z],
        dim=-1,
    ).reshape(*uv.shape[:-1], 2, 3)  # fmt: skip
    return Projection(uv=uv, z=Z, jacobian=J)


@dataclass(frozen=True)
class Unprojection:
    """Homogeneous points (..., 4) and, on request, d(point)/d(u, v, d) of shape (..., 4, 3)."""

    points: torch.Tensor
    jacobian: torch.Tensor | None = None


def unproject(
    uv: torch.Tensor, inv_depth: torch.Tensor, intrinsics: torch.Tensor, jacobian: bool = False
) -> Unprojection:
    """Homogeneous points ``[(u-cx)/fx, (v-cy)/fy, 1, d]`` of pixels (..., 2) at inverse depths."""
    if uv.shape[-1] != 2:
        raise ValueError(f"uv must have shape (..., 2), got {tuple(uv.shape)}")
    fx, fy, cx, cy = intrinsics.unbind(-1)
    x = (uv[..., 0] - cx) / fx
    y = (uv[..., 1] - cy) / fy
    x, y, d = torch.broadcast_tensors(x, y, inv_depth)
    pts = torch.stack([x, y, torch.ones_like(x), d], dim=-1)
    if not jacobian:
        return Unprojection(points=pts)
    o = torch.zeros_like(x)
    one = torch.ones_like(x)
    fx_b, fy_b = torch.broadcast_tensors(fx, fy)
    inv_fx = (1.0 / fx_b).expand_as(x)
    inv_fy = (1.0 / fy_b).expand_as(x)
    J = torch.stack(
        [inv_fx, o, o,
         o, inv_fy, o,
         o, o, o,
         o, o, one],
        dim=-1,
    ).reshape(*x.shape, 4, 3)  # fmt: skip
    return Unprojection(points=pts, jacobian=J)
