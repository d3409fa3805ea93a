"""The one training loop every stage uses.

A stage is a :class:`TrainingTask`: the parameters it trains and the loss of sample b of
step s. Every random choice of a sample (photo or clip, homography, augmentation, patches,
initial depths) is seeded by (seed, step, sample) alone, so a run can stop anywhere and
resume from its last checkpoint to exactly the same weights as an uninterrupted run (on
the CPU), and W processes split a batch without changing it.

A run folder holds ``config.json`` (the resolved stage config), ``metrics.csv`` (one row per
step), ``checkpoint/`` (``model.safetensors``, ``optimizer.pt`` and ``scheduler.pt``,
loaded with ``torch.load(weights_only=True)`` (tensors and plain containers only, no code),
and ``state.json``) and, when the run ends, ``weights.safetensors`` (loadable by
``salientvo run``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import pickle
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import torch

from salientvo.geometry.trajectory import atomic_write_text
from salientvo.nn.determinism import CUBLAS_WORKSPACE
from salientvo.nn.network import SalientVONet, load_weights, save_weights
from salientvo.train.config import OptimConfig
from salientvo.train.distributed import DistInfo, all_reduce_sum, barrier, reduce_gradients

CHECKPOINT_DIR = "checkpoint"
METRICS_FILE = "metrics.csv"
#: written when the task stops a run early (its reason)
STOPPED_FILE = "stopped.txt"
WEIGHTS_FILE = "weights.safetensors"
STATE_FILE = "state.json"
#: large primes mixing (seed, step, sample) into one generator seed
_SEED_MIX = (1_000_003, 7_919)


class TrainingError(RuntimeError):
    """A run cannot start or continue (e.g. a checkpoint that does not fit)."""


@dataclass(frozen=True)
class SampleLoss:
    loss: torch.Tensor
    metrics: dict[str, float]


class TrainingTask(Protocol):
    model: SalientVONet

    def parameters(self) -> list[torch.nn.Parameter]: ...

    def sample_loss(self, step: int, sample: int, generator: torch.Generator) -> SampleLoss: ...

    def after_step(self, step: int, metrics: dict[str, float]) -> dict[str, float]:
        """Called with the step's metrics (the same on every process); returns extra
        metrics to log (e.g. validation)."""
        ...

    def stop_reason(self) -> str | None:
        """Why training must stop now (checked after every step; the same on every
        process), or None to go on."""
        ...

    def state(self) -> dict[str, Any]: ...

    def load_state(self, state: dict[str, Any]) -> None: ...


def sample_seed(seed: int, step: int, sample: int) -> int:
    return (seed * _SEED_MIX[0] + step) * _SEED_MIX[1] + sample


@dataclass(frozen=True)
class RunResult:
    weights: Path
    steps_done: int
    skipped_steps: int
    seconds: float
    #: why the task stopped the run early (its checkpoint kept, no weights file), if it did
    stopped: str | None = None
    #: the caller asked the run to stop (e.g. on SIGTERM): its checkpoint is saved, and
    #: ``--resume`` goes on from it
    interrupted: bool = False


#: torch's OneCycleLR peaks at step (warm-up steps − 1) and divides by that: a warm-up of
#: exactly one step (1 % of 100 steps) fails, so one of one to two steps is made this long
MIN_WARMUP_STEPS = 2


def warmup_fraction(config: OptimConfig) -> float:
    """The schedule's warm-up fraction: the config's, unless that is one to two steps
    (then MIN_WARMUP_STEPS steps)."""
    warmup_steps = config.warmup_fraction * config.steps
    if 1 <= warmup_steps < MIN_WARMUP_STEPS < config.steps:
        return MIN_WARMUP_STEPS / config.steps
    return config.warmup_fraction


def _optimizer(params: list[torch.nn.Parameter], config: OptimConfig):
    optimizer = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimizer,
        max_lr=config.lr,
        total_steps=config.steps,
        pct_start=warmup_fraction(config),
        cycle_momentum=False,
        anneal_strategy="linear",
    )
    return optimizer, scheduler


def has_checkpoint(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a complete checkpoint to resume from."""
    return (Path(run_dir) / CHECKPOINT_DIR / STATE_FILE).is_file()


