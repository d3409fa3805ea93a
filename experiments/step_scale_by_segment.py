"""How the estimated motion's scale changes along the trajectory, from an eval folder.

    python experiments/step_scale_by_segment.py RESULTS [--edges 0,5,10,20,40]
                                                            [--drop-first K]

RESULTS is a `salientvo eval` (or `benchmarks/model_bars.py` per-sequence) results folder.
For every sequence and trial: the estimate is Sim(3)-aligned to the ground truth (the code
of `salientvo eval`), and per segment of frames [a, b) the ratio of the estimated to the
true distance travelled is taken. A consistent monocular scale gives ratios near 1 in
every segment; printed are the median and quartiles over sequences and trials per segment.
Also the median over trials of each trial's median angle between the aligned estimate's
and the truth's step from frame to frame (degrees: how well the per-frame translation's
direction is found). With ``--drop-first K`` also the mean ATE of the trials aligned and
scored without their first K frames (what the start costs).
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory


def _trials(results: Path):
    """(sequence name, ground truth, [trial trajectories]) for every run folder."""
    for truth in sorted(results.rglob("groundtruth.txt")):
        trials = sorted(truth.parent.glob("trial_*.txt"))
        estimates = [Trajectory.load_tum(t) for t in trials if t.stat().st_size > 0]
        if estimates:
            yield truth.parent.name, Trajectory.load_tum(truth), estimates


def _aligned_positions(truth: Trajectory, estimate: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    ate = absolute_trajectory_error(truth, estimate)
    ref = truth.subset(ate.association.reference_index).positions.numpy()
    est = ate.alignment.act(estimate.subset(ate.association.estimate_index).positions).numpy()
    return ref, est


def _step_direction_error_deg(truth: Trajectory, estimate: Trajectory) -> float:
    """Median angle between the aligned estimate's and the truth's frame-to-frame steps."""
    ref, est = _aligned_positions(truth, estimate)
    a, b = np.diff(ref, axis=0), np.diff(est, axis=0)
    norms = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    moving = norms > 0
    cos = (a * b).sum(1)[moving] / norms[moving]
    return float(np.degrees(np.median(np.arccos(np.clip(cos, -1.0, 1.0)))))


def _segment_ratios(truth: Trajectory, estimate: Trajectory, edges: list[int]) -> list[float]:
    ref, est = _aligned_positions(truth, estimate)
    true_steps = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    est_steps = np.linalg.norm(np.diff(est, axis=0), axis=1)
    ratios = []
    for a, b in itertools.pairwise(edges):
        travelled = true_steps[a:b].sum()
        ratios.append(float(est_steps[a:b].sum() / travelled) if travelled > 0 else np.nan)
    return ratios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("--edges", default="0,5,10,15,20,30,40,60", help="segment bounds")
    parser.add_argument("--drop-first", type=int, default=0)
    args = parser.parse_args()
    edges = [int(x) for x in args.edges.split(",")]
    rows, dropped, directions = [], [], []
    for _name, truth, estimates in _trials(args.results):
        for estimate in estimates:
            rows.append(_segment_ratios(truth, estimate, edges))
            directions.append(_step_direction_error_deg(truth, estimate))
            if args.drop_first:
                k = args.drop_first
                full = absolute_trajectory_error(truth, estimate).translation.rmse
                later = absolute_trajectory_error(truth.subset(range(k, len(truth))), estimate)
                dropped.append((full, later.translation.rmse))
    if not rows:
        raise SystemExit(f"{args.results}: no trials with ground truth found")
    ratios = np.array(rows)
    quartiles = np.nanpercentile(ratios, [25, 50, 75], axis=0)
    segments = [f"{a}-{b}" for a, b in itertools.pairwise(edges)]
    summary = {
        "trials": len(rows),
        "segments": segments,
        "median": quartiles[1].round(3).tolist(),
        "q25": quartiles[0].round(3).tolist(),
        "q75": quartiles[2].round(3).tolist(),
        "step_direction_error_deg_median": round(float(np.median(directions)), 1),
    }
    if dropped:
        full, later = np.array(dropped).mean(axis=0)
        summary["mean_ate_m"] = round(float(full), 3)
        summary[f"mean_ate_without_first_{args.drop_first}_m"] = round(float(later), 3)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
