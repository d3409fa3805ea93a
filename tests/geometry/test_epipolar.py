"""The Sampson distance on two views with a known answer."""

import pytest
import torch

from salientvo.geometry.camera import project
from salientvo.geometry.epipolar import fundamental_matrix, sampson_distance
from salientvo.geometry.lie import SE3

K = torch.tensor([80.0, 76.0, 40.0, 30.0], dtype=torch.float64)
#: camera i → camera j: a sideways and forward motion with a small rotation
T_J_I = SE3.exp(torch.tensor([0.3, -0.05, 0.1, 0.02, -0.04, 0.01], dtype=torch.float64))


def _matches(n: int = 50) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    X_i = torch.rand(n, 3, generator=generator, dtype=torch.float64) * 2 - 1
    X_i[:, 2] = 2 + 3 * torch.rand(n, generator=generator, dtype=torch.float64)
    return project(X_i, K).uv, project(T_J_I.act(X_i), K).uv


def test_true_matches_are_on_the_epipolar_line():
    x_i, x_j = _matches()
    d = sampson_distance(fundamental_matrix(T_J_I, K, K), x_i, x_j)
    assert float(d.abs().max()) < 1e-9


def test_the_distance_grows_with_the_offset_across_the_line_and_not_along_it():
    x_i, x_j = _matches()
    F = fundamental_matrix(T_J_I, K, K)
    line = (F @ torch.cat([x_i, torch.ones_like(x_i[:, :1])], -1)[..., None])[..., 0]
    normal = line[:, :2] / line[:, :2].norm(dim=-1, keepdim=True)
    along = torch.stack([-normal[:, 1], normal[:, 0]], -1)
    # along the line: still on it
    assert float(sampson_distance(F, x_i, x_j + 3.0 * along).max()) < 1e-9
    # across: the distance of a point on the line moved by e is e up to the other view's
    # term (between e/√2 and e), and it about doubles with e (the other view's term moves)
    one = sampson_distance(F, x_i, x_j + 1.0 * normal)
    two = sampson_distance(F, x_i, x_j + 2.0 * normal)
    assert bool(((one > 1 / 2**0.5 - 1e-6) & (one <= 1 + 1e-9)).all())
    torch.testing.assert_close(two, 2 * one, atol=0, rtol=1e-3)


def test_the_baseline_length_does_not_matter():
    x_i, x_j = _matches()
    shifted = x_j + torch.tensor([0.7, -1.3], dtype=torch.float64)
    longer = SE3(torch.cat([T_J_I.translation * 5, T_J_I.quaternion]))
    d1 = sampson_distance(fundamental_matrix(T_J_I, K, K), x_i, shifted)
    d5 = sampson_distance(fundamental_matrix(longer, K, K), x_i, shifted)
    torch.testing.assert_close(d1, d5, atol=1e-9, rtol=0)


def test_without_a_baseline_there_is_no_constraint_and_no_nan_gradient():
    x_i, x_j = _matches(5)
    x_j = x_j.clone().requires_grad_(True)
    still = SE3(torch.cat([torch.zeros(3, dtype=torch.float64), T_J_I.quaternion]))
    d = sampson_distance(fundamental_matrix(still, K, K), x_i, x_j)
    assert float(d.detach().abs().max()) == 0.0
    d.sum().backward()
    assert torch.isfinite(x_j.grad).all() and float(x_j.grad.abs().max()) == 0.0


def test_gradient_matches_central_differences():
    x_i, x_j = _matches(4)
    F = fundamental_matrix(T_J_I, K, K)
    x = (x_j + 0.5).requires_grad_(True)
    sampson_distance(F, x_i, x).sum().backward()
    h = 1e-6
    for axis in range(2):
        dx = torch.zeros_like(x_j)
        dx[:, axis] = h
        numeric = (
            sampson_distance(F, x_i, x_j + 0.5 + dx) - sampson_distance(F, x_i, x_j + 0.5 - dx)
        ) / (2 * h)
        assert x.grad[:, axis].tolist() == pytest.approx(numeric.tolist(), rel=1e-6, abs=1e-9)
