"""Synthetic bundle-adjustment problems with known truth.

Used by the tests (exact convergence, agreement with a reference solver), the install
self-check and the BA benchmark. A camera moves sideways and forwards along a gently
curving path while turning a little; every patch is a 3D point seen from its own frame at
a random pixel and depth, linked to the frames of a window around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges, reproject


@dataclass(frozen=True)
class SyntheticBAConfig:
    num_frames: int = 8
    patches_per_frame: int = 64
    #: (height, width) in pixels
    image_size: tuple[int, int] = (480, 640)
    #: fx, fy, cx, cy (TartanAir's camera)
    intrinsics: tuple[float, float, float, float] = (320.0, 320.0, 320.0, 240.0)
    depth_min_m: float = 2.0
    depth_max_m: float = 10.0
    step_m: float = 0.25
    yaw_step_deg: float = 2.0
    #: a patch of frame i is linked to frames j with |i - j| <= edge_window (None: all)
    edge_window: int | None = None
    #: the first frames keep their true pose (the gauge)
    fixed_frames: int = 2
    pose_noise_m: float = 0.05
    pose_noise_deg: float = 3.0
    #: relative error of the initial inverse depths (each is off by exactly this fraction)
    inv_depth_noise: float = 0.3
    target_noise_px: float = 0.0
    #: uniform weights in [weight_min, 1] per edge and axis (1.0: all ones)
    weight_min: float = 1.0
    #: fraction of edges whose target is moved far away and given zero weight
    outlier_fraction: float = 0.0
    outlier_offset_px: float = 40.0
    dtype: torch.dtype = torch.float64
    seed: int = 0


@dataclass(frozen=True)
class SyntheticBAProblem:
    T_world_cam_true: SE3
    inv_depth_true: torch.Tensor
    T_world_cam_init: SE3
    inv_depth_init: torch.Tensor
    centres: torch.Tensor
    intrinsics: torch.Tensor
    edges: Edges
    targets: torch.Tensor
    weights: torch.Tensor
    free_poses: torch.Tensor
    image_size: tuple[int, int]
    outliers: torch.Tensor  # (E,) bool
    #: (M,) patches seen from at least one other frame: only their depth is observable
    observed: torch.Tensor


def _true_trajectory(cfg: SyntheticBAConfig) -> SE3:
    i = torch.arange(cfg.num_frames, dtype=cfg.dtype)
    yaw = torch.deg2rad(torch.tensor(cfg.yaw_step_deg, dtype=cfg.dtype)) * i
    pitch = 0.02 * torch.sin(0.7 * i)
    x = cfg.step_m * i
    y = 0.05 * torch.sin(0.9 * i)
    z = 0.5 * cfg.step_m * i
    xi = torch.stack([x, y, z, pitch, yaw, torch.zeros_like(i)], dim=-1)
    # Exp of the stacked vector is a smooth path; only the values matter, not the curve type.
    return SE3.exp(xi)


def _random_unit(n: int, generator: torch.Generator, dtype: torch.dtype) -> torch.Tensor:
    v = torch.randn(n, 3, generator=generator, dtype=dtype)
    return v / v.norm(dim=-1, keepdim=True)


def make_synthetic_ba_problem(cfg: SyntheticBAConfig | None = None) -> SyntheticBAProblem:
    cfg = cfg or SyntheticBAConfig()
    g = torch.Generator().manual_seed(cfg.seed)
    N, P = cfg.num_frames, cfg.patches_per_frame
    height, width = cfg.image_size
    T_true = _true_trajectory(cfg)
    K = torch.tensor(cfg.intrinsics, dtype=cfg.dtype)

    # Patches: random pixels (away from the border) and depths in their own frame.
    M = N * P
    patch_frame = torch.arange(N).repeat_interleave(P)
    u = 8 + (width - 16) * torch.rand(M, generator=g, dtype=cfg.dtype)
    v = 8 + (height - 16) * torch.rand(M, generator=g, dtype=cfg.dtype)
    centres = torch.stack([u, v], dim=-1)
    depth = cfg.depth_min_m + (cfg.depth_max_m - cfg.depth_min_m) * torch.rand(
        M, generator=g, dtype=cfg.dtype
    )
    inv_depth_true = 1.0 / depth

    # Edges: every patch to every frame of its window (the self edge included), kept only
    # where the true reprojection is valid and inside the image.
    kk, jj = torch.meshgrid(torch.arange(M), torch.arange(N), indexing="ij")
    kk, jj = kk.reshape(-1), jj.reshape(-1)
    ii = patch_frame[kk]
    if cfg.edge_window is not None:
        near = (ii - jj).abs() <= cfg.edge_window
        kk, jj, ii = kk[near], jj[near], ii[near]
    rep = reproject(T_true, K, centres[kk][:, None], inv_depth_true[kk], ii, jj)
    uv = rep.coords[:, 0]
    visible = (
        rep.valid[:, 0]
        & (uv[:, 0] >= 0)
        & (uv[:, 0] < width)
        & (uv[:, 1] >= 0)
        & (uv[:, 1] < height)
    )
    edges = Edges(source=ii[visible], target=jj[visible], patch=kk[visible])
    targets = uv[visible]
    E = len(edges)
    if cfg.target_noise_px > 0:
        targets = targets + cfg.target_noise_px * torch.randn(E, 2, generator=g, dtype=cfg.dtype)
    weights = cfg.weight_min + (1.0 - cfg.weight_min) * torch.rand(
        E, 2, generator=g, dtype=cfg.dtype
    )
    outliers = torch.rand(E, generator=g, dtype=cfg.dtype) < cfg.outlier_fraction
    offsets = cfg.outlier_offset_px * _random_unit(E, g, cfg.dtype)[:, :2]
    targets = torch.where(outliers[:, None], targets + offsets, targets)
    weights = torch.where(outliers[:, None], torch.zeros_like(weights), weights)

    # Initial estimate: free poses moved by exactly the configured amounts, random directions.
    free = torch.arange(N) >= cfg.fixed_frames
    dt = cfg.pose_noise_m * _random_unit(N, g, cfg.dtype)
    dphi = math.radians(cfg.pose_noise_deg) * _random_unit(N, g, cfg.dtype)
    delta = torch.where(
        free[:, None], torch.cat([dt, dphi], dim=-1), torch.zeros(N, 6, dtype=cfg.dtype)
    )
    T_init = T_true.retract(delta)
    sign = torch.where(torch.rand(M, generator=g) < 0.5, -1.0, 1.0).to(cfg.dtype)
    inv_depth_init = inv_depth_true * (1.0 + cfg.inv_depth_noise * sign)
    seen_elsewhere = (edges.source != edges.target) & ~outliers
    observed = torch.zeros(M, dtype=torch.bool)
    observed[edges.patch[seen_elsewhere]] = True
    return SyntheticBAProblem(
        T_world_cam_true=T_true,
        inv_depth_true=inv_depth_true,
        T_world_cam_init=T_init,
        inv_depth_init=inv_depth_init,
        centres=centres,
        intrinsics=K,
        edges=edges,
        targets=targets,
        weights=weights,
        free_poses=free,
        image_size=cfg.image_size,
        outliers=outliers,
        observed=observed,
    )


@dataclass(frozen=True)
class PoseErrors:
    translation_m: float
    rotation_deg: float


def max_pose_error(T_a: SE3, T_b: SE3) -> PoseErrors:
    """Largest translation and rotation difference between corresponding poses."""
    diff = T_a.inv().compose(T_b).log()
    return PoseErrors(
        translation_m=float((T_a.translation - T_b.translation).norm(dim=-1).max()),
        rotation_deg=math.degrees(float(diff[:, 3:].norm(dim=-1).max())),
    )
