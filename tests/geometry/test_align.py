import pytest
import torch

from salientvo.geometry.align import Alignment, AlignmentError, align_positions, umeyama
from salientvo.geometry.lie import Sim3
from tests.geometry.test_lie import random_se3_tangent

F64 = torch.float64


def known_sim3(scale: float = 2.5, seed: int = 0) -> Sim3:
    xi = torch.cat([random_se3_tangent(seed=seed, max_angle=2.5), torch.tensor([0.0], dtype=F64)])
    S = Sim3.exp(xi)
    return Sim3(torch.cat([S.data[:7], torch.tensor([scale], dtype=F64)]))


def test_umeyama_recovers_a_known_similarity_exactly():
    x = torch.randn(40, 3, generator=torch.Generator().manual_seed(1), dtype=F64)
    S = known_sim3()
    est = umeyama(x, S.act(x), with_scale=True)
    torch.testing.assert_close(est.matrix(), S.matrix(), atol=1e-12, rtol=0)
    assert float(est.scale) == pytest.approx(2.5, abs=1e-12)


def test_umeyama_without_scale_recovers_a_rigid_transform():
    x = torch.randn(10, 3, generator=torch.Generator().manual_seed(2), dtype=F64)
    S = known_sim3(scale=1.0, seed=3)
    est = align_positions(x, S.act(x), "se3")
    torch.testing.assert_close(est.matrix(), S.matrix(), atol=1e-12, rtol=0)
    # A scaled copy cannot be matched without scale: the scale stays exactly 1.
    assert float(align_positions(x, 3.0 * x, Alignment.SE3).scale) == 1.0


def test_umeyama_never_returns_a_reflection():
    x = torch.randn(30, 3, generator=torch.Generator().manual_seed(4), dtype=F64)
    mirrored = x * torch.tensor([1.0, 1.0, -1.0], dtype=F64)
    R = umeyama(x, mirrored).rotation_matrix()
    assert float(torch.linalg.det(R)) == pytest.approx(1.0)


def test_scale_only_alignment_uses_the_sim3_scale_about_the_origin():
    # evo's --correct_scale without --align: positions are scaled by the Sim(3) scale.
    x = torch.randn(25, 3, generator=torch.Generator().manual_seed(5), dtype=F64)
    S = known_sim3(scale=0.4, seed=6)
    scale_only = align_positions(x, S.act(x), "scale")
    torch.testing.assert_close(scale_only.data[:7], Sim3.identity(dtype=F64).data[:7])
    assert float(scale_only.scale) == pytest.approx(0.4, abs=1e-12)
    assert align_positions(x, S.act(x), "none").matrix().equal(torch.eye(4, dtype=F64))


def test_degenerate_and_too_few_positions_are_rejected():
    line = torch.linspace(0, 1, 10, dtype=F64)[:, None] * torch.tensor([1.0, 2.0, 3.0], dtype=F64)
    with pytest.raises(AlignmentError, match="degenerate"):
        umeyama(line, line)
    with pytest.raises(AlignmentError, match="at least 3"):
        umeyama(line[:2], line[:2])
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        umeyama(line, line[:, :2])
    with pytest.raises(ValueError, match="'affine' is not a valid Alignment"):
        align_positions(line, line, "affine")
