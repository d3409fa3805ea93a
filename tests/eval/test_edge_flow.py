"""The audit of a predictor on the odometry's own edges, against the rendered truth."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.eval.edge_flow import (
    EdgeAudit,
    EdgeSamples,
    TrueDeltaAudit,
    TrueDeltaVisibilityAudit,
    TrueGateAudit,
    TrueVisibilityAudit,
    audit_edges,
    separation_auc,
    summarise,
)
from salientvo.eval.oracle import FlowOracle
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import FlowPrediction, FlowRequest

FRAMES = 24
CONFIG = replace(CPU_PRESET, patches_per_frame=24)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    config = SynthConfig(
        frames=FRAMES,
        seed=5,
        scene=SceneFamily.ROOM,
        motion=MotionConfig(kind=MotionKind.WALK),
        width=320,
        height=240,
    )
    root = tmp_path_factory.mktemp("edge_flow") / "seq"
    render_sequence(config, root)
    return read_tartanair(root)


class StillOracle(FlowOracle):
    """The oracle's patches and confidence, but δ = 0: every edge stays where it is."""

    def predict(self, request: FlowRequest) -> FlowPrediction:
        out = super().predict(request)
        return FlowPrediction(torch.zeros_like(out.delta), out.weight, out.hidden)


def test_the_oracle_lands_on_the_truth(sequence):
    result = audit_edges(FlowOracle(sequence, CONFIG.patches_per_frame), [sequence], CONFIG)
    summary = result.summary
    # With true flow the odometry recovers the path (the oracle tests' bar: 0.5 % of it).
    assert result.ate_m[sequence.name] < 0.005 * sequence.ground_truth.path_length()
    assert summary.samples > 1000
    # The oracle moves each visible edge onto the truth; the audit's truth (nearest-pixel
    # depth) and the oracle's (bilinear) differ by a few hundredths of a pixel.
    assert summary.weighted_after_px < 0.1
    assert sum(row.share for row in summary.by_residual) == pytest.approx(1.0)
    for row in summary.by_residual:
        if row.share > 0:
            assert row.after_px < 0.1 and row.weight > 0.9


def test_a_still_predictor_keeps_its_residuals(sequence):
    predictor = StillOracle(sequence, CONFIG.patches_per_frame)
    audit = EdgeAudit(predictor, sequence)
    odometry = VisualOdometry(audit, CONFIG)
    K = torch.tensor(sequence.calibration.intrinsics)
    for i in range(len(sequence)):
        image = torch.from_numpy(sequence.image(i)).permute(2, 0, 1)
        odometry.track(image, float(sequence.timestamps[i]), K)
    samples = audit.samples
    before, after = samples.column("before_px"), samples.column("after_px")
    assert len(before) > 1000
    np.testing.assert_allclose(after, before, atol=1e-5)
    assert samples.column("delta_px").max() == 0.0
    # Without corrections nothing converges: the poses come from the motion model alone,
    # so residuals grow; the ages count each edge's predictions from 1.
    assert np.median(before) > 0.5
    ages = samples.column("age")
    assert ages.min() == 1 and ages.max() > CONFIG.updates_per_frame
    gaps = samples.column("gap")
    assert gaps.min() == 1 and len(gaps) == len(before)


def test_summary_bins_and_errors():
    samples = EdgeSamples(
        before_px=[np.array([0.5, 0.5, 3.0, 9.0])],
        after_px=[np.array([0.1, 0.3, 1.0, 9.0])],
        delta_px=[np.array([0.4, 0.2, 2.0, 0.0])],
        weight=[np.array([1.0, 0.5, 1.0, 0.0])],
        age=[np.array([1, 2, 1, 5])],
        gap=[np.array([1, 1, 2, 12])],
        hidden_weight=[np.array([0.25])],
    )
    summary = summarise(samples)
    assert summary.samples == 4
    shares = [row.share for row in summary.by_residual]
    assert shares == [0.5, 0.0, 0.25, 0.0, 0.25]
    assert summary.by_residual[0].after_px == pytest.approx(0.2)
    assert summary.by_residual[0].weight == pytest.approx(0.75)
    assert summary.converged_by_age[0].share == 0.25 and summary.converged_by_age[1].share == 0.25
    assert [row.share for row in summary.by_gap] == [0.5, 0.25, 0.0, 0.0, 0.25]
    assert summary.by_gap[-1].label == ">= 9" and summary.by_gap[-1].before_px == 9.0
    assert summary.hidden_weight == 0.25 and summary.hidden_share == 0.2
    assert summary.weighted_after_px == pytest.approx((0.1 + 0.15 + 1.0) / 2.5)
    assert summary.landed_share == 0.75 and summary.landed_auc == 1.0
    assert "residual before" in summary.table()
    with pytest.raises(ValueError, match="no visible edge"):
        summarise(EdgeSamples())


