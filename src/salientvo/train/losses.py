"""The training losses (paper eq. 5–8 and 10), each a plain function of tensors.

* Feature loss L_F (eq. 5–6). The paper divides the correlation by Σ_mn ⟨F_mn, f⟩, which
  is not a normalisation for signed features (the sum can be zero or negative, flipping or
  blowing up the logits). Here features are L2-normalised, so the logits γ·cos ∈ [−γ, γ]
  are bounded for every point, and multiplied by the temperature γ = 10. The true position
  at 1/4 resolution is sub-pixel: its target is the bilinear soft label over the four
  surrounding cells (weights sum to 1), so the loss is smooth in the true position.
* Flow loss L_δ (eq. 7): the negative log-likelihood of a Gaussian whose *precision* is the
  confidence weight Σ (the BA's weight): Σ_a w_a e_a² − log w_a per edge. For a fixed
  error e it is minimal at w = 1/e², i.e. at min(1, 1/e²) for w ∈ (0, 1).
* Pose loss (eq. 10): Σ_ij ‖Log(G_ij⁻¹ T_ij)‖ over ordered frame pairs, G ground truth and T
  the estimate, whose translations are first scaled by a factor s (translation
  normalisation, then Umeyama: see :class:`ScaleMode`), both in units of the clip's mean
  true step between consecutive frames (so that every scene scale weighs alike). The paper
  leaves open whether s is a constant of the gradient; detached (the default), it pulls
  the estimate's motion towards s's clamp; ``differentiable_scale`` computes it as a closed
  form inside the autograd graph, which makes the loss invariant to the estimate's scale.
  :class:`PoseLossForm` chooses between the norm of the whole twist and DPVO's sum of the
  translation and rotation norms (the rotation's share of the gradient is small in the
  former).
* Epipolar term (not in the paper; pose-only): the Sampson distance of each edge's target
  (reprojection + δ) to the epipolar line of its source pixel under the true relative pose.
  It needs the poses and the intrinsics only, no depth or flow, and anchors every edge's δ,
  which the pose loss constrains only through the clip's 6(n − 1) pose directions.
* Consistency term (not in the paper; pose-only): the distance of each edge's target to
  its patch's reprojection at the true poses with the inverse depth that the patch's
  targets themselves imply (a confidence-weighted, depth-only BA at the true poses). Beyond
  the epipolar term's across-line error it sees the along-line errors of a patch's edges
  that no single depth explains; the depth comes from the network's own targets, never
  from a depth label.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import torch
import torch.nn.functional as F

from salientvo.geometry.align import (
    AlignmentError,
    differentiable_umeyama_scale,
    umeyama_scale,
)
from salientvo.geometry.epipolar import fundamental_matrix, sampson_distance
from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges, reproject
from salientvo.optim.ba import BAConfig, bundle_adjust

#: confidence weights are clamped to this before the log of the flow loss (sigmoid
#: outputs underflow to 0 in float32)
MIN_CONFIDENCE = 1e-6
#: consecutive-frame translations below this (scene units) count as no motion
MIN_STEP_LENGTH = 1e-9


# ----------------------------------------------------------------------- feature loss


def bilinear_soft_label(xy: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(L, 2) sub-pixel positions (x, y) → (L, H·W) soft labels (bilinear weights)."""
    L = xy.shape[0]
    base = torch.floor(xy)
    frac = xy - base
    x0 = base[:, 0].long()
    y0 = base[:, 1].long()
    label = torch.zeros(L, height * width, dtype=xy.dtype, device=xy.device)
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        wx = frac[:, 0] if dx else 1 - frac[:, 0]
        wy = frac[:, 1] if dy else 1 - frac[:, 1]
        x, y = x0 + dx, y0 + dy
        inside = (x >= 0) & (x < width) & (y >= 0) & (y < height)
        index = (y.clamp(0, height - 1) * width + x.clamp(0, width - 1))[:, None]
        label.scatter_add_(1, index, (wx * wy * inside)[:, None])
    return label / label.sum(1, keepdim=True).clamp_min(torch.finfo(xy.dtype).tiny)


