"""The classical front end (corners and Lucas-Kanade tracks) against the flow oracle's truth,
its checks, and the evaluation method that runs the odometry on it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.eval.config import CONFIG_FILE, RESOLVED_KEY, EvalConfig, Method
from salientvo.eval.klt import (
    BORDER_FEATURE_PX,
    KLTConfig,
    KLTPredictor,
    structure_orientation,
)
from salientvo.eval.oracle import FlowOracle
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark
from salientvo.nn.grid import feature_size
from salientvo.vo.predictor import FlowRequest

M = 24
#: median disagreement with the truth a working tracker stays under (feature pixels)
TRACK_TOLERANCE_PX = 0.3


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    folder = tmp_path_factory.mktemp("klt") / "seq"
    render_sequence(SynthConfig(frames=24, seed=5, width=160, height=120), folder)
    return read_tartanair(folder)


def _image(sequence, frame: int) -> torch.Tensor:
    return torch.from_numpy(sequence.image(frame)).permute(2, 0, 1).contiguous()


def _request(frames: tuple[int, ...], target: int, coords: torch.Tensor) -> FlowRequest:
    """Frame ``frames[0]``'s patches into graph position ``target``, at ``coords`` (M, 2)."""
    source = torch.zeros(M, dtype=torch.long)
    targets = torch.full((M,), target, dtype=torch.long)
    grid = coords[:, None, None, :].expand(M, 3, 3, 2).contiguous()
    return FlowRequest(frames, M, source, targets, torch.arange(M), grid, torch.zeros(M, 0))


def _both(sequence, frames: tuple[int, ...], config: KLTConfig | None = None):
    """The front end and the oracle fed the same frames and the front end's centres."""
    klt = KLTPredictor(M, config)
    oracle = FlowOracle(sequence, M)
    for f in frames:
        centres = klt.add_frame(f, _image(sequence, f), torch.Generator().manual_seed(0))
        oracle.add_frame(f, _image(sequence, f), torch.Generator().manual_seed(0))
        oracle.centres[f] = centres.numpy().astype(np.float64)
    return klt, oracle


def test_corners_are_inside_the_border_and_repeatable(sequence) -> None:
    image = _image(sequence, 0)
    a = KLTPredictor(M).add_frame(0, image, torch.Generator().manual_seed(0))
    b = KLTPredictor(M).add_frame(0, image, torch.Generator().manual_seed(1))
    h, w = feature_size(*image.shape[-2:])
    assert a.shape == (M, 2)
    assert torch.equal(a, b)  # corners, not random draws (the scene is textured)
    assert (a >= BORDER_FEATURE_PX - 0.5).all()
    assert (a[:, 0] <= w - 1 - BORDER_FEATURE_PX + 0.5).all()
    assert (a[:, 1] <= h - 1 - BORDER_FEATURE_PX + 0.5).all()


@pytest.mark.parametrize("frames", [(0, 1), (0, 1, 2, 3), (3, 2, 1, 0)])
def test_tracks_land_where_the_truth_does(sequence, frames) -> None:
    """Into the next frame and, chained through the frames between, three frames on (and
    backward): δ from any start reaches the true target; Σ is high where it does."""
    klt, oracle = _both(sequence, frames)
    coords = torch.zeros(M, 2) + torch.tensor([10.0, 8.0])
    request = _request(frames, len(frames) - 1, coords)
    truth = coords + oracle.predict(request).delta
    prediction = klt.predict(request)
    seen = (prediction.weight[:, 0] > 0) & (oracle.predict(request).weight[:, 0] > 0)
    assert int(seen.sum()) >= M // 2, "most tracks pass the checks"
    error = (coords + prediction.delta - truth)[seen].norm(dim=1)
    assert float(error.median()) < TRACK_TOLERANCE_PX


def test_robust_confidence_falls_with_the_residual(sequence) -> None:
    klt, _ = _both(sequence, (0, 1), KLTConfig(robust_scale_px=2.0, oriented=False))
    plain, _ = _both(sequence, (0, 1), KLTConfig(robust_scale_px=None, oriented=False))
    zero = _request((0, 1), 1, torch.zeros(M, 2))
    target = zero.coords[:, 1, 1] + plain.predict(zero).delta
    ok = plain.predict(zero).weight[:, 0] > 0
    on_target = klt.predict(_request((0, 1), 1, target))
    two_off = klt.predict(_request((0, 1), 1, target + torch.tensor([2.0, 0.0])))
    assert torch.allclose(on_target.weight[ok], torch.ones(int(ok.sum()), 2), atol=1e-6)
    assert torch.allclose(two_off.weight[ok], torch.full((int(ok.sum()), 2), 0.5), atol=1e-4)
    assert torch.allclose(two_off.delta[ok], torch.tensor([[-2.0, 0.0]]).expand(int(ok.sum()), 2))
    assert (on_target.weight[~ok] == 0).all()


