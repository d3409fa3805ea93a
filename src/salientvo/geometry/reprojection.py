"""Reprojection of patches between frames, with analytic Jacobians (paper §III-A).

The paper writes ``P̃^ij_k ~ K T^j (T^i)⁻¹ K⁻¹ P^i_k`` with ``T`` mapping world to camera.
salientvo stores every pose as ``T_world_cam`` (camera to world). The one conversion lives
in :func:`relative_pose`: ``T_target_source = T_world_cam[target]⁻¹ · T_world_cam[source]``,
which is the paper's ``T^j (T^i)⁻¹``.

Pose Jacobians are taken with respect to the bundle adjustment's update rule, a right
(body-frame) perturbation of each camera-to-world pose, ``T_world_cam ← T_world_cam ·
Exp(xi)`` with ``xi = [rho, phi]``. With ``T_ts = T_target_source`` and ``J_T`` the
derivative of the projection with respect to a left perturbation of ``T_ts``:

* perturbing the source pose gives ``T_ts · Exp(xi)``, so ``J_source = J_proj R_ts [w I,
  -p_src^]`` (equal to ``J_T · Ad(T_ts)``);
* perturbing the target pose gives ``Exp(-xi) · T_ts``, so ``J_target = -J_T``.

Everything is written as broadcast element-wise products (no batched tiny matmuls), which
is several times faster on the CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from salientvo.geometry.camera import check_intrinsics, project, unproject
from salientvo.geometry.lie import SE3

# A reprojection is valid only if the point's homogeneous depth in the target camera,
# Z_h = z_target / z_source (for inverse depth d = 1/z_source), exceeds this ratio: the
# point is in front of the target camera and not more than 5× closer to it than to the
# source camera. A ratio, so the test does not depend on the unknown monocular scale.
# DPVO's value.
MIN_DEPTH_RATIO = 0.2


@dataclass(frozen=True)
class Edges:
    """Edges of a patch graph: patch ``patch[e]`` of frame ``source[e]`` seen in ``target[e]``."""

    source: torch.Tensor
    target: torch.Tensor
    patch: torch.Tensor

    def __post_init__(self) -> None:
        for name in ("source", "target", "patch"):
            value = getattr(self, name)
            if not isinstance(value, torch.Tensor) or value.ndim != 1:
                raise ValueError(f"edges.{name} must be a 1-D tensor")
            if value.dtype != torch.long:
                raise TypeError(f"edges.{name} must be int64 (torch.long), got {value.dtype}")
        n = self.source.shape[0]
        if self.target.shape[0] != n or self.patch.shape[0] != n:
            raise ValueError(
                "edges.source, edges.target and edges.patch must have the same length, got "
                f"{n}, {self.target.shape[0]}, {self.patch.shape[0]}"
            )

    def __len__(self) -> int:
        return self.source.shape[0]

    def check_bounds(self, num_frames: int, num_patches: int) -> None:
        """Raise unless every index refers to an existing frame and patch."""
        if len(self) == 0:
            return
        for name, bound in (("source", num_frames), ("target", num_frames), ("patch", num_patches)):
            value = getattr(self, name)
            lo, hi = int(value.min()), int(value.max())
            if lo < 0 or hi >= bound:
                raise ValueError(f"edges.{name} has indices in [{lo}, {hi}], outside [0, {bound})")


def relative_pose(T_world_cam: SE3, source: torch.Tensor, target: torch.Tensor) -> SE3:
    """``T_target_source`` for each (source, target) pair: maps source-camera points into the
    target camera. The only place where camera-to-world poses are turned around."""
    return T_world_cam[target].inv().compose(T_world_cam[source])


def _relative_rotations_translations(
    T_world_cam: SE3, source: torch.Tensor, target: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotation matrices (E, 3, 3) and translations (E, 3) of ``T_target_source`` per edge.

    A graph has far fewer frame pairs than edges, so when N² < E the relative poses of all
    N² pairs are computed once and gathered (same arithmetic per pair, so same values).
    """
    N = T_world_cam.shape[0]
    E = source.shape[0]
    if N * N < E:
        src_all = torch.arange(N, device=source.device).repeat(N)
        tgt_all = torch.arange(N, device=source.device).repeat_interleave(N)
        T_pairs = relative_pose(T_world_cam, src_all, tgt_all)
        pair = target * N + source
        return T_pairs.rotation_matrix()[pair], T_pairs.translation[pair]
    T_ts = relative_pose(T_world_cam, source, target)
    return T_ts.rotation_matrix(), T_ts.translation


