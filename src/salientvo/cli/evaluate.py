"""``salientvo eval``: run the odometry over a benchmark's sequences and score it.

Two phases: runs (one TUM trajectory per sequence and trial, resumable: finished runs are
not redone) and scoring (reads only the results folder; ``salientvo score RESULTS``
re-scores it). Writes results.json, results.md, results.csv and one plot per sequence.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from salientvo.data.sequence import DatasetFormatError
from salientvo.eval.benchmark import EvalConfig, run_benchmark, score_results
from salientvo.eval.datasets import Dataset, find_sequences
from salientvo.vo.config import PRESETS
from salientvo.vo.factory import RANDOM_WEIGHTS_WARNING


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("eval", help="evaluate on a benchmark dataset", description=__doc__)
    p.add_argument("--dataset", required=True, choices=[d.value for d in Dataset])
    p.add_argument("--root", required=True, type=Path, help="a dataset root or one sequence folder")
    p.add_argument(
        "--sequences", default=None, help="comma-separated sequence names (default: all)"
    )
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    p.add_argument("--weights", type=Path, default=None)
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", required=True, type=Path, help="results folder")
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    if args.trials < 1 or args.stride < 1:
        print("salientvo eval: error: --trials and --stride must be positive", file=sys.stderr)
        return 2
    names = [n.strip() for n in args.sequences.split(",")] if args.sequences else None
    try:
        sequences = find_sequences(args.dataset, args.root, names)
    except DatasetFormatError as exc:
        print(f"salientvo eval: error: {exc}", file=sys.stderr)
        return 2
    if args.weights is None:
        print(RANDOM_WEIGHTS_WARNING, file=sys.stderr)
    config = EvalConfig(
        preset=args.preset,
        weights=str(args.weights) if args.weights else None,
        trials=args.trials,
        stride=args.stride,
        seed=args.seed,
        device=args.device,
    )

    def report(name: str, trial: int, record) -> None:
        if record is None:
            print(f"{name} trial {trial}: already done")
        else:
            rate = record.frames / max(record.seconds, 1e-9)
            print(f"{name} trial {trial}: {record.status}, {record.frames} frames ({rate:.1f}/s)")

    try:
        run_benchmark(sequences, config, args.out, on_run=report)
    except (FileExistsError, ValueError) as exc:
        print(f"salientvo eval: error: {exc}", file=sys.stderr)
        return 2
    frames = {s.name: len(s) for s in sequences}
    score_results(args.out, frames)
    print((args.out / "results.md").read_text())
    return 0
