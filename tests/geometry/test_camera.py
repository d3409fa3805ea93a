import pytest
import torch

from salientvo.geometry.camera import check_intrinsics, project, unproject
from tests.helpers import central_difference

K = torch.tensor([100.0, 200.0, 50.0, 60.0], dtype=torch.float64)


def test_project_known_point():
    # u = fx X/Z + cx = 100·1/4 + 50, v = fy Y/Z + cy = 200·2/4 + 60
    proj = project(torch.tensor([1.0, 2.0, 4.0], dtype=torch.float64), K)
    torch.testing.assert_close(proj.uv, torch.tensor([75.0, 160.0], dtype=torch.float64))
    torch.testing.assert_close(proj.z, torch.tensor(4.0, dtype=torch.float64))


def test_project_ignores_homogeneous_scale():
    p = torch.tensor([1.0, 2.0, 4.0, 0.25], dtype=torch.float64)
    torch.testing.assert_close(project(p, K).uv, project(p[:3], K).uv)


def test_unproject_then_project_is_identity_at_any_inverse_depth():
    uv = torch.tensor([[10.0, 20.0], [321.5, -40.0]], dtype=torch.float64)
    d = torch.tensor([0.5, 0.0], dtype=torch.float64)
    X = unproject(uv, d, K).points
    torch.testing.assert_close(X[:, 2:], torch.stack([torch.ones(2, dtype=torch.float64), d], -1))
    torch.testing.assert_close(project(X, K).uv, uv)
    # metric point = X[:3] / d: depth 2 for d = 0.5
    torch.testing.assert_close(
        X[0, :3] / X[0, 3],
        torch.tensor([(10 - 50) / 100 * 2, (20 - 60) / 200 * 2, 2.0], dtype=torch.float64),
    )


def test_projection_jacobian_matches_central_differences():
    g = torch.Generator().manual_seed(0)
    p = torch.randn(50, 3, generator=g, dtype=torch.float64)
    p[:, 2] = p[:, 2].abs() + 0.5
    J = project(p, K, jacobian=True).jacobian
    J_num = central_difference(lambda x: project(x, K).uv, p)
    rel = (J - J_num).norm() / J_num.norm()
    assert rel < 1e-8


def test_unprojection_jacobian_matches_central_differences():
    g = torch.Generator().manual_seed(1)
    uvd = torch.rand(30, 3, generator=g, dtype=torch.float64) * torch.tensor(
        [640.0, 480.0, 2.0], dtype=torch.float64
    )
    J = unproject(uvd[:, :2], uvd[:, 2], K, jacobian=True).jacobian
    J_num = central_difference(lambda x: unproject(x[:, :2], x[:, 2], K).points, uvd)
    torch.testing.assert_close(J, J_num, atol=1e-9, rtol=1e-8)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (torch.tensor([0.0, 100.0, 1.0, 1.0]), "focal lengths fx, fy must be positive"),
        (torch.tensor([100.0, -1.0, 1.0, 1.0]), "focal lengths fx, fy must be positive"),
        (torch.tensor([100.0, 100.0, 1.0]), r"shape \(\.\.\., 4\)"),
        (torch.tensor([100.0, float("nan"), 1.0, 1.0]), "non-finite"),
    ],
)
def test_bad_intrinsics_are_rejected_with_the_argument_name(bad, message):
    with pytest.raises(ValueError, match=message) as info:
        check_intrinsics(bad, "calibration")
    assert "calibration" in str(info.value)
