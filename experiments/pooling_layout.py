"""Channels-last layout on the CPU: average pooling and the matching encoder.

    python experiments/pooling_layout.py [--repeats 20]

One thread, median of the thread's CPU time per call, at the CPU network's 320×240 sizes
(matching map 64 × 60 × 80): ``F.avg_pool2d`` of a contiguous map against the same map in
channels-last layout (the 3×3 box sum of the salient score, the 4×4 pooling of the
correlation pyramid), the salient score as shipped (``salient_scores``, which pools
channels-last), and the shipped matching encoder against a channels-last copy of it whose
instance normalisation is written out (mean and variance over H, W) so that it keeps the
layout. Also whether each pair gives the same values.
"""

from __future__ import annotations

import argparse
import copy
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from salientvo.models import shipped_weights
from salientvo.nn.config import CPU_NETWORK
from salientvo.nn.network import load_weights
from salientvo.nn.salient import salient_scores

CHANNELS_LAST = torch.channels_last


def cpu_ms(f: Callable[[], torch.Tensor], repeats: int) -> float:
    f()
    times = []
    for _ in range(repeats):
        tic = time.thread_time()
        f()
        times.append(time.thread_time() - tic)
    return 1000 * sorted(times)[repeats // 2]


class LayoutKeepingInstanceNorm(nn.Module):
    def __init__(self, eps: float) -> None:
        super().__init__()
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        var, mean = torch.var_mean(x, dim=(2, 3), correction=0, keepdim=True)
        return (x - mean) * torch.rsqrt(var + self.eps)


def channels_last_copy(encoder: nn.Module) -> nn.Module:
    out = copy.deepcopy(encoder)
    for module in list(out.modules()):
        for name, child in list(module.named_children()):
            if isinstance(child, nn.InstanceNorm2d):
                setattr(module, name, LayoutKeepingInstanceNorm(child.eps))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    r = args.repeats
    fmap = torch.rand(
        1, CPU_NETWORK.feature_dim, 60, 80, generator=torch.Generator().manual_seed(0)
    )
    last = fmap.contiguous(memory_format=CHANNELS_LAST)
    print("| operation | contiguous ms | channels-last ms | same values |")
    print("|---|---|---|---|")
    for name, kernel, stride, padding in (
        ("3x3 box, stride 1", 3, 1, 1),
        ("4x4, stride 4", 4, 4, 0),
    ):
        a = F.avg_pool2d(fmap, kernel, stride, padding)
        b = F.avg_pool2d(last, kernel, stride, padding)
        t_a = cpu_ms(lambda k=kernel, s=stride, p=padding: F.avg_pool2d(fmap, k, s, p), r)
        t_b = cpu_ms(lambda k=kernel, s=stride, p=padding: F.avg_pool2d(last, k, s, p), r)
        print(f"| avg_pool2d {name} | {t_a:.2f} | {t_b:.2f} | {torch.equal(a, b)} |")
    print(
        f"| salient_scores (as shipped) | – | {cpu_ms(lambda: salient_scores(fmap), r):.2f} | – |"
    )
    network = load_weights(shipped_weights(CPU_NETWORK)).eval()
    encoder, encoder_last = network.fnet, channels_last_copy(network.fnet)
    image = torch.rand(1, 3, 240, 320, generator=torch.Generator().manual_seed(1)) * 2 - 1

    def run_last() -> torch.Tensor:
        x = image.contiguous(memory_format=CHANNELS_LAST)
        return encoder_last.head(encoder_last.stage2(encoder_last.stage1(encoder_last.stem(x))))

    with torch.no_grad():
        diff = (encoder(image) - run_last()).abs().max().item()
        t_a, t_b = cpu_ms(lambda: encoder(image), r), cpu_ms(run_last, r)
    print(f"| matching encoder 320x240 | {t_a:.1f} | {t_b:.1f} | max difference {diff:.1e} |")


if __name__ == "__main__":
    main()
