"""Time one bundle-adjustment call on graphs of the sizes the odometry runs.

    python benchmarks/bench_ba.py [--device cpu|cuda] [--repeats 30] [--no-tune-allocator]

Graphs (synthetic, float32, DPVO's 2 Gauss-Newton iterations per call):

* ``paper``: the paper preset's live graph: 22 frames in the removal window, 96 patches
  per frame, each patch linked to the visible frames within ±12 of its own (≈ 40k edges),
  the 10 newest poses optimised, the others fixed;
* ``cpu``: a CPU-preset-sized graph: 14 frames, 48 patches per frame, links within ±4
  (≈ 5k edges), the 6 newest poses optimised.

The camera moves 8 cm and turns 1° per frame, so most patches stay in view.

Prints a Markdown table row per graph: edges, median and 90th-percentile milliseconds.
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import dataclass

import torch

from salientvo.cli.runtime import tune_allocator
from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges
from salientvo.optim.ba import BAConfig, bundle_adjust
from salientvo.optim.synthetic import SyntheticBAConfig, make_synthetic_ba_problem


@dataclass(frozen=True)
class Graph:
    name: str
    frames: int
    patches_per_frame: int
    edge_window: int
    free_poses: int
    step_m: float


GRAPHS = (
    Graph("paper", frames=22, patches_per_frame=96, edge_window=12, free_poses=10, step_m=0.08),
    Graph("cpu", frames=14, patches_per_frame=48, edge_window=4, free_poses=6, step_m=0.08),
)


def time_graph(graph: Graph, device: torch.device, repeats: int) -> tuple[int, float, float]:
    cfg = SyntheticBAConfig(
        num_frames=graph.frames,
        patches_per_frame=graph.patches_per_frame,
        edge_window=graph.edge_window,
        step_m=graph.step_m,
        yaw_step_deg=1.0,
        fixed_frames=graph.frames - graph.free_poses,
        target_noise_px=0.5,
        weight_min=0.1,
        dtype=torch.float32,
    )
    p = make_synthetic_ba_problem(cfg)
    args = {
        "T_world_cam": SE3(p.T_world_cam_init.data.to(device)),
        "inv_depth": p.inv_depth_init.to(device),
        "centres": p.centres.to(device),
        "intrinsics": p.intrinsics.to(device),
        "edges": Edges(
            p.edges.source.to(device), p.edges.target.to(device), p.edges.patch.to(device)
        ),
        "targets": p.targets.to(device),
        "weights": p.weights.to(device),
        "free_poses": p.free_poses.to(device),
        "image_size": p.image_size,
        "config": BAConfig(iterations=2),
    }
    times = []
    for i in range(repeats + 3):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        tic = time.perf_counter()
        result = bundle_adjust(**args)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        if i >= 3:  # warm-up calls are not counted
            times.append((time.perf_counter() - tic) * 1000.0)
        assert result.status.steps_taken == 2
    times.sort()
    return len(p.edges), times[len(times) // 2], times[int(0.9 * (len(times) - 1))]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument(
        "--no-tune-allocator", action="store_true", help="keep glibc's malloc defaults"
    )
    args = parser.parse_args()
    tuned = False if args.no_tune_allocator else tune_allocator()
    device = torch.device(args.device)
    cpu = platform.processor() or platform.machine()
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {cpu}, device {device}, "
        f"allocator tuned: {tuned}"
    )
    print("| graph | edges | median ms / call | p90 ms / call |")
    print("|---|---|---|---|")
    for graph in GRAPHS:
        edges, median, p90 = time_graph(graph, device, args.repeats)
        print(f"| {graph.name} | {edges} | {median:.1f} | {p90:.1f} |")


if __name__ == "__main__":
    main()