def feature_loss(
    point_features: torch.Tensor,
    target_map: torch.Tensor,
    target_xy: torch.Tensor,
    mask: torch.Tensor,
    temperature: float,
) -> torch.Tensor:
    """Per-point cross-entropy (L,) of eq. 6, zero where ``mask`` is False.

    Args:
        point_features: (L, C) features of the points in their own frame.
        target_map: (C, H, W) matching features of the other frame.
        target_xy: (L, 2) true positions there (feature pixels, x, y).
        mask: (L,) the O of eq. 6 (inside both images and not occluded).
    """
    C, H, W = target_map.shape
    f = F.normalize(point_features, dim=1)
    m = F.normalize(target_map.reshape(C, H * W), dim=0)
    log_p = torch.log_softmax(temperature * (f @ m), dim=1)  # (L, HW)
    inside = (
        (target_xy[:, 0] >= 0)
        & (target_xy[:, 0] <= W - 1)
        & (target_xy[:, 1] >= 0)
        & (target_xy[:, 1] <= H - 1)
    )
    valid = mask & inside
    xy = torch.where(valid[:, None], target_xy, torch.zeros_like(target_xy))
    label = bilinear_soft_label(xy.to(log_p.dtype), H, W)
    return -(label * log_p).sum(1) * valid.to(log_p.dtype)


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over ``mask`` (0 when the mask is empty, still differentiable)."""
    m = mask.to(values.dtype)
    return (values * m).sum() / m.sum().clamp_min(1.0)


# -------------------------------------------------------------------------- flow loss


def flow_nll(delta_true: torch.Tensor, delta: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Per-edge negative log-likelihood (E,) of eq. 7 with the weights (E, 2) as precisions."""
    w = weight.clamp_min(MIN_CONFIDENCE)
    e = delta_true - delta
    return (w * e * e - torch.log(w)).sum(-1)


# -------------------------------------------------------------------------- pose loss


class ScaleMode(StrEnum):
    #: s = mean consecutive ground-truth translation / the estimate's (paper: "translation
    #: normalisation", used at first)
    NORMALISED = "normalised"
    #: s = the Umeyama similarity scale of the estimated onto the true positions
    UMEYAMA = "umeyama"


@dataclass(frozen=True)
class PoseLoss:
    loss: torch.Tensor  # mean over pairs of ‖Log(G_ij⁻¹ T_ij)‖
    translation: torch.Tensor  # mean ‖ρ‖ (ground-truth units), detached
    rotation_deg: torch.Tensor  # mean ‖φ‖ in degrees, detached
    scale: float


def mean_step(T: SE3) -> torch.Tensor:
    """The mean translation between consecutive poses (detached, float64)."""
    t = T.translation.detach().to(torch.float64)
    return (t[1:] - t[:-1]).norm(dim=-1).mean()


class PoseLossForm(StrEnum):
    #: mean ‖[ρ, φ]‖ over the pairs (eq. 10)
    JOINT = "joint"
    #: mean ‖ρ‖ + mean ‖φ‖ (DPVO's: translation and rotation weigh alike)
    SPLIT = "split"


def estimate_scale(T_est: SE3, T_true: SE3, mode: ScaleMode, max_scale: float) -> float:
    """The detached factor applied to the estimate's translations (clamped to max_scale)."""
    step_est = float(mean_step(T_est))
    if step_est <= MIN_STEP_LENGTH:
        return 1.0
    if ScaleMode(mode) is ScaleMode.UMEYAMA:
        try:
            s = float(umeyama_scale(T_est.translation, T_true.translation))
        except AlignmentError:
            s = float("nan")
        if not s > 0:  # negative, zero or NaN: fall back to the normalisation
            s = float(mean_step(T_true)) / step_est
    else:
        s = float(mean_step(T_true)) / step_est
    return min(s, max_scale)


def _differentiable_step(T: SE3) -> torch.Tensor:
    t = T.translation
    return _safe_norm(t[1:] - t[:-1]).mean()


