"""What a flow predictor does on the odometry's own edges, measured against the truth.

:mod:`salientvo.eval.flow` starts every patch at a chosen displacement from its true
reprojection; in the odometry the displacements are whatever the poses and depths of the
moment give, and an edge lives many updates. :class:`EdgeAudit` wraps a predictor, passes
every request of a running odometry through unchanged, and records per edge and update:
how far the current reprojection of the patch centre is from its true reprojection (rendered
depth, true poses: :func:`~salientvo.eval.flow.true_reprojection`), how far it is after
the predicted δ, |δ|, the confidence, and the edge's age (the how-many-th prediction for
this edge). Evaluation only: it reads rendered depth.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np
import torch
from scipy.stats import rankdata

from salientvo.data.sequence import ImageSequence
from salientvo.eval.flow import TrueReprojection, true_reprojection
from salientvo.geometry.align import AlignmentError
from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.vo.config import VOConfig
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import FlowPrediction, FlowPredictor, FlowRequest, feature_grid_of

#: residual bins (feature pixels): an edge is in bin k when RESIDUAL_BINS_PX[k] <= r < [k+1]
RESIDUAL_BINS_PX = (0.0, 1.0, 2.0, 4.0, 8.0, math.inf)
#: the open upper end of the integer bins below
OPEN_END = 10**9
#: age bins (predictions an edge has had, this one included)
AGE_BINS = (1, 2, 3, 6, 11, OPEN_END)
#: bins of the frame gap |target − source| (frames of the sequence)
GAP_BINS = (1, 2, 3, 5, 9, OPEN_END)


@dataclass
class EdgeSamples:
    """One row per (edge, update) with a visible true reprojection; weights of the rest."""

    before_px: list[np.ndarray] = field(default_factory=list)
    after_px: list[np.ndarray] = field(default_factory=list)
    delta_px: list[np.ndarray] = field(default_factory=list)
    weight: list[np.ndarray] = field(default_factory=list)
    age: list[np.ndarray] = field(default_factory=list)
    gap: list[np.ndarray] = field(default_factory=list)
    hidden_weight: list[np.ndarray] = field(default_factory=list)

    def column(self, name: str) -> np.ndarray:
        values = getattr(self, name)
        return np.concatenate(values) if values else np.zeros(0)


class EdgeAudit:
    """A :class:`~salientvo.vo.predictor.FlowPredictor` that forwards to ``inner`` and
    records its predictions against the truth of ``sequence`` (frame id = frame index)."""

    def __init__(self, inner: FlowPredictor, sequence: ImageSequence) -> None:
        if sequence.depth_paths is None or sequence.ground_truth is None:
            raise ValueError(f"sequence {sequence.name} needs depth maps and ground truth")
        self.inner = inner
        self.sequence = sequence
        self.hidden_dim = inner.hidden_dim
        self.patch_radius = inner.patch_radius
        self.feature_grid = feature_grid_of(inner)
        self.centres: dict[int, torch.Tensor] = {}
        self.ages: dict[tuple[int, int, int], int] = {}
        self.truths: dict[tuple[int, int], TrueReprojection] = {}
        self.samples = EdgeSamples()

    def add_frame(
        self, frame_id: int, image: torch.Tensor, generator: torch.Generator
    ) -> torch.Tensor:
        centres = self.inner.add_frame(frame_id, image, generator)
        self.centres[frame_id] = centres.clone()
        return centres

    def drop_frame(self, frame_id: int) -> None:
        self.inner.drop_frame(frame_id)

    def predict(self, request: FlowRequest) -> FlowPrediction:
        out = self.inner.predict(request)
        truth, visible = self._record(request, out)
        return self.intervene(request, out, truth, visible)

    def intervene(
        self,
        request: FlowRequest,
        out: FlowPrediction,
        truth: torch.Tensor,
        visible: torch.Tensor,
    ) -> FlowPrediction:
        """What the odometry receives (here: the predictor's answer unchanged). A diagnostic
        subclass may replace part of it with the truth, ``truth`` (E, 2) being the true
        reprojected centres and ``visible`` (E,) where they are seen."""
        return out

    def _pair_truth(self, a: int, b: int) -> TrueReprojection:
        """Frame a's patches in frame b (fixed for the run: true poses, rendered depth)."""
        if (a, b) not in self.truths:
            r = self.patch_radius
            self.truths[a, b] = true_reprojection(
                self.sequence, a, b, self.centres[a], r, self.feature_grid
            )
        return self.truths[a, b]

    def _truth(
        self, request: FlowRequest, src: torch.Tensor, tgt: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(E, 2) true reprojected centres and (E,) visibility of the request's edges, whose
        source and target frame ids are ``src`` and ``tgt``."""
        local = request.patch % request.patches_per_frame
        E = src.shape[0]
        truth = torch.zeros(E, 2)
        visible = torch.zeros(E, dtype=torch.bool)
        r = self.patch_radius
        for a, b in torch.unique(torch.stack([src, tgt], 1), dim=0).tolist():
            sel = (src == a) & (tgt == b)
            if a == b:  # a patch in its own frame: the truth is its centre
                truth[sel] = self.centres[a][local[sel]]
                visible[sel] = True
                continue
            reprojected = self._pair_truth(a, b)
            truth[sel] = reprojected.coords[local[sel], r, r]
            visible[sel] = reprojected.visible[local[sel]]
        return truth, visible

    def _ages(self, request: FlowRequest) -> np.ndarray:
        ids = request.frame_ids
        local = (request.patch % request.patches_per_frame).tolist()
        ages = np.empty(len(local), dtype=np.int64)
        for e, (s, t, k) in enumerate(
            zip(request.source.tolist(), request.target.tolist(), local, strict=True)
        ):
            key = (ids[s], ids[t], k)
            ages[e] = self.ages[key] = self.ages.get(key, 0) + 1
        return ages

    def _record(
        self, request: FlowRequest, out: FlowPrediction
    ) -> tuple[torch.Tensor, torch.Tensor]:
        r = self.patch_radius
        src, tgt = request.source_frames(), request.target_frames()
        truth, visible = self._truth(request, src, tgt)
        ages = self._ages(request)
        now = request.coords[:, r, r].float()
        weight = out.weight.float().mean(1)
        cross = request.source != request.target  # a patch in its own frame tells nothing
        seen = (visible & cross).numpy()
        s = self.samples
        s.before_px.append((now - truth).norm(dim=1).numpy()[seen])
        s.after_px.append((now + out.delta.float() - truth).norm(dim=1).numpy()[seen])
        s.delta_px.append(out.delta.float().norm(dim=1).numpy()[seen])
        s.weight.append(weight.numpy()[seen])
        s.age.append(ages[seen])
        s.gap.append((tgt - src).abs().numpy()[seen])
        s.hidden_weight.append(weight.numpy()[(~visible & cross).numpy()])
        return truth, visible


#: ``true-gate`` keeps an edge's confidence only where the network's δ lands this close
GATE_PX = 1.0


class TrueDeltaAudit(EdgeAudit):
    """Diagnostic: the odometry gets the true δ on every visible edge, the predictor's
    confidence kept (the record keeps the predictor's own answers)."""

    def intervene(self, request, out, truth, visible):
        now = request.coords[:, self.patch_radius, self.patch_radius]
        delta = torch.where(visible[:, None], truth - now, out.delta)
        return replace(out, delta=delta)


class TrueGateAudit(EdgeAudit):
    """Diagnostic: the predictor's δ, but confidence 0 wherever it leaves the edge more
    than GATE_PX from the truth or the patch is not visible."""

    def intervene(self, request, out, truth, visible):
        now = request.coords[:, self.patch_radius, self.patch_radius]
        landed = (now + out.delta - truth).norm(dim=1) <= GATE_PX
        keep = (visible & landed)[:, None]
        return replace(out, weight=torch.where(keep, out.weight, 0.0))


class TrueVisibilityAudit(EdgeAudit):
    """Diagnostic: the predictor's δ and confidence, but confidence 0 wherever the patch's
    point cannot be seen in the target frame (occluded, behind it or out of its view)."""

    def intervene(self, request, out, truth, visible):
        return replace(out, weight=_zero_where_hidden(out.weight, visible))


class TrueDeltaVisibilityAudit(TrueDeltaAudit):
    """Diagnostic: the true δ on every visible edge and confidence 0 on the rest; the
    predictor's confidence kept on the visible ones."""

    def intervene(self, request, out, truth, visible):
        true_delta = super().intervene(request, out, truth, visible)
        weight = _zero_where_hidden(out.weight, visible)
        return replace(true_delta, weight=weight)


def _zero_where_hidden(weight: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    return torch.where(visible[:, None], weight, torch.zeros_like(weight))


#: the audits by name (experiments/vo_edge_flow.py --intervene)
INTERVENTIONS: dict[str, type[EdgeAudit]] = {
    "none": EdgeAudit,
    "true-delta": TrueDeltaAudit,
    "true-gate": TrueGateAudit,
    "true-visibility": TrueVisibilityAudit,
    "true-delta-visibility": TrueDeltaVisibilityAudit,
}


@dataclass(frozen=True)
class BinRow:
    label: str
    share: float  # of the visible (edge, update) samples
    before_px: float  # median
    after_px: float  # median
    delta_px: float  # median |δ|
    weight: float  # mean

    def cells(self) -> str:
        return (
            f"| {self.label} | {100 * self.share:.0f} % | {self.before_px:.2f} | "
            f"{self.after_px:.2f} | {self.delta_px:.2f} | {self.weight:.2f} |"
        )


@dataclass(frozen=True)
class EdgeFlowSummary:
    samples: int
    by_residual: tuple[BinRow, ...]
    #: edges that start an update within 1 px of the truth, by age
    converged_by_age: tuple[BinRow, ...]
    #: every visible edge, by its frame gap
    by_gap: tuple[BinRow, ...]
    #: mean confidence of edges whose patch is not visible in the target frame
    hidden_weight: float
    #: their share of all (edge, update) samples between two different frames
    hidden_share: float
    #: confidence-weighted mean residual after the update, over visible edges
    weighted_after_px: float
    #: how well the confidence tells the edges whose δ lands within GATE_PX of the truth
    #: from the rest: the probability that a landed edge has the higher confidence of a
    #: random (landed, missed) pair (ROC AUC; 0.5: no better than chance, 1: a perfect judge)
    landed_auc: float
    #: share of the visible edges that land within GATE_PX
    landed_share: float

    def table(self) -> str:
        head = "| {} | share | before (median px) | after | abs δ | weight (mean) |"
        rule = "|---|---|---|---|---|---|"
        lines = [head.format("residual before"), rule, *(r.cells() for r in self.by_residual)]
        lines += ["", head.format("age (converged: before < 1 px)"), rule]
        lines += [r.cells() for r in self.converged_by_age]
        lines += ["", head.format("frame gap"), rule, *(r.cells() for r in self.by_gap)]
        lines += [
            "",
            f"{self.samples} visible (edge, update) samples; weight-averaged residual after "
            f"the update {self.weighted_after_px:.2f} px; occluded or out-of-view edges: "
            f"{100 * self.hidden_share:.0f} % of all, mean weight {self.hidden_weight:.2f}; "
            f"{100 * self.landed_share:.0f} % of the visible land within {GATE_PX:g} px, "
            f"confidence AUC for them {self.landed_auc:.3f}",
        ]
        return "\n".join(lines)


def _row(label: str, mask: np.ndarray, columns: dict[str, np.ndarray], total: int) -> BinRow:
    def median(name: str) -> float:
        return float(np.median(columns[name][mask])) if mask.any() else float("nan")

    weight = float(columns["weight"][mask].mean()) if mask.any() else float("nan")
    return BinRow(
        label,
        float(mask.sum()) / max(total, 1),
        median("before_px"),
        median("after_px"),
        median("delta_px"),
        weight,
    )


def _residual_label(lo: float, hi: float) -> str:
    return f">= {lo:g}" if hi == math.inf else f"{lo:g}-{hi:g}"


def _integer_label(lo: int, hi: int) -> str:
    """The label of the integer bin lo <= value < hi."""
    if hi == OPEN_END:
        return f">= {lo}"
    return str(lo) if hi == lo + 1 else f"{lo}-{hi - 1}"


def _integer_bins(
    bins: tuple[int, ...],
    values: np.ndarray,
    mask: np.ndarray,
    columns: dict[str, np.ndarray],
    total: int,
) -> tuple[BinRow, ...]:
    return tuple(
        _row(_integer_label(lo, hi), mask & (values >= lo) & (values < hi), columns, total)
        for lo, hi in itertools.pairwise(bins)
    )


def separation_auc(score: np.ndarray, positive: np.ndarray) -> float:
    """ROC AUC of ``score`` for the ``positive`` samples against the rest (ties count
    half); nan where either class is empty."""
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(score)  # 1-based, ties at their average rank (Mann-Whitney U)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def summarise(samples: EdgeSamples) -> EdgeFlowSummary:
    names = ("before_px", "after_px", "delta_px", "weight", "age", "gap")
    columns = {name: samples.column(name) for name in names}
    total = len(columns["before_px"])
    if total == 0:
        raise ValueError("no visible edge was predicted")
    before = columns["before_px"]
    by_residual = tuple(
        _row(_residual_label(lo, hi), (before >= lo) & (before < hi), columns, total)
        for lo, hi in itertools.pairwise(RESIDUAL_BINS_PX)
    )
    converged = before < RESIDUAL_BINS_PX[1]
    age = columns["age"]
    by_age = _integer_bins(AGE_BINS, age, converged, columns, total)
    everything = np.ones(total, dtype=bool)
    by_gap = _integer_bins(GAP_BINS, columns["gap"], everything, columns, total)
    hidden = samples.column("hidden_weight")
    weight = columns["weight"]
    landed = columns["after_px"] <= GATE_PX
    return EdgeFlowSummary(
        samples=total,
        by_residual=by_residual,
        converged_by_age=by_age,
        by_gap=by_gap,
        hidden_weight=float(hidden.mean()) if len(hidden) else float("nan"),
        hidden_share=len(hidden) / (len(hidden) + total),
        weighted_after_px=float((weight * columns["after_px"]).sum() / max(weight.sum(), 1e-12)),
        landed_auc=separation_auc(weight, landed),
        landed_share=float(landed.mean()),
    )


@dataclass(frozen=True)
class EdgeAuditResult:
    summary: EdgeFlowSummary
    #: per sequence name: the odometry's ATE (m, Sim(3)-aligned RMSE; inf where the
    #: estimate cannot be aligned)
    ate_m: dict[str, float]


def audit_edges(
    predictor: FlowPredictor,
    sequences: Sequence[ImageSequence],
    config: VOConfig,
    audit_type: type[EdgeAudit] = EdgeAudit,
) -> EdgeAuditResult:
    """Run the odometry (``config``) with ``predictor``, wrapped in ``audit_type``, over
    every frame of each sequence (rendered, undistorted); its predictions on the odometry's
    edges, summarised, and the trajectories' errors."""
    samples = EdgeSamples()
    ate_m: dict[str, float] = {}
    for sequence in sequences:
        audit = audit_type(predictor, sequence)
        odometry = VisualOdometry(audit, config)
        K = torch.tensor(sequence.calibration.intrinsics, dtype=torch.float32)
        for index in range(len(sequence)):
            image = torch.from_numpy(np.ascontiguousarray(sequence.image(index)))
            odometry.track(image.permute(2, 0, 1), float(sequence.timestamps[index]), K)
        estimate = odometry.finish()
        try:
            ate = absolute_trajectory_error(sequence.ground_truth, estimate, "sim3")
            ate_m[sequence.name] = float(ate.translation.rmse)
        except AlignmentError:  # a degenerate estimate (e.g. it never moved)
            ate_m[sequence.name] = math.inf
        for frame_id in list(audit.centres):
            predictor.drop_frame(frame_id)
        for f in fields(EdgeSamples):
            getattr(samples, f.name).extend(getattr(audit.samples, f.name))
    return EdgeAuditResult(summarise(samples), ate_m)
