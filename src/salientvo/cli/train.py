"""``salientvo train``: the three training stages (pretrain, pose, refine) from a recipe.

Run with ``torchrun --nproc-per-node N -m salientvo train ...`` for data parallelism
(gloo on CPU, NCCL on GPU); the batch of each step is split over the processes.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path

import torch
from tqdm import tqdm

from salientvo.cli.runtime import (
    EXIT_INPUT,
    EXIT_OK,
    EXIT_TRAINING_STOPPED,
    ReceivedSignals,
    deterministic_cuda,
    interruption_status,
    interruptions_recorded,
    output_path_problem,
)
from salientvo.data.images import ImageReadError
from salientvo.data.sequence import DatasetFormatError
from salientvo.eval.flow import FlowCorrectionConfig, flow_correction
from salientvo.models import shipped_weights
from salientvo.nn.network import WeightsError
from salientvo.train.clips import DataSource, find_posed_sequences
from salientvo.train.distributed import init_from_env
from salientvo.train.loop import TrainingError
from salientvo.train.recipes import RECIPES, Recipe, with_seed
from salientvo.train.stages import CONFIG_FILE, TrainingMonitor, run_pose_stage, run_pretrain
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.predictor import NetworkPredictor

#: losses shown in the progress bar, when a stage logs them
SHOWN = (
    "loss",
    "feature_salient",
    "flow",
    "translation_err",
    "rotation_err_deg",
    "val_ate",
    "flow_residual_px",
)
#: ``--init`` value naming the shipped model
SHIPPED = "shipped"
#: the flow gate's start displacement (feature pixels)
GATE_OFFSET_PX = 4.0


#: what each maintained recipe is for (``--help``)
RECIPE_SUMMARIES = {
    "paper": "the paper's schedule and network (a GPU's work)",
    "small": "the shipped CPU model: CPU network at 320x240, shorter clips, fewer patches",
    "finetune": "adapt a trained model (--init shipped or given weights) to your recordings",
    "micro": "minutes per stage on a CPU: for tests",
}
EXPERIMENTAL_NOTE = (
    "Experimental recipes (docs/training.md) run from a source checkout with "
    "'python experiments/train_experimental.py STAGE --recipe NAME ...'."
)
DATA_HELP = {
    "pretrain": "a folder of photos (the homography pre-training)",
    "pose": "a folder of sequences with poses in any layout salientvo eval reads (TartanAir, "
    "7-Scenes, TUM, EuRoC, KITTI, OIVIO, folder); repeatable, each with an optional sampling "
    "weight (default 1)",
}
DATA_HELP["refine"] = DATA_HELP["pose"]
STAGE_HELP = {
    "pretrain": "self-supervised homography pre-training on photos (features, then flow)",
    "pose": "pose-only training on posed sequences",
    "refine": "salient-patch refining on posed sequences",
}


def _recipes_epilog(recipes: dict[str, Recipe]) -> str:
    lines = ["recipes:"]
    for name in sorted(recipes):
        lines.append(f"  {name:<16} {RECIPE_SUMMARIES.get(name, 'experimental')}")
    if set(recipes) <= set(RECIPE_SUMMARIES):
        lines += ["", EXPERIMENTAL_NOTE]
    return "\n".join(lines)


def _common_options(recipes: dict[str, Recipe]) -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--recipe", choices=sorted(recipes), default="small", help="training recipe (see below)"
    )
    common.add_argument("--out", required=True, type=Path, help="run folder")
    common.add_argument(
        "--init",
        default=None,
        help="start from these weights (.safetensors), or 'shipped' for the shipped model of "
        "the recipe's architecture",
    )
    common.add_argument("--resume", action="store_true", help="continue from the run's checkpoint")
    common.add_argument(
        "--stop-after",
        type=int,
        default=None,
        help="stop (with a checkpoint) after this many steps; continue later with --resume",
    )
    common.add_argument(
        "--seed",
        type=int,
        default=None,
        help="training seed of every stage (default: the recipe's, 0); recorded in the run",
    )
    common.add_argument("--device", default="cpu", help="cpu or cuda")
    return common


def _add_pose_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--val", type=Path, default=None, help="held-out sequences for validation ATE")
    p.add_argument(
        "--photos",
        type=Path,
        default=None,
        help="photos for the recipe's homography flow term, where it has one",
    )
    p.add_argument(
        "--flow-gate-every",
        type=int,
        default=0,
        help="every N steps, measure how far the network corrects a displaced reprojection "
        "on the --val sequences (rendered, with depth: salientvo.eval.flow) and stop the run "
        "if the residual of a 4-pixel displacement after 8 updates is above "
        "--flow-gate-max-px (0: no gate)",
    )
    p.add_argument(
        "--flow-gate-max-px", type=float, default=1.0, help="the flow gate's bound, feature pixels"
    )


def add_parser(
    subparsers: argparse._SubParsersAction, recipes: dict[str, Recipe] | None = None
) -> None:
    """The ``train`` command with these recipes to choose from (default: the maintained
    ones, :data:`salientvo.train.recipes.RECIPES`), one sub-command per stage."""
    recipes = RECIPES if recipes is None else recipes
    epilog = _recipes_epilog(recipes)
    p = subparsers.add_parser(
        "train",
        help="train a network: homography pre-training, pose-only training, salient refining",
        description=__doc__,
        epilog=epilog,
    )
    common = _common_options(recipes)
    stages = p.add_subparsers(title="stages", metavar="STAGE", dest="stage", required=True)
    for stage, summary in STAGE_HELP.items():
        sp = stages.add_parser(
            stage, parents=[common], help=summary, description=summary, epilog=epilog
        )
        sp.add_argument(
            "--data", required=True, action="append", metavar="PATH[:WEIGHT]", help=DATA_HELP[stage]
        )
        if stage == "pretrain":
            sp.add_argument(
                "--flow-only",
                action="store_true",
                help="only the flow sub-stage, from --init (more flow pre-training for "
                "trained weights)",
            )
            sp.set_defaults(val=None, photos=None, flow_gate_every=0, flow_gate_max_px=1.0)
        else:
            _add_pose_options(sp)
        sp.set_defaults(handler=main, recipes=recipes)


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


def flow_gate(validation: Path, every: int, max_px: float) -> TrainingMonitor:
    """The flow gate: the median residual of a ``GATE_OFFSET_PX`` displacement after the
    flow audit's updates (:func:`salientvo.eval.flow.flow_correction`, the CPU preset's
    patches) on the held-out sequences, logged as ``flow_residual_px``; above ``max_px``
    the run stops."""
    sequences = find_posed_sequences(validation)
    config = FlowCorrectionConfig(offsets_px=(GATE_OFFSET_PX,))

    def measure(model) -> dict[str, float]:
        predictor = NetworkPredictor(
            model, CPU_PRESET.patches_per_frame, salient=True, nms_radius=CPU_PRESET.nms_radius
        )
        result = flow_correction(predictor, sequences, config)
        return {"flow_residual_px": result.median_error_px[0][-1]}

    def stop(measured: dict[str, float]) -> str | None:
        residual = measured["flow_residual_px"]
        if residual > max_px:
            return (
                f"flow gate: a {GATE_OFFSET_PX:g}-pixel displacement is left at {residual:.2f} "
                f"pixels after {config.iterations} updates (bound {max_px:g})"
            )
        return None

    return TrainingMonitor(every=every, measure=measure, stop=stop)


def _init_weights(init: str | None, recipe: Recipe) -> Path | None:
    if init is None:
        return None
    if init != SHIPPED:
        return Path(init)
    shipped = shipped_weights(recipe.network)
    if shipped is None:
        raise TrainingError(f"--init shipped: no model of the '{recipe.name}' architecture ships")
    return shipped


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

    # A single process stops cleanly on SIGINT/SIGTERM; a distributed one keeps the
    # default handlers (torchrun ends all its processes together).
    single = int(os.environ.get("WORLD_SIZE", "1")) == 1
    signal_guard = interruptions_recorded() if single else contextlib.nullcontext(ReceivedSignals())
    with signal_guard as signals:

        def interrupted() -> bool:
            return signals.signum is not None

        try:
            problem = output_path_problem(args.out / CONFIG_FILE)
            if problem is not None:
                raise TrainingError(f"--out {problem}")
            init = _init_weights(args.init, recipe)
            device = _device(args.device)
            info = init_from_env(device)
            if args.stage == "pretrain":
                if len(args.data) != 1:
                    raise TrainingError("pretrain reads one folder of photos (one --data)")
                result = run_pretrain(
                    recipe,
                    Path(args.data[0]),
                    args.out,
                    init,
                    args.resume,
                    info,
                    progress,
                    device,
                    args.stop_after,
                    flow_only=args.flow_only,
                    interrupted=interrupted,
                )
            else:
                monitor = None
                if args.flow_gate_every > 0:
                    if args.val is None:
                        raise TrainingError("--flow-gate-every needs held-out renders (--val)")
                    monitor = flow_gate(args.val, args.flow_gate_every, args.flow_gate_max_px)
                result = run_pose_stage(
                    recipe,
                    args.stage,
                    [DataSource.parse(text) for text in args.data],
                    args.out,
                    init,
                    args.resume,
                    args.val,
                    info,
                    progress,
                    device,
                    args.stop_after,
                    args.photos,
                    monitor,
                    interrupted,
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
            return EXIT_INPUT
        finally:
            if bar is not None:
                bar.close()
        if info.is_main:
            if result.interrupted:
                print(
                    f"salientvo train: interrupted after step {result.steps_done}; the checkpoint "
                    "is saved: continue with --resume",
                    file=sys.stderr,
                )
                return interruption_status(signals.signum)
            if result.stopped is not None:
                print(f"salientvo train: stopped after step {result.steps_done}: {result.stopped}")
                return EXIT_TRAINING_STOPPED
            if result.weights.is_file():
                print(f"weights: {result.weights} ({result.steps_done} steps)")
            else:
                print(f"stopped after step {result.steps_done}; continue with --resume")
            if result.skipped_steps:
                print(f"{result.skipped_steps} steps skipped (non-finite gradients)")
        return EXIT_OK
