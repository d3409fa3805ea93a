"""``salientvo run``: camera images (a folder or a video) + calibration → a trajectory.

The trajectory is written in TUM format (camera-to-world, up to scale, first pose at the
identity). Every output path is checked before tracking starts, and ``--out`` is not
touched before the first pose is final, so a run that fails early leaves an existing file
as it was. A pose is appended as soon as it is final (once its frame has left the
optimisation window); at the end the whole file is rewritten atomically with every frame
in order. A run stopped by SIGINT, SIGTERM or an unreadable frame writes every pose
estimated so far, with a ``#`` header line saying how many are not final; one that is
killed keeps the final poses.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from salientvo.cli.runtime import (
    EXIT_INPUT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
    ReceivedSignals,
    Terminated,
    deterministic_cuda,
    input_error,
    interruptions_raise,
    output_path_problem,
)
from salientvo.data.colmap import (
    IMAGES_DIR,
    SPARSE_DIR,
    ColmapImages,
    ColmapPoints,
    PinholeCamera,
    write_colmap_model,
)
from salientvo.data.datasets import read_sequence_folder
from salientvo.data.folder import CameraInput, InputError, read_calibration_file
from salientvo.data.pose_files import read_pose_file_any
from salientvo.data.sequence import Calibration, DatasetFormatError
from salientvo.data.transform import FrameSize, FrameSizeMode, ResizeCrop
from salientvo.geometry.align import AlignmentError
from salientvo.geometry.metrics import AssociationError, absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError, TUMWriter
from salientvo.nn.precision import Precision
from salientvo.viz.live import CLOUD_EVERY, LiveViewer, ViewerUnavailableError
from salientvo.vo.config import PRESETS, PatchSelectionMode
from salientvo.vo.factory import PRESET_NETWORKS, RANDOM_WEIGHTS_WARNING, build_odometry
from salientvo.vo.odometry import FrameResult, PointCloud, VisualOdometry


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run",
        help="estimate the camera trajectory of an image folder or video",
        description=__doc__,
    )
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--images", type=Path, help="folder of images, or a video file")
    source.add_argument(
        "--sequence",
        type=Path,
        help="a sequence folder of a dataset layout the readers know (TartanAir, EuRoC, TUM, "
        "KITTI, OIVIO, 7-Scenes, folder): frames, timestamps, calibration and ground truth "
        "from it",
    )
    p.add_argument(
        "--calib",
        type=Path,
        help="calibration: a text file 'fx fy cx cy [k1 k2 p1 p2 [k3]]', an OpenCV YAML/XML "
        "file, a Kalibr camchain, ORB-SLAM3 settings or a EuRoC sensor.yaml (needed with "
        "--images)",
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
    p.add_argument("--max-frames", type=int, default=None, help="track at most N frames")
    p.add_argument(
        "--preset", choices=sorted(PRESETS), default="cpu", help="odometry settings and network"
    )
    p.add_argument("--weights", type=Path, default=None, help="network weights (.safetensors)")
    p.add_argument(
        "--random-patches",
        action="store_true",
        help="DPVO's random patches instead of salient ones (the dpvo preset's choice)",
    )
    p.add_argument(
        "--resize",
        default=FrameSizeMode.AUTO.value,
        metavar="auto|none|WxH",
        help="frame size for the network: auto scales frames larger than the weights' training "
        "area down to about it (aspect kept; the intrinsics follow), none keeps them, WxH sets "
        "one; the trajectory is the same frames' camera poses either way",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random patch choices")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument(
        "--precision",
        choices=[p.value for p in Precision],
        default=Precision.FLOAT32.value,
        help="the network's arithmetic (float16: CUDA only; the geometry stays float32)",
    )
    p.add_argument("--plot", type=Path, default=None, help="also draw the trajectory (PNG)")
    p.add_argument(
        "--gt",
        type=Path,
        default=None,
        help="ground truth (any file 'salientvo score' reads, timestamped as the frames): "
        "print the ATE and draw --plot against it",
    )
    p.add_argument(
        "--save-ply", type=Path, default=None, help="also write the patch point cloud (PLY)"
    )
    viz = p.add_mutually_exclusive_group()
    viz.add_argument(
        "--viz",
        action="store_true",
        help="show the run live in Rerun's viewer (pip install 'salientvo[viz]')",
    )
    viz.add_argument(
        "--viz-save",
        type=Path,
        default=None,
        metavar="FILE.rrd",
        help="record the live view to a Rerun file instead (no screen needed; open it later "
        "with 'rerun FILE.rrd')",
    )
    p.add_argument(
        "--save-colmap",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write a COLMAP project: DIR/images (the frames as tracked) and the sparse "
        "model DIR/sparse/0 (camera, posed images, patch points)",
    )
    p.set_defaults(handler=main)


def _error(message: str) -> int:
    return input_error("salientvo run", message)


def _output_problem(args: argparse.Namespace) -> str | None:
    outputs = {"--out": args.out, "--plot": args.plot, "--save-ply": args.save_ply}
    if args.viz_save is not None:
        outputs["--viz-save"] = args.viz_save
    if args.save_colmap is not None:
        outputs["--save-colmap"] = args.save_colmap / SPARSE_DIR / "cameras.txt"
    for flag, path in outputs.items():
        problem = None if path is None else output_path_problem(path)
        if problem is not None:
            return f"{flag} {problem}"
    return None


def _write_stopped(vo: VisualOdometry, writer: TUMWriter, count: int, reason: str) -> str:
    """Write every pose estimated so far, final or not, with a header saying so."""
    trajectory = vo.current_trajectory()
    pending = len(trajectory) - writer.count
    header = (
        f"salientvo run stopped after {count} input frames ({reason}): "
        f"{len(trajectory)} poses, {pending} of them not final"
    )
    writer.finish(trajectory, header=header)
    return f"{len(trajectory)} poses written to {writer.path} ({pending} of them not final)"


def _size_line(
    size: tuple[int, int],
    transform: ResizeCrop,
    frame_size: FrameSize,
    training_size: tuple[int, int] | None,
) -> str:
    width, height = size
    if transform.is_identity:
        if frame_size.mode is FrameSizeMode.AUTO and training_size is None:
            return f"frames tracked at {width}x{height} (the weights record no training size)"
        return f"frames tracked at {width}x{height}"
    out_w, out_h = transform.output_size(width, height)
    why = "--resize" if frame_size.mode is FrameSizeMode.FIXED else "the working size of weights"
    if frame_size.mode is FrameSizeMode.AUTO:
        why += " trained at {}x{}; --resize none keeps the frames' size".format(*training_size)
    return f"frames {width}x{height} tracked at {out_w}x{out_h} ({why})"


#: what gets each tracked frame besides the odometry: its name, the image as tracked and
#: the odometry's result
FrameSink = Callable[[str, np.ndarray, FrameResult], None]


def _track_all(
    vo: VisualOdometry,
    camera: CameraInput,
    intrinsics: torch.Tensor,
    transform: ResizeCrop,
    sinks: list[FrameSink],
    signals: ReceivedSignals,
) -> int:
    count = 0
    with tqdm(total=len(camera), unit="frame", desc="tracking", mininterval=1.0) as bar:
        for frame in camera:
            rgb = transform(frame.image)
            image = torch.from_numpy(rgb).permute(2, 0, 1).contiguous()
            result = vo.track(image, frame.timestamp, intrinsics)
            for sink in sinks:
                sink(camera.frame_name(frame), rgb, result)
            count += 1
            bar.set_postfix_str(result.status.value)
            bar.update()
            signals.raise_if_received()  # a signal whose exception a finaliser dropped
    return count


def _viewer_sink(viewer: LiveViewer, vo: VisualOdometry, intrinsics: torch.Tensor) -> FrameSink:
    def log(_name: str, rgb: np.ndarray, result: FrameResult) -> None:
        redraw = viewer.frames % CLOUD_EVERY == 0
        viewer.frame(
            rgb,
            intrinsics,
            result,
            vo.patch_confidence(-1) if len(vo.graph) > 0 else None,
            trajectory=vo.current_trajectory() if redraw else None,
            cloud=vo.points() if redraw else None,
        )

    return log


@dataclass(frozen=True)
class _Input:
    camera: CameraInput
    calibration: Calibration
    #: the sequence's ground truth (--sequence), else None
    ground_truth: Trajectory | None
    #: what the run reads, for messages
    name: str


def _open_input(args: argparse.Namespace) -> _Input:
    """The camera input of --images (with --calib) or of --sequence; raises InputError."""
    selection = {"stride": args.stride, "skip": args.skip, "max_frames": args.max_frames}
    if args.sequence is not None:
        if args.calib is not None:
            raise InputError("--sequence takes the calibration from the sequence (no --calib)")
        try:
            layout, sequence = read_sequence_folder(args.sequence)
        except DatasetFormatError as exc:
            raise InputError(str(exc)) from None
        camera = CameraInput(sequence, sequence.calibration, args.timestamps, args.fps, **selection)
        print(f"{args.sequence}: a {layout.value} sequence of {len(sequence)} frames")
        return _Input(camera, sequence.calibration, sequence.ground_truth, str(args.sequence))
    if args.calib is None:
        raise InputError("--images needs --calib (the camera's calibration file)")
    calibration_file = read_calibration_file(args.calib)
    camera = CameraInput(
        args.images,
        calibration_file.calibration,
        timestamps=args.timestamps,
        fps=args.fps,
        calibrated_size=calibration_file.image_size,
        **selection,
    )
    return _Input(camera, calibration_file.calibration, None, str(args.images))


def main(args: argparse.Namespace) -> int:
    try:
        source = _open_input(args)
        camera, calibration = source.camera, source.calibration
        first_size = camera.check_first_frame()
        frame_size = FrameSize.parse(args.resize)
    except (InputError, ValueError) as exc:  # ValueError: --resize
        return _error(str(exc))
    problem = _output_problem(args)
    if problem is not None:
        return _error(problem)
    try:
        ground_truth = source.ground_truth
        if args.gt is not None:
            ground_truth = read_pose_file_any(args.gt).trajectory
    except TrajectoryFormatError as exc:
        return _error(f"--gt {exc}")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        return _error("--device cuda: no CUDA device is available")
    try:
        viewer = _open_viewer(args)
    except ViewerUnavailableError as exc:
        return _error(str(exc))
    deterministic_cuda(args.device)
    preset = PRESETS[args.preset]
    config = replace(
        preset,
        seed=args.seed,
        selection=PatchSelectionMode.RANDOM if args.random_patches else preset.selection,
    )
    writer = TUMWriter(args.out)

    def on_final_pose(_frame: int, timestamp: float, pose) -> None:
        writer.append(timestamp, pose)

    try:
        setup = build_odometry(
            config,
            args.weights,
            device=args.device,
            network_if_random=PRESET_NETWORKS[args.preset],
            on_final_pose=on_final_pose,
            precision=Precision(args.precision),
        )
    except ValueError as exc:  # a WeightsError, or a precision the device cannot run
        return _error(str(exc))
    if setup.random_weights:
        print(RANDOM_WEIGHTS_WARNING, file=sys.stderr)
    transform = frame_size.transform(*first_size, setup.training_size)
    intrinsics = torch.tensor(transform.intrinsics(calibration.intrinsics, *first_size))
    print(_size_line(first_size, transform, frame_size, setup.training_size))
    if args.stride > 1:
        print(
            f"--stride {args.stride}: every {args.stride}-th input frame is tracked and gets a pose"
        )
    vo = setup.odometry
    colmap = None if args.save_colmap is None else ColmapImages(args.save_colmap)
    sinks: list[FrameSink] = [] if colmap is None else [lambda n, rgb, _r: colmap.add(n, rgb)]
    if viewer is not None:
        sinks.append(_viewer_sink(viewer, vo, intrinsics))
    tic = time.perf_counter()
    try:
        with interruptions_raise() as signals:
            count = _track_all(vo, camera, intrinsics, transform, sinks, signals)
    except (InputError, KeyboardInterrupt) as exc:  # Terminated is a KeyboardInterrupt
        writer.close()
        stop = _stop_reason(exc)
        if len(vo.current_trajectory()) > 0:
            written = _write_stopped(vo, writer, vo.count, stop.reason)
            print(f"salientvo run: {written}", file=sys.stderr)
        if isinstance(exc, InputError):
            return _error(str(exc))
        print(f"salientvo run: {stop.reason}", file=sys.stderr)
        return stop.exit_status
    ended = camera.video_ended_early
    if ended is not None:
        print(
            f"salientvo run: warning: {source.name}: the video ended after {ended.decoded} of "
            f"the {ended.declared} frames its header declares (truncated or damaged); the "
            "trajectory covers the decoded frames",
            file=sys.stderr,
        )
    trajectory = vo.finish()
    writer.finish(trajectory)
    seconds = time.perf_counter() - tic
    wants_cloud = viewer is not None or args.save_ply is not None or colmap is not None
    cloud = vo.points() if wants_cloud else None
    if viewer is not None:
        viewer.trajectory(trajectory)
        viewer.cloud(cloud)
        viewer.close()
        if args.viz_save is not None:
            print(f"recording: {args.viz_save} (open it with: rerun {args.viz_save})")
    print(
        f"{count} frames tracked in {seconds:.1f} s ({count / seconds:.1f} frames/s); "
        f"{len(trajectory)} poses written to {args.out} (weights: {setup.weights})"
    )
    if ground_truth is not None or args.plot is not None:
        _score_and_plot(trajectory, ground_truth, args)
    if args.save_ply is not None:
        from salientvo.viz.plots import write_ply

        ply = write_ply(args.save_ply, cloud.points.numpy(), cloud.colours.numpy())
        print(f"point cloud: {ply} ({len(cloud.points)} points)")
    if colmap is not None:
        size = transform.output_size(*first_size)
        camera_model = PinholeCamera(*size, tuple(intrinsics.tolist()))
        model = _write_colmap(cloud, trajectory, colmap, camera_model)
        images = colmap.folder / IMAGES_DIR
        print(f"COLMAP model: {model} ({len(colmap.names)} images in {images})")
    return EXIT_OK


def _open_viewer(args: argparse.Namespace) -> LiveViewer | None:
    if not args.viz and args.viz_save is None:
        return None
    return LiveViewer(save=args.viz_save)


def _write_colmap(
    cloud: PointCloud, trajectory: Trajectory, images: ColmapImages, camera: PinholeCamera
) -> Path:
    points = ColmapPoints(
        cloud.points.to(torch.float64).numpy(),
        cloud.colours.numpy(),
        cloud.frames.numpy(),
        cloud.pixels.to(torch.float64).numpy(),
    )
    return write_colmap_model(images.folder, camera, images.names, trajectory.T_world_cam, points)


def _score_and_plot(
    trajectory: Trajectory, ground_truth: Trajectory | None, args: argparse.Namespace
) -> None:
    """The ATE against ``ground_truth`` (Sim(3)), and the plot: the aligned estimate over
    the ground truth in metres, or the estimate alone in its own units."""
    from salientvo.viz.plots import UNSCALED_UNIT, plot_trajectory

    shown, reference, unit = trajectory, None, UNSCALED_UNIT
    title = f"{Path(args.images or args.sequence).name}: {len(trajectory)} poses"
    if ground_truth is not None:
        try:
            ate = absolute_trajectory_error(ground_truth, trajectory)
        except (AssociationError, AlignmentError) as exc:
            print(f"salientvo run: warning: cannot score: {exc}", file=sys.stderr)
        else:
            rmse = ate.translation.rmse
            against = args.gt if args.gt is not None else f"the ground truth of {args.sequence}"
            print(f"ATE (sim3) against {against}: rmse {rmse:.4f} m")
            shown = Trajectory(
                trajectory.timestamps, ate.alignment.transform_se3(trajectory.T_world_cam)
            )
            reference, unit = ground_truth, "m"
            title += f", ATE {rmse:.3f} m (Sim3 aligned)"
    if args.plot is not None:
        plot = plot_trajectory(shown, args.plot, reference=reference, title=title, unit=unit)
        print(f"plot: {plot}")


@dataclass(frozen=True)
class _Stop:
    exit_status: int
    reason: str


def _stop_reason(exc: BaseException) -> _Stop:
    if isinstance(exc, Terminated):
        return _Stop(EXIT_TERMINATED, "terminated (SIGTERM)")
    if isinstance(exc, KeyboardInterrupt):
        return _Stop(EXIT_INTERRUPTED, "interrupted (SIGINT)")
    return _Stop(EXIT_INPUT, "an input frame could not be read")
