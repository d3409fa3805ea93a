"""The ATE of the best constant-velocity trajectory on the shared real sequences: an oracle
reference for the bars, not a method.

A camera moving at constant velocity along a straight line, after Sim(3) alignment, can be
any straight line travelled at constant speed, so its smallest ATE is the RMS residual of
the least-squares fit of the ground-truth positions by a + b·t (t the frame index). Where
that is below an estimate's ATE, the estimate is worse than knowing only that the camera
moves straight at a constant speed.

    python benchmarks/straight_line_floor.py
"""

from __future__ import annotations

import argparse

import numpy as np

from _common import SEQUENCES
from salientvo.data.datasets import Dataset, find_sequences

CASES = [
    ("tartanair_hospital_p000", Dataset.TARTANAIR, "tartanair_hospital_p000"),
    ("kitti_06_first51", Dataset.KITTI, "kitti_odometry_06_first51/sequences/06"),
]


def straight_line_ate(positions: np.ndarray) -> float:
    """RMS distance (m) of (N, 3) positions from their least-squares line a + b·t."""
    t = np.arange(len(positions), dtype=np.float64)
    design = np.stack([np.ones_like(t), t], axis=1)
    coef, *_ = np.linalg.lstsq(design, positions, rcond=None)
    residual = positions - design @ coef
    return float(np.sqrt((residual**2).sum(axis=1).mean()))


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    print("| sequence | path (m) | best straight line, constant speed: ATE (m) |")
    print("|---|---|---|")
    for name, dataset, folder in CASES:
        root = SEQUENCES / folder
        if not root.is_dir():
            print(f"| {name} | skipped: {root} absent | |")
            continue
        (sequence,) = find_sequences(dataset, root)
        positions = np.asarray(sequence.ground_truth.T_world_cam.translation, dtype=np.float64)
        path_m = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum())
        print(f"| {name} | {path_m:.1f} | {straight_line_ate(positions):.3f} |")


if __name__ == "__main__":
    main()
