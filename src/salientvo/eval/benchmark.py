"""Benchmark evaluation in two phases: runs (one TUM trajectory per sequence and trial),
then scoring, which reads only the files of the results folder.

Layout of a results folder::

    RESULTS/eval_config.json                  the settings, and the resolved odometry settings
    RESULTS/<sequence>/groundtruth.txt        the reader's ground truth (TUM, camera-to-world)
    RESULTS/<sequence>/sequence.json          frames in the sequence, kind of ground truth
    RESULTS/<sequence>/trial_<k>.txt          the estimate of trial k (TUM)
    RESULTS/<sequence>/trial_<k>.json         frames, seconds, status of trial k
    RESULTS/results.json, results.md, results.csv, <sequence>.png

A run that finished (its ``.json`` exists) is not redone, so an interrupted evaluation
resumes. Trials differ only by the odometry's seed (the random initial inverse depths and,
with random patches, the patch centres). A run that crashes, produces non-finite poses, or
poses fewer than ``min_posed_fraction`` of its frames is a failure (×): it is reported,
never dropped.

Methods: ``odometry`` (the default), and ``constant-pose``, a trivial baseline that puts
every frame at the identity (reads no image; trials are identical). Both are scored by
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
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
import torch

from salientvo.data.folder import FramePreparer
from salientvo.data.sequence import GroundTruthKind, ImageSequence
from salientvo.data.transform import ResizeCrop
from salientvo.geometry.align import AlignmentError
from salientvo.geometry.lie import SE3
from salientvo.geometry.metrics import (
    AssociationError,
    absolute_trajectory_error,
    associate,
    relative_pose_error,
)
from salientvo.geometry.trajectory import Trajectory, TUMWriter, atomic_write_text
from salientvo.nn.precision import Precision, check_precision
from salientvo.vo.config import PRESETS, PatchSelectionMode, VOConfig
from salientvo.vo.factory import PRESET_NETWORKS, build_odometry

CONFIG_FILE = "eval_config.json"
SEQUENCE_FILE = "sequence.json"
#: the key of eval_config.json holding the derived settings (for reading, not for resuming)
RESOLVED_KEY = "resolved"
#: estimate positions whose variance is at most this coincide (as the alignment decides)
COINCIDENT_VARIANCE = torch.finfo(torch.float64).eps
#: how a trial was aligned: Sim(3), or the limit for coincident estimate positions
SIM3 = "sim3"
COINCIDENT_LIMIT = "coincident-limit"
LIMIT_MARK = "‡"
NOT_APPLICABLE = "–"


class Method(StrEnum):
    #: the online odometry (a weights file, or a seeded random network)
    ODOMETRY = "odometry"
    #: a trivial baseline: every frame at the identity pose
    CONSTANT_POSE = "constant-pose"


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
    method: str = Method.ODOMETRY.value
    #: the split whose protocol set the settings below (None: none)
    split: str | None = None
    dataset: str | None = None
    #: (width, height) the undistorted frames are resized to, and (x, y) cropped per side
    resize: tuple[int, int] | None = None
    crop: tuple[int, int] = (0, 0)
    #: odometry settings replacing the preset's (None: the preset's)
    nms_radius: int | None = None
    #: patch selection at inference ("salient" or "random"; None: the preset's)
    selection: str | None = None
    removal_window: int | None = None
    #: frames a patch gets edges to, and the BA's image margin (None: the preset's)
    patch_lifetime: int | None = None
    image_margin_px: float | None = None
    #: the motion model's damping factors (None: the preset's)
    translation_damping: float | None = None
    rotation_damping: float | None = None
    #: EuRoC: camera ground truth (T_BS applied) or, as DPVO, the body's
    camera_ground_truth: bool = True
    #: the network's arithmetic (a :class:`Precision` value)
    precision: str = Precision.FLOAT32.value

    def __post_init__(self) -> None:
        Method(self.method)  # raises ValueError for an unknown method
        check_precision(Precision(self.precision), torch.device(self.device))
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}")
        if self.trials < 1 or self.stride < 1:
            raise ValueError("trials and stride must be positive")
        self.vo_config()  # the odometry overrides must make a valid configuration

    @property
    def frames(self) -> ResizeCrop:
        return ResizeCrop(self.resize, self.crop)

    def vo_config(self, trial: int = 0) -> VOConfig:
        """The preset with this configuration's overrides and the trial's seed."""
        overrides = {
            name: value
            for name, value in (
                ("nms_radius", self.nms_radius),
                (
                    "selection",
                    None if self.selection is None else PatchSelectionMode(self.selection),
                ),
                ("removal_window", self.removal_window),
                ("patch_lifetime", self.patch_lifetime),
                ("translation_damping", self.translation_damping),
                ("rotation_damping", self.rotation_damping),
            )
            if value is not None
        }
        preset = PRESETS[self.preset]
        if self.image_margin_px is not None:
            overrides["ba"] = replace(preset.ba, image_margin_px=self.image_margin_px)
        return replace(preset, seed=self.seed + trial, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """The settings and, under ``resolved``, the odometry settings they give."""
        data: dict[str, Any] = asdict(self)
        vo = asdict(self.vo_config()) if self.method == Method.ODOMETRY else None
        data[RESOLVED_KEY] = {"vo_config_trial_0": vo, "frames": asdict(self.frames)}
        return data

    @staticmethod
    def from_dict(data: dict[str, Any]) -> EvalConfig:
        """Read :meth:`to_dict`'s output (or an older file: missing fields get defaults)."""
        known = {f.name for f in fields(EvalConfig)}
        values = {k: v for k, v in data.items() if k in known}
        for key in ("resize", "crop"):
            if isinstance(values.get(key), list):
                values[key] = tuple(values[key])
        return EvalConfig(**values)

    @staticmethod
    def load(out: Path) -> EvalConfig:
        return EvalConfig.from_dict(json.loads((out / CONFIG_FILE).read_text()))


