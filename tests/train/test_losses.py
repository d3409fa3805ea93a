"""The training losses on cases with known answers."""

from __future__ import annotations

import math

import pytest
import torch

from salientvo.geometry.align import AlignmentError, umeyama_scale
from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges
from salientvo.train.losses import (
    PoseLossForm,
    ScaleMode,
    bilinear_soft_label,
    consistency_loss,
    differentiable_scale,
    epipolar_loss,
    estimate_scale,
    feature_loss,
    flow_nll,
    pose_loss,
)


def _map_with_peak(C: int, H: int, W: int, xy: tuple[int, int], seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    fmap = torch.randn(C, H, W, generator=g)
    return fmap, fmap[:, xy[1], xy[0]].clone()


def test_soft_label_is_bilinear_and_sums_to_one() -> None:
    label = bilinear_soft_label(torch.tensor([[2.0, 1.0], [2.25, 1.5]]), height=4, width=5)
    assert torch.allclose(label.sum(1), torch.ones(2))
    assert label[0, 1 * 5 + 2] == 1.0
    expected = {1 * 5 + 2: 0.375, 1 * 5 + 3: 0.125, 2 * 5 + 2: 0.375, 2 * 5 + 3: 0.125}
    for index, value in expected.items():
        assert label[1, index].item() == pytest.approx(value)


def test_feature_loss_is_lowest_when_the_correlation_peaks_at_the_truth() -> None:
    fmap, f = _map_with_peak(16, 8, 10, (4, 3))
    losses = []
    for x in range(10):
        for y in range(8):
            xy = torch.tensor([[float(x), float(y)]])
            losses.append(
                (feature_loss(f[None], fmap, xy, torch.tensor([True]), 10.0).item(), (x, y))
            )
    assert min(losses)[1] == (4, 3)
    # A peakier (larger γ) correlation gives a lower loss at the truth.
    xy = torch.tensor([[4.0, 3.0]])
    mask = torch.tensor([True])
    assert feature_loss(f[None], fmap, xy, mask, 20.0) < feature_loss(f[None], fmap, xy, mask, 5.0)


def test_feature_loss_ignores_masked_and_outside_points() -> None:
    fmap, f = _map_with_peak(16, 8, 10, (4, 3))
    points = torch.stack([f, -f])
    xy = torch.tensor([[4.0, 3.0], [4.0, 3.0]])
    loss = feature_loss(points, fmap, xy, torch.tensor([True, False]), 10.0)
    assert loss[1] == 0 and loss[0] > 0
    outside = feature_loss(
        points,
        fmap,
        torch.tensor([[-3.0, 3.0], [4.0, 30.0]]),
        torch.ones(2, dtype=torch.bool),
        10.0,
    )
    assert torch.equal(outside, torch.zeros(2))
    # No gradient flows from masked points.
    p = points.clone().requires_grad_(True)
    feature_loss(p, fmap, xy, torch.tensor([True, False]), 10.0).sum().backward()
    assert torch.equal(p.grad[1], torch.zeros(16)) and p.grad[0].abs().sum() > 0


@pytest.mark.parametrize("error", [0.25, 1.0, 2.0, 5.0])
def test_flow_nll_is_minimised_at_the_inverse_squared_error(error: float) -> None:
    """For a fixed error e the optimal confidence is min(1, 1/e²) (a precision, not a
    variance: torch's GaussianNLLLoss would give e²)."""
    logit = torch.zeros(1, 2, requires_grad=True)
    optimiser = torch.optim.Adam([logit], lr=0.05)
    delta_true = torch.tensor([[error, -error]])
    delta = torch.zeros(1, 2)
    for _ in range(3000):
        optimiser.zero_grad()
        flow_nll(delta_true, delta, torch.sigmoid(logit)).sum().backward()
        optimiser.step()
    best = min(1.0, 1.0 / error**2)
    assert torch.sigmoid(logit).detach() == pytest.approx(torch.full((1, 2), best), abs=0.02)
    # Scanning the weight confirms it; an MSE on δ would not depend on the weight at all.
    w = torch.linspace(0.001, 0.999, 999)[:, None].expand(-1, 2)
    scan = flow_nll(delta_true.expand(999, 2), delta.expand(999, 2), w)
    assert float(w[scan.argmin(), 0]) == pytest.approx(best, abs=0.002)


def test_flow_nll_rewards_the_right_correction() -> None:
    weight = torch.full((1, 2), 0.5)
    right = flow_nll(torch.tensor([[1.0, 2.0]]), torch.tensor([[1.0, 2.0]]), weight)
    wrong = flow_nll(torch.tensor([[1.0, 2.0]]), torch.tensor([[0.0, 0.0]]), weight)
    assert right.item() == pytest.approx(2 * -math.log(0.5)) and wrong > right


def _trajectory(n: int = 8, seed: int = 0) -> SE3:
    g = torch.Generator().manual_seed(seed)
    xi = torch.randn(n, 6, generator=g, dtype=torch.float64) * torch.tensor(
        [0.5, 0.5, 0.5, 0.1, 0.1, 0.1], dtype=torch.float64
    )
    return SE3.exp(xi)


@pytest.mark.parametrize("mode", list(ScaleMode))
def test_pose_loss_is_zero_for_the_true_trajectory(mode: ScaleMode) -> None:
    T = _trajectory()
    out = pose_loss(T, T, mode, max_scale=10.0)
    # The estimate is brought to the units of the true mean step.
    mean_step = float(T.translation.diff(dim=0).norm(dim=-1).mean())
    assert out.loss.item() < 1e-9 and out.scale == pytest.approx(1 / mean_step)


@pytest.mark.parametrize("mode", list(ScaleMode))
def test_pose_loss_is_invariant_to_the_estimates_scale(mode: ScaleMode) -> None:
    true = _trajectory()
    noisy = SE3(true.data.clone())
    estimate = noisy.retract(torch.randn(8, 6, dtype=torch.float64) * 0.02)
    reference = pose_loss(estimate, true, mode, max_scale=100.0).loss
    for c in (0.1, 3.0):
        scaled = SE3(torch.cat([estimate.translation * c, estimate.quaternion], -1))
        assert pose_loss(scaled, true, mode, max_scale=100.0).loss.item() == pytest.approx(
            reference.item(), rel=1e-9
        )
    assert reference > 0.005


def test_pose_loss_gradient_is_finite_at_the_optimum() -> None:
    T = _trajectory()
    data = T.data.clone().requires_grad_(True)
    pose_loss(SE3(data), T, ScaleMode.UMEYAMA, 10.0).loss.backward()
    assert torch.isfinite(data.grad).all()


def test_pose_loss_penalises_rotation_and_translation_errors() -> None:
    true = _trajectory()
    for axis in (0, 4):
        xi = torch.zeros(8, 6, dtype=torch.float64)
        xi[3, axis] = 0.1
        out = pose_loss(true.retract(xi), true, ScaleMode.UMEYAMA, 10.0)
        assert out.loss > 0.01


def test_umeyama_scale_handles_collinear_positions() -> None:
    x = torch.zeros(10, 3, dtype=torch.float64)
    x[:, 2] = torch.arange(10.0)
    assert umeyama_scale(x, 2.5 * x + 1.0).item() == pytest.approx(2.5)
    with pytest.raises(AlignmentError):
        umeyama_scale(torch.ones(5, 3), torch.randn(5, 3))


# ------------------------------------------------------------ the pose loss's options


def _noisy(true: SE3, sigma: float = 0.02, seed: int = 1) -> SE3:
    g = torch.Generator().manual_seed(seed)
    return true.retract(torch.randn(true.shape[0], 6, generator=g, dtype=torch.float64) * sigma)


@pytest.mark.parametrize("mode", list(ScaleMode))
def test_the_differentiable_scale_equals_the_closed_form(mode: ScaleMode) -> None:
    true, estimate = _trajectory(), _noisy(_trajectory())
    data = estimate.data.clone().requires_grad_(True)
    s = differentiable_scale(SE3(data), true, mode, max_scale=100.0)
    assert float(s.detach()) == pytest.approx(
        estimate_scale(estimate, true, mode, 100.0), rel=1e-12
    )
    if mode is ScaleMode.UMEYAMA:
        expected = umeyama_scale(estimate.translation, true.translation)
        assert float(s.detach()) == pytest.approx(float(expected), rel=1e-12)
    s.backward()
    assert float(data.grad[:, :3].abs().sum()) > 0  # it depends on the estimate's positions


def test_the_umeyama_scale_of_a_mirrored_estimate_is_still_positive() -> None:
    """At Umeyama's proper rotation the scale is (d1 + d2 ± d3) / var ≥ 0: a point-mirrored
    estimate (no proper rotation aligns it) gets a small positive scale, not a negative one."""
    true = _trajectory()
    mirrored = SE3(torch.cat([-true.translation, true.quaternion], -1))
    s = differentiable_scale(mirrored, true, ScaleMode.UMEYAMA, max_scale=100.0)
    assert 0 < float(s) < 1 / float(true.translation.diff(dim=0).norm(dim=-1).mean())
    assert float(s) == pytest.approx(float(umeyama_scale(mirrored.translation, true.translation)))


@pytest.mark.parametrize("mode", list(ScaleMode))
def test_with_the_differentiable_scale_the_estimates_scale_gets_no_gradient(mode) -> None:
    """The detached scale pulls the estimate's overall size; in the graph it does not."""
    true, estimate = _trajectory(), _noisy(_trajectory(), 0.05)
    k = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
    for differentiable, pull in ((True, False), (False, True)):
        k.grad = None
        scaled = SE3(torch.cat([estimate.translation * k, estimate.quaternion], -1))
        pose_loss(scaled, true, mode, 100.0, differentiable=differentiable).loss.backward()
        assert (abs(float(k.grad)) > 1e-3) is pull, (differentiable, float(k.grad))
        if differentiable:
            assert abs(float(k.grad)) < 1e-9


def test_the_split_form_weighs_translation_and_rotation_alike() -> None:
    true = _trajectory()
    estimate = _noisy(true, 0.05)
    split = pose_loss(estimate, true, ScaleMode.UMEYAMA, 100.0, form=PoseLossForm.SPLIT)
    joint = pose_loss(estimate, true, ScaleMode.UMEYAMA, 100.0, form=PoseLossForm.JOINT)
    unit = float(true.translation.diff(dim=0).norm(dim=-1).mean())
    # split: mean ‖ρ‖ (mean-step units) + mean ‖φ‖ (radians), each with weight one
    mean_rho, mean_phi = float(split.translation) / unit, math.radians(float(split.rotation_deg))
    assert float(split.loss) == pytest.approx(mean_rho + mean_phi, rel=1e-9)
    # joint: the mean of ‖[ρ, φ]‖, between the larger part and the sum
    assert max(mean_rho, mean_phi) <= float(joint.loss) < mean_rho + mean_phi
    # the rotation's share of the gradient: split gives it a whole unit-norm term
    data = estimate.data.clone().requires_grad_(True)
    for form, low in ((PoseLossForm.SPLIT, 0.2), (PoseLossForm.JOINT, 0.0)):
        data.grad = None
        pose_loss(SE3(data), true, ScaleMode.UMEYAMA, 100.0, form=form).loss.backward()
        assert float(data.grad[:, 3:].norm()) / float(data.grad.norm()) > low


# ---------------------------------------------------------------------- epipolar term


def _clip_edges(n: int, M: int) -> Edges:
    i, j = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
    i, j = i.reshape(-1).repeat_interleave(M), j.reshape(-1).repeat_interleave(M)
    patch = i * M + torch.arange(M).repeat(n * n)
    return Edges(i, j, patch)


def _epipolar_case(n: int = 4, M: int = 6):
    """True poses, feature-grid intrinsics, patch centres with known depths, the edges and
    the true targets (each centre's true reprojection)."""
    T = _trajectory(n, seed=3)
    K = torch.tensor([[40.0, 40.0, 20.0, 15.0]] * n, dtype=torch.float64)
    g = torch.Generator().manual_seed(5)
    centres = torch.rand(n * M, 2, generator=g, dtype=torch.float64) * torch.tensor([40.0, 30.0])
    depth = 2 + 3 * torch.rand(n * M, generator=g, dtype=torch.float64)
    edges = _clip_edges(n, M)
    fx, fy, cx, cy = K[0]
    c = centres[edges.patch]
    rays = torch.stack([(c[:, 0] - cx) / fx, (c[:, 1] - cy) / fy, torch.ones(len(c))], -1)
    X = rays * depth[edges.patch, None]
    T_ji = T[edges.target].inv().compose(T[edges.source])
    Xj = T_ji.act(X)
    targets = torch.stack([fx * Xj[:, 0] / Xj[:, 2] + cx, fy * Xj[:, 1] / Xj[:, 2] + cy], -1)
    return T, K, centres, edges, targets


def _epipolar_case_with(T, K, centres, edges, inv_depth):
    """The case's targets for other inverse depths of the patches."""
    fx, fy, cx, cy = K[0]
    c = centres[edges.patch]
    rays = torch.stack([(c[:, 0] - cx) / fx, (c[:, 1] - cy) / fy, torch.ones(len(c))], -1)
    X = rays / inv_depth[edges.patch, None]
    Xj = T[edges.target].inv().compose(T[edges.source]).act(X)
    targets = torch.stack([fx * Xj[:, 0] / Xj[:, 2] + cx, fy * Xj[:, 1] / Xj[:, 2] + cy], -1)
    return T, K, centres, edges, targets


def test_the_epipolar_term_is_zero_at_the_true_targets_and_grows_off_the_line() -> None:
    T, K, centres, edges, targets = _epipolar_case()
    zero = epipolar_loss(T, K, centres, edges, targets, 0.05, 16.0)
    assert float(zero) < 1e-9
    off = targets + torch.tensor([0.8, -0.6], dtype=torch.float64)  # 1 px in a fixed direction
    one = epipolar_loss(T, K, centres, edges, off, 0.05, 16.0)
    two = epipolar_loss(T, K, centres, edges, targets + 2 * (off - targets), 0.05, 16.0)
    assert 0.1 < float(one) <= 1.0 + 1e-9
    assert float(two) == pytest.approx(2 * float(one), rel=1e-2)
    # capped: beyond the cap a target counts as the cap
    far = epipolar_loss(T, K, centres, edges, targets + 100 * (off - targets), 0.05, 3.0)
    assert float(far) <= 3.0 + 1e-9


def test_the_epipolar_term_leaves_out_self_edges_and_pairs_without_baseline() -> None:
    T, K, centres, edges, targets = _epipolar_case()
    wrong = targets.clone()
    own = edges.source == edges.target
    wrong[own] += 5.0  # a self edge's target is its own business
    assert float(epipolar_loss(T, K, centres, edges, wrong, 0.05, 16.0)) < 1e-9
    # frames 1 and 2 at the same position: their pairs have no epipolar line
    data = T.data.clone()
    data[2, :3] = data[1, :3]
    still = SE3(data)
    pair = ((edges.source == 1) & (edges.target == 2)) | ((edges.source == 2) & (edges.target == 1))
    moved = targets.clone()
    moved[pair] += 5.0
    base = epipolar_loss(still, K, centres, edges, targets, 0.05, 16.0)
    assert float(epipolar_loss(still, K, centres, edges, moved, 0.05, 16.0)) == pytest.approx(
        float(base), abs=1e-12
    )


# ------------------------------------------------------------------- consistency term


def _consistency(T, K, centres, edges, targets, inv_depth, scale: float = 1.0):
    """The term with the estimate = the truth with translations times ``scale``."""
    T_est = SE3(torch.cat([T.translation * scale, T.quaternion], dim=-1))
    weights = torch.ones_like(targets)
    return consistency_loss(T, T_est, inv_depth, K, centres, edges, targets, weights, 8, 0.05, 16.0)


def _true_inv_depth(n: int = 4, M: int = 6) -> torch.Tensor:
    g = torch.Generator().manual_seed(5)
    torch.rand(n * M, 2, generator=g, dtype=torch.float64)  # the centres' draw
    return 1 / (2 + 3 * torch.rand(n * M, generator=g, dtype=torch.float64))


def test_the_consistency_term_is_zero_at_true_targets_from_wrong_depths_at_any_scale() -> None:
    T, K, centres, edges, targets = _epipolar_case()
    true = _true_inv_depth()
    for scale in (1.0, 0.1, 7.0):
        # the estimate's inverse depths are in its own units: the truth's divided by scale
        start = (true / scale) * (1 + 0.3 * torch.linspace(-1, 1, true.numel()).double())
        value = _consistency(T, K, centres, edges, targets, start, scale)
        assert float(value) < 1e-6, scale


def test_the_consistency_term_sees_along_line_errors_the_epipolar_term_does_not() -> None:
    T, K, centres, edges, targets = _epipolar_case()
    true = _true_inv_depth()
    # move one edge's target along its epipolar line: where the patch would be at another
    # depth (its other targets stay at the true depth's reprojections)
    e = int(torch.nonzero((edges.source == 0) & (edges.target == 3))[0])
    k = int(edges.patch[e])
    farther = true.clone()
    farther[k] *= 0.5
    _, _, _, _, moved_all = _epipolar_case_with(T, K, centres, edges, farther)
    moved = targets.clone()
    moved[e] = moved_all[e]
    shift = float((moved[e] - targets[e]).norm())
    assert shift > 1.0  # a real along-line displacement
    assert float(epipolar_loss(T, K, centres, edges, moved, 0.05, 16.0)) < 1e-9
    value = float(_consistency(T, K, centres, edges, moved, true))
    assert value > 0.1 * shift / int((edges.source != edges.target).sum())


def test_the_consistency_term_passes_gradient_to_the_targets_only() -> None:
    T, K, centres, edges, targets = _epipolar_case()
    moved = (targets + torch.tensor([0.5, -0.3], dtype=torch.float64)).requires_grad_()
    inv_depth = _true_inv_depth().requires_grad_()
    value = _consistency(T, K, centres, edges, moved, inv_depth)
    value.backward()
    assert moved.grad is not None and float(moved.grad.abs().sum()) > 0
    assert inv_depth.grad is None