def _save_checkpoint(
    run_dir: Path, model, optimizer, scheduler, task: TrainingTask, step: int, skipped: int
) -> None:
    """Write the checkpoint to a temporary folder, then swap it in (never half-written)."""
    tmp = run_dir / f".{CHECKPOINT_DIR}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    save_weights(model, tmp / "model.safetensors")
    torch.save(optimizer.state_dict(), tmp / "optimizer.pt")
    torch.save(
        {"scheduler": scheduler.state_dict(), "torch_rng": torch.get_rng_state()},
        tmp / "scheduler.pt",
    )
    state = {"next_step": step, "skipped_steps": skipped, "task": task.state()}
    (tmp / STATE_FILE).write_text(json.dumps(state, indent=2, sort_keys=True))
    final = run_dir / CHECKPOINT_DIR
    old = run_dir / f".{CHECKPOINT_DIR}.old"
    if final.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
    os.replace(tmp, final)
    if old.exists():
        shutil.rmtree(old)


def _load_checkpoint(
    run_dir: Path, model, optimizer, scheduler, task: TrainingTask
) -> tuple[int, int]:
    folder = run_dir / CHECKPOINT_DIR
    try:
        loaded = load_weights(folder / "model.safetensors")
        if loaded.config != model.config:
            raise TrainingError(
                f"{folder}: the checkpoint's architecture differs from this recipe's"
            )
        model.load_state_dict(loaded.state_dict())
        optimizer.load_state_dict(torch.load(folder / "optimizer.pt", weights_only=True))
        extra = torch.load(folder / "scheduler.pt", weights_only=True)
        scheduler.load_state_dict(extra["scheduler"])
        torch.set_rng_state(extra["torch_rng"])
        state = json.loads((folder / STATE_FILE).read_text())
    except (OSError, KeyError, ValueError, RuntimeError, pickle.UnpicklingError) as exc:
        if isinstance(exc, TrainingError):
            raise
        raise TrainingError(f"{folder}: cannot resume from this checkpoint ({exc})") from None
    task.load_state(state["task"])
    return int(state["next_step"]), int(state["skipped_steps"])


class _MetricsLog:
    """metrics.csv, one row per step; on resume, rows at or after the resumed step go."""

    def __init__(self, path: Path, start_step: int) -> None:
        self.path = path
        self.fields: list[str] | None = None
        self.rows: list[dict[str, str]] = []
        if start_step > 0 and path.is_file():
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                self.fields = list(reader.fieldnames or [])
                self.rows = [r for r in reader if int(r["step"]) < start_step]
        self._rewrite()

    def _rewrite(self) -> None:
        with self.path.open("w", newline="") as f:
            if self.fields:
                writer = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
                writer.writeheader()
                writer.writerows(self.rows)

    def append(self, row: dict[str, float]) -> None:
        text = {k: f"{v:.6g}" if isinstance(v, float) else str(v) for k, v in row.items()}
        new_fields = [k for k in text if self.fields is None or k not in self.fields]
        if self.fields is None or new_fields:
            self.fields = (self.fields or []) + new_fields
            self.rows.append(text)
            self._rewrite()
            return
        self.rows.append(text)
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore").writerow(text)


def _mean_metrics(
    per_sample: list[dict[str, float]], info: DistInfo, batch: int
) -> dict[str, float]:
    keys = sorted(per_sample[0]) if per_sample else []
    sums = torch.tensor([sum(m[k] for m in per_sample) for k in keys], dtype=torch.float64)
    all_reduce_sum(sums, info)
    return {k: float(v) / batch for k, v in zip(keys, sums.tolist(), strict=True)}


