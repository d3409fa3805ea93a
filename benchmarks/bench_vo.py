"""Speed of the online odometry: frames per second and time per stage, per preset.

    python benchmarks/bench_vo.py [--frames 60] [--long 0]

For each (preset, resolution), a seeded synthetic sequence (room, walking) is rendered
once and tracked with the preset's network at a seeded random initialisation (no trained
weights exist yet; the work per frame does not depend on the weights, except that keyframe
removal, which follows the predicted motion, changes how many frames stay in the graph).
Reported: frames per second, milliseconds per frame for each stage, the mean number of
active edges, and the process's peak resident memory. ``--long N`` additionally tracks an
N-frame sequence with the CPU preset at 320×240 and prints the resident memory every
N/10 frames (it must stay flat).
"""

from __future__ import annotations

import argparse
import platform
import resource
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from salientvo.cli.runtime import tune_allocator
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.nn.precision import Precision
from salientvo.vo.config import PRESETS
from salientvo.vo.factory import PRESET_NETWORKS, build_odometry

STAGES = (
    "features and patches",
    "reprojection",
    "correlation",
    "update operator",
    "bundle adjustment",
)


def rss_mib() -> float:
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def track(
    folder: Path,
    preset: str,
    frames: int,
    report_memory_every: int = 0,
    precision: Precision = Precision.FLOAT32,
):
    seq = read_tartanair(folder)
    # static_flow 0: a random network's flow says nothing about motion, so no frame is
    # skipped as static and every frame costs a full update.
    config = replace(PRESETS[preset], seed=0, static_flow=0.0)
    setup = build_odometry(
        config, None, network_if_random=PRESET_NETWORKS[preset], precision=precision
    )
    vo = setup.odometry
    K = torch.tensor(seq.calibration.intrinsics)
    images = [
        torch.from_numpy(seq.image(i)).permute(2, 0, 1).contiguous()
        for i in range(min(frames, len(seq)))
    ]
    tic = time.perf_counter()
    for i in range(frames):
        vo.track(images[i % len(images)], float(i) / 10.0, K)
        if report_memory_every and (i + 1) % report_memory_every == 0:
            print(f"  frame {i + 1}: {rss_mib():.0f} MiB resident, {len(vo.graph)} graph frames")
    seconds = time.perf_counter() - tic
    stages = dict(vo.stage_seconds)
    stages.update(vo.predictor.stage_seconds)
    return (
        frames / seconds,
        {k: 1000 * stages.get(k, 0.0) / frames for k in STAGES},
        float(np.mean(vo.edge_counts)),
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--long", type=int, default=0, help="frames of the memory run (0: skip)")
    args = parser.parse_args()
    tune_allocator()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {platform.machine()}")
    header = "| preset | size | frames/s | " + " | ".join(f"{s} ms" for s in STAGES) + " | edges |"
    print(header + "\n|" + "---|" * (header.count("|") - 1))
    with tempfile.TemporaryDirectory() as tmp:
        for size in ((320, 240), (640, 480)):
            folder = Path(tmp) / f"{size[0]}x{size[1]}"
            render_sequence(
                SynthConfig(frames=args.frames, seed=1, width=size[0], height=size[1]), folder
            )
            for preset in ("cpu", "paper"):
                frames = args.frames if preset == "cpu" else max(args.frames // 4, 12)
                fps, stages, edges = track(folder, preset, frames)
                cells = " | ".join(f"{stages[s]:.0f}" for s in STAGES)
                print(
                    f"| {preset} | {size[0]}x{size[1]} | {fps:.2f} | {cells} | {edges:.0f} |",
                    flush=True,
                )
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024
        print(f"peak resident memory: {peak} MiB")
        if args.long:
            folder = Path(tmp) / "320x240"
            print(f"memory over {args.long} frames (cpu preset, 320x240, the sequence looped):")
            track(folder, "cpu", args.long, report_memory_every=max(args.long // 10, 1))


if __name__ == "__main__":
    main()
