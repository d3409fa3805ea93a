"""Pose-training throughput: seconds per pose step of the `small` recipe and of its speed
options, added one after another, side by side in one run.

    python benchmarks/bench_train.py [--steps 10] [--threads 1] [--out out/bench_train]

Every variant trains the same `small` pose stage (start: the shipped model) through the
project's training loop (``run_pose_stage`` with ``--stop-after``) on the same rendered
sequences (4 × 30 frames at 320×240, seeds 9100-9103, cached in ``OUT/data``) for
``--steps`` steps; the first two steps are left out of the mean. Variants, cumulative:

1. ``small``: the pose stage as the shipped model was trained;
2. ``+ frozen encoders``: both encoders kept (no backward through them);
3. ``+ short clips``: 6 frames, 4 to start, 8 updates;
4. ``+ no grad before loss``: the loss from the 3rd update (DPVO's), the two before it
   without gradient;
5. ``+ edge window``: patch lifetime 4 (edges |i − j| ≤ 3);
6. ``+ 24 patches``.

Printed: a markdown table of seconds per step, steps per hour and the ratio to ``small``.
One thread per process, as training runs.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import statistics
from dataclasses import replace
from pathlib import Path

import torch

from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.models import shipped_weights
from salientvo.train.config import Encoder, PoseStageConfig
from salientvo.train.loop import METRICS_FILE
from salientvo.train.recipes import SMALL_RECIPE
from salientvo.train.stages import run_pose_stage

SEEDS = (9100, 9101, 9102, 9103)
SCENES = (SceneFamily.ROOM, SceneFamily.CORRIDOR, SceneFamily.STREET, SceneFamily.OPEN)
MOTIONS = (MotionKind.HANDHELD, MotionKind.FORWARD, MotionKind.DRIVING, MotionKind.WALK)
FRAMES = 30
WARMUP_STEPS = 2


def variants() -> list[tuple[str, PoseStageConfig]]:
    base = SMALL_RECIPE.pose
    out = [("small", base)]
    frozen = replace(base, frozen_encoders=(Encoder.MATCHING, Encoder.CONTEXT))
    out.append(("+ frozen encoders", frozen))
    short = replace(frozen, clip=replace(frozen.clip, frames=6), init_frames=4, updates=8)
    out.append(("+ short clips", short))
    no_grad = replace(short, loss_from_update=2, no_grad_before_loss=True)
    out.append(("+ no grad before loss", no_grad))
    window = replace(no_grad, patch_lifetime=4)
    out.append(("+ edge window", window))
    out.append(("+ 24 patches", replace(window, num_random=24)))
    return out


def render_data(root: Path) -> Path:
    for seed, scene, motion in zip(SEEDS, SCENES, MOTIONS, strict=True):
        folder = root / f"seq_{seed}"
        if not (folder / "pose_left.txt").is_file():
            config = SynthConfig(
                frames=FRAMES,
                seed=seed,
                scene=scene,
                motion=MotionConfig(kind=motion),
                width=320,
                height=240,
                photos=None,
            )
            render_sequence(config, folder)
    return root


def seconds_per_step(run: Path) -> float:
    with (run / METRICS_FILE).open(newline="") as f:
        rows = list(csv.DictReader(f))
    return statistics.mean(float(r["seconds"]) for r in rows[WARMUP_STEPS:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("out/bench_train"))
    args = parser.parse_args()
    if args.steps <= WARMUP_STEPS:
        parser.error(f"--steps must be more than {WARMUP_STEPS}")
    torch.set_num_threads(args.threads)
    data = render_data(args.out / "data")
    init = shipped_weights(SMALL_RECIPE.network)
    print(f"torch {torch.__version__}, {args.threads} thread(s), {args.steps} steps each")
    print("| variant | s / step | steps / hour | × small |")
    print("|---|---|---|---|")
    reference = None
    for index, (name, pose) in enumerate(variants()):
        run = args.out / "runs" / f"variant_{index}"
        shutil.rmtree(run, ignore_errors=True)
        pose = replace(pose, optim=replace(pose.optim, steps=10 * args.steps), validate_every=0)
        recipe = replace(SMALL_RECIPE, pose=pose)
        run_pose_stage(recipe, "pose", data, run, init=init, stop_after=args.steps)
        seconds = seconds_per_step(run)
        reference = reference or seconds
        print(f"| {name} | {seconds:.2f} | {3600 / seconds:.0f} | {reference / seconds:.2f} |")


if __name__ == "__main__":
    main()
