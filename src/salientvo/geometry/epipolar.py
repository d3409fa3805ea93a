"""Epipolar geometry of two pinhole views: the fundamental matrix and the Sampson distance.

For the relative pose ``T_j_i`` (camera i → camera j: ``X_j = R X_i + t``) and intrinsics
``K_i``, ``K_j`` (``[fx, fy, cx, cy]``), a pixel ``x_i`` of view i and its match ``x_j`` in
view j satisfy ``x_jᵀ F x_i = 0`` with ``F = K_j⁻ᵀ [t]ₓ R K_i⁻¹``. The Sampson distance is the
first-order distance (pixels) of the pair from that constraint; for a fixed ``x_i`` it is
the distance of ``x_j`` to the epipolar line ``F x_i`` up to a factor of at most √2 (exact
when the other image's term vanishes). It depends on the direction of ``t`` only, not on
its length (no depth, no scale), and is undefined for ``t = 0`` (a pure rotation).
"""

from __future__ import annotations

import torch

from salientvo.geometry.lie import SE3


def _skew(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) → (..., 3, 3) cross-product matrices."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack(
        [torch.stack([o, -z, y], -1), torch.stack([z, o, -x], -1), torch.stack([-y, x, o], -1)],
        -2,
    )


def _inverse_intrinsics(intrinsics: torch.Tensor) -> torch.Tensor:
    """(..., 4) ``[fx, fy, cx, cy]`` → (..., 3, 3) K⁻¹."""
    fx, fy, cx, cy = intrinsics.unbind(-1)
    o, one = torch.zeros_like(fx), torch.ones_like(fx)
    return torch.stack(
        [
            torch.stack([1 / fx, o, -cx / fx], -1),
            torch.stack([o, 1 / fy, -cy / fy], -1),
            torch.stack([o, o, one], -1),
        ],
        -2,
    )


def fundamental_matrix(
    T_j_i: SE3, intrinsics_i: torch.Tensor, intrinsics_j: torch.Tensor
) -> torch.Tensor:
    """(..., 3, 3) fundamental matrices of batched relative poses, with the translation
    normalised to unit length (so that F does not scale with the baseline); a zero
    translation gives F = 0."""
    t = T_j_i.translation
    length = t.norm(dim=-1, keepdim=True)
    direction = t / length.clamp_min(torch.finfo(t.dtype).tiny)
    E = _skew(direction) @ T_j_i.rotation_matrix()
    inv_i, inv_j = _inverse_intrinsics(intrinsics_i), _inverse_intrinsics(intrinsics_j)
    return inv_j.transpose(-1, -2) @ E @ inv_i


def sampson_distance(F: torch.Tensor, x_i: torch.Tensor, x_j: torch.Tensor) -> torch.Tensor:
    """(...,) Sampson distances (pixels) of matches ``x_i`` ↔ ``x_j`` (..., 2) under the
    fundamental matrices F (..., 3, 3); 0 where F x_i and Fᵀ x_j both vanish (no constraint,
    e.g. F = 0)."""
    ones = torch.ones_like(x_i[..., :1])
    hi, hj = torch.cat([x_i, ones], -1), torch.cat([x_j, ones], -1)
    Fx = (F @ hi[..., None])[..., 0]  # the epipolar line of x_i in view j
    Ftx = (F.transpose(-1, -2) @ hj[..., None])[..., 0]
    algebraic = (hj * Fx).sum(-1)
    gradient_sq = Fx[..., 0] ** 2 + Fx[..., 1] ** 2 + Ftx[..., 0] ** 2 + Ftx[..., 1] ** 2
    defined = gradient_sq > 0
    safe = torch.where(defined, gradient_sq, torch.ones_like(gradient_sq))
    squared = algebraic**2 / safe
    # sqrt with a zero (not infinite or NaN) gradient where the distance is 0
    positive = defined & (squared > 0)
    root = torch.where(positive, squared, torch.ones_like(squared)).sqrt()
    return torch.where(positive, root, torch.zeros_like(squared))
