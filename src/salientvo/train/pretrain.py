"""Homography pre-training: the unroll of one homography sample and its loss (§III-B).

One sample holds N frames of one photo under growing homographies. Every frame selects
salient + random patches on its own matching-feature map (the paper's patch set, eq. 11).

* Feature loss (eq. 5–6): the patch centres of frame 0 against frames 1 … N−1 (as the
  paper: points of the original frame), salient and random points weighted λ_K and λ_R.
* Flow loss (eq. 7): edges join every patch to every other frame (all ordered pairs
  i ≠ j). An edge's patch starts at its true position in the target frame plus one
  random displacement per edge (uniform in ±``max_displacement`` feature pixels per axis;
  a ``far_fraction`` share beyond reach, see :func:`start_displacements`) and moves
  rigidly by the predicted δ in each of the K update iterations (coordinates detached
  between iterations, the hidden state carried, as DPVO). At iteration k the true
  correction is the true centre minus the current one; L_δ is averaged over iterations
  and over the edges whose centre is visible (the mask O) in both frames (with
  ``hidden_confidence``, the hidden ones train the confidence too).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from salientvo.data.homography import HomographySample, apply_homography
from salientvo.geometry.reprojection import Edges, patch_offsets
from salientvo.nn.correlation import correlate, feature_pyramid, patch_features
from salientvo.nn.encoder import normalise_images
from salientvo.nn.grid import feature_to_image, image_to_feature
from salientvo.nn.network import SalientVONet
from salientvo.nn.structure import PIXEL_MAX
from salientvo.train.config import ConfidenceTarget, DeltaLoss, HomographyStageConfig, SubStage
from salientvo.train.losses import MIN_CONFIDENCE, feature_loss, flow_nll, masked_mean
from salientvo.train.unroll import select_patches

#: below this error (feature pixels) :func:`error_length` turns quadratic: a finite gradient
#: at a perfect δ, far below the sub-pixel errors it is meant to teach (0.05-0.5 px)
ERROR_LENGTH_EPS_PX = 0.01


@dataclass(frozen=True)
class PretrainLoss:
    total: torch.Tensor
    feature_salient: torch.Tensor
    feature_random: torch.Tensor
    flow: torch.Tensor  # 0 in the feature sub-stage
    #: mean |true − predicted| centre error after the last iteration (feature pixels)
    final_flow_error: float

    def log(self) -> dict[str, float]:
        return {
            "loss": float(self.total.detach()),
            "feature_salient": float(self.feature_salient),
            "feature_random": float(self.feature_random),
            "flow": float(self.flow),
            "flow_error_px": self.final_flow_error,
        }


def _to_frame(sample: HomographySample, i: int, j: int, xy: torch.Tensor) -> torch.Tensor:
    """Feature coordinates (..., 2) of frame i → their true feature coordinates in frame j."""
    H_ji = sample.homographies[j] @ torch.linalg.inv(sample.homographies[i])
    uv = feature_to_image(xy.reshape(-1, 2).to(torch.float64))
    return image_to_feature(apply_homography(H_ji, uv)).to(xy.dtype).reshape(xy.shape)


def _visible(sample: HomographySample, i: int, j: int, xy: torch.Tensor) -> torch.Tensor:
    """The mask O of feature coordinates (K, 2) of frame i in frame j."""
    _, mask = sample.correspondences(i, j, feature_to_image(xy))
    return mask


def _features_loss(
    sample: HomographySample,
    fmap: torch.Tensor,
    centres: torch.Tensor,
    salient: torch.Tensor,
    config: HomographyStageConfig,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(L_FK, L_FR): frame 0's centres against every later frame."""
    c0 = centres[0]
    x, y = c0[:, 0].long(), c0[:, 1].long()
    points = fmap[0][:, y, x].T  # (L, C)
    per_point, masks = [], []
    for t in range(1, fmap.shape[0]):
        true_xy = _to_frame(sample, 0, t, c0)
        mask = _visible(sample, 0, t, c0)
        per_point.append(feature_loss(points, fmap[t], true_xy, mask, config.temperature))
        masks.append(mask)
    loss, mask = torch.stack(per_point), torch.stack(masks)
    return masked_mean(loss, mask & salient), masked_mean(loss, mask & ~salient)


