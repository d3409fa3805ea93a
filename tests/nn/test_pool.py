"""The channels-last average pooling equals PyTorch's NCHW pooling bit for bit."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from salientvo.nn.pool import avg_pool2d


@pytest.mark.parametrize("shape", [(1, 64, 60, 80), (2, 32, 47, 61), (3, 8, 5, 126)])
@pytest.mark.parametrize(("kernel", "stride", "padding"), [(3, 1, 1), (4, 4, 0), (2, 2, 0)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_values_and_gradients_are_bit_identical(
    shape: tuple[int, ...], kernel: int, stride: int, padding: int, dtype: torch.dtype
) -> None:
    g = torch.Generator().manual_seed(sum(shape) + kernel)
    x = torch.rand(shape, generator=g, dtype=dtype) * 30 - 5
    reference_input = x.clone().requires_grad_()
    fast_input = x.clone().requires_grad_()
    reference = F.avg_pool2d(reference_input, kernel, stride, padding, count_include_pad=True)
    fast = avg_pool2d(fast_input, kernel, stride, padding)
    assert fast.shape == reference.shape
    assert torch.equal(fast, reference)
    upstream = torch.rand(reference.shape, generator=g, dtype=dtype)
    reference.backward(upstream)
    fast.backward(upstream)
    assert torch.equal(fast_input.grad, reference_input.grad)


def test_result_is_channels_last() -> None:
    out = avg_pool2d(torch.rand(1, 4, 8, 8), 2, 2)
    assert out.is_contiguous(memory_format=torch.channels_last)
    assert not out.is_contiguous()
