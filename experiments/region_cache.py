"""The correlation's region cache on and off, side by side, on the shared real sequences.

    python experiments/region_cache.py [--sizes auto none] [--repeats 2]

For each shared sequence (benchmarks/_common.py) and frame size (``auto``: the model's
working size, ``none``: native), the CPU preset with the shipped model tracks the frames
(prepared as ``salientvo run`` does) with the predictor's
:class:`~salientvo.nn.correlation.RegionCache` and without it, alternating, ``--repeats``
times each. Printed per row: frames/s and the correlation's milliseconds per frame with and
without (medians over the repeats), their ratio, the share of region products reused, and
whether the two trajectories are bit-identical.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_vo
from _common import SEQUENCES
from salientvo.data.datasets import read_sequence_folder
from salientvo.data.transform import FrameSize
from salientvo.models import shipped_weights
from salientvo.nn.config import CPU_NETWORK
from salientvo.nn.network import load_weights


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["auto", "none"])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    training_size = load_weights(shipped_weights(CPU_NETWORK)).training_size
    print(
        "| sequence | size | frames/s with / without | correlation ms with / without | "
        "correlation ratio | products reused | identical |\n|---|---|---|---|---|---|---|"
    )
    for folder in sorted(p for p in SEQUENCES.iterdir() if p.is_dir()):
        _, seq = read_sequence_folder(folder)
        for size in args.sizes:
            images, K, wh = bench_vo._real_frames(seq, FrameSize.parse(size), training_size)
            stamps = [float(t) for t in seq.timestamps]
            fps = {True: [], False: []}
            corr = {True: [], False: []}
            poses = {}
            share = 0.0
            for _ in range(args.repeats):
                for keep in (True, False):
                    timing = bench_vo.track_images(
                        images, stamps, K, "cpu", static_flow=None, region_cache=keep
                    )
                    fps[keep].append(timing.frames_per_second)
                    corr[keep].append(timing.stage_ms["correlation"])
                    poses.setdefault(keep, timing.T_world_cam)
                    if keep:
                        share = timing.region_reuse
            f_on, f_off = np.median(fps[True]), np.median(fps[False])
            c_on, c_off = np.median(corr[True]), np.median(corr[False])
            same = torch.equal(poses[True], poses[False])
            print(
                f"| {folder.name} | {wh[0]}x{wh[1]} ({size}) | {f_on:.2f} / {f_off:.2f} | "
                f"{c_on:.1f} / {c_off:.1f} | {c_on / max(c_off, 1e-9):.2f} | {share:.0%} | "
                f"{'yes' if same else 'no'} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
