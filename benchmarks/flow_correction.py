"""How far networks correct displaced reprojections, without the bundle adjustment.

    python benchmarks/flow_correction.py [WEIGHTS ...] [--root DIR]
        [--patches 64] [--pairs 4] [--gap 1] [--offsets 0 1 2 4] [--out out/flow_correction]

For each weights file ("shipped" or no argument: the shipped CPU model), the code of
:mod:`salientvo.eval.flow`: on frame pairs (a, a + gap) of sequences with rendered depth,
each patch the network selects starts at its true reprojection displaced by 0, 1, 2 or 4
(``--offsets``) feature pixels and runs 8 updates (δ applied, hidden state carried).
Printed: the median distance to the truth after each update, then as one JSON line the
residual after the last update per non-zero start displacement (the last line is the last
weights file's). Sequences: ``--root``
(TartanAir layout with depth maps), else the synthetic tuning set, rendered
here (`salientvo synth --sequences 12 --seed 4 --frames 60 --size 320x240`, photos from
../shared/data/photos where present), which no training or validation set of the shipped
model uses.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import torch

from salientvo.eval.flow import FlowCorrectionConfig, flow_correction
from salientvo.eval.tuning import benchmark_sequences
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import build_odometry


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="*", default=["shipped"])
    parser.add_argument("--root", type=Path, default=None)
    parser.add_argument("--patches", type=int, default=64, help="patches per frame")
    parser.add_argument("--pairs", type=int, default=4, help="frame pairs per sequence")
    parser.add_argument("--gap", type=int, default=1, help="frames between a and b")
    parser.add_argument("--offsets", type=float, nargs="+", default=[0.0, 1.0, 2.0, 4.0])
    parser.add_argument("--out", type=Path, default=Path("out/flow_correction"))
    args = parser.parse_args()
    torch.manual_seed(0)
    sequences = benchmark_sequences(args.root, args.out / "tuning")
    config = FlowCorrectionConfig(
        offsets_px=tuple(args.offsets), pairs_per_sequence=args.pairs, frame_gap=args.gap
    )
    vo_config = replace(CPU_PRESET, patches_per_frame=args.patches)
    for weights in args.weights:
        file = None if weights == "shipped" else weights
        predictor = build_odometry(vo_config, file).odometry.predictor
        result = flow_correction(predictor, sequences, config)
        print(f"\n{weights}: median distance to the truth (feature pixels), {result.patches}")
        print(f"patches, {len(sequences)} sequences, gap {args.gap}\n")
        print(result.table(), flush=True)
        # the residual after the last update for each start displacement, one JSON line
        last = {
            f"{offset:g}": round(errors[-1], 3)
            for offset, errors in zip(result.offsets_px, result.median_error_px, strict=True)
            if offset > 0
        }
        print(json.dumps(last), flush=True)


if __name__ == "__main__":
    main()