@dataclass(frozen=True)
class Reprojection:
    """Result of :func:`reproject` for E edges of K pixels each.

    ``coords`` (E, K, 2): pixels in the target frame. ``valid`` (E, K): in front of the target
    camera and not too close (see :data:`MIN_DEPTH_RATIO`). ``depth_ratio`` (E, K): Z_h.
    Jacobians, when requested (zero where not valid): ``J_source`` and ``J_target``
    (E, K, 2, 6) for the right-perturbed poses, ``J_inv_depth`` (E, K, 2).
    """

    coords: torch.Tensor
    valid: torch.Tensor
    depth_ratio: torch.Tensor
    J_source: torch.Tensor | None = None
    J_target: torch.Tensor | None = None
    J_inv_depth: torch.Tensor | None = None


def _per_frame_intrinsics(intrinsics: torch.Tensor, num_frames: int) -> torch.Tensor:
    check_intrinsics(intrinsics)
    if intrinsics.ndim == 1:
        return intrinsics.expand(num_frames, 4)
    if intrinsics.shape != (num_frames, 4):
        raise ValueError(
            f"intrinsics must have shape (4,) or (N, 4) with N = {num_frames} frames, got "
            f"{tuple(intrinsics.shape)}"
        )
    return intrinsics


def reproject(
    T_world_cam: SE3,
    intrinsics: torch.Tensor,
    source_uv: torch.Tensor,
    inv_depth: torch.Tensor,
    source: torch.Tensor,
    target: torch.Tensor,
    jacobians: bool = False,
    min_depth_ratio: float = MIN_DEPTH_RATIO,
) -> Reprojection:
    """Reproject pixels of source frames into target frames.

    Args:
        T_world_cam: (N,) camera-to-world poses.
        intrinsics: (4,) shared or (N, 4) per-frame ``[fx, fy, cx, cy]``.
        source_uv: (E, K, 2) pixels in frame ``source[e]``.
        inv_depth: (E,) one inverse depth per edge (a patch), or (E, K) per pixel.
        source, target: (E,) frame indices.
        jacobians: also return the analytic Jacobians.
    """
    if len(T_world_cam.shape) != 1:
        raise ValueError(
            f"T_world_cam must be a 1-D batch of poses, got shape {tuple(T_world_cam.shape)}"
        )
    num_frames = T_world_cam.shape[0]
    K_all = _per_frame_intrinsics(intrinsics, num_frames)
    if source_uv.ndim != 3 or source_uv.shape[-1] != 2:
        raise ValueError(f"source_uv must have shape (E, K, 2), got {tuple(source_uv.shape)}")
    E, K = source_uv.shape[:2]
    if source.shape != (E,) or target.shape != (E,):
        raise ValueError(
            f"source and target must have shape ({E},) to match source_uv, got "
            f"{tuple(source.shape)} and {tuple(target.shape)}"
        )
    if inv_depth.shape not in ((E,), (E, K)):
        raise ValueError(
            f"inv_depth must have shape ({E},) or ({E}, {K}), got {tuple(inv_depth.shape)}"
        )
    d = inv_depth[:, None].expand(E, K) if inv_depth.ndim == 1 else inv_depth

    R_ts, t_ts = _relative_rotations_translations(T_world_cam, source, target)
    R_ts = R_ts[:, None]  # (E, 1, 3, 3)
    t_ts = t_ts[:, None, :]  # (E, 1, 3)
    X_src = unproject(source_uv, d, K_all[source][:, None, :]).points  # (E, K, 4)
    p_src = X_src[..., :3]
    # X_tgt = T_ts X_src in homogeneous coordinates: [R p + t d, d].
    p_tgt = (R_ts * p_src[..., None, :]).sum(-1) + t_ts * d[..., None]
    proj = project(p_tgt, K_all[target][:, None, :], jacobian=jacobians)
    valid = proj.z > min_depth_ratio
    if not jacobians:
        return Reprojection(coords=proj.uv, valid=valid, depth_ratio=proj.z)

    # Rows a of d(u, v)/d p_tgt, zeroed where the reprojection is invalid.
    a = proj.jacobian * valid[..., None, None]  # (E, K, 2, 3)
    w = d[..., None, None]  # homogeneous coordinate of the point, (E, K, 1, 1)
    # Left perturbation of T_ts: d p_tgt / d[rho, phi] = [w I, -p_tgt^]; a^T (-p^) = (p × a)^T.
    J_T = torch.cat([w * a, torch.linalg.cross(p_tgt[..., None, :].expand_as(a), a, dim=-1)], -1)
    # Right perturbation of the source pose: d p_tgt / d xi = R [w I, -p_src^].
    aR = (a[..., :, None] * R_ts[:, :, None]).sum(-2)  # rows a^T R, (E, K, 2, 3)
    J_source = torch.cat(
        [w * aR, torch.linalg.cross(p_src[..., None, :].expand_as(aR), aR, dim=-1)], -1
    )
    # p_tgt = R p_src + t d  =>  d p_tgt / d d = t.
    J_inv_depth = (a * t_ts[:, :, None, :]).sum(-1)
    return Reprojection(
        coords=proj.uv,
        valid=valid,
        depth_ratio=proj.z,
        J_source=J_source,
        J_target=-J_T,
        J_inv_depth=J_inv_depth,
    )