def pair_edges(N: int, M: int, device: torch.device) -> Edges:
    """Edges from each of the M patches of every one of N frames to every other frame
    (frame pairs i ≠ j in row-major order, patches in order; patch index = i · M + k)."""
    frames = torch.arange(N, device=device)
    i, j = torch.meshgrid(frames, frames, indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)
    i, j = i[i != j], j[i != j]
    source = i.repeat_interleave(M)
    patch = source * M + torch.arange(M, device=device).repeat(i.numel())
    return Edges(source=source, target=j.repeat_interleave(M), patch=patch)


@dataclass(frozen=True)
class FlowEdges:
    """The flow sub-stage's edges of one sample and what their unroll reads."""

    edges: Edges
    patches: torch.Tensor  # (N·M, C, P, P) matching features of the patches
    context: torch.Tensor  # (N·M, D) context features at the patch centres
    pyramid: list[torch.Tensor]  # the correlation's pyramid of the matching features
    true_coords: torch.Tensor  # (E, P², 2) every patch pixel's true position in the target
    true_centre: torch.Tensor  # (E, 2) the patch centre's true position in the target
    visible: torch.Tensor  # (E,) bool: the centre is visible in both frames (the mask O)


def flow_edges(
    model: SalientVONet,
    sample: HomographySample,
    fmap: torch.Tensor,
    cmap: torch.Tensor,
    centres: torch.Tensor,
) -> FlowEdges:
    """Edges from every patch (centres (N, M, 2)) to every other frame, with their true
    positions under the sample's homographies."""
    net = model.config
    N, M = centres.shape[:2]
    device = fmap.device
    frame = torch.arange(N, device=device).repeat_interleave(M)
    flat_centres = centres.reshape(N * M, 2)
    patches = patch_features(fmap, frame, flat_centres, net.patch_radius)
    context = patch_features(cmap, frame, flat_centres, 0)[:, :, 0, 0]
    pyramid = feature_pyramid(fmap, net.corr_levels)
    edges = pair_edges(N, M, device)
    source, target, patch = edges.source, edges.target, edges.patch
    offsets = patch_offsets(net.patch_radius, flat_centres.dtype, device)
    P = net.patch_size
    true_coords = torch.empty(source.shape[0], P * P, 2, device=device)
    true_centre = torch.empty(source.shape[0], 2, device=device)
    visible = torch.empty(source.shape[0], dtype=torch.bool, device=device)
    for i in range(N):
        for j in range(N):
            if i == j:
                continue
            sel = (source == i) & (target == j)
            c = flat_centres[patch[sel]]
            true_coords[sel] = _to_frame(sample, i, j, c[:, None, :] + offsets[None])
            true_centre[sel] = _to_frame(sample, i, j, c)
            visible[sel] = _visible(sample, i, j, c)
    return FlowEdges(edges, patches, context, pyramid, true_coords, true_centre, visible)


