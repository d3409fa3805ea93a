"""The pose stages' training options: each does what it says, and nothing else."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from salientvo.geometry.lie import SE3
from salientvo.nn.network import random_network
from salientvo.nn.update import clamp_gradient
from salientvo.train.clips import (
    load_clip,
    pose_distance_matrix,
    read_training_sequences,
    sample_clip_frames,
)
from salientvo.train.config import Encoder, PerturbedStart, PhotoFlowConfig, PoseLossConfig
from salientvo.train.distributed import DistInfo
from salientvo.train.losses import PoseLossForm, ScaleMode
from salientvo.train.recipes import MICRO_RECIPE
from salientvo.train.stages import PoseTask
from salientvo.train.unroll import clip_start_poses, perturbed_start, pose_unroll_loss


def test_clamp_gradient_is_the_identity_forward_and_clamps_backward() -> None:
    x = torch.tensor([1.0, -2.0, 3.0], requires_grad=True)
    y = clamp_gradient(x, 0.01)
    assert torch.equal(y, x)
    (y * torch.tensor([0.5, -0.003, float("nan")])).sum().backward()
    assert x.grad.tolist() == pytest.approx([0.01, -0.003, 0.0])
    assert clamp_gradient(x, None) is x


def test_the_head_gradient_clip_changes_no_output() -> None:
    net = random_network(MICRO_RECIPE.network, seed=0).update
    E, D = 12, MICRO_RECIPE.network.context_dim
    g = torch.Generator().manual_seed(0)
    args = (
        torch.randn(E, D, generator=g),
        torch.randn(E, D, generator=g),
        torch.randn(E, MICRO_RECIPE.network.corr_features, generator=g),
        torch.randint(0, 3, (E,), generator=g),
        torch.randint(0, 3, (E,), generator=g),
        torch.randint(0, 4, (E,), generator=g),
    )
    plain, clipped = net(*args), net(*args, head_grad_clip=0.01)
    for name in ("hidden", "delta", "weight"):
        assert torch.equal(getattr(plain, name), getattr(clipped, name)), name


@pytest.fixture(scope="module")
def clip(sequence_root: Path):
    sequence = read_training_sequences(sequence_root / "train")[0]
    config = MICRO_RECIPE.pose
    rng = np.random.default_rng(0)
    distances = pose_distance_matrix(sequence.T_world_cam)
    frames = sample_clip_frames(distances, config.clip, rng)
    return load_clip(sequence, frames, config.clip, config.augment, rng)


def _loss(clip, config, seed: int = 0, network=MICRO_RECIPE.network):
    model = random_network(network, seed=1)
    generator = torch.Generator().manual_seed(seed)
    out = pose_unroll_loss(model, clip, config, ScaleMode.UMEYAMA, generator)
    out.total.backward()
    return model, out


def test_frozen_encoders_get_no_gradient_and_are_not_trained(clip, sequence_root: Path) -> None:
    config = replace(MICRO_RECIPE.pose, frozen_encoders=("matching", "context"))
    model, out = _loss(clip, config)
    assert all(p.grad is None for p in model.fnet.parameters())
    assert all(p.grad is None for p in model.inet.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.update.parameters())
    # the same loss as with trained encoders (the convolutions without autograd may take
    # other kernels: equal to float32 precision)
    _, plain = _loss(clip, MICRO_RECIPE.pose)
    assert float(out.total.detach()) == pytest.approx(float(plain.total.detach()), rel=1e-5)
    sequences = read_training_sequences(sequence_root / "train")
    matching_only = replace(config, frozen_encoders=(Encoder.MATCHING,))
    task = PoseTask(model, matching_only, sequences, [], DistInfo())
    trained = {id(p) for p in task.parameters()}
    assert not trained & {id(p) for p in model.fnet.parameters()}
    assert {id(p) for p in model.inet.parameters()} <= trained


def test_confidence_only_trains_the_confidence_head_alone(clip, sequence_root: Path) -> None:
    config = replace(MICRO_RECIPE.pose, confidence_only=True)
    model, out = _loss(clip, config)
    head = {id(p) for p in model.update.weight.parameters()}
    assert head and all(
        p.grad is not None and p.grad.abs().sum() > 0 for p in model.update.weight.parameters()
    )
    others = [p for p in model.parameters() if id(p) not in head]
    assert others and all(p.grad is None for p in others)
    # the same forward as the full stage's (kernels without autograd may differ in the
    # last bits)
    _, plain = _loss(clip, MICRO_RECIPE.pose)
    assert float(out.total.detach()) == pytest.approx(float(plain.total.detach()), rel=1e-5)
    sequences = read_training_sequences(sequence_root / "train")
    task = PoseTask(model, config, sequences, [], DistInfo())
    assert {id(p) for p in task.parameters()} == head
    photo = PhotoFlowConfig(stage=MICRO_RECIPE.flow, weight=1.0)
    with pytest.raises(ValueError, match="photo flow term"):
        replace(config, photo_flow=photo)


def test_an_oriented_confidence_reaches_the_bundle_adjustment(clip) -> None:
    oriented = replace(MICRO_RECIPE.network, orientation_footprint=3)
    config = replace(MICRO_RECIPE.pose, confidence_only=True)
    model, out = _loss(clip, config, network=oriented)
    _, plain = _loss(clip, config)  # the same weights (the seed), Σ on x and y
    # the same Σ on other axes: other poses, another loss, and the head still learns
    assert torch.isfinite(out.total) and float(out.total) != float(plain.total)
    assert all(
        p.grad is not None and p.grad.abs().sum() > 0 for p in model.update.weight.parameters()
    )


def test_updates_before_the_loss_without_gradient_leave_the_loss_alone(clip) -> None:
    config = replace(MICRO_RECIPE.pose, loss_from_update=2)
    _, with_grad = _loss(clip, config)
    _, without = _loss(clip, replace(config, no_grad_before_loss=True))
    assert float(with_grad.total.detach()) == float(without.total.detach())


def test_the_loss_options_change_the_loss_and_log_the_epipolar_distance(clip) -> None:
    _, plain = _loss(clip, MICRO_RECIPE.pose)
    terms = PoseLossConfig(differentiable_scale=True, form=PoseLossForm.SPLIT, epipolar_weight=0.1)
    _, other = _loss(clip, replace(MICRO_RECIPE.pose, loss=terms))
    assert float(other.total.detach()) != float(plain.total.detach())
    assert "epipolar_px" in other.log() and "epipolar_px" not in plain.log()
    assert other.log()["epipolar_px"] > 0


def test_an_identity_share_starts_that_share_of_clips_at_the_identity() -> None:
    xi = torch.zeros(6, 6, dtype=torch.float64)
    xi[:, 2] = torch.linspace(0, 1, 6)
    truth = SE3.exp(xi)
    generator = torch.Generator().manual_seed(0)
    counts = {True: 0, False: 0}
    config = replace(MICRO_RECIPE.pose, start=PerturbedStart(identity_share=0.3))
    for _ in range(400):
        start = clip_start_poses(truth, 40.0, config, generator)
        identity = bool(torch.equal(start.poses, SE3.identity(6).data))
        counts[identity] += 1
        assert (start.config.start is None) is identity
    assert counts[True] / 400 == pytest.approx(0.3, abs=0.06)
    never = replace(MICRO_RECIPE.pose, start=PerturbedStart())
    state = generator.get_state()
    start = clip_start_poses(truth, 40.0, never, generator)
    assert start.config.start is not None
    # no share, no draw: the disturbed start takes the same random numbers as before
    generator.set_state(state)
    expected = perturbed_start(truth, 40.0, PerturbedStart(), generator).data.float()
    assert torch.equal(start.poses, expected)
