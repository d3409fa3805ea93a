"""ATE of the odometry (CPU preset) with the weights after each training stage, on held-out
synthetic sequences (the model card's per-stage table).

    python benchmarks/stage_compare.py --val HELD_OUT_DIR [--frames 60] WEIGHTS [WEIGHTS ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from salientvo.geometry.align import AlignmentError
from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory
from salientvo.train.clips import find_posed_sequences
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import build_odometry


def sequence_ate(weights: Path, seq, frames: int) -> str:
    vo = build_odometry(CPU_PRESET, weights).odometry
    K = torch.tensor(seq.calibration.intrinsics)
    for i in range(frames):
        vo.track(torch.from_numpy(seq.image(i)).permute(2, 0, 1).contiguous(), float(i), K)
    reference = Trajectory(
        torch.arange(frames, dtype=torch.float64), seq.ground_truth.T_world_cam[:frames]
    )
    try:
        return f"{absolute_trajectory_error(reference, vo.finish()).translation.rmse:.3f}"
    except AlignmentError:
        return "× (no motion)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--val", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("weights", type=Path, nargs="+")
    args = parser.parse_args()
    sequences = find_posed_sequences(args.val)
    print("| weights | " + " | ".join(s.name for s in sequences) + " |")
    print("|---|" + "---|" * len(sequences))
    for w in args.weights:
        cells = [sequence_ate(w, s, min(args.frames, len(s))) for s in sequences]
        print(f"| {w} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
