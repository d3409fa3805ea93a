"""Is a network's flow on the odometry's edges biased along the true flow (too short or too
long a motion), or only noisy?

    python experiments/edge_bias.py WEIGHTS [WEIGHTS ...] [--root DIR]
        [--patch-lifetime 3] [--image-margin 0] [--out out/edge_bias]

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

from salientvo.eval.edge_flow import EdgeAudit, audit_edges
from salientvo.eval.tuning import benchmark_sequences
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import build_odometry

#: edges counted: true flow at least this long, and the target within this of the truth
MIN_FLOW_PX = 1.0
LANDED_PX = 1.0

RECORDS: list[np.ndarray] = []
#: per (update, target frame) with enough landed edges: |mean error| · √n / rms error
COHERENCE: list[float] = []
#: a frame's edges into a target frame are pooled when at least this many landed
MIN_POOLED_EDGES = 8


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
        for frame in torch.unique(tgt[landed]).tolist():
            e = error[landed & (tgt == frame)]
            if e.shape[0] >= MIN_POOLED_EDGES:
                rms = float(e.pow(2).sum(1).mean().sqrt())
                COHERENCE.append(float(e.mean(0).norm()) * e.shape[0] ** 0.5 / max(rms, 1e-9))
        return out


def summarise(rows: np.ndarray) -> str:
    along, across, length, predicted, weight = rows[:, :5].T
    sel = (length >= MIN_FLOW_PX) & (np.hypot(along, across) <= LANDED_PX)
    a, c, w = along[sel], across[sel], weight[sel]
    ratio = predicted[sel] / length[sel]
    return (
        f"share {sel.mean():.2f}, along mean {a.mean():+.3f} median {np.median(a):+.3f}, "
        f"across mean {c.mean():+.3f} median {np.median(c):+.3f}, weighted along "
        f"{(a * w).sum() / w.sum():+.3f}, flow ratio median {np.median(ratio):.4f} "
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
    parser.add_argument("--out", type=Path, default=Path("out/edge_bias"))
    args = parser.parse_args()
    torch.manual_seed(0)
    sequences = benchmark_sequences(args.root, args.out / "tuning")
    config = replace(
        CPU_PRESET,
        patch_lifetime=args.patch_lifetime,
        ba=replace(CPU_PRESET.ba, image_margin_px=args.image_margin),
    )
    for weights in args.weights:
        RECORDS.clear()
        COHERENCE.clear()
        file = None if weights == "shipped" else weights
        predictor = build_odometry(config, file).odometry.predictor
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
