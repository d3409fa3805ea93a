"""Average pooling through PyTorch's channels-last kernel.

On CPUs, torch 2.13's ``avg_pool2d`` of a contiguous (N, C, H, W) map is 7-11× slower than
the same pooling of the map in channels-last layout (a 3×3 box at stride 1 over a 64-channel
60×80 map: 3.6 ms against 0.33 ms on one core; docs/experiments/channels-last.md), and the
two give the same values and gradients bit for bit (tests/nn/test_pool.py). The layout
change costs one copy.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def avg_pool2d(x: torch.Tensor, kernel: int, stride: int, padding: int = 0) -> torch.Tensor:
    """``F.avg_pool2d(x, kernel, stride, padding)`` (padding counted) of a (N, C, H, W)
    map, computed and returned in channels-last layout."""
    x = x.contiguous(memory_format=torch.channels_last)
    return F.avg_pool2d(x, kernel, stride=stride, padding=padding, count_include_pad=True)
