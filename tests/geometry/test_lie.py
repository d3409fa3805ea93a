import math

import pytest
import torch

from salientvo.geometry.lie import (
    SE3,
    SMALL_ANGLE_SQ,
    Sim3,
    hat,
    matrix_to_quat,
    quat_to_matrix,
    so3_exp_quat,
    so3_log_quat,
)

DTYPES = [torch.float32, torch.float64]
TOL = {torch.float32: 2e-5, torch.float64: 1e-12}


def random_se3_tangent(*shape: int, dtype=torch.float64, max_angle=3.0, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    rho = torch.randn(*shape, 3, generator=g, dtype=torch.float64)
    axis = torch.randn(*shape, 3, generator=g, dtype=torch.float64)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    angle = max_angle * torch.rand(*shape, 1, generator=g, dtype=torch.float64)
    return torch.cat([rho, axis * angle], dim=-1).to(dtype)


def se3_hat(xi: torch.Tensor) -> torch.Tensor:
    M = torch.zeros(*xi.shape[:-1], 4, 4, dtype=xi.dtype)
    M[..., :3, :3] = hat(xi[..., 3:])
    M[..., :3, 3] = xi[..., :3]
    return M


def sim3_hat(xi: torch.Tensor) -> torch.Tensor:
    M = se3_hat(xi[..., :6])
    M[..., :3, :3] += xi[..., 6, None, None] * torch.eye(3, dtype=xi.dtype)
    return M


# ---------------------------------------------------------------------------- SO(3)


def test_hat_is_cross_product():
    v = torch.tensor([1.0, -2.0, 3.0], dtype=torch.float64)
    w = torch.tensor([0.5, 4.0, -1.0], dtype=torch.float64)
    torch.testing.assert_close(hat(v) @ w, torch.linalg.cross(v, w))


def test_quaternion_matrix_round_trip_including_half_turns():
    angles = torch.tensor([0.0, 1e-9, 0.3, 2.0, math.pi - 1e-7, math.pi], dtype=torch.float64)
    axes = torch.nn.functional.normalize(torch.randn(6, 3, dtype=torch.float64), dim=-1)
    q = so3_exp_quat(axes * angles[:, None])
    R = quat_to_matrix(q)
    q2 = matrix_to_quat(R)
    torch.testing.assert_close(quat_to_matrix(q2), R, atol=1e-12, rtol=0)
    assert bool((q2[:, 3] >= 0).all())


def test_known_rotation_about_z():
    # 90° about z maps x to y: a convention check independent of any identity.
    q = so3_exp_quat(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    R = quat_to_matrix(q)
    torch.testing.assert_close(
        R @ torch.tensor([1.0, 0, 0], dtype=torch.float64),
        torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64),
    )


@pytest.mark.parametrize("angle", [0.0, 1e-8, 1e-4, 0.0999, 0.1001, 1.0, 3.0, math.pi - 1e-6])
def test_so3_log_exp_across_the_small_angle_switch(angle):
    assert pytest.approx(0.1**2) == SMALL_ANGLE_SQ
    axis = torch.tensor([0.3, -0.5, 0.8], dtype=torch.float64)
    phi = axis / axis.norm() * angle
    torch.testing.assert_close(so3_log_quat(so3_exp_quat(phi)), phi, atol=1e-14, rtol=0)


# ---------------------------------------------------------------------------- SE(3)


@pytest.mark.parametrize("dtype", DTYPES)
def test_se3_exp_matches_matrix_exponential(dtype):
    xi = random_se3_tangent(50, dtype=torch.float64)
    expected = torch.linalg.matrix_exp(se3_hat(xi))
    got = SE3.exp(xi.to(dtype)).matrix().to(torch.float64)
    torch.testing.assert_close(got, expected, atol=TOL[dtype] * 10, rtol=0)


@pytest.mark.parametrize("scale", [1e-9, 1e-5, 0.05, 0.0999, 0.1001])
def test_se3_exp_small_angles_match_matrix_exponential(scale):
    xi = random_se3_tangent(20, max_angle=1.0) * scale
    torch.testing.assert_close(
        SE3.exp(xi).matrix(), torch.linalg.matrix_exp(se3_hat(xi)), atol=1e-15, rtol=0
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_se3_log_exp_identities(dtype):
    xi = random_se3_tangent(4, 5, dtype=dtype, max_angle=3.1)
    T = SE3.exp(xi)
    torch.testing.assert_close(T.log(), xi, atol=TOL[dtype] * 20, rtol=0)
    T2 = SE3.exp(T.log())
    torch.testing.assert_close(T2.matrix(), T.matrix(), atol=TOL[dtype] * 10, rtol=0)


def test_se3_batched_equals_unbatched():
    xi = random_se3_tangent(3, 4)
    pts = torch.randn(3, 4, 3, dtype=torch.float64)
    T = SE3.exp(xi)
    batched = [T.log(), T.inv().data, T.act(pts), T.adjoint(), T.compose(T.inv()).data]
    for i in range(3):
        for j in range(4):
            Tij = SE3.exp(xi[i, j])
            single = [
                Tij.log(),
                Tij.inv().data,
                Tij.act(pts[i, j]),
                Tij.adjoint(),
                Tij.compose(Tij.inv()).data,
            ]
            for b, s in zip(batched, single, strict=True):
                torch.testing.assert_close(b[i, j], s, atol=1e-14, rtol=0)


def test_se3_group_axioms_and_action():
    A = SE3.exp(random_se3_tangent(10, seed=1))
    B = SE3.exp(random_se3_tangent(10, seed=2))
    C = SE3.exp(random_se3_tangent(10, seed=3))
    torch.testing.assert_close(((A * B) * C).matrix(), (A * (B * C)).matrix(), atol=1e-12, rtol=0)
    torch.testing.assert_close(
        (A * A.inv()).matrix(),
        torch.eye(4, dtype=torch.float64).expand(10, 4, 4),
        atol=1e-14,
        rtol=0,
    )
    torch.testing.assert_close((A * B).matrix(), A.matrix() @ B.matrix(), atol=1e-12, rtol=0)
    p = torch.randn(10, 3, dtype=torch.float64)
    expected = (A.matrix() @ torch.cat([p, torch.ones(10, 1, dtype=torch.float64)], -1)[..., None])[
        ..., :3, 0
    ]
    torch.testing.assert_close(A.act(p), expected, atol=1e-12, rtol=0)
    # Homogeneous points [X, W] map to [R X + t W, W].
    w = torch.rand(10, 1, dtype=torch.float64)
    got = A.act(torch.cat([p, w], -1))
    torch.testing.assert_close(got[..., :3], A.act(p / w) * w, atol=1e-12, rtol=0)
    torch.testing.assert_close(got[..., 3:], w)


def test_se3_adjoint_identity():
    T = SE3.exp(random_se3_tangent(20, seed=4))
    xi = random_se3_tangent(20, seed=5, max_angle=0.5)
    lhs = (T * SE3.exp(xi) * T.inv()).matrix()
    rhs = SE3.exp((T.adjoint() @ xi[..., None])[..., 0]).matrix()
    torch.testing.assert_close(lhs, rhs, atol=1e-12, rtol=0)


def test_se3_from_matrix_round_trip():
    T = SE3.exp(random_se3_tangent(30, seed=6, max_angle=math.pi))
    torch.testing.assert_close(SE3.from_matrix(T.matrix()).matrix(), T.matrix(), atol=1e-13, rtol=0)
    torch.testing.assert_close(
        SE3.from_matrix(T.matrix()[:, :3]).matrix(), T.matrix(), atol=1e-13, rtol=0
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_se3_dtype_and_device_come_from_inputs(dtype, device):
    xi = random_se3_tangent(5, dtype=dtype).to(device)
    T = SE3.exp(xi)
    for out in (T.data, T.log(), T.inv().data, T.act(xi[:, :3]), T.adjoint(), T.matrix()):
        assert out.dtype == dtype
        assert out.device.type == device.type


def test_se3_gradients_are_finite_and_correct_at_identity():
    for xi0 in (
        torch.zeros(2, 6, dtype=torch.float64),
        random_se3_tangent(2, seed=7) * 1e-3,
        random_se3_tangent(2, seed=8),
    ):
        xi = xi0.clone().requires_grad_(True)
        assert torch.autograd.gradcheck(lambda x: SE3.exp(x).data, (xi,))
        assert torch.autograd.gradcheck(lambda x: SE3.exp(x).log(), (xi,))
    # log at the identity (through the quaternion series branch)
    q = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64, requires_grad=True)
    t = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t_, q_: SE3(torch.cat([t_, q_], -1)).log(), (t, q))


def test_se3_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"SE3 data must have shape \(\.\.\., 7\)"):
        SE3(torch.zeros(3, 6))
    with pytest.raises(ValueError, match="xi must have shape"):
        SE3.exp(torch.zeros(3, 7))
    with pytest.raises(TypeError, match="floating-point"):
        SE3(torch.zeros(3, 7, dtype=torch.long))