@dataclass(frozen=True)
class RunRecord:
    frames: int
    seconds: float
    status: str  # "ok" or "crashed: …"


def _trial_paths(folder: Path, trial: int) -> tuple[Path, Path]:
    return folder / f"trial_{trial}.txt", folder / f"trial_{trial}.json"


def _frame_indices(seq: ImageSequence, stride: int) -> range:
    return range(0, len(seq), stride)


def _track(seq: ImageSequence, config: EvalConfig, trial: int, writer: TUMWriter) -> int:
    """Run the odometry over every ``stride``-th frame; the number of frames tracked."""
    setup = build_odometry(
        config.vo_config(trial),
        config.weights,
        device=config.device,
        network_if_random=PRESET_NETWORKS[config.preset],
        on_final_pose=lambda _f, t, pose: writer.append(t, pose),
        precision=Precision(config.precision),
    )
    prepare = FramePreparer(seq.calibration)
    transform = config.frames
    K: torch.Tensor | None = None
    frames = 0
    for index in _frame_indices(seq, config.stride):
        undistorted = prepare(seq.image(index), str(seq.image_paths[index]))
        if K is None:
            h, w = undistorted.shape[:2]
            K = torch.tensor(transform.intrinsics(seq.calibration.intrinsics, w, h))
        image = transform(undistorted)
        setup.odometry.track(
            torch.from_numpy(image).permute(2, 0, 1).contiguous(), float(seq.timestamps[index]), K
        )
        frames += 1
    writer.finish(setup.odometry.finish())
    return frames


def _constant_pose(seq: ImageSequence, config: EvalConfig, writer: TUMWriter) -> int:
    """The trivial baseline: every ``stride``-th frame at the identity pose."""
    stamps = torch.as_tensor(seq.timestamps[:: config.stride], dtype=torch.float64)
    writer.finish(Trajectory(stamps, SE3.identity(len(stamps), dtype=torch.float64)))
    return len(stamps)


def run_sequence(seq: ImageSequence, config: EvalConfig, trial: int, folder: Path) -> RunRecord:
    """Run the configured method on one sequence and write its trajectory and record."""
    traj_path, record_path = _trial_paths(folder, trial)
    writer = TUMWriter(traj_path)
    tic = time.perf_counter()
    frames = 0
    try:
        if config.method == Method.CONSTANT_POSE:
            frames = _constant_pose(seq, config, writer)
        else:
            frames = _track(seq, config, trial, writer)
        status = "ok"
    except Exception as exc:  # a crashing run is a result (×), not the end of the evaluation
        writer.close()
        status = f"crashed: {type(exc).__name__}: {exc}"
        traceback.print_exc()
    record = RunRecord(frames=frames, seconds=time.perf_counter() - tic, status=status)
    atomic_write_text(record_path, json.dumps(asdict(record), indent=2) + "\n")
    return record


def _same_configuration(stored: dict[str, Any], text: str) -> bool:
    """Whether a results folder's configuration file is this one's: the settings, and the
    odometry settings they resolved to (a preset changed by a new version of salientvo
    must not be resumed into old results; files without them are judged by the settings)."""
    current = json.loads(text)
    if EvalConfig.from_dict(stored) != EvalConfig.from_dict(current):
        return False
    return RESOLVED_KEY not in stored or stored[RESOLVED_KEY] == current[RESOLVED_KEY]


