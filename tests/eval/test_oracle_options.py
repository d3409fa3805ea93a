"""The flow oracle's imprecision options: fresh or persistent noise, and a lag."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.eval.oracle import FlowOracle
from salientvo.vo.predictor import FlowRequest

M = 8


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    folder = tmp_path_factory.mktemp("oracle") / "seq"
    render_sequence(SynthConfig(frames=3, seed=5, width=160, height=120), folder)
    return read_tartanair(folder)


def _request(oracle: FlowOracle, sequence, offset: float) -> FlowRequest:
    """Frame 0's patches into frame 1, each started ``offset`` px (x) off its truth."""
    generator = torch.Generator().manual_seed(0)
    for frame in (0, 1):
        oracle.add_frame(frame, torch.from_numpy(sequence.image(frame)).permute(2, 0, 1), generator)
    source = torch.zeros(M, dtype=torch.long)
    target = torch.ones(M, dtype=torch.long)
    patch = torch.arange(M)
    zero = FlowRequest((0, 1), M, source, target, patch, torch.zeros(M, 3, 3, 2), torch.zeros(M, 0))
    truth = zero.coords[:, 1, 1] + oracle.predict(zero).delta  # δ from 0 = the true position
    coords = (truth + torch.tensor([offset, 0.0]))[:, None, None, :].expand(M, 3, 3, 2)
    return FlowRequest((0, 1), M, source, target, patch, coords.contiguous(), zero.hidden)


def test_lag_leaves_that_share_of_the_residual(sequence) -> None:
    exact = FlowOracle(sequence, M)
    lagging = FlowOracle(sequence, M, lag=0.25)
    request = _request(exact, sequence, offset=2.0)
    _request(lagging, sequence, offset=2.0)
    full, part = exact.predict(request), lagging.predict(request)
    seen = full.weight[:, 0] > 0
    assert int(seen.sum()) > 0
    assert torch.allclose(
        full.delta[seen], torch.tensor([[-2.0, 0.0]]).expand(int(seen.sum()), 2), atol=1e-4
    )
    assert torch.allclose(part.delta[seen], 0.75 * full.delta[seen], atol=1e-5)
    with pytest.raises(ValueError, match="lag"):
        FlowOracle(sequence, M, lag=1.5)


@pytest.mark.parametrize("persistent", [False, True])
def test_noise_is_drawn_per_request_or_kept_per_edge(sequence, persistent: bool) -> None:
    oracle = FlowOracle(sequence, M, noise_px=0.5, persistent_noise=persistent)
    request = _request(FlowOracle(sequence, M), sequence, offset=0.0)
    for frame in (0, 1):
        oracle.add_frame(
            frame,
            torch.from_numpy(sequence.image(frame)).permute(2, 0, 1),
            torch.Generator().manual_seed(0),
        )
    first, second = oracle.predict(request), oracle.predict(request)
    seen = (first.weight[:, 0] > 0).numpy()
    a, b = first.delta.numpy()[seen], second.delta.numpy()[seen]
    assert np.abs(a).max() > 0.01  # there is noise (the truth is δ = 0)
    if persistent:
        np.testing.assert_array_equal(a, b)
        assert len({tuple(row) for row in a.round(6).tolist()}) == len(a)  # each edge its own
    else:
        assert np.abs(a - b).max() > 0.01