def differentiable_scale(
    T_est: SE3, T_true: SE3, mode: ScaleMode, max_scale: float
) -> torch.Tensor:
    """:func:`estimate_scale` as a closed form inside the autograd graph (0-dim, the dtype
    of the estimate): the mean true step over the estimate's, or the Umeyama scale at its
    fixed rotation (never negative at a proper rotation: (d1 + d2 ± d3) / var); where that
    is zero or undefined (degenerate positions), the detached normalisation, as
    :func:`estimate_scale`. Clamped to ``max_scale``."""
    dtype = T_est.translation.dtype
    if float(mean_step(T_est)) <= MIN_STEP_LENGTH:
        return torch.ones((), dtype=dtype, device=T_est.data.device)
    true_step = float(mean_step(T_true))
    s = true_step / _differentiable_step(T_est)
    if ScaleMode(mode) is ScaleMode.UMEYAMA:
        try:
            u = differentiable_umeyama_scale(T_est.translation, T_true.translation)
        except AlignmentError:
            u = None
        positive = u is not None and bool(torch.isfinite(u)) and float(u.detach()) > 0
        s = u if positive else s.detach()
    return s.clamp(max=max_scale)


def _safe_norm(x: torch.Tensor) -> torch.Tensor:
    """‖x‖ over the last axis with a zero (not NaN) gradient at 0."""
    sq = (x * x).sum(-1)
    positive = sq > 0
    return torch.where(positive, sq.clamp_min(torch.finfo(x.dtype).tiny).sqrt(), sq * 0)


def pose_loss(
    T_est: SE3,
    T_true: SE3,
    mode: ScaleMode,
    max_scale: float,
    differentiable: bool = False,
    form: PoseLossForm = PoseLossForm.JOINT,
) -> PoseLoss:
    """Eq. 10 over every ordered pair i ≠ j of the n frames of (n,) camera-to-world poses.

    Translations are compared in units of the ground truth's mean consecutive-frame step
    (``translation`` is reported back in ground-truth units); ``differentiable`` keeps the
    scale factor in the autograd graph (:func:`differentiable_scale`), ``form`` chooses the
    norm of the twist (:class:`PoseLossForm`)."""
    n = T_est.shape[0]
    if T_true.shape[0] != n or n < 2:
        raise ValueError(f"need the same n >= 2 poses, got {n} and {T_true.shape[0]}")
    # Ground-truth translations in units of the clip's mean step: a car's clip and a
    # hand-held one weigh alike (DPVO normalises scenes by their true depth instead).
    unit = float(mean_step(T_true))
    unit = unit if unit > MIN_STEP_LENGTH else 1.0
    T_true = SE3(torch.cat([T_true.translation / unit, T_true.quaternion], dim=-1))
    if differentiable:
        s = differentiable_scale(T_est, T_true, mode, max_scale)
        scale = float(s.detach())
    else:
        s = scale = estimate_scale(T_est, T_true, mode, max_scale)
    T_true = T_true.to(T_est.dtype)
    scaled = SE3(torch.cat([T_est.translation * s, T_est.quaternion], dim=-1))
    i, j = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
    off = i != j
    i, j = i[off], j[off]
    T_ij = scaled[i].inv().compose(scaled[j])
    G_ij = T_true[i].inv().compose(T_true[j])
    xi = G_ij.inv().compose(T_ij).log()
    if PoseLossForm(form) is PoseLossForm.SPLIT:
        loss = _safe_norm(xi[:, :3]).mean() + _safe_norm(xi[:, 3:]).mean()
    else:
        loss = _safe_norm(xi).mean()
    return PoseLoss(
        loss=loss,
        translation=xi[:, :3].detach().norm(dim=-1).mean() * unit,
        rotation_deg=torch.rad2deg(xi[:, 3:].detach().norm(dim=-1).mean()),
        scale=scale,
    )


# ---------------------------------------------------------------------- epipolar term


