"""``salientvo train``: the three training stages (pretrain, pose, refine) from a recipe.

Run with ``torchrun --nproc-per-node N -m salientvo train ...`` for data parallelism
(gloo on CPU, NCCL on GPU); the batch of each step is split over the processes.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch
from tqdm import tqdm

from salientvo.cli.runtime import deterministic_cuda
from salientvo.data.images import ImageReadError
from salientvo.data.sequence import DatasetFormatError
from salientvo.nn.network import WeightsError
from salientvo.train.distributed import init_from_env
from salientvo.train.loop import TrainingError
from salientvo.train.recipes import RECIPES, Recipe, with_seed
from salientvo.train.stages import run_pose_stage, run_pretrain

#: losses shown in the progress bar, when a stage logs them
SHOWN = ("loss", "feature_salient", "flow", "translation_err", "rotation_err_deg", "val_ate")


def add_parser(
    subparsers: argparse._SubParsersAction, recipes: dict[str, Recipe] | None = None
) -> None:
    """The ``train`` command with these recipes to choose from (default: the maintained
    ones, :data:`salientvo.train.recipes.RECIPES`)."""
    recipes = RECIPES if recipes is None else recipes
    p = subparsers.add_parser(
        "train",
        help="train a network: homography pre-training, pose-only training, salient refining",
        description=__doc__,
    )
    p.add_argument("stage", choices=["pretrain", "pose", "refine"])
    p.add_argument("--recipe", choices=sorted(recipes), default="small")
    p.add_argument(
        "--data",
        required=True,
        type=Path,
        help="pretrain: a folder of photos; pose/refine: TartanAir-layout sequences with poses",
    )
    p.add_argument("--out", required=True, type=Path, help="run folder")
    p.add_argument("--init", type=Path, default=None, help="start from these weights")
    p.add_argument("--resume", action="store_true", help="continue from the run's checkpoint")
    p.add_argument(
        "--val", type=Path, default=None, help="held-out sequences for validation ATE (pose)"
    )
    p.add_argument(
        "--stop-after",
        type=int,
        default=None,
        help="stop (with a checkpoint) after this many steps; continue later with --resume",
    )
    p.add_argument(
        "--photos",
        type=Path,
        default=None,
        help="pose/refine: photos for the recipe's homography flow term, where it has one",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="training seed of every stage (default: the recipe's, 0); recorded in the run",
    )
    p.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    p.set_defaults(handler=main, recipes=recipes)


def _device(name: str) -> torch.device:
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise TrainingError("--device cuda: no CUDA device is available")
        local = int(os.environ.get("LOCAL_RANK", "0"))
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
        deterministic_cuda(name)
    return device


def main(args: argparse.Namespace) -> int:
    recipe = args.recipes[args.recipe]
    if args.seed is not None:
        recipe = with_seed(recipe, args.seed)
    bar = None

    def progress(step: int, total: int, metrics: dict[str, float]) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, initial=step - 1, unit="step", dynamic_ncols=True)
        bar.update(1)
        bar.set_postfix({k: f"{metrics[k]:.3g}" for k in SHOWN if k in metrics})

    try:
        device = _device(args.device)
        info = init_from_env(device)
        if args.stage == "pretrain":
            result = run_pretrain(
                recipe,
                args.data,
                args.out,
                args.init,
                args.resume,
                info,
                progress,
                device,
                args.stop_after,
            )
        else:
            result = run_pose_stage(
                recipe,
                args.stage,
                args.data,
                args.out,
                args.init,
                args.resume,
                args.val,
                info,
                progress,
                device,
                args.stop_after,
                args.photos,
            )
    except (
        TrainingError,
        DatasetFormatError,
        ImageReadError,
        WeightsError,
        FileNotFoundError,
        ValueError,
    ) as exc:
        print(f"salientvo train: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if bar is not None:
            bar.close()
    if info.is_main:
        if result.weights.is_file():
            print(f"weights: {result.weights} ({result.steps_done} steps)")
        else:
            print(f"stopped after step {result.steps_done}; continue with --resume")
        if result.skipped_steps:
            print(f"{result.skipped_steps} steps skipped (non-finite gradients)")
    return 0
