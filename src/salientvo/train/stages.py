"""The three training stages as tasks of the one loop, and their run folders.

``run_pretrain`` runs the feature sub-stage (``RUN/feature``), then the flow sub-stage
(``RUN/flow``, starting from the feature sub-stage's weights); ``run_pose`` and
``run_refine`` run the odometry unroll on sequences with poses. Every run folder gets
``config.json`` (the resolved recipe and stage settings, and the path and SHA-256 of the
weights it started from) and ``manifest.json`` (every photo or sequence the stage may
read, and the held-out validation sequences).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable
from dataclasses import MISSING, Field, asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from salientvo.data.homography import HomographyDataset
from salientvo.data.sequence import DatasetFormatError
from salientvo.geometry.align import AlignmentError
from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.geometry.trajectory import Trajectory, atomic_write_text
from salientvo.nn.network import SalientVONet, load_weights, random_network
from salientvo.train.clips import (
    DataSource,
    PosedSequence,
    load_clip,
    pose_distance_matrix,
    read_training_sequences,
    resize_with_intrinsics,
    sample_clip_frames,
)
from salientvo.train.config import Encoder, HomographyStageConfig, PoseStageConfig
from salientvo.train.distributed import DistInfo
from salientvo.train.loop import (
    CHECKPOINT_DIR,
    WEIGHTS_FILE,
    RunResult,
    SampleLoss,
    TrainingError,
    has_checkpoint,
    train,
)
from salientvo.train.losses import ScaleMode
from salientvo.train.pretrain import pretrain_loss, trained_parameters
from salientvo.train.recipes import Recipe
from salientvo.train.unroll import pose_unroll_loss
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import NetworkPredictor

MANIFEST_FILE = "manifest.json"
CONFIG_FILE = "config.json"
Progress = Callable[[int, int, dict[str, float]], None]


# ------------------------------------------------------------------------ pre-training


class PretrainTask:
    """Homography samples of the photos; ``samples_per_step`` (default: the stage's batch
    size) numbers them, so that a pose stage borrowing this task never draws one twice."""

    def __init__(
        self,
        model: SalientVONet,
        config: HomographyStageConfig,
        photos: str | os.PathLike[str],
        samples_per_step: int | None = None,
    ) -> None:
        self.model = model
        self.config = config
        self.samples_per_step = samples_per_step or config.optim.batch_size
        self.dataset = HomographyDataset(photos, config.homography, seed=config.optim.seed)

    def parameters(self) -> list[torch.nn.Parameter]:
        return trained_parameters(self.model, self.config)

    def sample_loss(self, step: int, sample: int, generator: torch.Generator) -> SampleLoss:
        index = step * self.samples_per_step + sample
        n = len(self.dataset.paths)
        order = np.random.default_rng([self.config.optim.seed, index // n]).permutation(n)
        out = pretrain_loss(
            self.model, self.dataset.sample(index, int(order[index % n])), self.config, generator
        )
        return SampleLoss(out.total, out.log())

    def after_step(self, step: int, metrics: dict[str, float]) -> dict[str, float]:
        return {}

    def stop_reason(self) -> str | None:
        return None

    def state(self) -> dict[str, Any]:
        return {}

    def load_state(self, state: dict[str, Any]) -> None:
        pass

    def manifest(self) -> dict[str, Any]:
        return {"photos": [str(p) for p in self.dataset.paths]}


# ------------------------------------------------------------------------ pose training


@dataclass
class ScaleSchedule:
    """Translation normalisation first, then Umeyama (see ScaleSwitchConfig)."""

    mode: ScaleMode = ScaleMode.NORMALISED
    block_sum: float = 0.0
    block_count: int = 0
    block_means: list[float] = field(default_factory=list)
    switched_at: int | None = None

    def update(self, step: int, loss: float, config: PoseStageConfig) -> None:
        if self.mode is ScaleMode.UMEYAMA:
            return
        switch = config.scale_switch
        if math.isfinite(loss):
            self.block_sum += loss
            self.block_count += 1
        if self.block_count >= switch.window:
            self.block_means.append(self.block_sum / self.block_count)
            self.block_sum, self.block_count = 0.0, 0
            if len(self.block_means) >= 2:
                before, now = self.block_means[-2], self.block_means[-1]
                if before - now < switch.min_relative_decrease * before:
                    self._switch(step)
        if (
            self.mode is ScaleMode.NORMALISED
            and step + 1 >= switch.max_fraction * config.optim.steps
        ):
            self._switch(step)

    def _switch(self, step: int) -> None:
        self.mode = ScaleMode.UMEYAMA
        self.switched_at = step + 1


def _sequence_ate(model: SalientVONet, posed: PosedSequence, config: PoseStageConfig) -> float:
    count = min(len(posed), config.validation_frames)
    predictor = NetworkPredictor(
        model, CPU_PRESET.patches_per_frame, salient=True, nms_radius=CPU_PRESET.nms_radius
    )
    vo = VisualOdometry(predictor, CPU_PRESET)
    seq = posed.sequence
    try:
        for i in range(count):
            rgb, K = resize_with_intrinsics(
                seq.image(posed.frames[i]),
                seq.calibration.intrinsics,
                config.clip.height,
                config.clip.width,
            )
            image = torch.from_numpy(rgb).permute(2, 0, 1).contiguous()
            vo.track(image, float(i), torch.tensor(K))
        estimate = vo.finish()
    except (ValueError, RuntimeError):
        return math.nan
    reference = Trajectory(torch.arange(count, dtype=torch.float64), posed.T_world_cam[:count])
    try:
        return absolute_trajectory_error(reference, estimate).translation.rmse
    except AlignmentError:  # e.g. every frame posed at the start: not a number
        return math.nan


def validation_ate(
    model: SalientVONet, sequences: list[PosedSequence], config: PoseStageConfig
) -> float:
    """Mean ATE (Sim3) of the odometry (CPU preset, salient patches) over the first
    ``validation_frames`` frames of each held-out sequence, at the clip resolution."""
    errors = []
    was_training = model.training
    try:
        for seq in sequences:
            errors.append(_sequence_ate(model, seq, config))
    finally:
        model.train(was_training)
    return float(np.mean(errors)) if errors else math.nan


@dataclass(frozen=True)
class TrainingMonitor:
    """A measurement of the model every ``every`` steps (and after the last), logged with
    the step's metrics, and the rule that stops training on it: ``stop`` returns the reason,
    or None. Run on every process (it must give the same result on each)."""

    every: int
    measure: Callable[[SalientVONet], dict[str, float]]
    stop: Callable[[dict[str, float]], str | None]

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError("a monitor needs every >= 1")


class PoseTask:
    def __init__(
        self,
        model: SalientVONet,
        config: PoseStageConfig,
        sequences: list[PosedSequence],
        validation: list[PosedSequence],
        info: DistInfo,
        photos: str | os.PathLike[str] | None = None,
        monitor: TrainingMonitor | None = None,
        sources: list[int] | None = None,
        weights: list[float] | None = None,
    ) -> None:
        """``sources[k]``: the data source of sequence k, ``weights[i]``: source i's
        sampling weight (default: one source)."""
        self.model = model
        self.config = config
        self.monitor = monitor
        self._stop: str | None = None
        self.photo_flow: PretrainTask | None = None
        if config.photo_flow is not None:
            if photos is None:
                raise TrainingError("this stage's photo flow term needs photos (--photos)")
            self.photo_flow = PretrainTask(
                model, config.photo_flow.stage, photos, config.optim.batch_size
            )
        sources = sources or [0] * len(sequences)
        weights = weights or [1.0]
        pairs = zip(sequences, sources, strict=True)
        kept = [(p, i) for p, i in pairs if len(p) >= config.clip.frames]
        if not kept:
            raise DatasetFormatError(
                f"no training sequence has the {config.clip.frames} posed frames a clip needs"
            )
        self.sequences = [p for p, _ in kept]
        #: per source, the positions of its usable sequences in ``self.sequences``
        self.by_source = [
            [k for k, (_, i) in enumerate(kept) if i == n] for n in range(len(weights))
        ]
        missing = [n for n, members in enumerate(self.by_source) if not members]
        if missing:
            raise DatasetFormatError(
                f"data source {missing[0] + 1} has no sequence with the {config.clip.frames} "
                "posed frames a clip needs"
            )
        total = sum(weights)
        self.source_weights = [w / total for w in weights]
        self.validation = validation
        self.distances = [pose_distance_matrix(p.T_world_cam) for p in self.sequences]
        self.schedule = ScaleSchedule()
        self.info = info

    def parameters(self) -> list[torch.nn.Parameter]:
        """Every parameter but those of the frozen encoders (the Σ head's alone where the
        stage trains the confidence only)."""
        if self.config.confidence_only:
            return list(self.model.update.weight.parameters())
        frozen = {
            Encoder.MATCHING: self.model.fnet,
            Encoder.CONTEXT: self.model.inet,
        }
        skip = {id(p) for e in self.config.frozen_encoders for p in frozen[e].parameters()}
        return [p for p in self.model.parameters() if id(p) not in skip]

    def pick_sequence(self, rng: np.random.Generator) -> int:
        """A clip's sequence: a source by its weight, then one of its sequences."""
        if len(self.by_source) == 1:
            return int(rng.integers(len(self.sequences)))
        source = int(rng.choice(len(self.by_source), p=self.source_weights))
        members = self.by_source[source]
        return members[int(rng.integers(len(members)))]

    def sample_loss(self, step: int, sample: int, generator: torch.Generator) -> SampleLoss:
        rng = np.random.default_rng([self.config.optim.seed, step, sample])
        k = self.pick_sequence(rng)
        frames = sample_clip_frames(self.distances[k], self.config.clip, rng)
        clip = load_clip(self.sequences[k], frames, self.config.clip, self.config.augment, rng)
        out = pose_unroll_loss(self.model, clip, self.config, self.schedule.mode, generator)
        loss = SampleLoss(out.total, out.log())
        if self.photo_flow is None:
            return loss
        photo = self.photo_flow.sample_loss(step, sample, generator)
        total = loss.loss + self.config.photo_flow.weight * photo.loss
        # "loss" stays the pose loss: the scale schedule reads it.
        metrics = {**loss.metrics, **{f"photo_{k}": v for k, v in photo.metrics.items()}}
        return SampleLoss(total, metrics)

    def after_step(self, step: int, metrics: dict[str, float]) -> dict[str, float]:
        self.schedule.update(step, metrics["loss"], self.config)
        extra = {"umeyama_scale": float(self.schedule.mode is ScaleMode.UMEYAMA)}
        every = self.config.validate_every
        last = step + 1 == self.config.optim.steps
        due = every > 0 and ((step + 1) % every == 0 or last)
        if self.validation and due and self.info.is_main:
            extra["val_ate"] = validation_ate(self.model, self.validation, self.config)
        monitor = self.monitor
        if monitor is not None and ((step + 1) % monitor.every == 0 or last):
            was_training = self.model.training
            try:
                with torch.no_grad():
                    measured = monitor.measure(self.model.eval())
            finally:
                self.model.train(was_training)
            extra.update(measured)
            self._stop = monitor.stop(measured)
        return extra

    def stop_reason(self) -> str | None:
        return self._stop

    def state(self) -> dict[str, Any]:
        s = asdict(self.schedule)
        s["mode"] = str(self.schedule.mode)
        return s

    def load_state(self, state: dict[str, Any]) -> None:
        self.schedule = ScaleSchedule(**{**state, "mode": ScaleMode(state["mode"])})

    def manifest(self) -> dict[str, Any]:
        def describe(seqs: list[PosedSequence]) -> list[dict[str, Any]]:
            return [
                {
                    "name": p.name,
                    "folder": str(p.sequence.image_paths[0].parent.parent),
                    "frames": len(p),
                }
                for p in seqs
            ]

        manifest = {"sequences": describe(self.sequences), "validation": describe(self.validation)}
        if self.photo_flow is not None:
            manifest.update(self.photo_flow.manifest())
        return manifest