def run_benchmark(
    sequences: list[ImageSequence],
    config: EvalConfig,
    out: Path,
    on_run: Callable[[str, int, RunRecord | None], None] | None = None,
) -> None:
    """Phase 1: every (sequence, trial) run not done yet; ``on_run`` hears of each."""
    out.mkdir(parents=True, exist_ok=True)
    config_path = out / CONFIG_FILE
    text = json.dumps(config.to_dict(), indent=2, sort_keys=True) + "\n"
    if config_path.is_file() and not _same_configuration(json.loads(config_path.read_text()), text):
        raise FileExistsError(f"{out} holds results of another configuration; choose another --out")
    atomic_write_text(config_path, text)
    for seq in sequences:
        if seq.ground_truth is None:
            raise ValueError(f"sequence {seq.name} has no ground truth to score against")
        folder = out / seq.name
        folder.mkdir(exist_ok=True)
        seq.ground_truth.save_tum(folder / "groundtruth.txt")
        info = {"frames": len(seq), "ground_truth": str(seq.ground_truth_kind)}
        atomic_write_text(folder / SEQUENCE_FILE, json.dumps(info, indent=2) + "\n")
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
    #: SIM3, or COINCIDENT_LIMIT for an estimate whose positions coincide
    alignment: str = SIM3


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


def _errors(
    gt: Trajectory, est: Trajectory, max_diff: float, with_rpe: bool
) -> tuple[float, float | None, str]:
    """ATE and RPE (m) of an estimate after Sim(3) alignment, and the alignment used."""
    if _coincident(gt, est, max_diff):
        ate, align, alignment = _coincident_limit_ate(gt, est, max_diff), "none", COINCIDENT_LIMIT
    else:
        result = absolute_trajectory_error(gt, est, "sim3", max_diff=max_diff)
        ate, align, alignment = result.translation.rmse, "sim3", SIM3
    rpe = None
    if with_rpe:
        rpe = relative_pose_error(gt, est, align=align, max_diff=max_diff).translation.rmse
    return ate, rpe, alignment