# ---------------------------------------------------------------------------- Sim(3)


def random_sim3_tangent(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    sigma = 0.8 * torch.randn(n, 1, generator=g, dtype=torch.float64)
    return torch.cat([random_se3_tangent(n, seed=seed + 100), sigma], dim=-1)


@pytest.mark.parametrize("dtype", DTYPES)
def test_sim3_exp_matches_matrix_exponential_and_log_inverts(dtype):
    xi = random_sim3_tangent(40)
    S = Sim3.exp(xi.to(dtype))
    torch.testing.assert_close(
        S.matrix().to(torch.float64),
        torch.linalg.matrix_exp(sim3_hat(xi)),
        atol=TOL[dtype] * 50,
        rtol=TOL[dtype] * 10,
    )
    torch.testing.assert_close(S.log().to(torch.float64), xi, atol=TOL[dtype] * 100, rtol=0)


def test_sim3_small_and_zero_tangents():
    xi = random_sim3_tangent(10, seed=3) * 1e-7
    xi[0] = 0.0
    S = Sim3.exp(xi)
    torch.testing.assert_close(
        S.matrix(), torch.linalg.matrix_exp(sim3_hat(xi)), atol=1e-15, rtol=0
    )
    torch.testing.assert_close(S.log(), xi, atol=1e-15, rtol=0)


def test_sim3_group_axioms_action_and_adjoint():
    A = Sim3.exp(random_sim3_tangent(10, seed=1))
    B = Sim3.exp(random_sim3_tangent(10, seed=2))
    torch.testing.assert_close((A * B).matrix(), A.matrix() @ B.matrix(), atol=1e-11, rtol=1e-12)
    torch.testing.assert_close(
        (A * A.inv()).matrix(),
        torch.eye(4, dtype=torch.float64).expand(10, 4, 4),
        atol=1e-12,
        rtol=0,
    )
    p = torch.randn(10, 3, dtype=torch.float64)
    expected = (A.matrix()[:, :3, :3] @ p[..., None])[..., 0] + A.matrix()[:, :3, 3]
    torch.testing.assert_close(A.act(p), expected, atol=1e-12, rtol=0)
    xi = random_sim3_tangent(10, seed=9) * 0.3
    lhs = (A * Sim3.exp(xi) * A.inv()).matrix()
    rhs = Sim3.exp((A.adjoint() @ xi[..., None])[..., 0]).matrix()
    torch.testing.assert_close(lhs, rhs, atol=1e-11, rtol=1e-11)
    torch.testing.assert_close(
        Sim3.from_matrix(A.matrix()).matrix(), A.matrix(), atol=1e-12, rtol=0
    )


def test_sim3_transform_of_poses():
    S = Sim3.exp(random_sim3_tangent(1, seed=4))[0]
    T = SE3.exp(random_se3_tangent(6, seed=5))
    moved = S.transform_se3(T)
    # Positions follow the similarity, orientations its rotation.
    torch.testing.assert_close(moved.translation, S.act(T.translation), atol=1e-12, rtol=0)
    torch.testing.assert_close(
        moved.rotation_matrix(), S.rotation_matrix() @ T.rotation_matrix(), atol=1e-12, rtol=0
    )


def test_sim3_gradcheck():
    xi = (random_sim3_tangent(2, seed=11) * 0.5).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: Sim3.exp(x).data, (xi,))
    assert torch.autograd.gradcheck(lambda x: Sim3.exp(x).log(), (xi,))