# --------------------------------------------------------------------------- running


def _initial_model(
    recipe: Recipe,
    init: str | os.PathLike[str] | None,
    seed: int,
    training_size: tuple[int, int],
) -> SalientVONet:
    """The stage's start (random or ``init``), marked with the stage's frame size
    (``training_size``, width and height), which its weights files record. Weights of
    the recipe's architecture but for the axes of their confidence (``NetworkConfig.
    orientation_footprint``) start it with the recipe's axes."""
    if init is None:
        model = random_network(recipe.network, seed=seed)
    else:
        model = load_weights(init)
        footprint = recipe.network.orientation_footprint
        if replace(model.config, orientation_footprint=footprint) != recipe.network:
            raise TrainingError(
                f"{init}: its architecture ({model.config}) is not the '{recipe.name}' "
                f"recipe's ({recipe.network})"
            )
        # the same weights with Σ on the recipe's axes (which the stage's training and the
        # run's config.json then hold)
        model.config = recipe.network
    model.training_size = training_size
    return model


def _init_record(init: str | os.PathLike[str] | None) -> dict[str, str] | None:
    """Which weights a stage started from: the file's path and SHA-256 (None: random)."""
    if init is None:
        return None
    path = Path(init).resolve()
    return {"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def _write_run_files(
    run_dir: Path,
    recipe: Recipe,
    stage: str,
    settings: Any,
    task,
    init: str | os.PathLike[str] | None,
    resume: bool,
) -> None:
    config = {"recipe": recipe.name, "stage": stage, "network": asdict(recipe.network)}
    config["init"] = _init_record(init)
    config["settings"] = asdict(settings)
    # as read back (tuples become lists, other values strings)
    config = json.loads(json.dumps(config, default=str))
    manifest = json.loads(json.dumps(task.manifest()))
    if resume:
        if not has_checkpoint(run_dir):
            raise TrainingError(f"{run_dir}: no checkpoint to resume from")
        _check_same_run(
            run_dir, config, manifest, {"network": recipe.network, "settings": settings}
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / CONFIG_FILE, json.dumps(config, indent=2, sort_keys=True))
    atomic_write_text(run_dir / MANIFEST_FILE, json.dumps(manifest, indent=2))