def test_an_intervention_reaches_the_odometry_and_the_record_keeps_the_raw_answer(sequence):
    still = StillOracle(sequence, CONFIG.patches_per_frame)
    result = audit_edges(still, [sequence], CONFIG, audit_type=TrueDeltaAudit)
    # The still predictor alone loses the path; with the true δ put in, it is recovered
    # (the audit's nearest-pixel truth is a little coarser than the oracle's).
    assert result.ate_m[sequence.name] < 0.02 * sequence.ground_truth.path_length()
    assert result.summary.by_residual[0].delta_px == 0.0  # recorded: the still answer
    alone = audit_edges(still, [sequence], CONFIG)
    assert alone.ate_m[sequence.name] > 3 * result.ate_m[sequence.name]


def test_the_true_gate_keeps_only_edges_the_predictor_lands(sequence):
    """A predictor whose δ is right on half of the patches and 3 px off on the rest: the
    gate passes exactly the right half's confidence."""

    class HalfWrong(FlowOracle):
        def predict(self, request):
            out = super().predict(request)
            wrong = (request.patch % 2 == 1)[:, None]
            return FlowPrediction(
                torch.where(wrong, out.delta + 3.0, out.delta), out.weight, out.hidden
            )

    seen = []

    class Spy(TrueGateAudit):
        def intervene(self, request, out, truth, visible):
            gated = super().intervene(request, out, truth, visible)
            cross = visible & (request.source != request.target)
            odd = request.patch % 2 == 1
            kept = (gated.weight[cross & ~odd] > 0).float().mean()
            seen.append((gated.weight[cross & odd].max(), kept))
            return gated

    audit_edges(HalfWrong(sequence, CONFIG.patches_per_frame), [sequence], CONFIG, Spy)
    assert seen and all(float(w_odd) == 0.0 for w_odd, _ in seen)
    # The right half keeps its confidence, but where the oracle's and the audit's truths
    # disagree (depth edges: bilinear against nearest-pixel depth) or the oracle sees an
    # occlusion.
    assert float(np.mean([float(kept) for _, kept in seen])) > 0.8


def test_separation_auc_counts_pairs_and_ties():
    score = np.array([0.1, 0.4, 0.35, 0.8])
    positive = np.array([False, True, False, True])
    # pairs (positive, negative): (0.4, 0.1) (0.4, 0.35) (0.8, 0.1) (0.8, 0.35) all right
    assert separation_auc(score, positive) == 1.0
    assert separation_auc(score, ~positive) == 0.0
    # (0.4 > 0.1) right, (0.4 < 0.8) wrong, (0.35 > 0.1) right, (0.35 < 0.8) wrong
    assert separation_auc(score, np.array([False, True, True, False])) == 0.5
    assert separation_auc(np.array([0.5, 0.5, 0.2]), np.array([True, False, False])) == 0.75
    assert np.isnan(separation_auc(score, np.zeros(4, dtype=bool)))


@pytest.mark.parametrize("audit_type", [TrueVisibilityAudit, TrueDeltaVisibilityAudit])
def test_the_visibility_gates_zero_exactly_the_hidden_edges(audit_type):
    """On a made-up request: hidden edges lose their confidence, visible ones keep it; the
    δ is the predictor's or the truth's by the audit's kind."""
    E = 4
    request = FlowRequest(
        frame_ids=(0, 1),
        patches_per_frame=E,
        source=torch.zeros(E, dtype=torch.long),
        target=torch.ones(E, dtype=torch.long),
        patch=torch.arange(E),
        coords=torch.zeros(E, 3, 3, 2),
        hidden=torch.zeros(E, 0),
    )
    out = FlowPrediction(torch.full((E, 2), 0.5), torch.full((E, 2), 0.7), torch.zeros(E, 0))
    truth = torch.full((E, 2), 2.0)
    visible = torch.tensor([True, False, True, False])
    audit = audit_type.__new__(audit_type)  # intervene reads only the patch radius
    audit.patch_radius = 1
    got = audit.intervene(request, out, truth, visible)
    assert torch.equal(got.weight[:, 0], torch.tensor([0.7, 0.0, 0.7, 0.0]))
    expected = 2.0 if audit_type is TrueDeltaVisibilityAudit else 0.5
    assert torch.equal(got.delta[visible], torch.full((2, 2), expected))
    assert torch.equal(got.delta[~visible], torch.full((2, 2), 0.5))