def _score_trial(
    gt: Trajectory,
    folder: Path,
    trial: int,
    config: EvalConfig,
    frames_in_sequence: int,
    kind: GroundTruthKind = GroundTruthKind.POSES,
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
        ate, rpe, alignment = _errors(
            gt, est, config.max_diff, with_rpe=kind is GroundTruthKind.POSES
        )
    except (AlignmentError, AssociationError) as exc:
        return TrialScore(trial, f"cannot score: {exc}", None, None, posed, ms)
    return TrialScore(trial, "ok", ate, rpe, posed, ms, alignment)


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


def _sequence_info(folder: Path) -> dict[str, Any]:
    path = folder / SEQUENCE_FILE
    return json.loads(path.read_text()) if path.is_file() else {}


def score_results(
    out: Path, frames_per_sequence: dict[str, int] | None = None
) -> list[SequenceScore]:
    """Phase 2: score every run in a results folder and write the tables and plots."""
    config = EvalConfig.load(out)
    scores = []
    kinds = {}
    for folder in sorted(p for p in out.iterdir() if (p / "groundtruth.txt").is_file()):
        gt = Trajectory.load_tum(folder / "groundtruth.txt")
        trials = sorted(int(p.stem.split("_")[1]) for p in folder.glob("trial_*.json"))
        info = _sequence_info(folder)
        kind = GroundTruthKind(info.get("ground_truth", GroundTruthKind.POSES))
        kinds[folder.name] = kind
        frames = (frames_per_sequence or {}).get(folder.name, info.get("frames"))
        if frames is None:
            records = [json.loads(_trial_paths(folder, t)[1].read_text()) for t in trials]
            frames = max((r["frames"] for r in records), default=0) * config.stride
        scores.append(
            SequenceScore(
                folder.name,
                [_score_trial(gt, folder, t, config, frames, kind) for t in trials],
            )
        )
        _plot(folder, gt, scores[-1], config, out / f"{folder.name}.png")
    _write_tables(out, scores, config, kinds)
    return scores


def _aligned_estimate(gt: Trajectory, est: Trajectory, max_diff: float) -> Trajectory:
    """The estimate after the alignment its score used (coincident: onto the centroid)."""
    if _coincident(gt, est, max_diff):
        matched = gt.positions[associate(gt, est, max_diff).reference_index]
        data = est.T_world_cam.data.clone()
        data[:, :3] = matched.mean(0).to(data.dtype)
        return Trajectory(est.timestamps, SE3(data))
    ate = absolute_trajectory_error(gt, est, "sim3", max_diff=max_diff)
    return Trajectory(est.timestamps, ate.alignment.transform_se3(est.T_world_cam))


def _plot(
    folder: Path, gt: Trajectory, score: SequenceScore, config: EvalConfig, path: Path
) -> None:
    ok = score.ok()
    if not ok:
        return
    from salientvo.viz.plots import plot_trajectory

    median = sorted(ok, key=lambda t: t.ate_m)[len(ok) // 2]
    est = Trajectory.load_tum(_trial_paths(folder, median.trial)[0])
    aligned = _aligned_estimate(gt, est, config.max_diff)
    mark = LIMIT_MARK if median.alignment == COINCIDENT_LIMIT else ""
    plot_trajectory(
        aligned,
        path,
        reference=gt,
        title=f"{score.sequence} ({config.method}): ATE {median.ate_m:.3f} m{mark} (Sim3)",
    )


def _cell(value: float | None, digits: int = 3) -> str:
    return "×" if value is None else f"{value:.{digits}f}"


#: runtimes below this many milliseconds get one decimal in the tables
MS_DECIMAL_BELOW = 10.0


def _ms_cell(ms: float) -> str:
    return f"{ms:.1f}" if ms < MS_DECIMAL_BELOW else f"{ms:.0f}"


def _row(s: SequenceScore, kind: GroundTruthKind) -> dict[str, Any]:
    ok = s.ok()
    rpes = [t.rpe_translation_m for t in ok]
    has_rpe = kind is GroundTruthKind.POSES and bool(ok) and None not in rpes
    times = [t.ms_per_frame for t in s.trials if t.ms_per_frame is not None]
    return {
        "sequence": s.sequence,
        "ate_mean_m": s.ate_mean,
        "ate_median_m": s.ate_median,
        "rpe_m": float(np.mean(rpes)) if has_rpe else None,
        "trials_ok": f"{len(ok)}/{len(s.trials)}",
        "posed": float(np.mean([t.posed_fraction for t in s.trials])),
        "ms_per_frame": float(np.mean(times)) if times else float("nan"),
        "ground_truth": str(kind),
        "coincident_limit": any(t.alignment == COINCIDENT_LIMIT for t in ok),
        "failures": [t.status for t in s.trials if t.status != "ok"],
    }


def _cells(r: dict[str, Any]) -> list[str]:
    mark = LIMIT_MARK if r["coincident_limit"] else ""
    ate = [_cell(r["ate_mean_m"]), _cell(r["ate_median_m"])]
    ate = [c + mark if c != "×" else c for c in ate]
    positions_only = r["ground_truth"] == GroundTruthKind.POSITIONS
    rpe = NOT_APPLICABLE if positions_only else _cell(r["rpe_m"])
    return [*ate, rpe, r["trials_ok"], f"{r['posed']:.0%}", _ms_cell(r["ms_per_frame"])]


def _note(config: EvalConfig, rows: list[dict[str, Any]]) -> str:
    split = f", split {config.split}" if config.split else ""
    lines = [
        f"Method {config.method}{split}. ATE: RMSE after Sim(3) alignment (evo's definition), "
        f"mean and median over {config.trials} trial(s); × marks a failed run (crash, "
        f"non-finite poses, or fewer than {config.min_posed_fraction:.0%} of the frames posed)."
    ]
    if any(r["coincident_limit"] for r in rows):
        lines.append(
            f"{LIMIT_MARK} in at least one trial the estimated positions all coincide (e.g. the "
            "constant-pose baseline): there the least-squares Sim(3) scale is 0 and the ATE is "
            "the ground truth's RMS spread about its centroid, an upper bound of any estimate's "
            "Sim(3) ATE on these frames (per-trial values in results.json)."
        )
    if any(r["ground_truth"] == GroundTruthKind.POSITIONS for r in rows):
        lines.append(f"{NOT_APPLICABLE} no RPE: the ground truth has positions only.")
    return "\n" + "\n\n".join(lines) + "\n"


def _write_tables(
    out: Path,
    scores: list[SequenceScore],
    config: EvalConfig,
    kinds: dict[str, GroundTruthKind] | None = None,
) -> None:
    kinds = kinds or {}
    rows = [_row(s, kinds.get(s.sequence, GroundTruthKind.POSES)) for s in scores]
    data = {
        "config": asdict(config),
        "sequences": rows,
        "trials": {s.sequence: [asdict(t) for t in s.trials] for s in scores},
    }
    atomic_write_text(out / "results.json", json.dumps(data, indent=2) + "\n")
    header = "| sequence | ATE mean (m) | ATE median (m) | RPE (m) | trials ok | posed | ms/frame |"
    lines = [header, "|---|---|---|---|---|---|---|"]
    csv = ["sequence,ate_mean_m,ate_median_m,rpe_m,trials_ok,posed,ms_per_frame"]
    plain = str.maketrans("", "", LIMIT_MARK)
    for r in rows:
        cells = _cells(r)
        lines.append(f"| {r['sequence']} | " + " | ".join(cells) + " |")
        values = [c.translate(plain) for c in cells]
        csv.append(
            ",".join(
                [r["sequence"], *[v if v not in ("×", NOT_APPLICABLE) else "" for v in values]]
            )
        )
    atomic_write_text(out / "results.md", "\n".join(lines) + "\n" + _note(config, rows))
    atomic_write_text(out / "results.csv", "\n".join(csv) + "\n")
