"""Benchmark evaluation in two phases: runs (one TUM trajectory per sequence and trial),
then scoring, which reads only the files of the results folder.

Layout of a results folder::

    RESULTS/eval_config.json
    RESULTS/<sequence>/groundtruth.txt        the reader's ground truth (TUM, camera-to-world)
    RESULTS/<sequence>/trial_<k>.txt          the estimate of trial k (TUM)
    RESULTS/<sequence>/trial_<k>.json         frames, seconds, status of trial k
    RESULTS/results.json, results.md, results.csv, <sequence>.png

A run that finished (its ``.json`` exists) is not redone, so an interrupted evaluation
resumes. Trials differ only by the odometry's seed (the random initial inverse depths and,
with random patches, the patch centres). A run that crashes, produces non-finite poses, or
poses fewer than ``min_posed_fraction`` of its frames is a failure (×): it is reported,
never dropped.
"""

from __future__ import annotations

import json
import math
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from salientvo.data.folder import FramePreparer
from salientvo.data.sequence import ImageSequence
from salientvo.geometry.align import AlignmentError
from salientvo.geometry.metrics import (
    AssociationError,
    absolute_trajectory_error,
    relative_pose_error,
)
from salientvo.geometry.trajectory import Trajectory, TUMWriter, atomic_write_text
from salientvo.vo.config import PRESETS
from salientvo.vo.factory import PRESET_NETWORKS, build_odometry

CONFIG_FILE = "eval_config.json"


@dataclass(frozen=True)
class EvalConfig:
    preset: str = "cpu"
    weights: str | None = None
    trials: int = 1
    stride: int = 1
    seed: int = 0
    device: str = "cpu"
    #: association tolerance between estimate and ground truth (seconds)
    max_diff: float = 0.02
    #: a run that poses fewer of its frames than this is a failure
    min_posed_fraction: float = 0.9


@dataclass(frozen=True)
class RunRecord:
    frames: int
    seconds: float
    status: str  # "ok" or "crashed: …"


def _trial_paths(folder: Path, trial: int) -> tuple[Path, Path]:
    return folder / f"trial_{trial}.txt", folder / f"trial_{trial}.json"


def run_sequence(seq: ImageSequence, config: EvalConfig, trial: int, folder: Path) -> RunRecord:
    """Track one sequence (every ``stride``-th frame) and write its trajectory."""
    traj_path, record_path = _trial_paths(folder, trial)
    vo_config = replace(PRESETS[config.preset], seed=config.seed + trial)
    writer = TUMWriter(traj_path)
    tic = time.perf_counter()
    frames = 0
    try:
        setup = build_odometry(
            vo_config,
            config.weights,
            device=config.device,
            network_if_random=PRESET_NETWORKS[config.preset],
            on_final_pose=lambda _f, t, pose: writer.append(t, pose),
        )
        prepare = FramePreparer(seq.calibration)
        K = torch.tensor(seq.calibration.intrinsics)
        for index in range(0, len(seq), config.stride):
            image = prepare(seq.image(index), str(seq.image_paths[index]))
            setup.odometry.track(
                torch.from_numpy(image).permute(2, 0, 1).contiguous(),
                float(seq.timestamps[index]),
                K,
            )
            frames += 1
        writer.finish(setup.odometry.finish())
        status = "ok"
    except Exception as exc:  # a crashing run is a result (×), not the end of the evaluation
        writer.close()
        status = f"crashed: {type(exc).__name__}: {exc}"
        traceback.print_exc()
    record = RunRecord(frames=frames, seconds=time.perf_counter() - tic, status=status)
    atomic_write_text(record_path, json.dumps(asdict(record), indent=2) + "\n")
    return record


def run_benchmark(
    sequences: list[ImageSequence],
    config: EvalConfig,
    out: Path,
    on_run: Callable[[str, int, RunRecord | None], None] | None = None,
) -> None:
    """Phase 1: every (sequence, trial) run not done yet; ``on_run`` hears of each."""
    out.mkdir(parents=True, exist_ok=True)
    config_path = out / CONFIG_FILE
    text = json.dumps(asdict(config), indent=2, sort_keys=True) + "\n"
    if config_path.is_file() and config_path.read_text() != text:
        raise FileExistsError(f"{out} holds results of another configuration; choose another --out")
    atomic_write_text(config_path, text)
    for seq in sequences:
        if seq.ground_truth is None:
            raise ValueError(f"sequence {seq.name} has no ground truth to score against")
        folder = out / seq.name
        folder.mkdir(exist_ok=True)
        seq.ground_truth.save_tum(folder / "groundtruth.txt")
        for trial in range(config.trials):
            if _trial_paths(folder, trial)[1].is_file():
                if on_run is not None:
                    on_run(seq.name, trial, None)  # already done
                continue
            record = run_sequence(seq, config, trial, folder)
            if on_run is not None:
                on_run(seq.name, trial, record)


# ---------------------------------------------------------------------------- scoring


@dataclass(frozen=True)
class TrialScore:
    trial: int
    status: str  # "ok", or why it failed
    ate_m: float | None
    rpe_translation_m: float | None
    posed_fraction: float
    ms_per_frame: float | None


