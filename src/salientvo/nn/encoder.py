"""Residual CNN encoders at 1/4 resolution (after DPVO's ``BasicEncoder4``).

Input normalisation: RGB images as uint8 (or float in [0, 255]) are scaled linearly onto
the network's ``input_range``: by default ``x / 127.5 - 1`` in [-1, 1] (DPVO's weights:
``x / 127.5 - 0.5`` in [-0.5, 1.5]). Two stages of two residual blocks each: width ``w``
at stride 2 and ``2w`` at stride 4, then a 1×1 projection to the output channels. The
matching encoder uses instance normalisation (features comparable across illumination
changes), the context encoder none.
"""

from __future__ import annotations

import torch
from torch import nn

from salientvo.nn.config import SALIENTVO_INPUT_RANGE, NetworkConfig


def normalise_images(
    images: torch.Tensor, input_range: tuple[float, float] = SALIENTVO_INPUT_RANGE
) -> torch.Tensor:
    """(..., 3, H, W) uint8 or float in [0, 255] → float32 in ``input_range`` (low, high)."""
    low, high = input_range
    scale, shift = 255.0 / (high - low), -low  # the default range: x / 127.5 - 1.0
    return images.to(torch.float32) / scale - shift


def _norm(kind: str, channels: int) -> nn.Module:
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=False)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown normalisation {kind!r}")


class ResidualBlock(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, norm: str, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, padding=1, stride=stride)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1)
        self.norm1 = _norm(norm, out_channels)
        self.norm2 = _norm(norm, out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.skip: nn.Module = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            self.skip = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride), _norm(norm, out_channels)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.norm1(self.conv1(x)))
        y = self.relu(self.norm2(self.conv2(y)))
        return self.relu(self.skip(x) + y)


class Encoder(nn.Module):
    """Normalised images (B, 3, H, W) → features (B, out_channels, H/4, W/4)."""

    def __init__(self, out_channels: int, width: int, norm: str) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, width, 7, stride=2, padding=3), _norm(norm, width), nn.ReLU(inplace=True)
        )
        self.stage1 = nn.Sequential(
            ResidualBlock(width, width, norm), ResidualBlock(width, width, norm)
        )
        self.stage2 = nn.Sequential(
            ResidualBlock(width, 2 * width, norm, stride=2),
            ResidualBlock(2 * width, 2 * width, norm),
        )
        self.head = nn.Conv2d(2 * width, out_channels, 1)
        # Channels-last convolutions are about twice as fast on CPUs (oneDNN) but PyTorch's
        # channels-last instance normalisation is slower than the whole gain, so only the
        # encoder without normalisation runs channels-last (the same values to rounding),
        # and only without gradients: its backward crashed (segmentation fault) with two
        # CPU threads under deterministic algorithms in torch 2.13.
        self.channels_last = norm == "none"
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.channels_last and not torch.is_grad_enabled():
            x = x.contiguous(memory_format=torch.channels_last)
        return self.head(self.stage2(self.stage1(self.stem(x)))).contiguous()


def matching_encoder(config: NetworkConfig) -> Encoder:
    return Encoder(config.feature_dim, config.encoder_width, norm="instance")


def context_encoder(config: NetworkConfig) -> Encoder:
    return Encoder(config.context_dim, config.encoder_width, norm="none")
