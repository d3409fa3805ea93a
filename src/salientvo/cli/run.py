"""``salientvo run``: camera images (a folder or a video) + calibration → a trajectory.

The trajectory is written in TUM format (camera-to-world, up to scale, first pose at the
identity). Each frame's pose is appended once it is final; at the end the whole file is
rewritten atomically with every frame in order, so an interrupted run keeps what it
finished and a finished run has the final poses.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch
from tqdm import tqdm

from salientvo.cli.runtime import deterministic_cuda
from salientvo.data.folder import CameraInput, InputError, read_calibration
from salientvo.geometry.trajectory import TUMWriter
from salientvo.nn.precision import Precision
from salientvo.vo.config import PRESETS, PatchSelectionMode
from salientvo.vo.factory import PRESET_NETWORKS, RANDOM_WEIGHTS_WARNING, build_odometry


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run",
        help="estimate the camera trajectory of an image folder or video",
        description=__doc__,
    )
    p.add_argument("--images", required=True, type=Path, help="folder of images, or a video file")
    p.add_argument(
        "--calib", required=True, type=Path, help="text file: fx fy cx cy [k1 k2 p1 p2 [k3]]"
    )
    p.add_argument("--out", required=True, type=Path, help="output trajectory (TUM format)")
    time_group = p.add_mutually_exclusive_group()
    time_group.add_argument("--timestamps", type=Path, help="file with one timestamp (s) per image")
    time_group.add_argument(
        "--fps", type=float, help="frame rate, when the file names hold no timestamps"
    )
    p.add_argument(
        "--stride", type=int, default=1, help="use every N-th input frame (the others get no pose)"
    )
    p.add_argument("--skip", type=int, default=0, help="skip the first N input frames")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    p.add_argument("--weights", type=Path, default=None, help="network weights (.safetensors)")
    p.add_argument(
        "--random-patches",
        action="store_true",
        help="DPVO's random patches instead of salient ones",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument(
        "--precision",
        choices=[p.value for p in Precision],
        default=Precision.FLOAT32.value,
        help="the network's arithmetic (float16: CUDA only; the geometry stays float32)",
    )
    p.add_argument("--plot", type=Path, default=None, help="also draw the trajectory (PNG)")
    p.add_argument(
        "--save-ply", type=Path, default=None, help="also write the patch point cloud (PLY)"
    )
    p.set_defaults(handler=main)


def _error(message: str) -> int:
    print(f"salientvo run: error: {message}", file=sys.stderr)
    return 2


def main(args: argparse.Namespace) -> int:
    try:
        calibration = read_calibration(args.calib)
        camera = CameraInput(
            args.images,
            calibration,
            timestamps=args.timestamps,
            fps=args.fps,
            stride=args.stride,
            skip=args.skip,
            max_frames=args.max_frames,
        )
    except InputError as exc:
        return _error(str(exc))
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        return _error("--device cuda: no CUDA device is available")
    deterministic_cuda(args.device)
    config = replace(
        PRESETS[args.preset],
        seed=args.seed,
        selection=PatchSelectionMode.RANDOM if args.random_patches else PatchSelectionMode.SALIENT,
    )
    writer = TUMWriter(args.out)
    try:
        setup = build_odometry(
            config,
            args.weights,
            device=args.device,
            network_if_random=PRESET_NETWORKS[args.preset],
            on_final_pose=lambda _f, t, pose: writer.append(t, pose),
            precision=Precision(args.precision),
        )
    except ValueError as exc:  # a WeightsError, or a precision the device cannot run
        writer.close()
        return _error(str(exc))
    if setup.random_weights:
        print(RANDOM_WEIGHTS_WARNING, file=sys.stderr)
    intrinsics = torch.tensor(calibration.intrinsics)
    if args.stride > 1:
        print(
            f"--stride {args.stride}: every {args.stride}-th input frame is tracked and gets a pose"
        )
    vo = setup.odometry
    tic = time.perf_counter()
    count = 0
    try:
        with tqdm(total=len(camera), unit="frame", desc="tracking", mininterval=1.0) as bar:
            for frame in camera:
                image = torch.from_numpy(frame.image).permute(2, 0, 1).contiguous()
                result = vo.track(image, frame.timestamp, intrinsics)
                count += 1
                bar.set_postfix_str(result.status.value)
                bar.update()
    except InputError as exc:
        writer.close()
        return _error(str(exc))
    if count == 0:
        writer.close()
        return _error(f"{args.images}: no frames to track (check --skip / --max-frames)")
    trajectory = vo.finish()
    writer.finish(trajectory)
    seconds = time.perf_counter() - tic
    print(
        f"{count} frames tracked in {seconds:.1f} s ({count / seconds:.1f} frames/s); "
        f"{len(trajectory)} poses written to {args.out} (weights: {setup.weights})"
    )
    if args.plot is not None:
        from salientvo.viz.plots import plot_trajectory

        print(f"plot: {plot_trajectory(trajectory, args.plot, title=str(args.images))}")
    if args.save_ply is not None:
        from salientvo.viz.plots import write_ply

        cloud = vo.points()
        ply = write_ply(args.save_ply, cloud.points.numpy(), cloud.colours.numpy())
        print(f"point cloud: {ply} ({len(cloud.points)} points)")
    return 0