def train(
    task: TrainingTask,
    config: OptimConfig,
    run_dir: str | os.PathLike[str],
    resume: bool = False,
    info: DistInfo | None = None,
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
    stop_after: int | None = None,
    interrupted: Callable[[], bool] | None = None,
) -> RunResult:
    """Run (or resume) a stage; ``stop_after`` ends early after that many steps of this
    call (a checkpoint is written), for training in chunks; ``interrupted``, asked after
    every step of a single-process run, ends it there with a checkpoint when it says so
    (a signal received, say). Runs under ``torch.use_deterministic_algorithms(True)``
    (restored afterwards)."""
    previous = torch.are_deterministic_algorithms_enabled()
    # The backward of advanced indexing accumulates with atomics on the CPU unless
    # deterministic algorithms are on: without them two identical runs differ (1e-4).
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", CUBLAS_WORKSPACE)
    torch.use_deterministic_algorithms(True)
    try:
        return _train(
            task,
            config,
            Path(run_dir),
            resume,
            info or DistInfo(),
            progress,
            stop_after,
            interrupted,
        )
    finally:
        torch.use_deterministic_algorithms(previous)


def _train(
    task: TrainingTask,
    config: OptimConfig,
    run_dir: Path,
    resume: bool,
    info: DistInfo,
    progress: Callable[[int, int, dict[str, float]], None] | None,
    stop_after: int | None,
    interrupted: Callable[[], bool] | None,
) -> RunResult:
    if config.batch_size % info.world_size:
        raise TrainingError(
            f"batch size {config.batch_size} does not split over {info.world_size} processes"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    model = task.model
    params = task.parameters()
    optimizer, scheduler = _optimizer(params, config)
    start, skipped = 0, 0
    if resume and has_checkpoint(run_dir):
        start, skipped = _load_checkpoint(run_dir, model, optimizer, scheduler, task)
    elif resume:
        raise TrainingError(f"{run_dir}: no checkpoint to resume from")
    log = _MetricsLog(run_dir / METRICS_FILE, start) if info.is_main else None
    model.train()
    tic = time.perf_counter()
    end = config.steps if stop_after is None else min(config.steps, start + stop_after)
    for step in range(start, end):
        step_tic = time.perf_counter()
        optimizer.zero_grad(set_to_none=False)
        per_sample = []
        for b in info.samples(config.batch_size):
            generator = torch.Generator().manual_seed(sample_seed(config.seed, step, b))
            out = task.sample_loss(step, b, generator)
            (out.loss / config.batch_size).backward()
            per_sample.append(out.metrics)
        # After the reduction every process holds the same gradients, so the same norm.
        reduce_gradients(params, info)
        metrics = _mean_metrics(per_sample, info, config.batch_size)
        grad_norm = float(torch.nn.utils.clip_grad_norm_(params, config.grad_clip_norm))
        if math.isfinite(grad_norm):
            optimizer.step()
            metrics["grad_norm"] = grad_norm
        else:  # a non-finite gradient anywhere: skip the step
            skipped += 1
            metrics["grad_norm"] = math.nan
        metrics["lr"] = scheduler.get_last_lr()[0]
        scheduler.step()
        metrics.update(task.after_step(step, metrics))
        metrics["seconds"] = time.perf_counter() - step_tic
        if log is not None:
            log.append({"step": step, **metrics, "skipped_steps": skipped})
        if progress is not None and info.is_main:
            progress(step + 1, config.steps, metrics)
        done = step + 1
        reason = task.stop_reason()
        # Processes of a distributed run could see a signal at different steps: only a
        # single process stops on request (a distributed one ends as torchrun ends it).
        asked = interrupted is not None and info.world_size == 1 and interrupted()
        if done % config.checkpoint_every == 0 or done == end or reason is not None or asked:
            if info.is_main:
                _save_checkpoint(run_dir, model, optimizer, scheduler, task, done, skipped)
            barrier(info)
        if asked and done < config.steps:
            seconds = time.perf_counter() - tic
            return RunResult(run_dir / WEIGHTS_FILE, done, skipped, seconds, interrupted=True)
        if reason is not None:
            if info.is_main:
                text = f"stopped after step {done}: {reason}\n"
                atomic_write_text(run_dir / STOPPED_FILE, text)
            seconds = time.perf_counter() - tic
            return RunResult(run_dir / WEIGHTS_FILE, done, skipped, seconds, stopped=reason)
    done = end
    weights = run_dir / WEIGHTS_FILE
    if info.is_main and done == config.steps:
        save_weights(model, weights, metadata={"salientvo.training_steps": str(done)})
    barrier(info)
    return RunResult(weights, done, skipped, time.perf_counter() - tic)
