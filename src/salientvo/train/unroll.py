"""Pose-only training: the odometry unrolled over a clip, with the loss of eq. 10 (§III-D).

The schedule follows DPVO's training unroll. All frames are encoded; every frame selects
its patches (random for pose training; salient-pool + random for refining, eq. 11), with
inverse depths drawn uniformly in (0, 1) and every pose at the identity. The graph starts
with the first ``init_frames`` frames, each patch linked to every one of those frames (its
own included, as the odometry's graph has it);
from update ``init_frames`` on, each update adds the next frame (pose copied from the
previous one, or, with the stage's damping factors, the odometry's motion-model
prediction; its patches at the median inverse depth of the two previous frames, edges
from all earlier patches into it and from its patches to all frames so far). Each update:
reproject (poses and depths detached), correlate, run the update operator, then two
Gauss-Newton steps of the weighted BA (first pose fixed) give poses through which the
pose loss back-propagates into δ and Σ. The loss is the mean over updates from
``loss_from_update`` on. Nothing here reads depth, flow or any label but the poses.

With the stage's ``start`` (:class:`~salientvo.train.config.PerturbedStart`) the poses
start instead at the ground truth (relative to the first frame) with each later frame
disturbed by random noise, and a frame the unroll adds keeps its disturbed start (or, with
``added_frames_from_motion_model``, starts at the motion model's prediction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges, reproject_patches
from salientvo.nn.correlation import correlate, feature_pyramid, patch_features
from salientvo.nn.network import SalientVONet
from salientvo.nn.salient import PatchSelection, SalientConfig, select_mixed
from salientvo.optim.ba import bundle_adjust
from salientvo.train.clips import TrainingClip
from salientvo.train.config import PerturbedStart, PoseStageConfig
from salientvo.train.losses import MIN_STEP_LENGTH, ScaleMode, mean_step, pose_loss
from salientvo.vo.motion import predict_pose
from salientvo.vo.predictor import feature_intrinsics


@dataclass(frozen=True)
class UnrollLoss:
    total: torch.Tensor
    #: at the last update: mean translation (ground-truth units) and rotation (deg) errors
    translation: float
    rotation_deg: float
    scale: float
    edges: int

    def log(self) -> dict[str, float]:
        return {
            "loss": float(self.total.detach()),
            "translation_err": self.translation,
            "rotation_err_deg": self.rotation_deg,
            "scale": self.scale,
            "edges": float(self.edges),
        }


def edges_between(
    sources: torch.Tensor,
    targets: torch.Tensor,
    M: int,
    device: torch.device,
    include_self: bool = True,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(source, target, patch) edges from every one of the M patches of each ``sources``
    frame to every ``targets`` frame (patch index = frame · M + k)."""
    i, j = torch.meshgrid(sources, targets, indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)
    if not include_self:
        i, j = i[i != j], j[i != j]
    k = torch.arange(M, device=device)
    source = i.repeat_interleave(M)
    target = j.repeat_interleave(M)
    patch = source * M + k.repeat(i.numel())
    return source, target, patch


def select_patches(
    fmap: torch.Tensor,
    num_salient: int,
    num_random: int,
    nms_radius: int,
    border: int,
    generator: torch.Generator,
) -> PatchSelection:
    """Each frame's patch set: salient-pool + random centres (eq. 11; only random if 0
    salient), the salient ones first."""
    config = SalientConfig(num_patches=max(num_salient, 1), nms_radius=nms_radius, border=border)
    return select_mixed(fmap.detach(), num_salient, num_random, generator, config)


def new_frame_pose(T_world_cam: SE3, config: PoseStageConfig) -> SE3:
    """The initial pose of a frame added after the N poses of ``T_world_cam`` (N >= 2): the
    motion model's prediction from the last two (with 0 / 0 damping: the last pose)."""
    return predict_pose(
        SE3(T_world_cam.data[-2]),
        SE3(T_world_cam.data[-1]),
        config.translation_damping,
        config.rotation_damping,
    )


def start_added_frame(poses: torch.Tensor, n: int, config: PoseStageConfig) -> torch.Tensor:
    """The (N, 7) poses with frame n, which the unroll adds after frames 0 … n-1, at its
    start: the motion model's prediction from the current estimate of those, or, from a
    :class:`PerturbedStart` without ``added_frames_from_motion_model``, its disturbed start
    (unchanged)."""
    if config.start is not None and not config.start.added_frames_from_motion_model:
        return poses
    poses = poses.clone()
    poses[n] = new_frame_pose(SE3(poses[:n]), config).data
    return poses


#: the initial inverse depths are uniform in (0, 1)
MEAN_INITIAL_INV_DEPTH = 0.5