def _flow_loss(
    model: SalientVONet,
    sample: HomographySample,
    fmap: torch.Tensor,
    cmap: torch.Tensor,
    centres: torch.Tensor,
    config: HomographyStageConfig,
    generator: torch.Generator,
    axes: torch.Tensor | None = None,
) -> tuple[torch.Tensor, float]:
    """Eq. 8 over every ordered frame pair; ``axes`` (N, M, 2, 2): those the confidence
    applies along (the NLL's residuals are taken on them), None: the image's x and y."""
    net = model.config
    N, M = centres.shape[:2]
    device = fmap.device
    setup = flow_edges(model, sample, fmap, cmap, centres)
    source, target, patch = setup.edges.source, setup.edges.target, setup.edges.patch
    patches, context, pyramid = setup.patches, setup.context, setup.pyramid
    true_centre, visible = setup.true_centre, setup.visible
    P = net.patch_size
    E = source.shape[0]
    shift = start_displacements(E, config, generator)
    coords = (setup.true_coords + shift.to(device)[:, None, :]).reshape(E, P, P, 2)
    hidden = torch.zeros(E, net.context_dim, device=device)
    centre_index = (P * P) // 2
    on_axes = _on_axes(None if axes is None else axes.reshape(N * M, 2, 2)[patch])
    losses = []
    error = torch.zeros(())
    for _ in range(config.iterations):
        coords = coords.detach()
        corr = correlate(pyramid, net.corr_levels, patches, patch, target, coords, net.corr_radius)
        out = model.update(hidden, context[patch], corr, source, target, patch)
        hidden = out.hidden
        current = coords.reshape(E, P * P, 2)[:, centre_index]
        losses.append(
            _flow_term(
                on_axes(true_centre - current), on_axes(out.delta), out.weight, visible, config
            )
        )
        coords = coords + out.delta[:, None, None, :]
        error = (true_centre - (current + out.delta)).detach().norm(dim=-1)
    near = shift.abs().amax(1).to(device) <= config.max_displacement  # the error within reach
    per_iteration = torch.stack(losses)
    if config.iteration_gamma != 1:
        per_iteration = (
            iteration_weights(len(losses), config.iteration_gamma).to(per_iteration) * per_iteration
        )
    return per_iteration.mean(), float(masked_mean(error, visible & near))


def iteration_weights(K: int, gamma: float) -> torch.Tensor:
    """(K,) the weights of the flow loss's K iterations: γ^(K-1-k), scaled to a mean of 1."""
    w = gamma ** torch.arange(K - 1, -1, -1, dtype=torch.float64)
    return w * (K / w.sum())


def _on_axes(axes: torch.Tensor | None) -> Callable[[torch.Tensor], torch.Tensor]:
    """Each edge's vector (E, 2) in the coordinates of its axes (E, 2, 2) (their rows)."""
    if axes is None:
        return lambda v: v
    return lambda v: (axes @ v[..., None])[..., 0]


def _flow_term(
    delta_true: torch.Tensor,
    delta: torch.Tensor,
    weight: torch.Tensor,
    visible: torch.Tensor,
    config: HomographyStageConfig,
) -> torch.Tensor:
    """One iteration's L_δ: the NLL over the visible edges; with ``hidden_confidence`` over
    every edge, the hidden ones with δ detached (they train the confidence only). With
    ``confidence_target`` "landed" the confidence is trained by :func:`landed_loss`
    instead and the NLL trains δ only. With ``delta_loss`` "norm" δ is trained by
    :func:`error_length` over the visible edges and the confidence by its target with δ
    held fixed."""
    if config.hidden_confidence:
        delta = torch.where(visible[:, None], delta, delta.detach())
        mask = torch.ones_like(visible)
    else:
        mask = visible
    if config.delta_loss is DeltaLoss.NORM:
        delta_term = masked_mean(error_length(delta_true, delta), visible)
    elif config.confidence_target is ConfidenceTarget.NLL:
        return masked_mean(flow_nll(delta_true, delta, weight), mask)
    else:  # the NLL's gradient for δ (w held fixed)
        delta_term = masked_mean(flow_nll(delta_true, delta, weight.detach()), visible)
    confidence = _confidence_term(delta_true, delta.detach(), weight, visible, mask, config)
    return delta_term + confidence


def _confidence_term(
    delta_true: torch.Tensor,
    delta: torch.Tensor,
    weight: torch.Tensor,
    visible: torch.Tensor,
    mask: torch.Tensor,
    config: HomographyStageConfig,
) -> torch.Tensor:
    """The confidence's loss for a δ held fixed: the NLL over ``mask``, or the landed
    cross-entropy."""
    if config.confidence_target is ConfidenceTarget.NLL:
        return masked_mean(flow_nll(delta_true, delta, weight), mask)
    return masked_mean(landed_loss(delta_true, delta, weight, visible, config.landed_px), mask)