def _pairs_with_baseline(T_ji: SE3, edges: Edges, min_baseline: float) -> torch.Tensor:
    """(E,) the edges between two frames whose relative poses (E,) ``T_ji`` are more than
    ``min_baseline`` apart (the pairs an epipolar line or a depth is defined for)."""
    return (edges.source != edges.target) & (T_ji.translation.norm(dim=-1) > min_baseline)


def epipolar_loss(
    T_true: SE3,
    intrinsics: torch.Tensor,
    centres: torch.Tensor,
    edges: Edges,
    targets: torch.Tensor,
    min_baseline_steps: float,
    max_distance_px: float,
) -> torch.Tensor:
    """Mean Sampson distance (feature pixels) of the edges' targets (E, 2) to the epipolar
    lines of their patch centres (centres (n·M, 2), feature-grid intrinsics (n, 4)) under
    the true relative poses of the (n,) frames. Edges within a frame, and pairs whose true
    baseline is below ``min_baseline_steps`` of the clip's mean step (no epipolar line),
    are left out; each distance counts up to ``max_distance_px`` (beyond, no gradient)."""
    T = SE3(T_true.data.to(torch.float64))
    i, j = edges.source, edges.target
    T_ji = T[j].inv().compose(T[i])
    step = float(mean_step(T))
    usable = _pairs_with_baseline(T_ji, edges, min_baseline_steps * max(step, MIN_STEP_LENGTH))
    K = intrinsics.to(torch.float64)
    F = fundamental_matrix(T_ji, K[i], K[j]).to(targets.dtype)
    distance = sampson_distance(F, centres[edges.patch].to(targets.dtype), targets)
    return masked_mean(distance.clamp(max=max_distance_px), usable)


# ------------------------------------------------------------------- consistency term


def consistency_loss(
    T_true: SE3,
    T_est: SE3,
    inv_depth: torch.Tensor,
    intrinsics: torch.Tensor,
    centres: torch.Tensor,
    edges: Edges,
    targets: torch.Tensor,
    weights: torch.Tensor,
    iterations: int,
    min_baseline_steps: float,
    max_distance_px: float,
) -> torch.Tensor:
    """Mean distance (feature pixels) of the edges' targets (E, 2) to their patches'
    reprojections at the true poses of the (n,) frames, each patch at the inverse depth
    its targets imply there: ``iterations`` Gauss-Newton steps of a depth-only BA at the
    true poses, from the estimate's inverse depths (n·M,), weighted by the confidence
    ``weights`` (E, 2), all detached (the gradient reaches the targets only). The true
    translations are first brought to the estimate's units (ratio of the mean steps),
    where its inverse depths live. Edges within a frame and pairs closer than
    ``min_baseline_steps`` mean steps are left out; a distance counts up to
    ``max_distance_px``."""
    true_step, est_step = float(mean_step(T_true)), float(mean_step(T_est))
    if true_step <= MIN_STEP_LENGTH or est_step <= MIN_STEP_LENGTH:
        return targets.sum() * 0.0
    T = SE3(T_true.data.detach().to(torch.float64))
    T = SE3(torch.cat([T.translation * (est_step / true_step), T.quaternion], dim=-1))
    K = intrinsics.detach().to(torch.float64)
    uv = centres.detach().to(torch.float64)
    solved = bundle_adjust(
        T,
        inv_depth.detach().to(torch.float64),
        uv,
        K,
        edges,
        targets.detach().to(torch.float64),
        weights.detach().to(torch.float64),
        free_poses=torch.zeros(T.shape[0], dtype=torch.bool, device=T.data.device),
        config=BAConfig(iterations=iterations),
    )
    i, j = edges.source, edges.target
    seen = reproject(T, K, uv[edges.patch][:, None], solved.inv_depth[edges.patch], i, j)
    T_ji = T[j].inv().compose(T[i])
    usable = _pairs_with_baseline(T_ji, edges, min_baseline_steps * est_step) & seen.valid[:, 0]
    distance = _safe_norm(targets - seen.coords[:, 0].to(targets.dtype))
    return masked_mean(distance.clamp(max=max_distance_px), usable)
