"""``salientvo eval``: run the odometry (or a baseline) over a benchmark's sequences and
score it.

Two phases: runs (one TUM trajectory per sequence and trial, resumable: finished runs are
not redone) and scoring (reads only the results folder; ``salientvo score RESULTS``
re-scores it). Writes results.json, results.md, results.csv and one plot per sequence.

``--split paper`` applies the paper's protocol for the dataset (sequences, stride,
resizing, NMS radius, removal window; see ``salientvo.eval.splits``). With a dataset
root, the split's sequences are run (all must be there, unless ``--sequences`` names a
subset); with one sequence folder as ``--root`` (names not the paper's), that sequence
is run with the split's settings. ``--method constant-pose`` scores a trivial baseline
(every frame at the identity) with the same code.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from salientvo.cli.runtime import EXIT_INPUT, deterministic_cuda
from salientvo.data.datasets import Dataset, find_sequences, sequence_folders
from salientvo.data.sequence import DatasetFormatError, ImageSequence
from salientvo.data.transform import FrameSizeMode
from salientvo.eval.config import EvalConfig, Method
from salientvo.eval.report import score_and_report
from salientvo.eval.run import RunRecord, run_benchmark
from salientvo.eval.splits import SPLITS, DatasetProtocol, SplitError, protocol
from salientvo.models import shipped_weights
from salientvo.nn.precision import Precision
from salientvo.vo.config import PRESETS
from salientvo.vo.factory import PRESET_NETWORKS, RANDOM_WEIGHTS_WARNING

PROG = "salientvo eval"
DEFAULT_PRESET = "cpu"
#: the preset of a split's runs unless --preset says otherwise
SPLIT_PRESET = "paper"


class UsageError(ValueError):
    """Bad arguments; the message says which."""


def add_graph_options(parser: argparse.ArgumentParser) -> None:
    """The graph settings that replace the preset's (``salientvo eval`` and the scripts):
    ``--patches-per-frame``, ``--patch-lifetime``, ``--keyframe-index``, ``--image-margin``;
    see :func:`graph_options`."""
    parser.add_argument(
        "--patches-per-frame",
        type=int,
        default=None,
        help="patches selected in each frame (default: the preset's)",
    )
    parser.add_argument(
        "--patch-lifetime",
        type=int,
        default=None,
        help="frames a patch gets edges to (default: the preset's; at least the keyframe "
        "index + 2)",
    )
    parser.add_argument(
        "--keyframe-index",
        type=int,
        default=None,
        help="the keyframe test's frame, this many frames behind the newest (default: the "
        "preset's)",
    )
    parser.add_argument(
        "--image-margin",
        type=float,
        default=None,
        help="the BA leaves out edges reprojected further than this many 1/4-resolution "
        "pixels outside the image (default: the preset's)",
    )


def graph_options(args: argparse.Namespace) -> dict[str, int | float | None]:
    """:func:`add_graph_options`' values as :class:`EvalConfig` fields (None: the preset's)."""
    return {
        "patches_per_frame": args.patches_per_frame,
        "patch_lifetime": args.patch_lifetime,
        "keyframe_index": args.keyframe_index,
        "image_margin_px": args.image_margin,
    }


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("eval", help="evaluate on a benchmark dataset", description=__doc__)
    p.add_argument(
        "--dataset", required=True, choices=[d.value for d in Dataset], help="dataset layout"
    )
    p.add_argument("--root", required=True, type=Path, help="a dataset root or one sequence folder")
    p.add_argument(
        "--sequences", default=None, help="comma-separated sequence names (default: all)"
    )
    p.add_argument(
        "--split", choices=sorted(SPLITS), default=None, help="a protocol: 'paper' (§IV)"
    )
    p.add_argument(
        "--method",
        choices=[m.value for m in Method],
        default=Method.ODOMETRY.value,
        help="the odometry; klt: its geometry with a classical front end (corners, "
        "Lucas-Kanade) in the network's place; or the constant-pose baseline (every frame at "
        "the identity)",
    )
    p.add_argument(
        "--trials", type=int, default=1, help="runs per sequence (seeds --seed, --seed + 1, …)"
    )
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help=f"odometry preset (default {DEFAULT_PRESET}; {SPLIT_PRESET} with --split)",
    )
    p.add_argument(
        "--weights", type=Path, default=None, help="network weights (default: the shipped model)"
    )
    p.add_argument(
        "--stride",
        type=int,
        default=None,
        help="track every N-th frame (default 1, or the split's)",
    )
    add_graph_options(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the first trial")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument(
        "--precision",
        choices=[p.value for p in Precision],
        default=Precision.FLOAT32.value,
        help="the network's arithmetic (float16: CUDA only)",
    )
    p.add_argument(
        "--resize",
        default=None,
        metavar="auto|none|WxH",
        help="frame size for the network (as salientvo run's; default auto, the weights' "
        "working size; a --split sets its own)",
    )
    p.add_argument("--out", required=True, type=Path, help="results folder")
    p.set_defaults(handler=main)


def _names(args: argparse.Namespace) -> list[str] | None:
    return [n.strip() for n in args.sequences.split(",") if n.strip()] if args.sequences else None


def _stride(args: argparse.Namespace, split: DatasetProtocol | None) -> int:
    if split is None:
        return args.stride if args.stride is not None else 1
    if args.stride is not None and args.stride != split.stride:
        raise UsageError(
            f"--stride {args.stride} conflicts with --split {args.split} "
            f"({split.dataset} uses stride {split.stride}); leave --stride out"
        )
    return split.stride


def _sequences(args: argparse.Namespace, split: DatasetProtocol | None) -> list[ImageSequence]:
    names = _names(args)
    if split is None:
        return find_sequences(args.dataset, args.root, names)
    single = sequence_folders(args.dataset, args.root).single
    if single:
        print(
            f"{args.root}: one sequence folder: run with the {args.split} split's "
            f"{split.dataset} settings (its sequence list is for dataset roots)"
        )
    elif names is None:
        names = list(split.sequences)
        try:
            return find_sequences(args.dataset, args.root, names, split.camera_ground_truth)
        except DatasetFormatError as exc:
            raise DatasetFormatError(
                f"{exc} (the {args.split} split runs all {len(names)} {split.dataset} "
                "sequences; pass --sequences to run a subset)"
            ) from None
    return find_sequences(args.dataset, args.root, names, split.camera_ground_truth)


def build_config(args: argparse.Namespace, split: DatasetProtocol | None) -> EvalConfig:
    """The evaluation settings the arguments and the split resolve to."""
    if args.trials < 1 or (args.stride is not None and args.stride < 1):
        raise UsageError("--trials and --stride must be positive")
    preset = args.preset or (SPLIT_PRESET if split is not None else DEFAULT_PRESET)
    common = {
        "preset": preset,
        "weights": str(args.weights) if args.weights else None,
        "trials": args.trials,
        "stride": _stride(args, split),
        "seed": args.seed,
        "device": args.device,
        "precision": Precision(args.precision),
        "method": Method(args.method),
        "dataset": args.dataset,
        **graph_options(args),
    }
    if split is None:
        return EvalConfig(**common, frame_size=args.resize or FrameSizeMode.AUTO.value)
    if args.resize is not None:
        raise UsageError(f"--resize conflicts with --split {args.split} (it sets the frame size)")
    return EvalConfig(
        **common,
        max_diff=split.max_diff_s,
        split=args.split,
        resize=split.frames.size,
        crop=split.frames.crop,
        nms_radius=split.nms_radius,
        removal_window=split.removal_window,
        camera_ground_truth=split.camera_ground_truth,
    )


def _report(name: str, trial: int, record: RunRecord | None) -> None:
    if record is None:
        print(f"{name} trial {trial}: already done")
    else:
        rate = record.frames / max(record.seconds, 1e-9)
        lost = ""
        if record.lost_frames:
            lost = f", {record.lost_frames} lost, {record.restarts} restarts"
        print(f"{name} trial {trial}: {record.status}, {record.frames} frames ({rate:.1f}/s){lost}")


def main(args: argparse.Namespace) -> int:
    try:
        split = protocol(args.split, args.dataset) if args.split else None
        config = build_config(args, split)
        sequences = _sequences(args, split)
    except (UsageError, SplitError, DatasetFormatError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    if config.device.startswith("cuda") and not torch.cuda.is_available():
        print(f"{PROG}: error: --device cuda: no CUDA device is available", file=sys.stderr)
        return EXIT_INPUT
    deterministic_cuda(config.device)
    if config.method is Method.ODOMETRY and args.weights is None:
        shipped = shipped_weights(PRESET_NETWORKS[config.preset])
        print(
            RANDOM_WEIGHTS_WARNING if shipped is None else f"weights: shipped model {shipped}",
            file=sys.stderr,
        )
    try:
        run_benchmark(sequences, config, args.out, on_run=_report)
    except (FileExistsError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    score_and_report(args.out, {s.name: len(s) for s in sequences})
    print((args.out / "results.md").read_text())
    return 0
