"""Is a network's flow on the odometry's edges biased along the true flow (too short or too
long a motion), or only noisy?

    python experiments/edge_bias.py WEIGHTS [WEIGHTS ...] [--root DIR]
        [--patch-lifetime 3] [--image-margin 0] [--ablate none|agg_pair|agg_patch]
        [--remove-frame-mean] [--gate-delta off|net|true|net-minus-frame-mean|
        net-minus-frame-affine|shuffled|net-minus-patch-mean|true-plus-noise] [--noise-px S]
        [--true-depth-seed] [--out out/edge_bias]

The odometry (CPU preset with the given lifetime and margin) runs over each sequence with
its predictor wrapped as in :mod:`salientvo.eval.edge_flow`; for every visible edge between
two frames the error of the network's target (current reprojection + δ) against the true
reprojection is split into its component along the true flow (true target − patch centre
in its own frame; negative: the target lags behind the truth, a shorter motion) and across
it. Also, per bin of the residual before the update, the share of it that δ leaves
uncorrected on average (a lag behind the truth that the motion model's prediction sets),
and how coherent the errors of the edges into one frame are (|mean error| · √n / rms error
over the n landed edges into a target frame at one update: below 1 for independent errors,
median about 0.85 for 2-D Gaussian ones; up to √n for errors all alike, which the BA takes for
motion).
``--ablate`` zeroes one soft aggregation of the update operator (its residual branch
contributes nothing), to see whether the shared component comes from it.
``--remove-frame-mean`` is a diagnostic intervention: before the odometry receives δ, the
mean error of the landed edges into each target frame (against the truth) is subtracted
from δ of every visible edge into that frame: what the odometry would reach without the
shared component, the rest of the error kept. ``--gate-delta`` keeps the confidence only
on visible edges whose network target lands within 1 px of the truth (the ``true-gate``
audit) and gives those edges the network's δ (``net``), the true δ (``true``: is it the
sub-pixel error or which edges land?) or the network's δ less the frame's mean landed error
(``net-minus-frame-mean``) or less an affine field of the target's position fitted to
the frame's landed errors by least squares (``net-minus-frame-affine``: shift, zoom,
rotation and shear, the low-order part of the error that a pose change of the frame mimics),
the true δ plus the error of another landed edge of the same request, drawn at random
(``shuffled``: the network's errors with their structure destroyed), or the network's δ
less the mean landed error of the edge's patch over its target frames
(``net-minus-patch-mean``: without an offset that stays with the patch), or the true δ
plus Gaussian noise of ``--noise-px`` per axis drawn per update (``true-plus-noise``: how
much independent error of a given size costs on these sequences and this graph).
``--true-depth-seed``: once the odometry is initialised, a new frame's patches start at
their true inverse depths (rendered depth) scaled so that their median is the odometry's
usual seed (the median of the recent patches): what a depth seed with the true shape of
the scene would give, the scale left to the odometry.
Printed per weights, for edges the network has brought within 1 px (after δ) and true
flow of at least 1 px: the share of edges, the mean and median error along and across
(feature pixels), the confidence-weighted mean along, and the median ratio of the
predicted to the true flow length along the flow. Also the per-sequence ATE.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from _common import cpu_preset_graph
from salientvo.eval.edge_flow import EdgeAudit, audit_edges
from salientvo.eval.flow import _depth_at
from salientvo.eval.tuning import benchmark_sequences
from salientvo.vo.factory import build_odometry
from salientvo.vo.odometry import VisualOdometry

#: edges counted: true flow at least this long, and the target within this of the truth
MIN_FLOW_PX = 1.0
LANDED_PX = 1.0

RECORDS: list[np.ndarray] = []
#: per (update, target frame) with enough landed edges: |mean error| · √n / rms error
COHERENCE: list[float] = []
#: a frame's edges into a target frame are pooled when at least this many landed
MIN_POOLED_EDGES = 8
#: set by --remove-frame-mean
REMOVE_FRAME_MEAN: list[bool] = [False]
#: set by --gate-delta
GATE_DELTA: list[str] = ["off"]
SHUFFLE_GENERATOR = torch.Generator().manual_seed(0)
#: set by --noise-px
NOISE_PX: list[float] = [0.0]


class BiasAudit(EdgeAudit):
    """Records (along, across, true flow length, predicted length along, weight) per
    visible cross-frame edge."""

    def intervene(self, request, out, truth, visible):
        r = self.patch_radius
        ids = torch.tensor(request.frame_ids)
        src = ids[request.source]
        local = request.patch % request.patches_per_frame
        centre = torch.stack(
            [self.centres[int(a)][int(k)] for a, k in zip(src, local, strict=True)]
        ).float()
        cross = request.source != request.target
        keep = visible & cross
        flow = truth - centre
        length = flow.norm(dim=1).clamp(min=1e-9)
        unit = flow / length[:, None]
        target = request.coords[:, r, r].float() + out.delta.float()
        error = target - truth
        along = (error * unit).sum(1)
        across = error[:, 0] * unit[:, 1] - error[:, 1] * unit[:, 0]
        predicted = ((target - centre) * unit).sum(1)
        weight = out.weight.float().mean(1)
        residual = truth - request.coords[:, r, r].float()  # what δ should be
        rows = torch.cat(
            [torch.stack([along, across, length, predicted, weight], 1), residual, error], 1
        )[keep]
        RECORDS.append(rows.numpy())
        landed = keep & (error.norm(dim=1) <= LANDED_PX) & (length >= MIN_FLOW_PX)
        tgt = ids[request.target]
        delta = out.delta.clone()
        for frame in torch.unique(tgt[landed]).tolist():
            into = landed & (tgt == frame)
            e = error[into]
            if e.shape[0] >= MIN_POOLED_EDGES:
                rms = float(e.pow(2).sum(1).mean().sqrt())
                COHERENCE.append(float(e.mean(0).norm()) * e.shape[0] ** 0.5 / max(rms, 1e-9))
                if REMOVE_FRAME_MEAN[0] or GATE_DELTA[0] == "net-minus-frame-mean":
                    shift = e.mean(0).to(delta.dtype)
                    delta[keep & (tgt == frame)] -= shift
                elif GATE_DELTA[0] == "net-minus-frame-affine":
                    xy1 = torch.cat([truth[into], torch.ones_like(truth[into][:, :1])], 1)
                    field = torch.linalg.lstsq(xy1.double(), e.double()).solution
                    into_all = keep & (tgt == frame)
                    at = torch.cat([truth[into_all], torch.ones_like(truth[into_all][:, :1])], 1)
                    delta[into_all] -= (at.double() @ field).to(delta.dtype)
        if GATE_DELTA[0] != "off":
            return _gated(request, out, truth, visible, error, delta)
        if REMOVE_FRAME_MEAN[0]:
            return replace(out, delta=delta)
        return out


def _gated(request, out, truth, visible, error, minus_mean):
    """Confidence 0 except on visible edges that land within LANDED_PX; their δ as chosen."""
    landed = visible & (error.norm(dim=1) <= LANDED_PX)
    if GATE_DELTA[0] == "true":
        true_delta = (out.delta.float() - error).to(out.delta.dtype)  # truth - reprojection
        delta = torch.where(landed[:, None], true_delta, out.delta)
    elif GATE_DELTA[0] in ("net-minus-frame-mean", "net-minus-frame-affine"):
        delta = minus_mean
    elif GATE_DELTA[0] == "shuffled":
        picked = torch.nonzero(landed).squeeze(1)
        order = torch.randperm(picked.numel(), generator=SHUFFLE_GENERATOR)
        true_delta = out.delta.float() - error
        delta = out.delta.clone()
        delta[picked] = (true_delta[picked] + error[picked[order]]).to(delta.dtype)
    elif GATE_DELTA[0] == "true-plus-noise":
        noise = torch.randn(error.shape, generator=SHUFFLE_GENERATOR) * NOISE_PX[0]
        delta = torch.where(landed[:, None], out.delta.float() - error + noise, out.delta.float())
        delta = delta.to(out.delta.dtype)
    elif GATE_DELTA[0] == "net-minus-patch-mean":
        delta = out.delta.clone()
        patches, group = torch.unique(request.patch[landed], return_inverse=True)
        total = torch.zeros(patches.numel(), 2).index_add_(0, group, error[landed])
        count = torch.zeros(patches.numel()).index_add_(0, group, torch.ones(group.numel()))
        mean = total / count[:, None]
        several = (count >= 2)[group]
        shift = torch.where(several[:, None], mean[group], torch.zeros_like(mean[group]))
        delta[landed] -= shift.to(delta.dtype)
    else:
        delta = out.delta
    weight = torch.where(landed[:, None], out.weight, torch.zeros_like(out.weight))
    return replace(out, delta=delta, weight=weight)


def seed_true_depths() -> None:
    """Make VisualOdometry start new patches at their true relative inverse depths (see
    ``--true-depth-seed``)."""
    usual = VisualOdometry._initial_inv_depth

    def seeded(self, count: int) -> torch.Tensor:
        base = usual(self, count)
        audit = self.predictor
        if not self.initialised or not isinstance(audit, EdgeAudit):
            return base
        frame = self.count - 1
        uv = audit.feature_grid.feature_to_image(audit.centres[frame].double()).numpy()
        depth = torch.as_tensor(_depth_at(audit.sequence.depth(frame), uv))
        ok = torch.isfinite(depth) & (depth > 0)
        if int(ok.sum()) < count // 2:
            return base
        inv = torch.where(ok, 1.0 / depth.clamp(min=1e-6), torch.nan)
        inv = inv / inv[ok].median() * base.median().double()
        inv = torch.where(ok, inv, base.median().double())
        return inv.to(base.dtype)

    VisualOdometry._initial_inv_depth = seeded


def ablate(predictor, name: str) -> None:
    """Zero the output of the update operator's soft aggregation ``name``."""
    if name == "none":
        return
    module = getattr(predictor.network.update, name)
    module.register_forward_hook(lambda _m, _args, output: torch.zeros_like(output))