def _check_same_run(
    run_dir: Path, config: dict[str, Any], manifest: dict[str, Any], sources: dict[str, Any]
) -> None:
    """A resumed run must have the recipe, settings, start weights and data it began with
    (runs written before the start weights were recorded are not checked for them; a
    setting added since the run began counts as the same where it holds its default, the
    behaviour the run had). ``sources``: the dataclasses that some of ``config``'s entries
    were written from."""
    differ = []
    if (run_dir / CONFIG_FILE).is_file():
        before = json.loads((run_dir / CONFIG_FILE).read_text())
        for k in config:
            if k not in before:
                continue
            now = _without_added_defaults(config[k], before[k], sources.get(k))
            if before[k] != now:
                differ.append(k)
    manifest_path = run_dir / MANIFEST_FILE
    if manifest_path.is_file() and json.loads(manifest_path.read_text()) != manifest:
        differ.append("data")
    if differ:
        raise TrainingError(
            f"{run_dir} was started with another {', '.join(differ)}; resume it with the "
            "same recipe, options and data, or start a new run folder"
        )


def _without_added_defaults(now: Any, before: Any, source: Any) -> Any:
    """``now`` (a config entry as written from the dataclass ``source``) without the fields
    that ``before`` (the same entry as a run first wrote it) lacks and that hold their
    default in ``source``, at any depth."""
    if not (isinstance(now, dict) and isinstance(before, dict) and is_dataclass(source)):
        return now
    out = dict(now)
    for f in fields(source):
        if f.name not in now:
            continue
        value = getattr(source, f.name)
        if f.name not in before:
            if _holds_default(f, value):
                del out[f.name]
        else:
            out[f.name] = _without_added_defaults(now[f.name], before[f.name], value)
    return out


