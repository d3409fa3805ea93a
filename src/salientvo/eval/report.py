"""The report of an evaluation: results.json, results.md, results.csv and one plot per
sequence, written into the results folder from the scores (:mod:`salientvo.eval.score`).

Tables: ATE mean and median over the trials, RPE, trials ok, frames posed, runtime; ×
marks a failed run, ‡ an ATE at the coincident-position limit, – no RPE (ground truth of
positions only).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from salientvo.data.sequence import GroundTruthKind
from salientvo.eval.config import GROUND_TRUTH_FILE, EvalConfig, trial_paths
from salientvo.eval.score import SequenceScore, TrialAlignment, aligned_estimate, score_results
from salientvo.geometry.trajectory import Trajectory, atomic_write_text

LIMIT_MARK = "‡"
NOT_APPLICABLE = "–"
#: runtimes below this many milliseconds get one decimal in the tables
MS_DECIMAL_BELOW = 10.0


def score_and_report(
    out: Path, frames_per_sequence: dict[str, int] | None = None
) -> list[SequenceScore]:
    """Phase 2: score every run in a results folder and write the tables and plots."""
    scores = score_results(out, frames_per_sequence)
    write_report(out, EvalConfig.load(out), scores)
    return scores


def write_report(out: Path, config: EvalConfig, scores: list[SequenceScore]) -> None:
    """The plot of every sequence with a successful trial, and the tables."""
    for score in scores:
        _plot(out / score.sequence, score, config, out / f"{score.sequence}.png")
    _write_tables(out, scores, config)


def _plot(folder: Path, score: SequenceScore, config: EvalConfig, path: Path) -> None:
    ok = score.ok()
    if not ok:
        return
    from salientvo.viz.plots import plot_trajectory

    gt = Trajectory.load_tum(folder / GROUND_TRUTH_FILE)
    median = sorted(ok, key=lambda t: t.ate_m)[len(ok) // 2]
    est = Trajectory.load_tum(trial_paths(folder, median.trial).trajectory)
    aligned = aligned_estimate(gt, est, config.max_diff)
    mark = LIMIT_MARK if median.alignment is TrialAlignment.COINCIDENT_LIMIT else ""
    plot_trajectory(
        aligned,
        path,
        reference=gt,
        title=f"{score.sequence} ({config.method}): ATE {median.ate_m:.3f} m{mark} (Sim3)",
    )


def _cell(value: float | None, digits: int = 3) -> str:
    return "×" if value is None else f"{value:.{digits}f}"


def _ms_cell(ms: float) -> str:
    return f"{ms:.1f}" if ms < MS_DECIMAL_BELOW else f"{ms:.0f}"


@dataclass(frozen=True)
class SequenceRow:
    """A sequence's line of the tables (and, in this order, of results.json's
    ``sequences``)."""

    sequence: str
    ate_mean_m: float | None
    ate_median_m: float | None
    rpe_m: float | None
    trials_ok: str  # "ok/all"
    posed: float
    ms_per_frame: float  # NaN: no trial has a runtime
    ground_truth: GroundTruthKind
    #: whether a successful trial's ATE is the coincident-position limit (‡)
    coincident_limit: bool
    failures: list[str]


def _row(s: SequenceScore) -> SequenceRow:
    ok = s.ok()
    rpes = [t.rpe_translation_m for t in ok]
    has_rpe = s.ground_truth is GroundTruthKind.POSES and bool(ok) and None not in rpes
    times = [t.ms_per_frame for t in s.trials if t.ms_per_frame is not None]
    return SequenceRow(
        sequence=s.sequence,
        ate_mean_m=s.ate_mean,
        ate_median_m=s.ate_median,
        rpe_m=float(np.mean(rpes)) if has_rpe else None,
        trials_ok=f"{len(ok)}/{len(s.trials)}",
        posed=float(np.mean([t.posed_fraction for t in s.trials])),
        ms_per_frame=float(np.mean(times)) if times else float("nan"),
        ground_truth=s.ground_truth,
        coincident_limit=any(t.alignment is TrialAlignment.COINCIDENT_LIMIT for t in ok),
        failures=[t.status for t in s.trials if t.status != "ok"],
    )


def _cells(r: SequenceRow) -> list[str]:
    mark = LIMIT_MARK if r.coincident_limit else ""
    ate = [_cell(r.ate_mean_m), _cell(r.ate_median_m)]
    ate = [c + mark if c != "×" else c for c in ate]
    positions_only = r.ground_truth is GroundTruthKind.POSITIONS
    rpe = NOT_APPLICABLE if positions_only else _cell(r.rpe_m)
    return [*ate, rpe, r.trials_ok, f"{r.posed:.0%}", _ms_cell(r.ms_per_frame)]


def _note(config: EvalConfig, rows: list[SequenceRow]) -> str:
    split = f", split {config.split}" if config.split else ""
    lines = [
        f"Method {config.method}{split}. ATE: RMSE after Sim(3) alignment (evo's definition), "
        f"mean and median over {config.trials} trial(s); × marks a failed run (crash, "
        f"non-finite poses, or fewer than {config.min_posed_fraction:.0%} of the frames posed)."
    ]
    if any(r.coincident_limit for r in rows):
        lines.append(
            f"{LIMIT_MARK} in at least one trial the estimated positions all coincide (e.g. the "
            "constant-pose baseline): there the least-squares Sim(3) scale is 0 and the ATE is "
            "the ground truth's RMS spread about its centroid, an upper bound of any estimate's "
            "Sim(3) ATE on these frames (per-trial values in results.json)."
        )
    if any(r.ground_truth is GroundTruthKind.POSITIONS for r in rows):
        lines.append(f"{NOT_APPLICABLE} no RPE: the ground truth has positions only.")
    return "\n" + "\n\n".join(lines) + "\n"


def _write_tables(out: Path, scores: list[SequenceScore], config: EvalConfig) -> None:
    rows = [_row(s) for s in scores]
    data = {
        "config": asdict(config),
        "sequences": [asdict(r) for r in rows],
        "trials": {s.sequence: [asdict(t) for t in s.trials] for s in scores},
    }
    atomic_write_text(out / "results.json", json.dumps(data, indent=2) + "\n")
    header = "| sequence | ATE mean (m) | ATE median (m) | RPE (m) | trials ok | posed | ms/frame |"
    lines = [header, "|---|---|---|---|---|---|---|"]
    csv = ["sequence,ate_mean_m,ate_median_m,rpe_m,trials_ok,posed,ms_per_frame"]
    plain = str.maketrans("", "", LIMIT_MARK)
    for r in rows:
        cells = _cells(r)
        lines.append(f"| {r.sequence} | " + " | ".join(cells) + " |")
        values = [c.translate(plain) for c in cells]
        csv.append(
            ",".join([r.sequence, *[v if v not in ("×", NOT_APPLICABLE) else "" for v in values]])
        )
    atomic_write_text(out / "results.md", "\n".join(lines) + "\n" + _note(config, rows))
    atomic_write_text(out / "results.csv", "\n".join(csv) + "\n")
