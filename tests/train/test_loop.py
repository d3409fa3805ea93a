"""The training loop's one-cycle schedule works for every stage length."""

from __future__ import annotations

import pytest
import torch

from salientvo.train.config import OptimConfig
from salientvo.train.loop import MIN_WARMUP_STEPS, _optimizer, warmup_fraction


def _lrs(config: OptimConfig) -> list[float]:
    param = torch.nn.Parameter(torch.zeros(1))
    optimizer, scheduler = _optimizer([param], config)
    lrs = []
    for _ in range(config.steps):
        lrs.append(scheduler.get_last_lr()[0])
        optimizer.step()
        scheduler.step()
    return lrs


@pytest.mark.parametrize("steps", [1, 2, 3, 10, 100, 150, 200, 2400])
def test_every_stage_length_has_a_schedule(steps: int):
    lrs = _lrs(OptimConfig(steps=steps, lr=1e-3))
    assert len(lrs) == steps
    assert all(0 < lr <= 1e-3 * (1 + 1e-9) for lr in lrs)
    if steps >= 100:  # a warm-up of at least one step: it reaches the peak
        assert max(lrs) == pytest.approx(1e-3, rel=1e-9)


def test_a_one_step_warm_up_becomes_two_steps_and_longer_ones_stay():
    # 1 % of 100 steps is exactly one step, which torch's OneCycleLR divides by zero for.
    assert warmup_fraction(OptimConfig(steps=100, lr=1e-3)) == MIN_WARMUP_STEPS / 100
    # torch's schedule peaks at step (warm-up steps − 1).
    lrs = _lrs(OptimConfig(steps=100, lr=1e-3))
    assert lrs.index(max(lrs)) == MIN_WARMUP_STEPS - 1
    assert warmup_fraction(OptimConfig(steps=2400, lr=1e-3)) == 0.01
    lrs = _lrs(OptimConfig(steps=2400, lr=1e-3))
    assert lrs.index(max(lrs)) == 24 - 1