def test_structure_orientation_of_a_straight_edge_a_corner_and_a_flat_window() -> None:
    """A straight step edge at 30°: all the information across it, none along it; a
    corner of two perpendicular edges: both directions; a flat window: none."""
    h = w = 101
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    angle = np.deg2rad(30.0)
    normal = np.array([np.cos(angle), np.sin(angle)])
    edge = np.where((x - 50) * normal[0] + (y - 50) * normal[1] > 0, 200, 50).astype(np.uint8)
    corner = np.where((x > 50) ^ (y > 50), 200, 50).astype(np.uint8)
    flat = np.full((h, w), 120, np.uint8)
    centre = np.array([[50.0, 50.0]])
    on_edge = structure_orientation(edge, centre, 21, 3)
    assert abs(abs(float(on_edge.axes[0, 0] @ normal)) - 1) < 1e-3
    assert abs(float(on_edge.axes[0, 1] @ normal)) < 0.05
    assert on_edge.scale[0, 0] == 1 and on_edge.scale[0, 1] < 0.05  # aliased: not 0
    np.testing.assert_allclose(on_edge.axes[0] @ on_edge.axes[0].T, np.eye(2), atol=1e-5)
    at_corner = structure_orientation(corner, centre, 21, 3)
    assert at_corner.scale[0, 1] > 0.9
    nothing = structure_orientation(flat, centre, 21, 3)
    assert (nothing.scale == 0).all()


def test_oriented_confidence_keeps_the_weight_across_and_scales_it_along(sequence) -> None:
    oriented, _ = _both(sequence, (0, 1))
    plain, _ = _both(sequence, (0, 1), KLTConfig(oriented=False))
    request = _request((0, 1), 1, torch.zeros(M, 2) + torch.tensor([10.0, 8.0]))
    a, b = oriented.predict(request), plain.predict(request)
    assert b.axes is None and a.axes is not None and a.axes.shape == (M, 2, 2)
    assert torch.equal(a.delta, b.delta)
    torch.testing.assert_close(a.axes @ a.axes.transpose(1, 2), torch.eye(2).expand(M, 2, 2))
    ratio = oriented.orientation[0].scale[:, 1]
    torch.testing.assert_close(a.weight[:, 0], b.weight[:, 0])
    torch.testing.assert_close(a.weight[:, 1], b.weight[:, 1] * torch.as_tensor(ratio).float())
    assert float(ratio.min()) > 0 and float(ratio.max()) <= 1  # corners: both directions


def test_an_unrelated_frame_fails_the_forward_backward_check(sequence) -> None:
    klt, _ = _both(sequence, (0,))
    noise = torch.randint(0, 256, (3, 120, 160), generator=torch.Generator().manual_seed(3))
    klt.add_frame(1, noise.to(torch.uint8), torch.Generator().manual_seed(0))
    prediction = klt.predict(_request((0, 1), 1, torch.zeros(M, 2)))
    assert float((prediction.weight[:, 0] > 0).float().mean()) < 0.2
    assert (prediction.delta[prediction.weight[:, 0] == 0] == 0).all()


def test_klt_method_tracks_and_records_its_settings(sequence, tmp_path) -> None:
    out = tmp_path / "klt"
    config = EvalConfig(method=Method.KLT.value)
    run_benchmark([sequence], config, out)
    klt_ate = score_and_report(out)[0].ate_mean
    run_benchmark([sequence], EvalConfig(method=Method.CONSTANT_POSE.value), tmp_path / "c")
    constant_ate = score_and_report(tmp_path / "c")[0].ate_mean
    assert klt_ate is not None and constant_ate is not None
    assert klt_ate < 0.5 * constant_ate
    stored = json.loads((out / CONFIG_FILE).read_text())
    assert stored["method"] == "klt" and stored[RESOLVED_KEY]["vo_config_trial_0"] is not None