def _holds_default(f: Field, value: Any) -> bool:
    if f.default is not MISSING:
        return value == f.default
    if f.default_factory is not MISSING:
        return value == f.default_factory()
    return False


def run_pretrain(
    recipe: Recipe,
    photos: str | os.PathLike[str],
    out: str | os.PathLike[str],
    init: str | os.PathLike[str] | None = None,
    resume: bool = False,
    info: DistInfo | None = None,
    progress: Progress | None = None,
    device: torch.device | str = "cpu",
    stop_after: int | None = None,
    flow_only: bool = False,
    interrupted: Callable[[], bool] | None = None,
) -> RunResult:
    """Feature pre-training, then flow pre-training from its weights (``out``/feature,
    ``out``/flow); the flow sub-stage's weights are the stage's result. ``stop_after`` ends
    the sub-stage in progress early (with a checkpoint) after that many steps; ``resume``
    continues it, then runs the next. ``flow_only``: the flow sub-stage alone, from
    ``init`` (more flow pre-training for trained weights). ``interrupted``: see
    :func:`salientvo.train.loop.train`."""
    info = info or DistInfo()
    out = Path(out)
    if flow_only and init is None:
        raise TrainingError("the flow sub-stage alone starts from given weights (--init)")
    sub_stages = (("feature", recipe.feature), ("flow", recipe.flow))
    if flow_only:
        sub_stages = sub_stages[1:]
    if resume and not any((out / name / CHECKPOINT_DIR).is_dir() for name, _ in sub_stages):
        raise TrainingError(f"{out}: no checkpoint to resume from")
    result = None
    weights = init
    for name, stage in sub_stages:
        run_dir = out / name
        if resume and (run_dir / WEIGHTS_FILE).is_file():  # this sub-stage is finished
            weights = run_dir / WEIGHTS_FILE
            continue
        size = (stage.homography.width, stage.homography.height)
        model = _initial_model(recipe, weights, stage.optim.seed, size).to(device)
        task = PretrainTask(model, stage, photos)
        # --resume continues the sub-stage in progress; the next one starts afresh.
        can_resume = resume and (run_dir / CHECKPOINT_DIR).is_dir()
        if info.is_main:
            _write_run_files(run_dir, recipe, f"pretrain-{name}", stage, task, weights, can_resume)
        result = train(
            task, stage.optim, run_dir, can_resume, info, progress, stop_after, interrupted
        )
        if result.steps_done < stage.optim.steps:  # stopped early: resume goes on from here
            return result
        weights = result.weights
    if result is None:  # both sub-stages were already finished
        return RunResult(Path(weights), recipe.flow.optim.steps, 0, 0.0)
    return result


