"""Ablation in the spirit of the paper's Table VI: which training stages matter.

Trains, with one recipe (default ``micro``) and one seed, four variants: full (homography
pre-training → pose training → salient refining), without pre-training, without refining,
and with neither; the full model is also run with random instead of salient patches. Each
is scored (ATE RMSE after Sim(3) alignment, the mean of ``--trials`` odometry runs) on
held-out synthetic sequences and on the shared real sequences.

Finished training runs and evaluations are reused. The layout under ``--out`` is
``runs/pretrain/{feature,flow}``, ``runs/P/{pose,refine}`` (with pre-training) and
``runs/-/{pose,refine}`` (without), so runs trained elsewhere with the same recipe and data
can be linked in.

    python benchmarks/ablation.py --photos PHOTOS --train SEQS --val SEQS \
        [--test SEQS] [--recipe micro] [--trials 1] [--skip-training] [--out out/ablation]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace
from pathlib import Path

from _common import SEQUENCES
from salientvo.data.datasets import Dataset, find_sequences
from salientvo.eval.config import EvalConfig
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark
from salientvo.train.loop import WEIGHTS_FILE
from salientvo.train.recipes import RECIPES
from salientvo.train.stages import run_pose_stage, run_pretrain

REAL = [
    ("hospital", Dataset.TARTANAIR, "tartanair_hospital_p000", (320, 240)),
    ("kitti06", Dataset.KITTI, "kitti_odometry_06_first51/sequences/06", (612, 184)),
    ("tum_fr3", Dataset.TUM, "tum_fr3_long_office_household_17", (320, 240)),
]


@dataclass(frozen=True)
class Variant:
    name: str
    pretrain: bool
    refine: bool
    random_patches: bool = False


VARIANTS = [
    Variant("full", True, True),
    Variant("w/o homography pre-training", False, True),
    Variant("w/o salient refining", True, False),
    Variant("neither", False, False),
    Variant("full, random patches at inference", True, True, random_patches=True),
]


def _train(variant: Variant, args, recipe) -> Path | None:
    """The variant's weights, trained where missing (None: missing, and ``--skip-training``)."""
    # The pose stage depends only on the pre-training: the variants with and without
    # refining share it (runs/P/pose, runs/-/pose).
    root = args.out / "runs" / ("P" if variant.pretrain else "-")
    pose = root / "pose" / WEIGHTS_FILE
    final = root / "refine" / WEIGHTS_FILE if variant.refine else pose
    if final.is_file() or args.skip_training:
        return final if final.is_file() else None
    init = None
    if variant.pretrain:
        pre = args.out / "runs" / "pretrain"
        if not (pre / "flow" / WEIGHTS_FILE).is_file():
            run_pretrain(recipe, args.photos, pre)
        init = pre / "flow" / WEIGHTS_FILE
    if not pose.is_file():
        run_pose_stage(recipe, "pose", args.train, pose.parent, init=init, validation=args.val)
    if variant.refine:
        run_pose_stage(recipe, "refine", args.train, final.parent, init=pose)
    return final


def _ates(sequences, config: EvalConfig, out: Path) -> list[float | None]:
    run_benchmark(sequences, config, out)
    return [score.ate_mean for score in score_and_report(out)]


def _cell(ate: float | None) -> str:
    return "×" if ate is None else f"{ate:.3f}"


def _geometric_mean(ates: list[float | None]) -> float | None:
    if any(a is None for a in ates):
        return None
    return math.exp(sum(math.log(a) for a in ates) / len(ates))


@dataclass(frozen=True)
class VariantScores:
    #: mean ATE per held-out synthetic sequence (None: a failed run)
    synthetic: list[float | None]
    #: the real sequences' table cells
    real: list[str]


def _evaluate(variant: Variant, weights: Path, args, held_out) -> VariantScores:
    slug = variant.name.replace(" ", "_").replace("/", "").replace(",", "")
    selection = "random" if variant.random_patches else None
    base = EvalConfig(weights=str(weights), selection=selection, trials=args.trials)
    synthetic = _ates(held_out, base, args.out / "eval" / slug / "synthetic")
    real = []
    for name, dataset, folder, size in REAL:
        root = SEQUENCES / folder
        if not root.is_dir():
            real.append("–")
            continue
        config = replace(base, resize=size)
        sequences = find_sequences(dataset, root)
        real += [_cell(a) for a in _ates(sequences, config, args.out / "eval" / slug / name)]
    return VariantScores(synthetic, real)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", type=Path, required=True)
    parser.add_argument("--train", type=Path, required=True)
    parser.add_argument("--val", type=Path, required=True, help="validation during training")
    parser.add_argument("--test", type=Path, help="held-out synthetic sequences (default --val)")
    parser.add_argument("--recipe", default="micro", choices=sorted(RECIPES))
    parser.add_argument("--trials", type=int, default=1, help="odometry runs per sequence")
    parser.add_argument(
        "--skip-training", action="store_true", help="evaluate only the variants already trained"
    )
    parser.add_argument("--out", type=Path, default=Path("out/ablation"))
    args = parser.parse_args()
    recipe = RECIPES[args.recipe]
    held_out = find_sequences(Dataset.TARTANAIR, args.test or args.val)
    names = [s.name for s in held_out]
    summary, per_sequence = [], []
    for variant in VARIANTS:
        weights = _train(variant, args, recipe)
        if weights is None:
            summary.append(f"| {variant.name} | not trained |")
            continue
        scores = _evaluate(variant, weights, args, held_out)
        held = _cell(_geometric_mean(scores.synthetic))
        summary.append(f"| {variant.name} | {held} | " + " | ".join(scores.real) + " |")
        cells = " | ".join(map(_cell, scores.synthetic))
        per_sequence.append(f"| {variant.name} | {cells} |")
    print(f"ATE (m, Sim(3)), recipe {args.recipe}, one training seed, mean of {args.trials} trials")
    header = [f"held-out synthetic ({len(names)}, geometric mean)"] + [n for n, *_ in REAL]
    print("| variant | " + " | ".join(header) + " |")
    print("|---|" + "---|" * len(header))
    print("\n".join(summary))
    print("\nPer held-out synthetic sequence:")
    print("| variant | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    print("\n".join(per_sequence))


if __name__ == "__main__":
    main()
