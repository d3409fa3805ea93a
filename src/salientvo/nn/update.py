"""The recurrent update operator (after DPVO): per-edge hidden state → flow correction δ
and confidence weights Σ.

For each edge, the correlation features, the context features of its patch and its hidden
state are merged; information then flows along each patch's track (the edges of the same
patch to the previous and next frame), is softly aggregated over all edges of the same
patch and over all edges of the same frame pair, and passes two gated-residual blocks.
Two heads give δ (2D, pixels at 1/4 resolution) and Σ = sigmoid(·) ∈ (0, 1) per axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from salientvo.nn.config import NetworkConfig

LAYER_NORM_EPS = 1e-3


class _ClampGradient(torch.autograd.Function):
    """Identity forward; the backward clamps the incoming gradient to ±bound per element
    and zeroes non-finite entries (DPVO's GradientClip)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, bound: float) -> torch.Tensor:
        ctx.bound = bound
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        finite = torch.where(torch.isfinite(grad), grad, torch.zeros_like(grad))
        return finite.clamp(-ctx.bound, ctx.bound), None


def clamp_gradient(x: torch.Tensor, bound: float | None) -> torch.Tensor:
    """``x`` with its gradient clamped to ±bound in the backward pass (None: unchanged)."""
    return x if bound is None else _ClampGradient.apply(x, bound)


class GatedResidual(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.gate = nn.Sequential(nn.Linear(dim, dim), nn.Sigmoid())
        self.res = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.gate(x) * self.res(x)


def group_index(keys: torch.Tensor) -> tuple[torch.Tensor, int]:
    """Dense group ids (E,) for arbitrary integer keys, in sorted key order."""
    unique, inverse = torch.unique(keys, sorted=True, return_inverse=True)
    return inverse, int(unique.numel())


class SoftAggregate(nn.Module):
    """A softmax-weighted mean over the members of each group, broadcast back to them."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.f = nn.Linear(dim, dim)
        self.g = nn.Linear(dim, dim)
        self.h = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
        group, count = group_index(keys)
        # The softmax in float32 at least (the layers may run lower under autocast).
        logits = self.g(x)
        wide = torch.promote_types(logits.dtype, torch.float32)
        logits = logits.to(wide)
        expanded = group[:, None].expand_as(logits)
        peak = torch.full((count, x.shape[1]), float("-inf"), dtype=logits.dtype, device=x.device)
        peak = peak.scatter_reduce(0, expanded, logits, reduce="amax", include_self=True)
        w = torch.exp(logits - peak[group])
        total = torch.zeros_like(peak).scatter_add(0, expanded, w)
        mean = torch.zeros_like(total).scatter_add(0, expanded, self.f(x).to(wide) * w) / total
        return self.h(mean)[group]


def track_neighbours(
    patch: torch.Tensor, target: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """For each edge, the index of the edge of the same patch into the previous and the next
    target frame (-1 where there is none)."""
    E = patch.shape[0]
    if E == 0:
        empty = torch.empty(0, dtype=torch.long, device=patch.device)
        return empty, empty
    span = int(target.max()) + 2
    key = patch * span + target + 1
    sorted_key, order = torch.sort(key, stable=True)

    def find(query: torch.Tensor) -> torch.Tensor:
        pos = torch.searchsorted(sorted_key, query).clamp(max=E - 1)
        hit = sorted_key[pos] == query
        return torch.where(hit, order[pos], torch.full_like(pos, -1))

    return find(key - 1), find(key + 1)


@dataclass(frozen=True)
class UpdateOutput:
    hidden: torch.Tensor  # (E, D)
    delta: torch.Tensor  # (E, 2) flow correction
    weight: torch.Tensor  # (E, 2) confidence in (0, 1)


def _mlp(dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))


class UpdateOperator(nn.Module):
    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        D = config.context_dim
        self.corr = nn.Sequential(
            nn.Linear(config.corr_features, D),
            nn.ReLU(inplace=True),
            nn.Linear(D, D),
            nn.LayerNorm(D, eps=LAYER_NORM_EPS),
            nn.ReLU(inplace=True),
            nn.Linear(D, D),
        )
        self.norm = nn.LayerNorm(D, eps=LAYER_NORM_EPS)
        self.prev = _mlp(D)
        self.next = _mlp(D)
        self.agg_patch = SoftAggregate(D)
        self.agg_pair = SoftAggregate(D)
        self.gru = nn.Sequential(
            nn.LayerNorm(D, eps=LAYER_NORM_EPS),
            GatedResidual(D),
            nn.LayerNorm(D, eps=LAYER_NORM_EPS),
            GatedResidual(D),
        )
        self.delta = nn.Sequential(nn.ReLU(), nn.Linear(D, 2))
        self.weight = nn.Sequential(nn.ReLU(), nn.Linear(D, 2), nn.Sigmoid())

    def forward(
        self,
        hidden: torch.Tensor,
        context: torch.Tensor,
        corr: torch.Tensor,
        source: torch.Tensor,
        target: torch.Tensor,
        patch: torch.Tensor,
        head_grad_clip: float | None = None,
    ) -> UpdateOutput:
        """``head_grad_clip``: the gradient reaching δ and Σ's logits is clamped to ±this
        per element (training only; the outputs are the same)."""
        net = self.norm(hidden + context + self.corr(corr))
        prev, nxt = track_neighbours(patch, target)
        has_prev = (prev >= 0)[:, None].to(net.dtype)
        has_next = (nxt >= 0)[:, None].to(net.dtype)
        net = net + self.prev(has_prev * net[prev.clamp(min=0)])
        net = net + self.next(has_next * net[nxt.clamp(min=0)])
        net = net + self.agg_patch(net, patch)
        pair = source * (int(target.max()) + 1 if target.numel() else 1) + target
        net = net + self.agg_pair(net, pair)
        net = self.gru(net)
        delta = clamp_gradient(self.delta(net), head_grad_clip)
        return UpdateOutput(hidden=net, delta=delta, weight=self.confidence(net, head_grad_clip))

    def confidence(self, hidden: torch.Tensor, head_grad_clip: float | None = None) -> torch.Tensor:
        """The Σ head on the new hidden state (E, D) → (E, 2) in (0, 1), its logits'
        gradient clamped to ±``head_grad_clip`` (None: not clamped)."""
        if head_grad_clip is None:
            return self.weight(hidden)
        *logit_layers, squash = self.weight
        logits = hidden
        for layer in logit_layers:
            logits = layer(logits)
        return squash(clamp_gradient(logits, head_grad_clip))
