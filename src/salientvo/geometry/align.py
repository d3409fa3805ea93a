"""Alignment of corresponding 3D positions: Umeyama's SE(3) and Sim(3), and scale only.

Conventions match evo (the field's reference tool) so that figures are comparable:

* ``se3``: rotation and translation minimising Σ‖y − (R x + t)‖²;
* ``sim3``: also a scale, ``y ≈ s R x + t`` (Umeyama 1991, eq. 40–42);
* ``scale``: the Sim(3) solution's scale ``s`` alone, applied about the origin (``y ≈ s x``),
  which is what ``evo_ape --correct_scale`` without ``--align`` does;
* ``none``: the identity.
"""

from __future__ import annotations

from enum import StrEnum

import torch

from salientvo.geometry.lie import Sim3, matrix_to_quat


class Alignment(StrEnum):
    SIM3 = "sim3"
    SE3 = "se3"
    SCALE = "scale"
    NONE = "none"


class AlignmentError(ValueError):
    """The positions do not determine the requested alignment (too few or degenerate)."""


def _check_positions(x: torch.Tensor, y: torch.Tensor) -> None:
    if x.ndim != 2 or x.shape[-1] != 3 or x.shape != y.shape:
        raise ValueError(
            f"source and target positions must both have shape (N, 3), got {tuple(x.shape)} and "
            f"{tuple(y.shape)}"
        )


def _proper_svd(cov: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Umeyama's step: the SVD ``U D Vh`` of the (3, 3) cross-covariance and the sign
    matrix S (diagonal, S[2] = −1 where ``det U · det Vh < 0``) that makes ``U S Vh`` a
    proper rotation."""
    U, D, Vh = torch.linalg.svd(cov)
    S = torch.ones(3, dtype=cov.dtype, device=cov.device)
    if float(torch.linalg.det(U) * torch.linalg.det(Vh)) < 0:
        S[2] = -1.0
    return U @ torch.diag(S) @ Vh, D, S


def umeyama(source: torch.Tensor, target: torch.Tensor, with_scale: bool = True) -> Sim3:
    """The similarity (scale fixed to 1 unless ``with_scale``) that maps ``source`` onto
    ``target`` in the least-squares sense. Positions are (N, 3); computed in float64."""
    _check_positions(source, target)
    n = source.shape[0]
    if n < 3:
        raise AlignmentError(f"alignment needs at least 3 corresponding positions, got {n}")
    x = source.to(torch.float64)
    y = target.to(torch.float64)
    mean_x, mean_y = x.mean(0), y.mean(0)
    xc, yc = x - mean_x, y - mean_y
    var_x = (xc * xc).sum() / n
    cov = yc.T @ xc / n
    R, D, S = _proper_svd(cov)
    eps = torch.finfo(torch.float64).eps
    if int((eps * max(float(D[0]), 1.0) < D).sum()) < 2 or float(var_x) <= eps:
        raise AlignmentError("positions are degenerate (collinear or coincident): cannot align")
    s = (D * S).sum() / var_x if with_scale else torch.tensor(1.0, dtype=torch.float64)
    t = mean_y - s * (R @ mean_x)
    return Sim3.from_parts(t, matrix_to_quat(R), s)


def umeyama_scale(source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The scale of the least-squares similarity mapping ``source`` onto ``target`` (N, 3).

    Unlike :func:`umeyama` this only needs the source positions to be spread (collinear
    positions, e.g. a camera driving straight, determine the scale but not the rotation).
    Not differentiable: the result is detached.
    """
    _check_positions(source, target)
    x = source.detach().to(torch.float64)
    y = target.detach().to(torch.float64)
    xc, yc = x - x.mean(0), y - y.mean(0)
    var_x = (xc * xc).sum() / x.shape[0]
    if x.shape[0] < 2 or float(var_x) <= torch.finfo(torch.float64).eps:
        raise AlignmentError("source positions are coincident: the scale is undetermined")
    _, D, S = _proper_svd(yc.T @ xc / x.shape[0])
    return (D * S).sum() / var_x


def differentiable_umeyama_scale(source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """:func:`umeyama_scale` as a closed form inside the autograd graph: the least-squares
    scale ``Σ⟨R (x − x̄), y − ȳ⟩ / Σ‖x − x̄‖²`` at Umeyama's rotation R (held fixed: at the
    optimum the cost is stationary in R), in the dtype of ``source``. Equal in value to
    :func:`umeyama_scale`, differentiable in both position sets."""
    _check_positions(source, target)
    x = source.detach().to(torch.float64)
    y = target.detach().to(torch.float64)
    xc, yc = x - x.mean(0), y - y.mean(0)
    if x.shape[0] < 2 or float((xc * xc).sum() / x.shape[0]) <= torch.finfo(torch.float64).eps:
        raise AlignmentError("source positions are coincident: the scale is undetermined")
    R = _proper_svd(yc.T @ xc)[0].to(source.dtype)
    sc = source - source.mean(0)
    tc = (target - target.mean(0)).to(source.dtype)
    return ((sc @ R.T) * tc).sum() / (sc * sc).sum()


def align_positions(source: torch.Tensor, target: torch.Tensor, mode: Alignment | str) -> Sim3:
    """The transform of the requested ``mode`` that best maps ``source`` onto ``target``."""
    mode = Alignment(mode)
    if mode is Alignment.NONE:
        _check_positions(source, target)
        return Sim3.identity(dtype=torch.float64)
    if mode is Alignment.SE3:
        return umeyama(source, target, with_scale=False)
    sim3 = umeyama(source, target, with_scale=True)
    if mode is Alignment.SIM3:
        return sim3
    identity = Sim3.identity(dtype=torch.float64)
    return Sim3(torch.cat([identity.data[:7], sim3.data[7:]]))
