"""The update step hands the predictor's oriented confidence (its ``axes``) to the BA."""

from __future__ import annotations

from dataclasses import replace

import torch

from salientvo.vo.config import CPU_PRESET
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import FlowPrediction, FlowRequest
from tests.helpers import FixedCentresPredictor

N, M = 12, 6
HEIGHT, WIDTH = 64, 96
INTRINSICS = torch.tensor([60.0, 58.0, 47.5, 31.5])
SWAP = torch.tensor([[0.0, 1.0], [1.0, 0.0]])


class Predictor(FixedCentresPredictor):
    """Smooth δ and anisotropic Σ of where each edge lands; ``axes`` says how Σ is
    handed over: ``None`` (image axes), ``"swapped"`` (the same Σ on swapped axes: the
    same problem) or ``"rotated"`` (the same Σ on axes turned by 30°: another problem)."""

    def __init__(self, axes: str | None) -> None:
        generator = torch.Generator().manual_seed(3)
        x = torch.randint(2, WIDTH // 4 - 2, (N, M, 1), generator=generator)
        y = torch.randint(2, HEIGHT // 4 - 2, (N, M, 1), generator=generator)
        super().__init__(torch.cat([x, y], dim=-1).float())
        self.axes = axes

    def predict(self, request: FlowRequest) -> FlowPrediction:
        centre = request.coords[:, 1, 1]
        E = centre.shape[0]
        delta = 0.3 * torch.sin(0.7 * centre + request.source[:, None].float())
        weight = torch.stack([torch.full((E,), 0.9), torch.full((E,), 0.05)], 1)
        hidden = request.hidden.new_zeros(request.hidden.shape)
        if self.axes is None:
            return FlowPrediction(delta, weight, hidden)
        if self.axes == "swapped":
            return FlowPrediction(delta, weight.flip(1), hidden, SWAP.expand(E, 2, 2))
        angle = torch.tensor(30.0).deg2rad()
        c, s = torch.cos(angle), torch.sin(angle)
        turned = torch.stack([torch.stack([c, s]), torch.stack([-s, c])])
        return FlowPrediction(delta, weight, hidden, turned.expand(E, 2, 2))


def _trajectory(axes: str | None) -> torch.Tensor:
    config = replace(CPU_PRESET, keyframe_threshold=0.0, static_flow=0.0)
    odometry = VisualOdometry(Predictor(axes), config)
    image = torch.zeros(3, HEIGHT, WIDTH, dtype=torch.uint8)
    for frame in range(N):
        odometry.track(image, float(frame), INTRINSICS)
    return torch.stack(list(odometry.graph.poses))


def test_the_same_confidence_on_swapped_axes_gives_the_same_poses() -> None:
    plain = _trajectory(None)
    torch.testing.assert_close(_trajectory("swapped"), plain, atol=1e-5, rtol=0)


def test_turned_axes_reach_the_bundle_adjustment() -> None:
    plain = _trajectory(None)
    turned = _trajectory("rotated")
    assert float((turned - plain).abs().max()) > 1e-3