def _score_trial(
    gt: Trajectory, folder: Path, trial: int, config: EvalConfig, frames_in_sequence: int
) -> TrialScore:
    traj_path, record_path = _trial_paths(folder, trial)
    record = json.loads(record_path.read_text())
    ms = 1000.0 * record["seconds"] / max(record["frames"], 1)
    if record["status"] != "ok":
        return TrialScore(trial, record["status"], None, None, 0.0, ms)
    est = Trajectory.load_tum(traj_path)
    expected = math.ceil(frames_in_sequence / config.stride)
    posed = len(est) / max(expected, 1)
    if not bool(torch.isfinite(est.T_world_cam.data).all()):
        return TrialScore(trial, "non-finite poses", None, None, posed, ms)
    if posed < config.min_posed_fraction:
        return TrialScore(trial, f"posed only {posed:.0%} of the frames", None, None, posed, ms)
    try:
        ate = absolute_trajectory_error(gt, est, "sim3", max_diff=config.max_diff)
        rpe = relative_pose_error(gt, est, align="sim3", max_diff=config.max_diff)
    except (AlignmentError, AssociationError) as exc:
        return TrialScore(trial, f"cannot score: {exc}", None, None, posed, ms)
    return TrialScore(trial, "ok", ate.translation.rmse, rpe.translation.rmse, posed, ms)


@dataclass(frozen=True)
class SequenceScore:
    sequence: str
    trials: list[TrialScore]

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


def score_results(
    out: Path, frames_per_sequence: dict[str, int] | None = None
) -> list[SequenceScore]:
    """Phase 2: score every run in a results folder and write the tables and plots."""
    config = EvalConfig(**json.loads((out / CONFIG_FILE).read_text()))
    scores = []
    for folder in sorted(p for p in out.iterdir() if (p / "groundtruth.txt").is_file()):
        gt = Trajectory.load_tum(folder / "groundtruth.txt")
        trials = sorted(int(p.stem.split("_")[1]) for p in folder.glob("trial_*.json"))
        frames = (frames_per_sequence or {}).get(folder.name)
        if frames is None:
            records = [json.loads(_trial_paths(folder, t)[1].read_text()) for t in trials]
            frames = max((r["frames"] for r in records), default=0) * config.stride
        scores.append(
            SequenceScore(
                folder.name, [_score_trial(gt, folder, t, config, frames) for t in trials]
            )
        )
        _plot(folder, gt, scores[-1], config, out / f"{folder.name}.png")
    _write_tables(out, scores, config)
    return scores


def _plot(
    folder: Path, gt: Trajectory, score: SequenceScore, config: EvalConfig, path: Path
) -> None:
    ok = score.ok()
    if not ok:
        return
    from salientvo.viz.plots import plot_trajectory

    median = sorted(ok, key=lambda t: t.ate_m)[len(ok) // 2]
    est = Trajectory.load_tum(_trial_paths(folder, median.trial)[0])
    ate = absolute_trajectory_error(gt, est, "sim3", max_diff=config.max_diff)
    aligned = Trajectory(est.timestamps, ate.alignment.transform_se3(est.T_world_cam))
    plot_trajectory(
        aligned, path, reference=gt, title=f"{score.sequence}: ATE {median.ate_m:.3f} m (Sim3)"
    )


def _cell(value: float | None, digits: int = 3) -> str:
    return "×" if value is None else f"{value:.{digits}f}"


def _write_tables(out: Path, scores: list[SequenceScore], config: EvalConfig) -> None:
    rows = []
    for s in scores:
        ok = s.ok()
        rows.append(
            {
                "sequence": s.sequence,
                "ate_mean_m": s.ate_mean,
                "ate_median_m": s.ate_median,
                "rpe_m": float(np.mean([t.rpe_translation_m for t in ok])) if ok else None,
                "trials_ok": f"{len(ok)}/{len(s.trials)}",
                "posed": float(np.mean([t.posed_fraction for t in s.trials])),
                "ms_per_frame": float(
                    np.mean([t.ms_per_frame for t in s.trials if t.ms_per_frame is not None])
                ),
                "failures": [t.status for t in s.trials if t.status != "ok"],
            }
        )
    data = {
        "config": asdict(config),
        "sequences": rows,
        "trials": {s.sequence: [asdict(t) for t in s.trials] for s in scores},
    }
    atomic_write_text(out / "results.json", json.dumps(data, indent=2) + "\n")
    header = "| sequence | ATE mean (m) | ATE median (m) | RPE (m) | trials ok | posed | ms/frame |"
    lines = [header, "|---|---|---|---|---|---|---|"]
    csv = ["sequence,ate_mean_m,ate_median_m,rpe_m,trials_ok,posed,ms_per_frame"]
    for r in rows:
        cells = [
            _cell(r["ate_mean_m"]),
            _cell(r["ate_median_m"]),
            _cell(r["rpe_m"]),
            r["trials_ok"],
            f"{r['posed']:.0%}",
            f"{r['ms_per_frame']:.0f}",
        ]
        lines.append(f"| {r['sequence']} | " + " | ".join(cells) + " |")
        csv.append(",".join([r["sequence"], *[c if c != "×" else "" for c in cells]]))
    note = (
        f"\nATE: RMSE after Sim(3) alignment (evo's definition), mean and median over "
        f"{config.trials} trial(s); × marks a failed run (crash, non-finite poses, or fewer "
        f"than {config.min_posed_fraction:.0%} of the frames posed).\n"
    )
    atomic_write_text(out / "results.md", "\n".join(lines) + "\n" + note)
    atomic_write_text(out / "results.csv", "\n".join(csv) + "\n")
