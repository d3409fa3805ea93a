"""``salientvo demo``: render a seeded synthetic sequence with changing light, track it with
the shipped model, and report the accuracy and speed.

Needs nothing but the package: the scene uses the bundled textures, the model is the one
shipped inside the package (a seeded random network, loudly, if it is missing).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from salientvo.cli.runtime import EXIT_INPUT
from salientvo.data.synthetic.effects import parse_effects
from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.geometry.align import AlignmentError
from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory
from salientvo.nn.grid import FEATURE_STRIDE
from salientvo.nn.network import WeightsError
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import PRESET_NETWORKS, RANDOM_WEIGHTS_WARNING, build_odometry

#: the demo's scene: never one of the training sequences (their seeds are dataset seeds ·
#: 10 000 + index and their textures the photo collection; this one uses bundled textures)
DEMO_SEED = 2026
DEMO_FRAMES = 100
DEMO_SIZE = (320, 240)
DEMO_EFFECTS = "lights"
#: the patch picture shows this frame of the final graph (behind the newest: it has edges
#: both ways)
PICTURE_POSITION = -5


def demo_config(frames: int = DEMO_FRAMES, seed: int = DEMO_SEED) -> SynthConfig:
    return SynthConfig(
        frames=frames,
        seed=seed,
        scene=SceneFamily.ROOM,
        motion=MotionConfig(kind=MotionKind.WALK),
        effects=parse_effects(DEMO_EFFECTS),
        width=DEMO_SIZE[0],
        height=DEMO_SIZE[1],
        photos=None,
    )


def _plot_results(out, reference, trajectory, picture, picture_image, setup) -> float | None:
    """Trajectory plot (aligned when possible) and patch picture; the ATE or None."""
    from salientvo.viz.plots import plot_patch_confidence, plot_trajectory

    try:
        ate = absolute_trajectory_error(reference, trajectory)
        ate_m: float | None = ate.translation.rmse
        shown = Trajectory(
            trajectory.timestamps, ate.alignment.transform_se3(trajectory.T_world_cam)
        )
        title = f"demo: ATE {ate_m:.3f} m (Sim3 aligned)"
    except AlignmentError:  # e.g. every pose at the start: nothing to align
        ate_m, shown, title = None, trajectory, "demo: the estimate could not be aligned"
    plot_trajectory(shown, out / "trajectory.png", reference, title=title)
    if picture is not None:
        plot_patch_confidence(
            picture_image,
            picture.centres.numpy(),
            picture.confidence.numpy(),
            out / "patches.png",
            patch_px=FEATURE_STRIDE * (2 * setup.odometry.predictor.patch_radius + 1),
            title=f"frame {picture.frame}: selected patches coloured by confidence",
        )
    return ate_m


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="render a synthetic sequence and track it with the shipped model",
        description=__doc__,
    )
    p.add_argument("--out", type=Path, default=Path("salientvo-demo"), help="output folder")
    p.add_argument("--frames", type=int, default=DEMO_FRAMES, help="frames to render and track")
    p.add_argument("--seed", type=int, default=DEMO_SEED, help="scene and camera path seed")
    p.add_argument("--weights", type=Path, default=None, help="weights (default: shipped model)")
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    if args.frames < CPU_PRESET.init_frames + 2:
        print(
            f"salientvo demo: error: --frames must be at least {CPU_PRESET.init_frames + 2}",
            file=sys.stderr,
        )
        return EXIT_INPUT
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    config = demo_config(args.frames, args.seed)
    with tqdm(total=config.frames, unit="frame", desc="rendering", mininterval=1.0) as bar:
        render_sequence(config, out / "sequence", on_frame=lambda _i: bar.update())
    sequence = read_tartanair(out / "sequence")
    try:
        setup = build_odometry(
            replace(CPU_PRESET), args.weights, network_if_random=PRESET_NETWORKS["cpu"]
        )
    except WeightsError as exc:
        print(f"salientvo demo: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    if setup.random_weights:
        print(RANDOM_WEIGHTS_WARNING, file=sys.stderr)
    vo = setup.odometry
    intrinsics = torch.tensor(sequence.calibration.intrinsics)
    recent: dict[int, np.ndarray] = {}
    picture = None
    picture_image = None
    tic = time.perf_counter()
    for i in tqdm(range(len(sequence)), unit="frame", desc="tracking", mininterval=1.0):
        rgb = sequence.image(i)
        recent[i] = rgb
        recent.pop(i - 4 * CPU_PRESET.removal_window, None)
        vo.track(torch.from_numpy(rgb).permute(2, 0, 1).contiguous(), float(i), intrinsics)
    if len(vo.graph):
        picture = vo.patch_confidence(max(PICTURE_POSITION, -len(vo.graph)))
        picture_image = recent.get(picture.frame)
        if picture_image is None:  # older than the images kept
            picture = None
    trajectory = vo.finish()
    seconds = time.perf_counter() - tic
    trajectory.save_tum(out / "trajectory.txt")
    path_m = float(sequence.ground_truth.positions.diff(dim=0).norm(dim=-1).sum())
    ate_m = _plot_results(out, sequence.ground_truth, trajectory, picture, picture_image, setup)
    print(f"weights: {setup.weights}")
    print(
        f"{len(trajectory)}/{len(sequence)} frames posed in {seconds:.1f} s "
        f"({len(sequence) / seconds:.1f} frames/s on {torch.get_num_threads()} threads)"
    )
    if ate_m is None:
        print("ATE: not defined (the estimate's positions are degenerate: no motion)")
    else:
        print(
            f"ATE {ate_m:.3f} m (Sim3 aligned) over a {path_m:.1f} m path "
            f"({100 * ate_m / path_m:.1f} %)"
        )
    print(
        f"written: {out / 'trajectory.txt'}, {out / 'trajectory.png'}"
        + (f", {out / 'patches.png'}" if picture is not None else "")
    )
    return 0