def patch_offsets(
    radius: int, dtype: torch.dtype, device: torch.device | None = None
) -> torch.Tensor:
    """Pixel offsets (P², 2) ``(du, dv)`` of a (2r+1)×(2r+1) patch, row-major (v outer, u inner)."""
    if radius < 0:
        raise ValueError(f"radius must be non-negative, got {radius}")
    r = torch.arange(-radius, radius + 1, dtype=dtype, device=device)
    dv, du = torch.meshgrid(r, r, indexing="ij")
    return torch.stack([du.reshape(-1), dv.reshape(-1)], dim=-1)


def reproject_patches(
    T_world_cam: SE3,
    intrinsics: torch.Tensor,
    centres: torch.Tensor,
    inv_depth: torch.Tensor,
    edges: Edges,
    radius: int,
    jacobians: bool = False,
    min_depth_ratio: float = MIN_DEPTH_RATIO,
) -> Reprojection:
    """Reproject every pixel of (2r+1)² patches along the edges of a patch graph.

    ``centres`` (M, 2) are the patch centres in their source frame, ``inv_depth`` (M,) one
    inverse depth per patch (the patch is fronto-parallel). Returns (E, P², ...) results in
    the pixel order of :func:`patch_offsets`.
    """
    M = centres.shape[0]
    if centres.shape != (M, 2):
        raise ValueError(f"centres must have shape (M, 2), got {tuple(centres.shape)}")
    if inv_depth.shape != (M,):
        raise ValueError(
            f"inv_depth must have shape ({M},) to match centres, got {tuple(inv_depth.shape)}"
        )
    edges.check_bounds(T_world_cam.shape[0], M)
    offsets = patch_offsets(radius, centres.dtype, centres.device)
    uv = centres[edges.patch][:, None, :] + offsets[None]
    return reproject(
        T_world_cam,
        intrinsics,
        uv,
        inv_depth[edges.patch],
        edges.source,
        edges.target,
        jacobians=jacobians,
        min_depth_ratio=min_depth_ratio,
    )
