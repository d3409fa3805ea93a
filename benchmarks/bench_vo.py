"""Speed of the online odometry: frames per second and time per stage, per preset.

    python benchmarks/bench_vo.py [--frames 200] [--long 0] [--device cpu] [--precision float32]
                                  [--sizes 320x240,640x480] [--presets cpu,paper,dpvo] [--twice]
                                  [--weights PRESET=FILE ...] [--real [--graph JSON [--rounds 2]]]

For each (preset, resolution), a seeded synthetic sequence (room, walking) is rendered
once and tracked. Networks: the CPU preset runs the shipped model (its default); the
paper and dpvo presets have no shipped weights and run their architectures (the paper
network; for dpvo with DPVO's conventions, as a converted DPVO checkpoint has them) at a
seeded random initialisation, unless ``--weights dpvo=converted.safetensors`` gives a file
(the work per frame hardly depends on the weights: keyframe removal, which
follows the estimated motion, changes how many frames stay in the graph). Static-start
skipping is off, so every frame costs a full update. Reported: frames per second over all
frames (the initialisation's updates included), milliseconds per frame for each stage, the
mean number of active edges, the process's CPU time per frame (all its threads; less
disturbed than the wall clock by other jobs on the machine) and its peak resident memory.
``--twice`` tracks each sequence a second time and says whether the two trajectories are
bit-identical (the determinism check for a CUDA device, where the CLI runs under
deterministic algorithms).
``--long N`` additionally tracks an N-frame sequence with the CPU preset at 320×240 and
prints the resident memory every N/10 frames (it must stay flat).

``--real`` tracks the shared real sequences instead (TartanAir hospital, KITTI 06, TUM fr3,
EuRoC V1_01; ``../shared/data/sequences``) with the CPU preset and the shipped model, at
their native size and at the model's working size (what ``salientvo run`` uses by
default), frames decoded and undistorted beforehand: frames per second, the median and
95th percentile of the time per frame (wall clock, and the process's CPU time, which
another job on the machine disturbs less) and the time per stage. ``--graph JSON``
(e.g. ``'{"patch_lifetime": 4, "keyframe_index": 2}'``) compares in one run: each sequence
at the working size only, tracked with the preset and with those fields replaced,
alternately, ``--rounds`` times (default 2), and the ratio of the CPU time per frame.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from salientvo.cli.runtime import deterministic_cuda, tune_allocator
from salientvo.data.datasets import read_sequence_folder
from salientvo.data.folder import FramePreparer
from salientvo.data.sequence import ImageSequence
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.data.transform import FrameSize
from salientvo.models import shipped_weights
from salientvo.nn.config import CPU_NETWORK
from salientvo.nn.correlation import RegionCache
from salientvo.nn.network import load_weights
from salientvo.nn.precision import Precision
from salientvo.vo.config import PRESETS
from salientvo.vo.factory import PRESET_NETWORKS, build_odometry

#: the presets whose default network is the paper-size one (``--paper-frames``)
PAPER_SIZE_PRESETS = ("paper", "dpvo")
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


@dataclass(frozen=True)
class TrackTiming:
    frames_per_second: float
    stage_ms: dict[str, float]  # per frame
    mean_edges: float
    T_world_cam: torch.Tensor  # (N, 7) the final trajectory
    #: (N,) milliseconds of each frame's track(): wall clock, and the process's CPU time
    frame_ms: np.ndarray
    frame_cpu_ms: np.ndarray
    #: share of the correlation's region products the region cache reused (0: none or off)
    region_reuse: float = 0.0


def track_images(
    images: list[torch.Tensor],
    timestamps: list[float],
    K: torch.Tensor,
    preset: str,
    report_memory_every: int = 0,
    precision: Precision = Precision.FLOAT32,
    device: str = "cpu",
    static_flow: float | None = 0.0,
    weights: Path | None = None,
    region_cache: bool = True,
    graph: dict[str, object] | None = None,
) -> TrackTiming:
    """Track ``images`` (3, H, W) with ``weights`` (None: the preset's default network);
    ``static_flow`` None keeps the preset's static-start probe (0: off, every frame a full
    update); ``region_cache`` False switches the correlation's region cache off; ``graph``
    replaces fields of the preset."""
    config = replace(PRESETS[preset], seed=0, **(graph or {}))
    if static_flow is not None:
        config = replace(config, static_flow=static_flow)
    setup = build_odometry(
        config,
        weights,
        device=device,
        network_if_random=PRESET_NETWORKS[preset],
        precision=precision,
    )
    vo = setup.odometry
    if not region_cache:
        vo.predictor.region_cache = None
    synchronise = torch.cuda.synchronize if device.startswith("cuda") else lambda: None
    synchronise()
    wall, cpu = [], []
    tic = time.perf_counter()
    for i, (image, timestamp) in enumerate(zip(images, timestamps, strict=True)):
        frame_tic, frame_cpu = time.perf_counter(), time.process_time()
        vo.track(image, timestamp, K)
        synchronise()
        wall.append(time.perf_counter() - frame_tic)
        cpu.append(time.process_time() - frame_cpu)
        if report_memory_every and (i + 1) % report_memory_every == 0:
            print(f"  frame {i + 1}: {rss_mib():.0f} MiB resident, {len(vo.graph)} graph frames")
    seconds = time.perf_counter() - tic
    stages = dict(vo.stage_seconds)
    stages.update(vo.predictor.stage_seconds)
    frames = len(images)
    return TrackTiming(
        frames_per_second=frames / seconds,
        stage_ms={k: 1000 * stages.get(k, 0.0) / frames for k in STAGES},
        mean_edges=float(np.mean(vo.edge_counts)) if vo.edge_counts else 0.0,
        T_world_cam=vo.finish().T_world_cam.data,
        frame_ms=1000 * np.asarray(wall),
        frame_cpu_ms=1000 * np.asarray(cpu),
        region_reuse=_region_reuse(getattr(vo.predictor, "region_cache", None)),
    )


def _region_reuse(cache: RegionCache | None) -> float:
    if cache is None or cache.reused + cache.computed == 0:
        return 0.0
    return cache.reused / (cache.reused + cache.computed)


def track(
    folder: Path,
    preset: str,
    frames: int,
    report_memory_every: int = 0,
    precision: Precision = Precision.FLOAT32,
    device: str = "cpu",
    weights: Path | None = None,
) -> TrackTiming:
    """A rendered sequence, looped to ``frames`` frames, at 10 frames/s."""
    seq = read_tartanair(folder)
    K = torch.tensor(seq.calibration.intrinsics)
    images = [
        torch.from_numpy(seq.image(i)).permute(2, 0, 1).contiguous()
        for i in range(min(frames, len(seq)))
    ]
    looped = [images[i % len(images)] for i in range(frames)]
    stamps = [float(i) / 10.0 for i in range(frames)]
    return track_images(
        looped, stamps, K, preset, report_memory_every, precision, device, weights=weights
    )


def _real_frames(
    seq: ImageSequence, frame_size: FrameSize, training_size: tuple[int, int] | None
) -> tuple[list[torch.Tensor], torch.Tensor, tuple[int, int]]:
    """A sequence's frames as ``salientvo run`` prepares them: undistorted, cropped to the
    stride, at ``frame_size``; their intrinsics and (width, height)."""
    prepare = FramePreparer(seq.calibration)
    frames = [prepare(seq.image(i), str(seq.image_paths[i])) for i in range(len(seq))]
    h, w = frames[0].shape[:2]
    transform = frame_size.transform(w, h, training_size)
    K = torch.tensor(transform.intrinsics(seq.calibration.intrinsics, w, h))
    images = [torch.from_numpy(transform(f)).permute(2, 0, 1).contiguous() for f in frames]
    return images, K, transform.output_size(w, h)


def _real_row(
    name: str, size: str, images: list[torch.Tensor], timing: TrackTiming, graph: str | None
) -> str:
    wall, cpu = timing.frame_ms, timing.frame_cpu_ms
    p50, p95 = np.percentile(wall, 50), np.percentile(wall, 95)
    c50, c95 = np.percentile(cpu, 50), np.percentile(cpu, 95)
    cells = " | ".join(f"{timing.stage_ms[s]:.1f}" for s in STAGES)
    graph_cell = "" if graph is None else f" {graph} |"
    return (
        f"| {name} | {size} |{graph_cell} {len(images)} | {timing.frames_per_second:.2f} | "
        f"{p50:.1f} | {p95:.1f} | {p95 / p50:.2f} | {c50:.1f} | {c95 / c50:.2f} | {cells} | "
        f"{timing.mean_edges:.0f} |"
    )


def real_table(
    precision: Precision, device: str, graph: dict[str, object], rounds: int = 1
) -> None:
    """The shared real sequences with the CPU preset and the shipped model: at native and
    working size; or, with ``graph``, at the working size only, tracked with the preset and
    with ``graph``'s fields replaced, alternately, ``rounds`` times (a comparison in one
    run), then the ratio of the medians of the CPU time per frame."""
    from _common import SEQUENCES

    training_size = load_weights(shipped_weights(CPU_NETWORK)).training_size
    compare = bool(graph)
    header = (
        "| sequence | size |"
        + (" graph |" if compare else "")
        + " frames | frames/s | p50 ms | p95 ms | p95 / p50 | CPU p50 ms | "
        "CPU p95 / p50 | " + " | ".join(f"{s} ms" for s in STAGES) + " | edges |"
    )
    print(header + "\n|" + "---|" * (header.count("|") - 1))
    sizes = ("auto",) if compare else ("none", "auto")
    graphs = (("preset", {}), ("replaced", graph)) if compare else ((None, {}),)
    ratios = []
    for folder in sorted(p for p in SEQUENCES.iterdir() if p.is_dir()):
        _, seq = read_sequence_folder(folder)
        for choice in (FrameSize.parse(text) for text in sizes):
            images, K, size = _real_frames(seq, choice, training_size)
            stamps = [float(t) for t in seq.timestamps]
            cpu_p50: dict[str | None, list[float]] = {name: [] for name, _ in graphs}
            for _ in range(rounds if compare else 1):
                for name, fields in graphs:
                    timing = track_images(
                        images,
                        stamps,
                        K,
                        "cpu",
                        precision=precision,
                        device=device,
                        static_flow=None,
                        graph=fields,
                    )
                    cpu_p50[name].append(float(np.percentile(timing.frame_cpu_ms, 50)))
                    label = f"{size[0]}x{size[1]} ({choice})"
                    print(_real_row(folder.name, label, images, timing, name), flush=True)
            if compare:
                ratio = np.median(cpu_p50["replaced"]) / np.median(cpu_p50["preset"])
                ratios.append(f"{folder.name} {ratio:.2f}")
    if compare:
        print("CPU p50 per frame, replaced / preset (median over rounds): " + ", ".join(ratios))


def _size(text: str) -> tuple[int, int]:
    width, height = text.split("x")
    return int(width), int(height)


def _preset_weights(pairs: list[str]) -> dict[str, Path]:
    """``PRESET=FILE`` arguments → {preset: weights file}."""
    weights = {}
    for pair in pairs:
        preset, sep, path = pair.partition("=")
        if not sep or preset not in PRESETS:
            raise SystemExit(
                f"--weights {pair!r}: expected PRESET=FILE, PRESET in {sorted(PRESETS)}"
            )
        weights[preset] = Path(path)
    return weights


def _network_line(preset: str, weights: Path | None) -> str:
    """Which network a preset runs, in words."""
    if weights is not None:
        config = load_weights(weights).config
        return (
            f"{preset}: {weights} ({config.context_dim}-wide update, {config.feature_dim} features)"
        )
    shipped = shipped_weights(PRESET_NETWORKS[preset])
    if shipped is not None:
        return f"{preset}: shipped model {shipped.name}"
    config = PRESET_NETWORKS[preset]
    return (
        f"{preset}: random init ({config.context_dim}-wide update, {config.feature_dim} "
        f"features, grid offset {config.grid_offset:g}, {config.corr_level_coords} 1/16 lookup)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--long", type=int, default=0, help="frames of the memory run (0: skip)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--precision", choices=[p.value for p in Precision], default="float32")
    parser.add_argument("--sizes", default="320x240,640x480")
    parser.add_argument("--presets", default="cpu,paper", help="any of " + ",".join(PRESETS))
    parser.add_argument(
        "--paper-frames",
        type=int,
        default=None,
        help="frames for the presets of the paper-size network, paper and dpvo (default all)",
    )
    parser.add_argument(
        "--weights",
        action="append",
        default=[],
        metavar="PRESET=FILE",
        help="a weights file for a preset (e.g. dpvo=converted.safetensors); repeatable",
    )
    parser.add_argument("--twice", action="store_true", help="check two runs are bit-identical")
    parser.add_argument(
        "--real", action="store_true", help="the shared real sequences instead (see above)"
    )
    parser.add_argument(
        "--graph",
        type=json.loads,
        default={},
        help='with --real: CPU preset fields to replace, e.g. \'{"patch_lifetime": 4, '
        '"keyframe_index": 2}\'',
    )
    parser.add_argument(
        "--rounds", type=int, default=2, help="with --real --graph: alternations per sequence"
    )
    args = parser.parse_args()
    tune_allocator()
    deterministic_cuda(args.device)
    precision = Precision(args.precision)
    weights = _preset_weights(args.weights)
    device_name = (
        torch.cuda.get_device_name(args.device)
        if args.device.startswith("cuda")
        else f"{os.cpu_count()} CPUs ({platform.machine()}), {torch.get_num_threads()} threads"
    )
    print(f"torch {torch.__version__}, {device_name}, {precision.value}")
    if args.real:
        if args.graph:
            print(f"CPU preset with {args.graph}")
        real_table(precision, args.device, args.graph, args.rounds)
        return
    presets = args.presets.split(",")
    for preset in presets:
        print(_network_line(preset, weights.get(preset)))
    header = (
        "| preset | size | frames/s | CPU ms / frame | "
        + " | ".join(f"{s} ms" for s in STAGES)
        + " | edges |"
    )
    if args.twice:
        header += " two runs identical |"
    print(header + "\n|" + "---|" * (header.count("|") - 1))
    with tempfile.TemporaryDirectory() as tmp:
        for size in map(_size, args.sizes.split(",")):
            folder = Path(tmp) / f"{size[0]}x{size[1]}"
            render_sequence(
                SynthConfig(frames=args.frames, seed=1, width=size[0], height=size[1]), folder
            )
            for preset in presets:
                frames = args.frames
                if preset in PAPER_SIZE_PRESETS and args.paper_frames is not None:
                    frames = args.paper_frames
                w = weights.get(preset)
                timing = track(
                    folder, preset, frames, precision=precision, device=args.device, weights=w
                )
                cells = " | ".join(f"{timing.stage_ms[s]:.1f}" for s in STAGES)
                cpu_ms = float(timing.frame_cpu_ms.mean())
                row = (
                    f"| {preset} | {size[0]}x{size[1]} | {timing.frames_per_second:.2f} | "
                    f"{cpu_ms:.0f} | {cells} | {timing.mean_edges:.0f} |"
                )
                if args.twice:
                    again = track(
                        folder, preset, frames, precision=precision, device=args.device, weights=w
                    )
                    same = torch.equal(timing.T_world_cam, again.T_world_cam)
                    row += f" {'yes' if same else 'NO'} |"
                print(row, flush=True)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024
        print(f"peak resident memory: {peak} MiB")
        if args.device.startswith("cuda"):
            print(f"peak CUDA memory: {torch.cuda.max_memory_allocated() / 2**20:.0f} MiB")
        if args.long:
            folder = Path(tmp) / "320x240"
            if not folder.exists():
                render_sequence(SynthConfig(frames=args.frames, seed=1), folder)
            print(f"memory over {args.long} frames (cpu preset, 320x240, the sequence looped):")
            track(folder, "cpu", args.long, report_memory_every=max(args.long // 10, 1))


if __name__ == "__main__":
    main()
