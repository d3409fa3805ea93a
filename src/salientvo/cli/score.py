"""``salientvo score``: accuracy of a trajectory against ground truth (any system's output).

Both files may be TUM (``timestamp tx ty tz qx qy qz qw``), KITTI (12 values per line),
TartanAir's ``pose_left.txt`` or EuRoC's ground-truth ``data.csv``, told apart by their
content (see salientvo.data.pose_files). KITTI and TartanAir files are timestamped by line
index unless a timestamps file is given. Poses are associated by timestamp (nearest within
--max-diff), the estimate is aligned (Sim(3) by default, as the paper's monocular tables),
and ATE and RPE are reported as evo computes them, with the share of poses they cover.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from salientvo.cli.runtime import EXIT_INPUT, EXIT_OK, input_error, output_path_problem
from salientvo.data.pose_files import PoseFile, read_pose_file_any
from salientvo.geometry.align import Alignment, AlignmentError
from salientvo.geometry.metrics import (
    DEFAULT_MAX_DIFF_S,
    Association,
    AssociationError,
    absolute_trajectory_error,
    associate,
    relative_pose_error,
)
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError, atomic_write_text

#: fewest matched poses that a Sim(3) alignment and an RPE can use
MIN_MATCHED_POSES = 3
#: below this share of the shorter trajectory's poses, the result warns that it covers
#: only part of the trajectory
LOW_COVERAGE_FRACTION = 0.5
RESULTS_FILE = "results.json"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "score", help="ATE and RPE of a trajectory against ground truth", description=__doc__
    )
    p.add_argument(
        "results",
        nargs="?",
        type=Path,
        default=None,
        help="a results folder of 'salientvo eval' to re-score (instead of --gt/--est)",
    )
    formats = "TUM, KITTI, TartanAir pose_left.txt or EuRoC data.csv"
    p.add_argument("--gt", type=Path, help=f"ground-truth trajectory ({formats})")
    p.add_argument("--est", type=Path, help=f"estimated trajectory ({formats})")
    p.add_argument(
        "--gt-timestamps",
        type=Path,
        default=None,
        help="timestamps (s, one per line, e.g. KITTI's times.txt) for a ground truth "
        "timestamped by line index (KITTI, TartanAir)",
    )
    p.add_argument(
        "--est-timestamps",
        type=Path,
        default=None,
        help="the same for an estimate timestamped by line index",
    )
    p.add_argument(
        "--align",
        choices=[a.value for a in Alignment],
        default="sim3",
        help="alignment of the estimate before the errors (sim3: monocular)",
    )
    p.add_argument(
        "--max-diff", type=float, default=DEFAULT_MAX_DIFF_S, help="association tolerance (s)"
    )
    p.add_argument("--delta", type=int, default=1, help="RPE frame distance")
    p.add_argument("--out", type=Path, default=None, help=f"folder for {RESULTS_FILE}")
    p.add_argument(
        "--plot", type=Path, default=None, help="also draw the aligned estimate and the truth (PNG)"
    )
    p.set_defaults(handler=main)


def _error(message: str) -> int:
    return input_error("salientvo score", message)


def _span(trajectory: Trajectory) -> str:
    t = trajectory.timestamps
    return f"{float(t.min()):.3f}…{float(t.max()):.3f} s"


@dataclass(frozen=True)
class Coverage:
    """How much of each trajectory the matched poses cover."""

    matched: int
    estimate_poses: int
    reference_poses: int

    @property
    def fraction(self) -> float:
        """Matched poses over the shorter trajectory's poses."""
        return self.matched / min(self.estimate_poses, self.reference_poses)

    @property
    def low(self) -> bool:
        return self.fraction < LOW_COVERAGE_FRACTION


def _association(gt: PoseFile, est: PoseFile, max_diff: float) -> Association:
    """The matched poses, or an error naming both time ranges (and the likely cause)."""
    hint = ""
    if gt.indexed != est.indexed:
        indexed, pose_file = ("--gt", gt) if gt.indexed else ("--est", est)
        hint = (
            f" {indexed} is timestamped by line index (a {pose_file.format.value.upper()} "
            f"file): give its timestamps with {indexed}-timestamps."
        )
    try:
        association = associate(gt.trajectory, est.trajectory, max_diff)
    except AssociationError as exc:
        raise AssociationError(f"{exc}.{hint}") from None
    if len(association) < MIN_MATCHED_POSES:
        raise AssociationError(
            f"{len(association)} pose(s) matched within {max_diff} s, at least "
            f"{MIN_MATCHED_POSES} needed (ground truth {_span(gt.trajectory)}, estimate "
            f"{_span(est.trajectory)}): are both in the same clock?{hint}"
        )
    return association


