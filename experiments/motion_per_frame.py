"""How far cameras move between frames: rendered training sequences against real ones.

    python experiments/motion_per_frame.py ROOT [ROOT ...] [--shared]

For every TartanAir-layout sequence with poses under each ROOT (and with ``--shared``, the
shared real sequences of ../shared/data/sequences whose ground truth has one pose per
image: TartanAir hospital and KITTI 06), the median and 90th percentile of the
rotation between consecutive frames (degrees), the median translation (m), and the median
rotational flow that rotation makes at the 1/4 feature resolution of a 320-pixel-wide input
(fx · θ / 4, depth-independent: the part of the flow a clip's pose distance can bound).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from _common import SEQUENCES
from salientvo.data.datasets import Dataset, find_sequences
from salientvo.data.sequence import ImageSequence
from salientvo.data.tartanair import find_tartanair_sequences, read_tartanair
from salientvo.nn.grid import FEATURE_STRIDE

SHARED_SEQUENCES = (
    (Dataset.TARTANAIR, "tartanair_hospital_p000"),
    (Dataset.KITTI, "kitti_odometry_06_first51/sequences/06"),
)
REFERENCE_WIDTH_PX = 320


def _row(sequence: ImageSequence) -> str:
    T = sequence.ground_truth.T_world_cam
    step = T[:-1].inv().compose(T[1:]).log().double()
    angle = np.degrees(step[:, 3:].norm(dim=-1).numpy())
    move = step[:, :3].norm(dim=-1).numpy()
    fx = sequence.calibration.intrinsics[0] * REFERENCE_WIDTH_PX / sequence.image(0).shape[1]
    flow = np.radians(angle) * fx / FEATURE_STRIDE
    return (
        f"| {sequence.name} | {np.median(angle):.2f} | {np.percentile(angle, 90):.2f} "
        f"| {np.median(move):.3f} | {np.median(flow):.2f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="*", type=Path)
    parser.add_argument("--shared", action="store_true", help="add the shared real sequences")
    args = parser.parse_args()
    sequences = [read_tartanair(p) for root in args.roots for p in find_tartanair_sequences(root)]
    if args.shared:
        for dataset, name in SHARED_SEQUENCES:
            if (SEQUENCES / name).is_dir():
                sequences += find_sequences(dataset, SEQUENCES / name)
    if not sequences:
        raise SystemExit("no sequences with poses found")
    print(
        "| sequence | rotation / frame, median (deg) | 90th pct | translation / frame, median (m) "
        f"| rotational flow, median (feature px at {REFERENCE_WIDTH_PX} px wide) |"
    )
    print("|---|---|---|---|---|")
    for sequence in sequences:
        if sequence.ground_truth is not None and len(sequence) > 1:
            print(_row(sequence), flush=True)


if __name__ == "__main__":
    main()