def perturbed_start(
    T_world_cam: SE3, fx_feature: float, start: PerturbedStart, generator: torch.Generator
) -> SE3:
    """The (N,) start poses of :class:`PerturbedStart` for true poses ``T_world_cam``.

    The true poses relative to the first frame, their translations in units of
    ``unit = step_parallax_px / (fx_feature · MEAN_INITIAL_INV_DEPTH)`` per mean true step
    (so that the random initial depths see about that parallax per step), each frame but
    the first then moved by Exp(ξ) in its own frame, ξ Gaussian per axis: translation
    σ = translation_noise_steps · unit, rotation σ = rotation_noise_deg, both times one
    factor per clip drawn uniformly from ``noise_scale``."""
    T = SE3(T_world_cam.data.to(torch.float64))
    relative = SE3(T.data[:1]).inv().compose(T)
    step = mean_step(T).clamp_min(MIN_STEP_LENGTH)
    unit = start.step_parallax_px / (fx_feature * MEAN_INITIAL_INV_DEPTH)
    scaled = SE3(torch.cat([relative.translation * (unit / step), relative.quaternion], dim=-1))
    N = T.shape[0]
    low, high = start.noise_scale
    factor = low
    if high > low:  # (a fixed factor draws nothing: the same noise as before the option)
        factor += (high - low) * float(torch.rand((), generator=generator, dtype=torch.float64))
    noise = torch.randn(N, 6, generator=generator, dtype=torch.float64) * factor
    noise[:, :3] *= start.translation_noise_steps * unit
    noise[:, 3:] *= math.radians(start.rotation_noise_deg)
    noise[0] = 0.0
    return scaled.compose(SE3.exp(noise.to(T.data.device)))


def pose_unroll_loss(
    model: SalientVONet,
    clip: TrainingClip,
    config: PoseStageConfig,
    scale_mode: ScaleMode,
    generator: torch.Generator,
) -> UnrollLoss:
    net = model.config
    device = next(model.parameters()).device
    images = clip.images.to(device)
    N = images.shape[0]
    encoded = model.encode(images)
    fmap, cmap = encoded.matching, encoded.context
    centres = select_patches(
        fmap, config.num_salient, config.num_random, config.nms_radius, net.patch_radius, generator
    ).coords
    M = centres.shape[1]
    frame_of_patch = torch.arange(N, device=device).repeat_interleave(M)
    flat_centres = centres.reshape(N * M, 2)
    patches = patch_features(fmap, frame_of_patch, flat_centres, net.patch_radius)
    context = patch_features(cmap, frame_of_patch, flat_centres, 0)[:, :, 0, 0]
    pyramid = feature_pyramid(fmap, net.corr_levels)
    K = feature_intrinsics(clip.intrinsics.to(device))
    feature_size = (fmap.shape[2], fmap.shape[3])
    T_true = SE3(clip.T_world_cam.data.to(device))

    if config.start is None:
        poses = SE3.identity(N, device=device).data
    else:
        start = perturbed_start(T_true, float(K[0]), config.start, generator)
        poses = start.data.to(device=device, dtype=torch.float32)
    inv_depth = torch.rand(N * M, generator=generator).to(device)
    n = config.init_frames
    first = torch.arange(n, device=device)
    source, target, patch = edges_between(first, first, M, device)
    hidden = torch.zeros(source.shape[0], net.context_dim, device=device)
    P = net.patch_size
    losses = []
    last = None
    for step in range(config.updates):
        poses, inv_depth = poses.detach(), inv_depth.detach()
        if step >= config.init_frames and n < N:
            poses = start_added_frame(poses, n, config)
            previous = inv_depth[(n - 2) * M : n * M]
            inv_depth = inv_depth.clone()
            inv_depth[n * M : (n + 1) * M] = previous.median()
            old = torch.arange(n, device=device)
            new = torch.tensor([n], device=device)
            s1, t1, p1 = edges_between(old, new, M, device)
            s2, t2, p2 = edges_between(new, torch.arange(n + 1, device=device), M, device)
            source = torch.cat([source, s1, s2])
            target = torch.cat([target, t1, t2])
            patch = torch.cat([patch, p1, p2])
            added = s1.shape[0] + s2.shape[0]
            hidden = torch.cat([hidden, hidden.new_zeros(added, net.context_dim)])
            n += 1
        edges = Edges(source, target, patch)
        T = SE3(poses[:n])
        centres_n, depth_n = flat_centres[: n * M], inv_depth[: n * M]
        coords = reproject_patches(T, K, centres_n, depth_n, edges, radius=net.patch_radius)
        coords = coords.coords.reshape(-1, P, P, 2).detach()
        corr = correlate(pyramid, net.corr_levels, patches, patch, target, coords, net.corr_radius)
        out = model.update(hidden, context[patch], corr, source, target, patch)
        hidden = out.hidden
        targets = coords[:, P // 2, P // 2] + out.delta
        result = bundle_adjust(
            T,
            depth_n,
            centres_n,
            K,
            edges,
            targets,
            out.weight,
            image_size=feature_size,
            config=config.ba,
        )
        poses = torch.cat([result.T_world_cam.data, poses[n:]])
        inv_depth = torch.cat([result.inv_depth, inv_depth[n * M :]])
        if step >= config.loss_from_update:
            last = pose_loss(result.T_world_cam, T_true[:n], scale_mode, config.max_scale)
            losses.append(last.loss)
    if last is None:
        raise ValueError("loss_from_update must be below the number of updates")
    return UnrollLoss(
        total=torch.stack(losses).mean(),
        translation=float(last.translation),
        rotation_deg=float(last.rotation_deg),
        scale=last.scale,
        edges=int(source.shape[0]),
    )
