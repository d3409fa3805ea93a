"""What the pose unroll's loss rewards: a network's δ against none, from either start.

    python experiments/unroll_probe.py [WEIGHTS ...] [--root DIR] [--clips 12]
        [--max-pose-distance 8.5] [--out out/unroll_probe]

For each weights file ("shipped" or no argument: the shipped CPU model), the unroll of
pose training (:func:`salientvo.train.unroll.pose_unroll_loss`, `small`'s settings, no
gradient) over ``--clips`` clips of the tuning set (or of ``--root``, TartanAir layout): once
with the network's δ and once with δ = 0 (the network's confidence kept), each from DPVO's
identity start and from the disturbed ground truth (``PerturbedStart()``). Printed per case:
the mean loss (Umeyama scale, as late in training), the rotation error at the last update
and the median scale factor the alignment applied (clamped at the stage's ``max_scale``).

A scale at the clamp with the rotation error of δ = 0 marks an estimate that barely moves
and is blown up by the alignment: a loss the network lowers without correcting flow.
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from salientvo.eval.tuning import benchmark_sequences
from salientvo.nn.network import SalientVONet
from salientvo.nn.update import UpdateOutput
from salientvo.train.clips import load_clip, pose_distance_matrix, posed_frames, sample_clip_frames
from salientvo.train.config import PerturbedStart, PoseStageConfig
from salientvo.train.losses import ScaleMode
from salientvo.train.recipes import SMALL_RECIPE
from salientvo.train.unroll import pose_unroll_loss
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import build_odometry


@dataclass(frozen=True)
class ProbeResult:
    loss: float
    rotation_deg: float
    scale: float


def _zero_delta(module, inputs, output: UpdateOutput) -> UpdateOutput:
    return UpdateOutput(hidden=output.hidden, delta=output.delta * 0, weight=output.weight)


@torch.no_grad()
def probe(
    model: SalientVONet, sequences, config: PoseStageConfig, clips: int, zero_delta: bool
) -> ProbeResult:
    hook = model.update.register_forward_hook(_zero_delta) if zero_delta else None
    rng = np.random.default_rng(0)
    losses, rotations, scales = [], [], []
    try:
        for c in range(clips):
            posed = posed_frames(sequences[c % len(sequences)])
            distances = pose_distance_matrix(posed.T_world_cam)
            frames = sample_clip_frames(distances, config.clip, rng)
            clip = load_clip(posed, frames, config.clip, None, rng)
            generator = torch.Generator().manual_seed(c)
            out = pose_unroll_loss(model, clip, config, ScaleMode.UMEYAMA, generator)
            losses.append(float(out.total))
            rotations.append(out.rotation_deg)
            scales.append(out.scale)
    finally:
        if hook is not None:
            hook.remove()
    return ProbeResult(float(np.mean(losses)), float(np.mean(rotations)), statistics.median(scales))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="*", default=["shipped"])
    parser.add_argument("--root", type=Path, default=None)
    parser.add_argument("--clips", type=int, default=12)
    parser.add_argument("--max-pose-distance", type=float, default=None)
    parser.add_argument("--out", type=Path, default=Path("out/unroll_probe"))
    args = parser.parse_args()
    torch.manual_seed(0)
    sequences = benchmark_sequences(args.root, args.out / "tuning")
    base = SMALL_RECIPE.pose
    if args.max_pose_distance is not None:
        base = replace(base, clip=replace(base.clip, max_pose_distance=args.max_pose_distance))
    starts = (("identity", base), ("disturbed", replace(base, start=PerturbedStart())))
    print("| weights | start | δ | loss | rotation error (deg) | scale |")
    print("|---|---|---|---|---|---|")
    for weights in args.weights:
        file = None if weights == "shipped" else weights
        model = build_odometry(CPU_PRESET, file).odometry.predictor.network.eval()
        for start_name, config in starts:
            for zero in (False, True):
                r = probe(model, sequences, config, args.clips, zero)
                delta = "0" if zero else "network"
                print(
                    f"| {weights} | {start_name} | {delta} | {r.loss:.3f} | "
                    f"{r.rotation_deg:.2f} | {r.scale:.1f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
