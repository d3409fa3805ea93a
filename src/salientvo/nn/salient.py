"""Salient patch selection on the matching-feature map (paper §III-A, eq. 1-3).

The map ``F`` (B, C, H, W) is first made non-negative (ReLU), as D2-Net's detector assumes,
so that the channel ratio β is defined. For each pixel (m, n) and channel h:

* ``α_{m,n,h} = exp(F_{m,n,h}) / Σ_{(m',n') ∈ N(m,n)} exp(F_{m',n',h})``, N the 3×3
  neighbourhood within the map. Computed stably: exp(F − max F) of the channel and a 3×3
  box sum where no value can underflow (every channel's maximum below
  :func:`box_sum_limit`, the usual case), else a log-sum-exp over the neighbours with the
  local maximum subtracted; no exponential overflows either way;
* ``β_{m,n,h} = F_{m,n,h} / (max_g F_{m,n,g} + ε)``;
* ``s_{m,n} = max_h α_{m,n,h} β_{m,n,h}``.

Then: the map is cut into square cells and each cell keeps its best pixel; non-maximum
suppression keeps a candidate only if no better candidate lies within ``nms_radius``
feature-map pixels (Chebyshev distance); the ``k`` best survivors are the patch centres.
Optionally (not in the paper) candidates marked as lying on an image edge
(:func:`image_edges`: the grey image's structure tensor over the patch's footprint has
eigenvalues further apart than a ratio, Harris's and Shi-Tomasi's measure) take part in no
suppression and survive nowhere: such a patch constrains the flow across its line only,
and the per-axis confidence cannot say so (docs/experiments/aperture.md).
Where fewer than k survive, the best suppressed candidates fill the set, and
``shortfall`` says how many. Ties break deterministically: by raster order (row-major,
earlier first) everywhere.

Also: random selection (DPVO's), and the mixed set of the paper's eq. 11 (k_s salient
centres drawn at random from the NMS survivors plus k_r random centres) for training.
Coordinates are (x, y) in feature-map pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from salientvo.nn.pool import avg_pool2d
from salientvo.nn.structure import principal_axes, structure_map

#: ε of the channel ratio β
BETA_EPS = 1e-6
#: headroom (in e-folds) kept above the smallest normal number by the box-sum path of α
UNDERFLOW_HEADROOM = 20.0


@dataclass(frozen=True)
class SalientConfig:
    num_patches: int = 96
    #: cell size (feature-map pixels) of the grid maximum
    cell: int = 2
    #: NMS radius in feature-map pixels (4; the paper uses 1 for 320×240 input)
    nms_radius: int = 4
    #: centres keep this distance to the map border (the patch must fit)
    border: int = 1

    def __post_init__(self) -> None:
        if self.num_patches < 1 or self.cell < 1 or self.nms_radius < 0 or self.border < 0:
            raise ValueError("num_patches and cell must be >= 1, nms_radius and border >= 0")


@dataclass(frozen=True)
class PatchSelection:
    coords: torch.Tensor  # (B, k, 2) float (x, y) feature-map pixels
    scores: torch.Tensor  # (B, k) saliency of each centre (NaN for random centres)
    #: (B,) how many centres came from the NMS survivors (the rest filled in)
    num_salient: torch.Tensor
    #: (B,) how many of the k requested centres could not be salient NMS survivors
    shortfall: torch.Tensor


def box_sum_limit(dtype: torch.dtype) -> float:
    """Largest channel maximum for which exp(F − max) of a non-negative F stays a normal
    number ``UNDERFLOW_HEADROOM`` e-folds above underflow (float32: 67)."""
    return -math.log(torch.finfo(dtype).tiny) - UNDERFLOW_HEADROOM


def _local_softmax(Fp: torch.Tensor) -> torch.Tensor:
    """α (B, C, H, W): each value's softmax weight within its 3×3 neighbourhood, per channel,
    of a non-negative map."""
    B, C, H, W = Fp.shape
    peak = Fp.amax(dim=(2, 3), keepdim=True)
    if bool((peak <= box_sum_limit(Fp.dtype)).all()):
        e = torch.exp(Fp - peak)
        # Zero padding: neighbours outside the map add nothing.
        box = avg_pool2d(e, 3, stride=1, padding=1) * 9.0
        return e / box
    padded = F.pad(Fp, (1, 1, 1, 1), value=float("-inf"))
    # 3×3 neighbourhoods (B, C, 9, H, W); -inf outside the map adds nothing to the sum.
    neighbours = F.unfold(padded.reshape(B * C, 1, H + 2, W + 2), kernel_size=3).reshape(
        B, C, 9, H, W
    )
    return torch.exp(Fp - torch.logsumexp(neighbours, dim=2))


def salient_scores(features: torch.Tensor) -> torch.Tensor:
    """Eq. 1-3: the saliency map s (B, H, W) of features (B, C, H, W)."""
    if features.ndim != 4:
        raise ValueError(f"features must have shape (B, C, H, W), got {tuple(features.shape)}")
    Fp = F.relu(features)
    beta = Fp / (Fp.amax(dim=1, keepdim=True) + BETA_EPS)
    return (_local_softmax(Fp) * beta).amax(dim=1)


def _cell_maxima(scores: torch.Tensor, cell: int, border: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Best pixel of each cell: flat pixel index and score (B, cells); first in raster order
    on ties. Pixels within ``border`` of the edge are not candidates."""
    B, H, W = scores.shape
    s = scores.clone()
    if border > 0:
        s[:, :border] = -1.0
        s[:, H - border :] = -1.0
        s[:, :, :border] = -1.0
        s[:, :, W - border :] = -1.0
    Hc, Wc = -(-H // cell), -(-W // cell)
    s = F.pad(s, (0, Wc * cell - W, 0, Hc * cell - H), value=-1.0)
    blocks = (
        s.reshape(B, Hc, cell, Wc, cell).permute(0, 1, 3, 2, 4).reshape(B, Hc * Wc, cell * cell)
    )
    best, within = blocks.max(dim=-1)  # torch returns the first maximal index
    cy = torch.arange(Hc, device=s.device).repeat_interleave(Wc) * cell
    cx = torch.arange(Wc, device=s.device).repeat(Hc) * cell
    y = cy[None] + within // cell
    x = cx[None] + within % cell
    return y * W + x, best


def _order(scores: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Permutation sorting by score (descending), then pixel index (ascending)."""
    by_index = torch.argsort(index, dim=-1, stable=True)
    s = torch.gather(scores, -1, by_index)
    by_score = torch.argsort(-s, dim=-1, stable=True)
    return torch.gather(by_index, -1, by_score)


def _nms(
    candidates: torch.Tensor, cand_scores: torch.Tensor, shape: tuple[int, int], radius: int
) -> torch.Tensor:
    """Candidates (B, K) flat indices that are the best within ``radius`` (Chebyshev) of
    every other candidate: greedy NMS is replaced by the parallel local-maximum rule on a
    priority map, exact for ties (priority = rank in score-then-raster order)."""
    B, K = candidates.shape
    H, W = shape
    if radius == 0:
        return (cand_scores >= 0).clone()
    order = _order(cand_scores, candidates)
    priority = torch.empty_like(candidates)
    priority.scatter_(1, order, torch.arange(K, 0, -1, device=candidates.device).expand(B, K))
    priority = torch.where(cand_scores >= 0, priority, torch.zeros_like(priority))
    pmap = torch.zeros(B, H * W, dtype=torch.float64, device=candidates.device)
    pmap.scatter_(1, candidates, priority.to(torch.float64))
    pooled = F.max_pool2d(
        pmap.reshape(B, 1, H, W), 2 * radius + 1, stride=1, padding=radius
    ).reshape(B, H * W)
    local_best = torch.gather(pooled, 1, candidates)
    return (priority.to(torch.float64) == local_best) & (cand_scores >= 0)


@dataclass(frozen=True)
class _Candidates:
    index: torch.Tensor  # (B, K) flat pixel index of each cell's best
    scores: torch.Tensor  # (B, K)
    survives: torch.Tensor  # (B, K) bool


def image_edges(image: torch.Tensor, stride: int, footprint: int, ratio: float) -> torch.Tensor:
    """(B, H // stride, W // stride) bool: feature pixels whose ``footprint``×``footprint``
    neighbourhood (feature pixels) of the image (B, 3, H, W) has a structure tensor with
    λ_max > ``ratio`` · λ_min (a straight edge; flat areas, with no gradient, are not
    edges). Feature pixel x covers image pixels [stride·x, stride·x + stride), as the
    encoder's stride does."""
    if ratio < 1.0:
        raise ValueError("the edge ratio must be at least 1")
    large, small = principal_axes(structure_map(image, stride, footprint)).eigenvalues.unbind(-1)
    return (large > ratio * small) & (large > 0)


def _candidates(
    scores: torch.Tensor, config: SalientConfig, edges: torch.Tensor | None = None
) -> _Candidates:
    index, best = _cell_maxima(scores, config.cell, config.border)
    if edges is None:
        survives = _nms(index, best, tuple(scores.shape[1:]), config.nms_radius)
        return _Candidates(index, best, survives)
    on_edge = torch.gather(edges.flatten(1), 1, index)
    # an edge candidate suppresses no neighbour and survives nowhere
    for_nms = torch.where(on_edge, torch.full_like(best, -1.0), best)
    survives = _nms(index, for_nms, tuple(scores.shape[1:]), config.nms_radius)
    return _Candidates(index, best, survives & ~on_edge)


def _to_xy(index: torch.Tensor, width: int) -> torch.Tensor:
    return torch.stack([index % width, index // width], dim=-1).to(torch.float32)


def select_salient(
    features: torch.Tensor, config: SalientConfig | None = None, edges: torch.Tensor | None = None
) -> PatchSelection:
    """The k most salient patch centres of each feature map (B, C, H, W); candidates where
    ``edges`` (B, H, W) is set come only after every survivor."""
    config = config or SalientConfig()
    scores = salient_scores(features)
    _B, H, W = scores.shape
    if edges is not None and edges.shape != scores.shape:
        raise ValueError(f"edges {tuple(edges.shape)} must match the map {tuple(scores.shape)}")
    cand = _candidates(scores, config, edges)
    k = config.num_patches
    # Survivors first (by score, then raster order), then the suppressed, then non-candidates.
    rank_key = torch.where(
        cand.survives, cand.scores + 2.0, torch.where(cand.scores >= 0, cand.scores, -2.0)
    )
    order = _order(rank_key, cand.index)
    if order.shape[1] < k:
        raise ValueError(
            f"the feature map ({H}x{W}) has only {order.shape[1]} cells; cannot select {k} patches"
        )
    chosen = order[:, :k]
    index = torch.gather(cand.index, 1, chosen)
    chosen_scores = torch.gather(cand.scores, 1, chosen)
    num_salient = cand.survives.sum(dim=1).clamp(max=k)
    if bool((torch.gather(cand.scores, 1, chosen) < 0).any()):
        raise ValueError(f"the feature map ({H}x{W}) has too few usable cells for {k} patches")
    return PatchSelection(
        coords=_to_xy(index, W),
        scores=chosen_scores,
        num_salient=num_salient,
        shortfall=k - num_salient,
    )


def select_random(
    shape: tuple[int, int, int],
    num_patches: int,
    generator: torch.Generator,
    border: int = 1,
    device: torch.device | None = None,
) -> PatchSelection:
    """DPVO's selection: uniform integer centres (B, k) at least ``border`` from the edge."""
    B, H, W = shape
    if 2 * border >= H or 2 * border >= W:
        raise ValueError(f"feature map {H}x{W} too small for border {border}")
    x = torch.randint(border, W - border, (B, num_patches), generator=generator)
    y = torch.randint(border, H - border, (B, num_patches), generator=generator)
    coords = torch.stack([x, y], dim=-1).to(torch.float32).to(device)
    nan = torch.full((B, num_patches), float("nan"), device=device)
    zero = torch.zeros(B, dtype=torch.long, device=device)
    return PatchSelection(coords=coords, scores=nan, num_salient=zero, shortfall=zero)


def select_mixed(
    features: torch.Tensor,
    num_salient: int,
    num_random: int,
    generator: torch.Generator,
    config: SalientConfig | None = None,
) -> PatchSelection:
    """Eq. 11: ``num_salient`` centres drawn at random from the salient pool (the NMS
    survivors; all candidates if the pool is smaller) and ``num_random`` random centres."""
    config = config or SalientConfig()
    scores = salient_scores(features)
    B, H, W = scores.shape
    cand = _candidates(scores, config)
    coords, picked_scores, salient_counts = [], [], []
    for b in range(B):
        pool = torch.nonzero(cand.survives[b]).flatten()
        if pool.numel() < num_salient:
            pool = torch.nonzero(cand.scores[b] >= 0).flatten()
        pick = pool[torch.randperm(pool.numel(), generator=generator)[:num_salient].to(pool.device)]
        coords.append(_to_xy(cand.index[b, pick], W))
        picked_scores.append(cand.scores[b, pick])
        salient_counts.append(int(pick.numel()))
    rand = select_random((B, H, W), num_random, generator, config.border, features.device)
    return PatchSelection(
        coords=torch.cat([torch.stack(coords), rand.coords], dim=1),
        scores=torch.cat([torch.stack(picked_scores), rand.scores], dim=1),
        num_salient=torch.tensor(salient_counts, device=features.device),
        shortfall=num_salient - torch.tensor(salient_counts, device=features.device),
    )
