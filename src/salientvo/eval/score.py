"""Phase 2 of an evaluation: the scores of the runs, from the files of the results folder
alone (its layout: :mod:`salientvo.eval.config`; the tables and plots:
:mod:`salientvo.eval.report`).

A run that crashed, produced non-finite poses, or posed fewer than ``min_posed_fraction``
of its frames is a failure (×): it is reported, never dropped. Every method is scored by
the same code. An estimate whose positions all coincide (the constant pose, or an
odometry that never moves) has no Sim(3) alignment in the usual sense (evo returns NaN):
its least-squares limit is scale 0 with every position mapped onto the ground truth's
centroid, so its ATE is the RMS spread of the ground truth about that centroid. That is
an upper bound of the Sim(3) ATE of *any* estimate on the same frames, which makes the
constant pose the floor a method must beat; such rows are marked ‡. Its RPE compares the
ground truth's relative motions with no motion (alignment cannot change identity
relative poses). Ground truth of positions only (OIVIO's laser tracker) has no RPE (–).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
import torch

from salientvo.data.sequence import GroundTruthKind
from salientvo.eval.config import GROUND_TRUTH_FILE, SEQUENCE_FILE, EvalConfig, trial_paths
from salientvo.geometry.align import Alignment, AlignmentError
from salientvo.geometry.lie import SE3
from salientvo.geometry.metrics import (
    AssociationError,
    absolute_trajectory_error,
    associate,
    relative_pose_error,
)
from salientvo.geometry.trajectory import Trajectory

#: estimate positions whose variance is at most this coincide (as the alignment decides)
COINCIDENT_VARIANCE = torch.finfo(torch.float64).eps


class TrialAlignment(StrEnum):
    """How a trial was aligned to the ground truth for its score."""

    SIM3 = "sim3"
    #: the least-squares limit for coincident estimate positions (scale 0)
    COINCIDENT_LIMIT = "coincident-limit"


@dataclass(frozen=True)
class TrialScore:
    trial: int
    status: str  # "ok", or why it failed
    ate_m: float | None
    rpe_translation_m: float | None
    posed_fraction: float
    ms_per_frame: float | None
    alignment: TrialAlignment = TrialAlignment.SIM3


def _coincident(gt: Trajectory, est: Trajectory, max_diff: float) -> bool:
    """Whether the estimate's positions matched with the ground truth all coincide."""
    matched = est.positions[associate(gt, est, max_diff).estimate_index].to(torch.float64)
    spread = matched - matched.mean(0)
    return float((spread * spread).sum(-1).mean()) <= COINCIDENT_VARIANCE


def _coincident_limit_ate(gt: Trajectory, est: Trajectory, max_diff: float) -> float:
    """Sim(3) ATE of coincident estimate positions: the RMS spread of the matched ground
    truth about its centroid (least-squares scale 0, translation onto the centroid)."""
    matched = gt.positions[associate(gt, est, max_diff).reference_index].to(torch.float64)
    spread = matched - matched.mean(0)
    return float((spread * spread).sum(-1).mean().sqrt())


@dataclass(frozen=True)
class TrajectoryErrors:
    ate_m: float
    #: None: not computed (ground truth of positions only)
    rpe_translation_m: float | None
    alignment: TrialAlignment


def trajectory_errors(
    gt: Trajectory, est: Trajectory, max_diff: float, with_rpe: bool
) -> TrajectoryErrors:
    """ATE and RPE (m) of an estimate after Sim(3) alignment, and the alignment used."""
    if _coincident(gt, est, max_diff):
        ate = _coincident_limit_ate(gt, est, max_diff)
        align, alignment = Alignment.NONE, TrialAlignment.COINCIDENT_LIMIT
    else:
        result = absolute_trajectory_error(gt, est, Alignment.SIM3, max_diff=max_diff)
        ate, align, alignment = result.translation.rmse, Alignment.SIM3, TrialAlignment.SIM3
    rpe = None
    if with_rpe:
        rpe = relative_pose_error(gt, est, align=align, max_diff=max_diff).translation.rmse
    return TrajectoryErrors(ate, rpe, alignment)


