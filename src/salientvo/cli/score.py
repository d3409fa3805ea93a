"""``salientvo score``: accuracy of a trajectory against ground truth (any system's output).

Both files are TUM (``timestamp tx ty tz qx qy qz qw``) or KITTI (12 values per line,
timestamps = line index), told apart by their number of columns. Poses are associated
by timestamp (nearest within --max-diff), the estimate is aligned (Sim(3) by default, as
the paper's monocular tables), and ATE and RPE are reported as evo computes them.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

from salientvo.geometry.align import Alignment, AlignmentError
from salientvo.geometry.metrics import (
    DEFAULT_MAX_DIFF_S,
    AssociationError,
    absolute_trajectory_error,
    relative_pose_error,
)
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError, atomic_write_text

TUM_COLUMNS = 8
KITTI_COLUMNS = 12


def load_any(path: Path) -> Trajectory:
    """A TUM or KITTI trajectory file, by its column count."""
    if not path.is_file():
        raise TrajectoryFormatError(f"{path}: file not found")
    for line in path.read_text().splitlines():
        fields = line.replace(",", " ").split()
        if fields and not line.lstrip().startswith("#"):
            if len(fields) == KITTI_COLUMNS:
                return Trajectory.load_kitti(path)
            return Trajectory.load_tum(path)
    raise TrajectoryFormatError(f"{path}: no poses found")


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
    p.add_argument("--gt", type=Path, help="ground-truth trajectory (TUM or KITTI)")
    p.add_argument("--est", type=Path, help="estimated trajectory (TUM or KITTI)")
    p.add_argument("--align", choices=[a.value for a in Alignment], default="sim3")
    p.add_argument(
        "--max-diff", type=float, default=DEFAULT_MAX_DIFF_S, help="association tolerance (s)"
    )
    p.add_argument("--delta", type=int, default=1, help="RPE frame distance")
    p.add_argument("--out", type=Path, default=None, help="folder for results.json")
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    if args.results is not None:
        return _rescore(args.results)
    if args.gt is None or args.est is None:
        print(
            "salientvo score: error: give a results folder, or both --gt and --est", file=sys.stderr
        )
        return 2
    try:
        gt = load_any(args.gt)
        est = load_any(args.est)
        ate = absolute_trajectory_error(gt, est, args.align, max_diff=args.max_diff)
        rpe = relative_pose_error(
            gt, est, delta=args.delta, align=args.align, max_diff=args.max_diff
        )
    except (TrajectoryFormatError, AssociationError, AlignmentError) as exc:
        print(f"salientvo score: error: {exc}", file=sys.stderr)
        return 2
    results = {
        "gt": str(args.gt),
        "est": str(args.est),
        "alignment": args.align,
        "scale": float(ate.alignment.scale),
        "max_diff_s": args.max_diff,
        "reference_poses": len(gt),
        "estimate_poses": len(est),
        "matched_poses": len(ate.association),
        "ate_m": asdict(ate.translation),
        "rpe": {
            "delta_frames": args.delta,
            "translation_m": asdict(rpe.translation),
            "rotation_deg": asdict(rpe.rotation_deg),
        },
    }
    matched = len(ate.association)
    print(f"matched {matched} of {len(est)} estimated poses ({len(gt)} in the ground truth)")
    t = ate.translation
    stats = f"rmse {t.rmse:.4f} m, mean {t.mean:.4f} m, median {t.median:.4f} m, max {t.max:.4f} m"
    print(f"ATE ({args.align}): {stats}")
    print(
        f"RPE (delta {args.delta}): translation rmse {rpe.translation.rmse:.4f} m, "
        f"rotation rmse {rpe.rotation_deg.rmse:.3f} deg"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "results.json", json.dumps(results, indent=2) + "\n")
        print(f"results: {args.out / 'results.json'}")
    return 0


def _rescore(folder: Path) -> int:
    from salientvo.eval.config import CONFIG_FILE
    from salientvo.eval.report import score_and_report

    if not (folder / CONFIG_FILE).is_file():
        print(
            f"salientvo score: error: {folder}: not a results folder of 'salientvo eval'",
            file=sys.stderr,
        )
        return 2
    score_and_report(folder)
    print((folder / "results.md").read_text())
    return 0
