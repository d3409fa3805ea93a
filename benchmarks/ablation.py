"""Ablation in the spirit of the paper's Table VI: which training stages matter.

Trains, with one recipe (default ``micro``) and one seed, four variants: full (homography
pre-training → pose training → salient refining), without pre-training, without refining,
and with neither; the full model is also run with random instead of salient patches. Each
is scored (ATE RMSE after Sim(3) alignment, one trial) on held-out synthetic sequences and
on the shared real sequences. Finished training runs and evaluations are reused.

    PYTHONPATH=. python benchmarks/ablation.py --photos PHOTOS --train SEQS --val SEQS \
        [--recipe micro] [--out out/ablation]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

from tests.helpers import SEQUENCES

from salientvo.eval.benchmark import EvalConfig, run_benchmark, score_results
from salientvo.eval.datasets import Dataset, find_sequences
from salientvo.train.config import RECIPES
from salientvo.train.loop import WEIGHTS_FILE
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


def _train(variant: Variant, args, recipe) -> Path:
    tag = f"{'P' if variant.pretrain else '-'}{'R' if variant.refine else '-'}"
    root = args.out / "runs" / tag
    init = None
    if variant.pretrain:
        pre = args.out / "runs" / "pretrain"
        if not (pre / "flow" / WEIGHTS_FILE).is_file():
            run_pretrain(recipe, args.photos, pre)
        init = pre / "flow" / WEIGHTS_FILE
    pose = root / "pose"
    if not (pose / WEIGHTS_FILE).is_file():
        run_pose_stage(recipe, "pose", args.train, pose, init=init, validation=args.val)
    if not variant.refine:
        return pose / WEIGHTS_FILE
    refine = root / "refine"
    if not (refine / WEIGHTS_FILE).is_file():
        run_pose_stage(recipe, "refine", args.train, refine, init=pose / WEIGHTS_FILE)
    return refine / WEIGHTS_FILE


def _ate(sequences, config: EvalConfig, out: Path) -> list[str]:
    run_benchmark(sequences, config, out)
    cells = []
    for score in score_results(out):
        ate = score.ate_mean
        cells.append("×" if ate is None else f"{ate:.3f}")
    return cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", type=Path, required=True)
    parser.add_argument("--train", type=Path, required=True)
    parser.add_argument("--val", type=Path, required=True)
    parser.add_argument("--recipe", default="micro", choices=sorted(RECIPES))
    parser.add_argument("--out", type=Path, default=Path("out/ablation"))
    args = parser.parse_args()
    recipe = RECIPES[args.recipe]
    held_out = find_sequences(Dataset.TARTANAIR, args.val)
    header = [s.name for s in held_out] + [name for name, *_ in REAL]
    rows = []
    for variant in VARIANTS:
        weights = _train(variant, args, recipe)
        slug = variant.name.replace(" ", "_").replace("/", "").replace(",", "")
        selection = "random" if variant.random_patches else None
        base = EvalConfig(weights=str(weights), selection=selection)
        cells = _ate(held_out, base, args.out / "eval" / slug / "synthetic")
        for name, dataset, folder, size in REAL:
            root = SEQUENCES / folder
            if not root.is_dir():
                cells.append("–")
                continue
            config = replace(base, resize=size)
            cells += _ate(find_sequences(dataset, root), config, args.out / "eval" / slug / name)
        rows.append(f"| {variant.name} | " + " | ".join(cells) + " |")
    print(f"ATE (m, Sim(3)), recipe {args.recipe}, one training seed, one trial")
    print("| variant | " + " | ".join(header) + " |")
    print("|---|" + "---|" * len(header))
    print("\n".join(rows))


if __name__ == "__main__":
    main()
