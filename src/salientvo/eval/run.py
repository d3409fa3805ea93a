"""Phase 1 of an evaluation: the runs, one TUM trajectory per sequence and trial, written
into a results folder (its layout: :mod:`salientvo.eval.config`).

A run that finished (its ``.json`` exists) is not redone, so an interrupted evaluation
resumes. Trials differ only by the odometry's seed (the random initial inverse depths and,
with random patches, the patch centres). A run that crashes is recorded as such (scoring
reports it as a failure, ×), never dropped.

Methods: ``odometry`` (the default); ``klt``, the same odometry with a classical front end
in the network's place (corners and Lucas-Kanade tracks, :mod:`salientvo.eval.klt`: what
the geometry does without the network); and ``constant-pose``, a trivial baseline that
puts every frame at the identity (reads no image; trials are identical).
"""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from salientvo.data.folder import FramePreparer
from salientvo.data.sequence import ImageSequence
from salientvo.data.transform import ResizeCrop
from salientvo.eval.config import (
    CONFIG_FILE,
    GROUND_TRUTH_FILE,
    RESOLVED_KEY,
    SEQUENCE_FILE,
    EvalConfig,
    Method,
    trial_paths,
)
from salientvo.eval.klt import KLTPredictor
from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory, TUMWriter, atomic_write_text
from salientvo.vo.factory import PRESET_NETWORKS, OdometrySetup, build_odometry
from salientvo.vo.odometry import TrackingStatus, VisualOdometry

#: seconds between progress bar refreshes
PROGRESS_INTERVAL_S = 1.0


@dataclass(frozen=True)
class RunRecord:
    frames: int
    seconds: float
    status: str  # "ok" or "crashed: …"
    #: frames the odometry marked lost (too little confident flow into them)
    lost_frames: int = 0
    #: times the graph was started again after lost frames
    restarts: int = 0


@dataclass
class _TrackCount:
    frames: int = 0
    lost_frames: int = 0
    restarts: int = 0

    def add(self, status: TrackingStatus) -> None:
        self.frames += 1
        self.lost_frames += status is TrackingStatus.LOST
        self.restarts += status is TrackingStatus.REINITIALISED


def _frame_indices(seq: ImageSequence, stride: int) -> range:
    return range(0, len(seq), stride)


def _odometry(config: EvalConfig, trial: int, writer: TUMWriter) -> OdometrySetup:
    """The odometry of the configured method: the network's, or the classical front end's."""
    vo_config = config.vo_config(trial)

    def on_final_pose(_frame: int, timestamp: float, pose: SE3) -> None:
        writer.append(timestamp, pose)

    if config.method is Method.KLT:
        predictor = KLTPredictor(vo_config.patches_per_frame)
        odometry = VisualOdometry(predictor, vo_config, on_final_pose=on_final_pose)
        return OdometrySetup(odometry, "Lucas-Kanade (OpenCV)", random_weights=False)
    return build_odometry(
        vo_config,
        config.weights,
        device=config.device,
        network_if_random=PRESET_NETWORKS[config.preset],
        on_final_pose=on_final_pose,
        precision=config.precision,
    )


def _track(
    seq: ImageSequence, config: EvalConfig, trial: int, writer: TUMWriter, count: _TrackCount
) -> None:
    """Run the odometry over every ``stride``-th frame, counting into ``count``."""
    setup = _odometry(config, trial, writer)
    prepare = FramePreparer(seq.calibration)
    transform: ResizeCrop | None = None
    K: torch.Tensor | None = None
    indices = list(_frame_indices(seq, config.stride))
    with tqdm(indices, unit="frame", desc=seq.name, mininterval=PROGRESS_INTERVAL_S) as bar:
        for index in bar:
            undistorted = prepare(seq.image(index), str(seq.image_paths[index]))
            if transform is None or K is None:
                h, w = undistorted.shape[:2]
                transform = config.frame_transform(w, h, setup.training_size)
                K = torch.tensor(transform.intrinsics(seq.calibration.intrinsics, w, h))
            image = torch.from_numpy(transform(undistorted)).permute(2, 0, 1).contiguous()
            result = setup.odometry.track(image, float(seq.timestamps[index]), K)
            bar.set_postfix_str(result.status.value)
            count.add(result.status)
    writer.finish(setup.odometry.finish())


def _constant_pose(seq: ImageSequence, config: EvalConfig, writer: TUMWriter) -> int:
    """The trivial baseline: every ``stride``-th frame at the identity pose."""
    stamps = torch.as_tensor(seq.timestamps[:: config.stride], dtype=torch.float64)
    writer.finish(Trajectory(stamps, SE3.identity(len(stamps), dtype=torch.float64)))
    return len(stamps)


def run_sequence(seq: ImageSequence, config: EvalConfig, trial: int, folder: Path) -> RunRecord:
    """Run the configured method on one sequence and write its trajectory and record."""
    paths = trial_paths(folder, trial)
    writer = TUMWriter(paths.trajectory)
    tic = time.perf_counter()
    count = _TrackCount()
    try:
        if config.method is Method.CONSTANT_POSE:
            count.frames = _constant_pose(seq, config, writer)
        else:
            _track(seq, config, trial, writer, count)
        status = "ok"
    except Exception as exc:  # a crashing run is a result (×), not the end of the evaluation
        writer.close()
        status = f"crashed: {type(exc).__name__}: {exc}"
        traceback.print_exc()
    record = RunRecord(
        frames=count.frames,
        seconds=time.perf_counter() - tic,
        status=status,
        lost_frames=count.lost_frames,
        restarts=count.restarts,
    )
    atomic_write_text(paths.record, json.dumps(asdict(record), indent=2) + "\n")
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
        seq.ground_truth.save_tum(folder / GROUND_TRUTH_FILE)
        info = {"frames": len(seq), "ground_truth": str(seq.ground_truth_kind)}
        atomic_write_text(folder / SEQUENCE_FILE, json.dumps(info, indent=2) + "\n")
        for trial in range(config.trials):
            if trial_paths(folder, trial).record.is_file():
                if on_run is not None:
                    on_run(seq.name, trial, None)  # already done
                continue
            record = run_sequence(seq, config, trial, folder)
            if on_run is not None:
                on_run(seq.name, trial, record)
