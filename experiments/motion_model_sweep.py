"""The motion model's damping (CPU preset, shipped model) on a synthetic tuning set.

    python experiments/motion_model_sweep.py [--weights FILE] [--trials 3]
                                                         [--out out/motion_model_sweep]

The tuning set is rendered here, as `salientvo synth --sequences 12 --seed 4 --frames 60
--size 320x240` would (textures from ../shared/data/photos where present): every scene
family and motion, with effects, seeds 40000-40011, which no training or validation set of
the shipped model uses. The shared real sequences play no part in the choice.

For each damping variant (translation, rotation), every sequence is tracked ``--trials``
times (trial = the odometry's seed) with the code of `salientvo eval`. Printed: the mean
ATE (Sim(3) alignment) per sequence, and per variant the geometric mean of its ATE ratio to
DPVO's damping (0.5, 0.5) and on how many sequences it is better.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from salientvo.eval.config import EvalConfig
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark
from salientvo.eval.tuning import tuning_sequences

#: (translation, rotation) damping; the first is the reference (DPVO's)
VARIANTS = ((0.5, 0.5), (0.7, 0.7), (0.9, 0.9), (0.9, 0.5), (1.0, 0.5))


def _mean_ates(weights: str | None, trials: int, damping: tuple[float, float], sequences, out):
    t, r = damping
    name = f"damping_{t}_{r}"
    config = EvalConfig(weights=weights, trials=trials, translation_damping=t, rotation_damping=r)
    run_benchmark(sequences, config, out / name)
    ates = {}
    for score in score_and_report(out / name):
        values = [trial.ate_m for trial in score.trials]
        ates[score.sequence] = math.inf if None in values else sum(values) / len(values)
    return ates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the shipped CPU model")
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("out/motion_model_sweep"))
    args = parser.parse_args()
    sequences = tuning_sequences(args.out / "tuning")
    results = {d: _mean_ates(args.weights, args.trials, d, sequences, args.out) for d in VARIANTS}
    reference = results[VARIANTS[0]]
    names = sorted(reference)
    print("| sequence | " + " | ".join(f"t {t}, r {r}" for t, r in VARIANTS) + " |")
    print("|---|" + "---|" * len(VARIANTS))
    for s in names:
        print(f"| {s} | " + " | ".join(f"{results[d][s]:.3f}" for d in VARIANTS) + " |")
    cells = []
    for d in VARIANTS:
        ratios = [results[d][s] / reference[s] for s in names]
        geo = math.exp(sum(math.log(x) for x in ratios) / len(ratios))
        cells.append(f"{geo:.3f} ({sum(x < 1 for x in ratios)}/{len(names)} better)")
    print("| geometric mean of ATE / (0.5, 0.5) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