def _read(path: Path, timestamps: Path | None, flag: str) -> PoseFile:
    pose_file = read_pose_file_any(path, timestamps)
    if pose_file.note is not None:
        print(f"{flag} {path}: {pose_file.format} file, {pose_file.note}")
    return pose_file


def main(args: argparse.Namespace) -> int:
    if args.results is not None:
        return _rescore(args.results)
    if args.gt is None or args.est is None:
        return _error("give a results folder, or both --gt and --est")
    outputs = {"--out": None if args.out is None else args.out / RESULTS_FILE, "--plot": args.plot}
    for flag, path in outputs.items():
        problem = None if path is None else output_path_problem(path)
        if problem is not None:
            return _error(f"{flag} {problem}")
    try:
        gt = _read(args.gt, args.gt_timestamps, "--gt")
        est = _read(args.est, args.est_timestamps, "--est")
        association = _association(gt, est, args.max_diff)
        reference, estimate = gt.trajectory, est.trajectory
        ate = absolute_trajectory_error(reference, estimate, args.align, max_diff=args.max_diff)
        rpe = relative_pose_error(
            reference, estimate, delta=args.delta, align=args.align, max_diff=args.max_diff
        )
    except (TrajectoryFormatError, AssociationError, AlignmentError) as exc:
        return _error(str(exc))
    coverage = Coverage(len(association), len(est.trajectory), len(gt.trajectory))
    results = {
        "gt": str(args.gt),
        "est": str(args.est),
        "gt_format": gt.format.value,
        "est_format": est.format.value,
        "alignment": args.align,
        "scale": float(ate.alignment.scale),
        "max_diff_s": args.max_diff,
        "reference_poses": coverage.reference_poses,
        "estimate_poses": coverage.estimate_poses,
        "matched_poses": coverage.matched,
        "coverage": coverage.fraction,
        "ate_m": asdict(ate.translation),
        "rpe": {
            "delta_frames": args.delta,
            "translation_m": asdict(rpe.translation),
            "rotation_deg": asdict(rpe.rotation_deg),
        },
    }
    print(
        f"matched {coverage.matched} of {coverage.estimate_poses} estimated poses "
        f"({coverage.reference_poses} in the ground truth): coverage {coverage.fraction:.0%}"
    )
    if coverage.low:
        print(
            f"salientvo score: warning: only {coverage.fraction:.0%} of the poses are matched "
            f"(ground truth {_span(gt.trajectory)}, estimate {_span(est.trajectory)}): the "
            "errors describe part of the trajectory",
            file=sys.stderr,
        )
    t = ate.translation
    stats = f"rmse {t.rmse:.4f} m, mean {t.mean:.4f} m, median {t.median:.4f} m, max {t.max:.4f} m"
    print(f"ATE ({args.align}): {stats}")
    print(
        f"RPE (delta {args.delta}): translation rmse {rpe.translation.rmse:.4f} m, "
        f"rotation rmse {rpe.rotation_deg.rmse:.3f} deg"
    )
    if args.out is not None:
        atomic_write_text(args.out / RESULTS_FILE, json.dumps(results, indent=2) + "\n")
        print(f"results: {args.out / RESULTS_FILE}")
    if args.plot is not None:
        from salientvo.viz.plots import plot_trajectory

        aligned = Trajectory(
            est.trajectory.timestamps, ate.alignment.transform_se3(est.trajectory.T_world_cam)
        )
        title = f"{args.est.name} against {args.gt.name}: ATE {t.rmse:.3f} m ({args.align})"
        print(f"plot: {plot_trajectory(aligned, args.plot, reference=gt.trajectory, title=title)}")
    return EXIT_OK


def _rescore(folder: Path) -> int:
    from salientvo.eval.config import CONFIG_FILE
    from salientvo.eval.report import score_and_report

    if not (folder / CONFIG_FILE).is_file():
        print(
            f"salientvo score: error: {folder}: not a results folder of 'salientvo eval'",
            file=sys.stderr,
        )
        return EXIT_INPUT
    score_and_report(folder)
    print((folder / "results.md").read_text())
    return EXIT_OK
