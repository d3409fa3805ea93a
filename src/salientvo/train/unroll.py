"""Pose-only training: the odometry unrolled over a clip, with the loss of eq. 10 (§III-D).

The unroll runs the odometry's own graph and update step (:mod:`salientvo.vo.graph`,
:func:`salientvo.vo.step.update_step`); it differs from the online odometry only in what it
is given and in its schedule, which follows DPVO's training unroll:

* all frames are encoded up front, with their gradient (:class:`ClipPredictor`); every
  frame selects its patches (random for pose training; salient-pool + random for refining,
  eq. 11), with inverse depths drawn uniformly in (0, 1);
* the graph starts with the first ``init_frames`` frames; from update ``init_frames`` on,
  each update adds the next frame. Frames join as in the odometry: edges by its rule with
  the stage's ``patch_lifetime``, an added frame's depths at the median of the last
  frames', its pose at the motion model's prediction (the stage's damping factors; 0 / 0,
  DPVO's choice, copies the previous pose);
* poses start at the identity, or with the stage's ``start``
  (:class:`~salientvo.train.config.PerturbedStart`) at the ground truth (relative to the
  first frame) with each later frame disturbed by random noise; an added frame then keeps
  its disturbed start (or, with ``added_frames_from_motion_model``, starts at the motion
  model's prediction);
* every pose but the first is free in the BA (the stage's BA settings), and the BA's
  output keeps its autograd graph: the pose loss back-propagates through it into δ and Σ
  (each update starts from the previous one's poses and depths as data).

The loss is the mean over updates from ``loss_from_update`` on. Nothing here reads depth,
flow or any label but the poses; tests/train/test_unroll_follows_odometry.py checks that
the unroll and the odometry build the same graph from the same start.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import torch

from salientvo.geometry.lie import SE3
from salientvo.nn.correlation import feature_pyramid, patch_features
from salientvo.nn.network import EncodedFrames, SalientVONet
from salientvo.nn.salient import PatchSelection, SalientConfig, select_mixed
from salientvo.train.clips import TrainingClip
from salientvo.train.config import Encoder, PerturbedStart, PoseStageConfig
from salientvo.train.losses import (
    MIN_STEP_LENGTH,
    ScaleMode,
    consistency_loss,
    epipolar_loss,
    mean_step,
    pose_loss,
)
from salientvo.vo.graph import (
    INITIAL_INV_DEPTH_MAX,
    PatchGraph,
    new_frame_edges,
    random_inv_depth,
    seeded_inv_depth,
)
from salientvo.vo.motion import DampedVelocityPrior
from salientvo.vo.predictor import (
    EdgeFeatures,
    EdgePredictor,
    FlowPrediction,
    FlowRequest,
    predict_edges,
)
from salientvo.vo.step import StepResult, update_step


@dataclass(frozen=True)
class UnrollLoss:
    total: torch.Tensor
    #: at the last update: mean translation (ground-truth units) and rotation (deg) errors
    translation: float
    rotation_deg: float
    scale: float
    edges: int
    #: mean epipolar distance of the targets over the counted updates (NaN: not computed)
    epipolar_px: float = math.nan
    #: mean consistency distance of the targets over the counted updates (NaN: not computed)
    consistency_px: float = math.nan

    def log(self) -> dict[str, float]:
        metrics = {
            "loss": float(self.total.detach()),
            "translation_err": self.translation,
            "rotation_err_deg": self.rotation_deg,
            "scale": self.scale,
            "edges": float(self.edges),
        }
        if not math.isnan(self.epipolar_px):
            metrics["epipolar_px"] = self.epipolar_px
        if not math.isnan(self.consistency_px):
            metrics["consistency_px"] = self.consistency_px
        return metrics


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


def start_added_frame(
    graph: PatchGraph, start_pose: torch.Tensor, config: PoseStageConfig
) -> torch.Tensor:
    """The (7,) start of a frame the unroll adds to ``graph``: the motion model's prediction
    from the current estimate (the stage's damping factors; 0 / 0: the last pose), or, from
    a :class:`PerturbedStart` without ``added_frames_from_motion_model``, its disturbed start
    ``start_pose``."""
    if config.start is not None and not config.start.added_frames_from_motion_model:
        return start_pose
    prior = DampedVelocityPrior(config.translation_damping, config.rotation_damping)
    return prior(graph, len(graph), float(len(graph)))


#: the initial inverse depths are uniform in (0, 1)
MEAN_INITIAL_INV_DEPTH = INITIAL_INV_DEPTH_MAX / 2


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


class ClipPredictor:
    """The network's edge predictor over a clip encoded up front, with its gradient: the
    training counterpart of :class:`~salientvo.vo.predictor.NetworkPredictor` (frame ids
    are clip frame indices)."""

    def __init__(
        self,
        model: SalientVONet,
        encoded: EncodedFrames,
        centres: torch.Tensor,
        head_grad_clip: float | None = None,
        confidence_only: bool = False,
        axes: torch.Tensor | None = None,
    ) -> None:
        """``confidence_only``: everything but the Σ head runs without gradient; ``axes``
        (N, M, 2, 2): those of each patch's confidence (``SalientVONet.patch_axes``)."""
        net = model.config
        self.model = model
        self.head_grad_clip = head_grad_clip
        self.confidence_only = confidence_only
        self.hidden_dim = net.context_dim
        self.patch_radius = net.patch_radius
        fmap, cmap = encoded.matching, encoded.context
        N, M = centres.shape[:2]
        frame_of_patch = torch.arange(N, device=fmap.device).repeat_interleave(M)
        flat = centres.reshape(N * M, 2)
        patches = patch_features(fmap, frame_of_patch, flat, net.patch_radius)
        context = patch_features(cmap, frame_of_patch, flat, 0)[:, :, 0, 0]
        pyramid = feature_pyramid(fmap, net.corr_levels)
        self.features = EdgeFeatures(
            pyramid=pyramid,
            patches=patches,
            context=context,
            axes=None if axes is None else axes.reshape(N * M, 2, 2),
        )

    def predict(self, request: FlowRequest) -> FlowPrediction:
        if request.frame_ids != tuple(range(len(request.frame_ids))):
            raise ValueError("the clip's graph holds its first frames, in order")
        if not self.confidence_only:
            return predict_edges(
                self.model, self.features, request, head_grad_clip=self.head_grad_clip
            )
        with torch.no_grad():
            out = predict_edges(self.model, self.features, request)
        weight = self.model.update.confidence(out.hidden, self.head_grad_clip)
        return replace(out, weight=weight)


@dataclass(frozen=True)
class UnrollStart:
    """Where the unroll's graph starts: every clip frame's (N, 7) pose (the graph's first
    frames start there; a frame added later starts there or at the motion model, see
    :func:`start_added_frame`) and (N·M,) inverse depths (the later frames' are seeded)."""

    T_world_cam: torch.Tensor
    inv_depth: torch.Tensor


class ClipUnroll:
    """The odometry's graph over a clip of N frames with (N, M, 2) patch centres and
    feature-grid intrinsics (4,), and its updates (:meth:`steps`): the first
    ``init_frames`` frames, then one more frame per update from update ``init_frames`` on.
    Frames join as in the odometry: edges by its rule
    (:func:`~salientvo.vo.graph.new_frame_edges` with the stage's ``patch_lifetime``),
    inverse depths from ``start`` for the first frames and seeded after."""

    def __init__(
        self,
        predictor: EdgePredictor,
        centres: torch.Tensor,
        intrinsics: torch.Tensor,
        start: UnrollStart,
        config: PoseStageConfig,
        image_size: tuple[int, int],
    ) -> None:
        self.predictor = predictor
        self.centres = centres
        self.intrinsics = intrinsics
        self.start = start
        self.config = config
        self.image_size = image_size
        self.graph = PatchGraph(predictor.hidden_dim, device=centres.device)
        M = centres.shape[1]
        for i in range(config.init_frames):
            self._add_frame(start.T_world_cam[i], start.inv_depth[i * M : (i + 1) * M])

    def _add_frame(self, pose: torch.Tensor, inv_depth: torch.Tensor) -> None:
        g = self.graph
        n = len(g)
        g.add_frame(n, float(n), pose, self.intrinsics, self.centres[n], inv_depth)
        g.add_edges(new_frame_edges(len(g), g.patches_per_frame, self.config.patch_lifetime))

    def steps(self) -> Iterator[StepResult]:
        """Run the updates, yielding each one's result."""
        N, M = self.centres.shape[:2]
        g = self.graph
        for step in range(self.config.updates):
            n = len(g)
            if step >= self.config.init_frames and n < N:
                pose = start_added_frame(g, self.start.T_world_cam[n], self.config)
                self._add_frame(pose, seeded_inv_depth(g, M))
            yield update_step(g, self.predictor, self.config.ba, image_size=self.image_size)


@dataclass(frozen=True)
class ClipStartPoses:
    poses: torch.Tensor  # (N, 7)
    #: the stage settings the clip's added frames follow (no ``start`` for an identity start)
    config: PoseStageConfig


def clip_start_poses(
    T_true: SE3, fx_feature: float, config: PoseStageConfig, generator: torch.Generator
) -> ClipStartPoses:
    """A clip's start: the identity, or the disturbed truth (for all but the stage's
    ``start.identity_share`` of the clips, which start at the identity)."""
    N, device = T_true.shape[0], T_true.data.device
    start = config.start
    draw_identity = start is not None and start.identity_share > 0
    if draw_identity and float(torch.rand((), generator=generator)) < start.identity_share:
        start, config = None, replace(config, start=None)
    if start is None:
        return ClipStartPoses(SE3.identity(N, device=device).data, config)
    disturbed = perturbed_start(T_true, fx_feature, start, generator)
    return ClipStartPoses(disturbed.data.to(device=device, dtype=torch.float32), config)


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
    frozen = set(config.frozen_encoders)
    encoded = model.encode(
        images,
        matching_grad=Encoder.MATCHING not in frozen and not config.confidence_only,
        context_grad=Encoder.CONTEXT not in frozen and not config.confidence_only,
    )
    centres = select_patches(
        encoded.matching,
        config.num_salient,
        config.num_random,
        config.nms_radius,
        net.patch_radius,
        generator,
    ).coords
    M = centres.shape[1]
    predictor = ClipPredictor(
        model,
        encoded,
        centres,
        config.head_grad_clip,
        config.confidence_only,
        axes=model.patch_axes(images, centres),
    )
    K = net.feature_grid.intrinsics(clip.intrinsics.to(device))  # the network's grid
    image_size = (encoded.matching.shape[2], encoded.matching.shape[3])
    T_true = SE3(clip.T_world_cam.data.to(device))
    clip_start = clip_start_poses(T_true, float(K[0]), config, generator)
    config = clip_start.config
    inv_depth = random_inv_depth(N * M, generator).to(device)
    start = UnrollStart(T_world_cam=clip_start.poses, inv_depth=inv_depth)
    terms = config.loss
    losses, epipolar, consistency = [], [], []
    last = None
    steps = ClipUnroll(predictor, centres, K, start, config, image_size).steps()
    for step in range(config.updates):
        counted = step >= config.loss_from_update
        with torch.set_grad_enabled(counted or not config.no_grad_before_loss):
            result = next(steps)
        if not counted:
            continue
        n = result.T_world_cam.shape[0]
        last = pose_loss(
            result.T_world_cam,
            T_true[:n],
            scale_mode,
            config.max_scale,
            differentiable=terms.differentiable_scale,
            form=terms.form,
        )
        loss = last.loss
        state = result.state
        if terms.epipolar_weight > 0:
            distance = epipolar_loss(
                T_true[:n],
                state.intrinsics,
                state.centres,
                state.edges,
                result.targets,
                terms.epipolar_min_baseline_steps,
                terms.epipolar_max_px,
            )
            epipolar.append(float(distance.detach()))
            loss = loss + terms.epipolar_weight * distance
        if terms.consistency_weight > 0:
            distance = consistency_loss(
                T_true[:n],
                result.T_world_cam,
                result.inv_depth,
                state.intrinsics,
                state.centres,
                state.edges,
                result.targets,
                result.prediction.weight,
                terms.consistency_iterations,
                terms.epipolar_min_baseline_steps,
                terms.epipolar_max_px,
            )
            consistency.append(float(distance.detach()))
            loss = loss + terms.consistency_weight * distance
        losses.append(loss)
    if last is None:
        raise ValueError("loss_from_update must be below the number of updates")
    return UnrollLoss(
        total=torch.stack(losses).mean(),
        translation=float(last.translation),
        rotation_deg=float(last.rotation_deg),
        scale=last.scale,
        edges=int(result.coords.shape[0]),
        epipolar_px=sum(epipolar) / len(epipolar) if epipolar else math.nan,
        consistency_px=sum(consistency) / len(consistency) if consistency else math.nan,
    )