def run_pose_stage(
    recipe: Recipe,
    stage: str,
    data: str | os.PathLike[str] | DataSource | list[DataSource],
    out: str | os.PathLike[str],
    init: str | os.PathLike[str] | None = None,
    resume: bool = False,
    validation: str | os.PathLike[str] | None = None,
    info: DistInfo | None = None,
    progress: Progress | None = None,
    device: torch.device | str = "cpu",
    stop_after: int | None = None,
    photos: str | os.PathLike[str] | None = None,
    monitor: TrainingMonitor | None = None,
    interrupted: Callable[[], bool] | None = None,
) -> RunResult:
    """Pose-only training (``stage="pose"``) or salient refining (``"refine"``);
    ``data`` is a folder of sequences in any layout the readers know, or data sources with
    sampling weights (:class:`~salientvo.train.clips.DataSource`); ``photos`` feeds the
    recipe's photo flow term, where it has one; ``monitor`` measures the model during
    training and may stop it (:class:`TrainingMonitor`); ``interrupted``: see
    :func:`salientvo.train.loop.train`."""
    info = info or DistInfo()
    settings = recipe.pose if stage == "pose" else recipe.refine
    if isinstance(data, DataSource):
        data = [data]
    sources = data if isinstance(data, list) else [DataSource(Path(data))]
    sequences, source_of = [], []
    for n, source in enumerate(sources):
        found = read_training_sequences(source.path, settings.clip.frames)
        sequences += found
        source_of += [n] * len(found)
    held_out = read_training_sequences(validation) if validation is not None else []
    train_names = {p.sequence.image_paths[0].resolve() for p in sequences}
    if any(p.sequence.image_paths[0].resolve() in train_names for p in held_out):
        raise TrainingError("a validation sequence is also a training sequence")
    size = (settings.clip.width, settings.clip.height)
    model = _initial_model(recipe, init, settings.optim.seed, size).to(device)
    weights = [source.weight for source in sources]
    task = PoseTask(model, settings, sequences, held_out, info, photos, monitor, source_of, weights)
    run_dir = Path(out)
    if info.is_main:
        _write_run_files(run_dir, recipe, stage, settings, task, init, resume)
    return train(task, settings.optim, run_dir, resume, info, progress, stop_after, interrupted)