def summarise(rows: np.ndarray) -> str:
    along, across, length, predicted, weight = rows[:, :5].T
    sel = (length >= MIN_FLOW_PX) & (np.hypot(along, across) <= LANDED_PX)
    a, c, w = along[sel], across[sel], weight[sel]
    ratio = predicted[sel] / length[sel]
    return (
        f"share {sel.mean():.2f}, along mean {a.mean():+.3f} median {np.median(a):+.3f}, "
        f"across mean {c.mean():+.3f} median {np.median(c):+.3f}, weighted along "
        f"{(a * w).sum() / w.sum():+.3f}, rms {np.sqrt((a**2 + c**2).mean()):.3f}, "
        f"flow ratio median {np.median(ratio):.4f} "
        f"(n = {sel.sum()})\n" + _lag(rows)
    )


def _lag(rows: np.ndarray) -> str:
    """Per bin of the residual before the update r (what δ should be): the share of r that
    δ leaves uncorrected, α = −⟨e, r⟩ / ⟨r, r⟩ (0: δ removes the residual on average; 1:
    δ ignores it), e the error after δ; and e's size across r relative to |r|."""
    residual, error = rows[:, 5:7], rows[:, 7:9]
    size = np.linalg.norm(residual, axis=1)
    lines = []
    for lo, hi in ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0)):
        sel = (size >= lo) & (size < hi)
        if sel.sum() == 0:
            continue
        r, e = residual[sel], error[sel]
        alpha = -(e * r).sum() / (r * r).sum()
        lines.append(f"  |r| {lo}-{hi}: share {sel.mean():.2f}, uncorrected share {alpha:+.3f}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="+")
    parser.add_argument("--root", type=Path, default=None)
    parser.add_argument("--patch-lifetime", type=int, default=3)
    parser.add_argument("--image-margin", type=float, default=0.0)
    parser.add_argument("--ablate", choices=["none", "agg_pair", "agg_patch"], default="none")
    parser.add_argument("--remove-frame-mean", action="store_true")
    parser.add_argument(
        "--gate-delta",
        choices=[
            "off",
            "net",
            "true",
            "net-minus-frame-mean",
            "net-minus-frame-affine",
            "shuffled",
            "net-minus-patch-mean",
            "true-plus-noise",
        ],
        default="off",
    )
    parser.add_argument("--noise-px", type=float, default=0.0)
    parser.add_argument("--true-depth-seed", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("out/edge_bias"))
    args = parser.parse_args()
    REMOVE_FRAME_MEAN[0] = args.remove_frame_mean
    GATE_DELTA[0] = args.gate_delta
    NOISE_PX[0] = args.noise_px
    if args.true_depth_seed:
        seed_true_depths()
    torch.manual_seed(0)
    sequences = benchmark_sequences(args.root, args.out / "tuning")
    config = cpu_preset_graph(args.patch_lifetime, args.image_margin)
    for weights in args.weights:
        RECORDS.clear()
        COHERENCE.clear()
        file = None if weights == "shipped" else weights
        predictor = build_odometry(config, file).odometry.predictor
        ablate(predictor, args.ablate)
        result = audit_edges(predictor, sequences, config, BiasAudit)
        print(f"\n{weights}: {summarise(np.concatenate(RECORDS))}")
        c = np.array(COHERENCE)
        print(
            f"  coherence of the landed errors into a frame (|mean|·√n / rms; about 0.85 for "
            f"independent errors): median {np.median(c):.2f}, p90 {np.percentile(c, 90):.2f}"
        )
        ates = ", ".join(f"{name} {ate:.3f}" for name, ate in result.ate_m.items())
        print(f"ATE (m): {ates}", flush=True)


if __name__ == "__main__":
    main()
