"""The flow pre-training's start displacements: within reach, and the far share beyond it."""

from dataclasses import replace

import pytest
import torch

from salientvo.train.pretrain import start_displacements
from salientvo.train.recipes import SMALL_RECIPE

E = 20_000


def test_without_far_edges_every_start_is_within_reach_per_axis():
    config = SMALL_RECIPE.flow
    assert config.far_fraction == 0
    shift = start_displacements(E, config, torch.Generator().manual_seed(0))
    limit = config.max_displacement
    assert float(shift.abs().max()) <= limit
    # uniform per axis: the mean of |x| is half the limit
    assert float(shift.abs().mean()) == pytest.approx(limit / 2, rel=0.03)
    # the same draws as before the option existed: one uniform (E, 2) tensor
    expected = (torch.rand(E, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1) * limit
    torch.testing.assert_close(shift, expected, atol=0, rtol=0)


def test_the_far_share_starts_in_the_stated_ring():
    config = replace(SMALL_RECIPE.flow, far_fraction=0.3, far_displacement_px=(8.0, 24.0))
    shift = start_displacements(E, config, torch.Generator().manual_seed(1))
    length = shift.norm(dim=1)
    near = shift.abs().amax(1) <= config.max_displacement
    far = ~near
    assert float(far.float().mean()) == pytest.approx(0.3, abs=0.02)
    assert float(length[far].min()) >= 8.0 and float(length[far].max()) <= 24.0
    assert float(length[far].mean()) == pytest.approx(16.0, rel=0.03)
    # a uniform direction: no preferred axis or sign
    assert float(shift[far].mean(0).abs().max()) < 0.5


def test_the_near_share_starts_within_its_bound_and_leaves_the_far_share_alone():
    config = replace(
        SMALL_RECIPE.flow, far_fraction=0.2, near_fraction=0.5, near_displacement_px=0.5
    )
    shift = start_displacements(E, config, torch.Generator().manual_seed(2))
    reach = shift.abs().amax(1)
    far = reach > config.max_displacement
    near = reach <= 0.5
    assert float(far.float().mean()) == pytest.approx(0.2, abs=0.02)
    # half of the others within ±0.5 per axis (plus the few uniform starts that land there)
    share = float(near.float().mean()) / 0.8
    assert share == pytest.approx(0.5 + 0.5 * (0.5 / 4) ** 2, abs=0.03)
    assert float(shift[near].abs().mean()) == pytest.approx(0.25, rel=0.05)
    # without a near share the starts are the far setting's alone, draw for draw
    plain = start_displacements(
        E, replace(config, near_fraction=0.0), torch.Generator().manual_seed(2)
    )
    assert torch.equal(plain[far], shift[far])
    with pytest.raises(ValueError, match="near_fraction"):
        replace(SMALL_RECIPE.flow, near_fraction=1.5)


def test_far_settings_are_checked():
    with pytest.raises(ValueError, match="far_fraction"):
        replace(SMALL_RECIPE.flow, far_fraction=1.5)
    with pytest.raises(ValueError, match="far_displacement_px"):
        replace(SMALL_RECIPE.flow, far_displacement_px=(10.0, 5.0))


def test_hidden_edges_train_only_the_confidence():
    from salientvo.train.pretrain import _flow_term

    delta_true = torch.tensor([[1.0, 0.0], [6.0, -3.0]])
    delta = torch.zeros(2, 2, requires_grad=True)
    weight = torch.full((2, 2), 0.5, requires_grad=True)
    visible = torch.tensor([True, False])
    off = _flow_term(delta_true, delta, weight, visible, SMALL_RECIPE.flow)
    off.backward()
    assert float(weight.grad[1].abs().sum()) == 0.0  # masked out: nothing learns from it
    delta.grad, weight.grad = None, None
    on = _flow_term(
        delta_true, delta, weight, visible, replace(SMALL_RECIPE.flow, hidden_confidence=True)
    )
    on.backward()
    assert float(delta.grad[1].abs().sum()) == 0.0  # δ learns nothing from a hidden point
    assert float(delta.grad[0].abs().sum()) > 0.0
    # its confidence is pushed down: at w = 0.5 the NLL falls with w when e² > 1/w
    assert float(weight.grad[1].min()) > 0.0


def test_landed_loss_is_lowest_at_the_landing_probability():
    from salientvo.train.pretrain import landed_loss

    # four edges a network cannot tell apart: three land, one misses by 10 px
    delta_true = torch.tensor([[0.5, 0.0], [0.0, 0.5], [0.3, 0.3], [10.0, 0.0]])
    delta = torch.zeros(4, 2)
    visible = torch.ones(4, dtype=torch.bool)
    grid = torch.linspace(0.05, 0.95, 19)
    losses = [
        float(landed_loss(delta_true, delta, torch.full((4, 2), w), visible, 1.0).mean())
        for w in grid
    ]
    assert float(grid[int(torch.tensor(losses).argmin())]) == pytest.approx(0.75)
    # the flow NLL would give them all 2 / Σ_axes mean(e²) instead: the one far edge decides
    from salientvo.train.losses import flow_nll

    nll = [float(flow_nll(delta_true, delta, torch.full((4, 2), w)).mean()) for w in grid]
    optimum = 2 / float((delta_true**2).mean(0).sum())  # ≈ 0.079
    nearest = grid[int((grid - optimum).abs().argmin())]
    assert float(grid[int(torch.tensor(nll).argmin())]) == pytest.approx(float(nearest))
    assert optimum < 0.1
    # a hidden point is a miss, wherever δ puts it
    hidden = torch.tensor([True, True, True, False])
    on_truth = landed_loss(delta_true, delta_true, torch.full((4, 2), 0.9), hidden, 1.0)
    assert float(on_truth[3]) > float(on_truth[0])


def test_landed_target_trains_the_confidence_and_leaves_delta_to_the_nll():
    from salientvo.train.pretrain import _flow_term

    config = replace(SMALL_RECIPE.flow, confidence_target="landed")
    delta_true = torch.tensor([[0.2, 0.0], [6.0, -3.0]])
    delta = torch.zeros(2, 2, requires_grad=True)
    weight = torch.full((2, 2), 0.5, requires_grad=True)
    _flow_term(delta_true, delta, weight, torch.ones(2, dtype=torch.bool), config).backward()
    assert float(weight.grad[0].max()) < 0.0  # landed: confidence up
    assert float(weight.grad[1].min()) > 0.0  # missed: confidence down
    # δ's gradient is the NLL's with the confidence as a constant: 2 w (δ − δ_true)
    assert torch.allclose(delta.grad, 2 * 0.5 * (delta - delta_true).detach() / 2)
    with pytest.raises(ValueError, match="confidence_target"):
        replace(SMALL_RECIPE.flow, confidence_target="mse")
    with pytest.raises(ValueError, match="landed_px"):
        replace(SMALL_RECIPE.flow, landed_px=0.0)


def test_the_norm_delta_loss_weighs_sub_pixel_errors_as_large_ones():
    from salientvo.train.losses import flow_nll
    from salientvo.train.pretrain import ERROR_LENGTH_EPS_PX, _flow_term, error_length

    config = replace(SMALL_RECIPE.flow, delta_loss="norm")
    delta_true = torch.tensor([[0.3, -0.4], [6.0, 8.0]], dtype=torch.float64)  # 0.5 and 10 px
    delta = torch.zeros(2, 2, dtype=torch.float64, requires_grad=True)
    weight = torch.full((2, 2), 0.5, dtype=torch.float64, requires_grad=True)
    visible = torch.ones(2, dtype=torch.bool)
    _flow_term(delta_true, delta, weight, visible, config).backward()
    # δ: the mean of the errors' lengths, a gradient of (almost) unit length on each edge,
    # pointing away from the truth, whatever the error's size
    lengths = delta.grad.norm(dim=1) * 2
    assert torch.allclose(lengths, torch.ones(2, dtype=torch.float64), atol=1e-3)
    assert torch.allclose(
        delta.grad * 2 / lengths[:, None], -delta_true / delta_true.norm(dim=1, keepdim=True)
    )
    # the NLL would give the 0.5 px edge a twentieth of the 10 px edge's pull
    d = torch.zeros(2, 2, dtype=torch.float64, requires_grad=True)
    flow_nll(delta_true, d, weight.detach()).sum().backward()
    assert float(d.grad[0].norm() / d.grad[1].norm()) == pytest.approx(0.05)
    # the confidence: the NLL's gradient with δ held fixed
    w = torch.full((2, 2), 0.5, dtype=torch.float64, requires_grad=True)
    flow_nll(delta_true, delta.detach(), w).mean().backward()
    assert torch.allclose(weight.grad, w.grad)
    # the length itself: exact away from zero, zero with a finite gradient at a perfect δ
    assert float(error_length(delta_true, torch.zeros(2, 2, dtype=torch.float64))[1]) == (
        pytest.approx(10.0, abs=ERROR_LENGTH_EPS_PX)
    )
    perfect = delta_true.clone().requires_grad_(True)
    length = error_length(delta_true, perfect)
    length.sum().backward()
    assert float(length.detach().abs().max()) == 0.0 and bool(torch.isfinite(perfect.grad).all())
    with pytest.raises(ValueError, match="delta_loss"):
        replace(SMALL_RECIPE.flow, delta_loss="l1")


def test_an_oriented_confidence_takes_the_nll_on_its_axes():
    import numpy as np

    from salientvo.data.homography import HomographyConfig, make_sample
    from salientvo.nn.network import random_network
    from salientvo.train.pretrain import pretrain_loss
    from salientvo.train.recipes import MICRO_RECIPE

    rng = np.random.default_rng(0)
    photo = (rng.random((160, 200, 3)) * 255).astype(np.uint8)
    sample = make_sample(photo, HomographyConfig(frames=2, height=64, width=96), rng)
    config = replace(MICRO_RECIPE.flow, iterations=2)

    def loss(footprint: int):
        network = replace(MICRO_RECIPE.network, orientation_footprint=footprint)
        model = random_network(network, seed=0)
        return pretrain_loss(model, sample, config, torch.Generator().manual_seed(0))

    plain, oriented = loss(0), loss(3)
    # the same patches, features and flow (the measured error), another NLL
    assert float(oriented.feature_salient) == float(plain.feature_salient)
    assert oriented.final_flow_error == plain.final_flow_error
    assert float(oriented.flow) != float(plain.flow)
    assert torch.isfinite(oriented.total)


def test_iteration_gamma_weighs_the_later_iterations_as_stated():
    import numpy as np

    from salientvo.data.homography import HomographyConfig, make_sample
    from salientvo.nn.network import random_network
    from salientvo.train.pretrain import iteration_weights, pretrain_loss
    from salientvo.train.recipes import MICRO_RECIPE

    # the weights: γ^(K-1-k) scaled to a mean of 1; γ = 1 weighs every iteration alike
    assert torch.allclose(iteration_weights(3, 1.0), torch.ones(3, dtype=torch.float64))
    expected = torch.tensor([0.25, 0.5, 1.0], dtype=torch.float64) * 3 / 1.75
    assert torch.allclose(iteration_weights(3, 0.5), expected)

    rng = np.random.default_rng(0)
    photo = (rng.random((160, 200, 3)) * 255).astype(np.uint8)
    sample = make_sample(photo, HomographyConfig(frames=2, height=64, width=96), rng)
    model = random_network(MICRO_RECIPE.network, seed=0)

    def flow(iterations: int, gamma: float = 1.0) -> float:
        config = replace(MICRO_RECIPE.flow, iterations=iterations, iteration_gamma=gamma)
        out = pretrain_loss(model, sample, config, torch.Generator().manual_seed(0))
        return float(out.flow)

    # each iteration's own term, from the means over the first 1, 2 and 3 iterations (the
    # same patches and starts: the iterations before are the same whatever K)
    one, two, three = flow(1), flow(2), flow(3)
    terms = torch.tensor([one, 2 * two - one, 3 * three - 2 * two], dtype=torch.float64)
    assert float(terms.std()) > 1e-3  # the iterations' terms differ: the weights can show
    for gamma in (0.5, 1e-9):
        weighted = float((iteration_weights(3, gamma) * terms).mean())
        assert flow(3, gamma) == pytest.approx(weighted, rel=1e-4)
    assert flow(3, 1e-9) == pytest.approx(float(terms[-1]), rel=1e-4)  # the last alone
    for bad in (0.0, -0.5, 1.5):
        with pytest.raises(ValueError, match="iteration_gamma"):
            replace(MICRO_RECIPE.flow, iteration_gamma=bad)