def aligned_estimate(gt: Trajectory, est: Trajectory, max_diff: float) -> Trajectory:
    """The estimate after the alignment its score used (coincident: onto the centroid)."""
    if _coincident(gt, est, max_diff):
        matched = gt.positions[associate(gt, est, max_diff).reference_index]
        data = est.T_world_cam.data.clone()
        data[:, :3] = matched.mean(0).to(data.dtype)
        return Trajectory(est.timestamps, SE3(data))
    ate = absolute_trajectory_error(gt, est, Alignment.SIM3, max_diff=max_diff)
    return Trajectory(est.timestamps, ate.alignment.transform_se3(est.T_world_cam))


def _score_trial(
    gt: Trajectory,
    folder: Path,
    trial: int,
    config: EvalConfig,
    frames_in_sequence: int,
    kind: GroundTruthKind = GroundTruthKind.POSES,
) -> TrialScore:
    paths = trial_paths(folder, trial)
    record = json.loads(paths.record.read_text())
    ms = 1000.0 * record["seconds"] / max(record["frames"], 1)
    if record["status"] != "ok":
        return TrialScore(trial, record["status"], None, None, 0.0, ms)
    est = Trajectory.load_tum(paths.trajectory)
    expected = math.ceil(frames_in_sequence / config.stride)
    posed = len(est) / max(expected, 1)
    if not bool(torch.isfinite(est.T_world_cam.data).all()):
        return TrialScore(trial, "non-finite poses", None, None, posed, ms)
    if posed < config.min_posed_fraction:
        return TrialScore(trial, f"posed only {posed:.0%} of the frames", None, None, posed, ms)
    try:
        errors = trajectory_errors(gt, est, config.max_diff, with_rpe=kind is GroundTruthKind.POSES)
    except (AlignmentError, AssociationError) as exc:
        return TrialScore(trial, f"cannot score: {exc}", None, None, posed, ms)
    return TrialScore(
        trial, "ok", errors.ate_m, errors.rpe_translation_m, posed, ms, errors.alignment
    )


@dataclass(frozen=True)
class SequenceScore:
    sequence: str
    trials: list[TrialScore]
    #: what the sequence's ground truth measures (positions only: no RPE)
    ground_truth: GroundTruthKind = GroundTruthKind.POSES

    def ok(self) -> list[TrialScore]:
        return [t for t in self.trials if t.status == "ok"]

    @property
    def ate_mean(self) -> float | None:
        ok = self.ok()
        return float(np.mean([t.ate_m for t in ok])) if ok and len(ok) == len(self.trials) else None

    @property
    def ate_median(self) -> float | None:
        ok = self.ok()
        return (
            float(np.median([t.ate_m for t in ok])) if ok and len(ok) == len(self.trials) else None
        )


def _sequence_info(folder: Path) -> dict[str, Any]:
    path = folder / SEQUENCE_FILE
    return json.loads(path.read_text()) if path.is_file() else {}


def score_results(
    out: Path, frames_per_sequence: dict[str, int] | None = None
) -> list[SequenceScore]:
    """Phase 2: score every run in a results folder (reads its files, writes none; the
    tables and plots: :func:`salientvo.eval.report.score_and_report`)."""
    config = EvalConfig.load(out)
    scores = []
    for folder in sorted(p for p in out.iterdir() if (p / GROUND_TRUTH_FILE).is_file()):
        gt = Trajectory.load_tum(folder / GROUND_TRUTH_FILE)
        trials = sorted(int(p.stem.split("_")[1]) for p in folder.glob("trial_*.json"))
        info = _sequence_info(folder)
        kind = GroundTruthKind(info.get("ground_truth", GroundTruthKind.POSES))
        frames = (frames_per_sequence or {}).get(folder.name, info.get("frames"))
        if frames is None:
            records = [json.loads(trial_paths(folder, t).record.read_text()) for t in trials]
            frames = max((r["frames"] for r in records), default=0) * config.stride
        scores.append(
            SequenceScore(
                folder.name,
                [_score_trial(gt, folder, t, config, frames, kind) for t in trials],
                kind,
            )
        )
    return scores