def error_length(delta_true: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """(E,) the length of each edge's error (feature pixels), smoothed within
    ``ERROR_LENGTH_EPS_PX`` of zero so that its gradient stays finite at a perfect δ."""
    e = delta_true - delta
    return ((e * e).sum(-1) + ERROR_LENGTH_EPS_PX**2).sqrt() - ERROR_LENGTH_EPS_PX


def landed_loss(
    delta_true: torch.Tensor,
    delta: torch.Tensor,
    weight: torch.Tensor,
    visible: torch.Tensor,
    landed_px: float,
) -> torch.Tensor:
    """(E,) binary cross-entropy, summed over the two axes, of the confidence (E, 2)
    against whether δ lands within ``landed_px`` of the truth on a visible edge (target 1)
    or not (target 0: a miss, or a point that cannot be seen)."""
    landed = visible & ((delta_true - delta).norm(dim=-1) <= landed_px)
    target = landed[:, None].to(weight.dtype).expand_as(weight)
    w = weight.clamp(MIN_CONFIDENCE, 1 - MIN_CONFIDENCE)
    return F.binary_cross_entropy(w, target, reduction="none").sum(-1)


def start_displacements(
    E: int, config: HomographyStageConfig, generator: torch.Generator
) -> torch.Tensor:
    """(E, 2) displacements of the edges' starts from their true positions: uniform in
    ±max_displacement per axis, except a ``far_fraction`` share (chosen at random) beyond
    reach, of a length uniform in ``far_displacement_px`` and a uniform direction, and a
    ``near_fraction`` share of the others uniform in ±near_displacement_px per axis."""
    shift = (torch.rand(E, 2, generator=generator) * 2 - 1) * config.max_displacement
    # (a share of 0 draws nothing: the same starts as without the setting)
    if config.far_fraction > 0:
        far = torch.rand(E, generator=generator) < config.far_fraction
        low, high = config.far_displacement_px
        length = low + (high - low) * torch.rand(E, generator=generator)
        angle = torch.rand(E, generator=generator) * (2 * torch.pi)
        ring = torch.stack([angle.cos(), angle.sin()], 1) * length[:, None]
        shift = torch.where(far[:, None], ring, shift)
    else:
        far = torch.zeros(E, dtype=torch.bool)
    if config.near_fraction > 0:
        near = (torch.rand(E, generator=generator) < config.near_fraction) & ~far
        close = (torch.rand(E, 2, generator=generator) * 2 - 1) * config.near_displacement_px
        shift = torch.where(near[:, None], close, shift)
    return shift


def pretrain_loss(
    model: SalientVONet,
    sample: HomographySample,
    config: HomographyStageConfig,
    generator: torch.Generator,
) -> PretrainLoss:
    """The loss of one sample: L_F (feature sub-stage) or eq. 8 (flow sub-stage)."""
    device = next(model.parameters()).device
    images = sample.images.to(device) * PIXEL_MAX
    flow_stage = config.sub_stage is SubStage.FLOW
    fmap = model.fnet(normalise_images(images, model.config.input_range))
    selection = select_patches(
        fmap,
        config.num_salient,
        config.num_random,
        config.nms_radius,
        model.config.patch_radius,
        generator,
    )
    centres = selection.coords  # (N, M, 2)
    M = centres.shape[1]
    salient = torch.arange(M, device=device) < int(selection.num_salient[0])
    salient = salient[None].expand(fmap.shape[0] - 1, M)
    l_fk, l_fr = _features_loss(sample, fmap, centres, salient, config)
    total = config.weight_salient * l_fk + config.weight_random * l_fr
    flow = torch.zeros((), device=device)
    error = float("nan")
    if flow_stage:
        cmap = model.inet(normalise_images(images))
        axes = model.patch_axes(images, centres)
        flow, error = _flow_loss(model, sample, fmap, cmap, centres, config, generator, axes)
        total = total + config.weight_flow * flow
    return PretrainLoss(total, l_fk.detach(), l_fr.detach(), flow.detach(), error)


def trained_parameters(
    model: SalientVONet, config: HomographyStageConfig
) -> list[torch.nn.Parameter]:
    """Feature sub-stage: the matching encoder only (L_F depends on nothing else); flow
    sub-stage: every parameter."""
    if config.sub_stage is SubStage.FEATURE:
        return list(model.fnet.parameters())
    return list(model.parameters())
