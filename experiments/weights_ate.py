"""The odometry's ATE with several weights files, side by side: the synthetic tuning set
and the two real sequences with bars, at the model's resolution.

    python experiments/weights_ate.py WEIGHTS [WEIGHTS ...] [--trials 1]
        [--tuning DIR] [--out out/weights_ate] [--patch-lifetime N] [--keyframe-index K]
        [--image-margin PX] [--translation-damping D] [--preset cpu|paper] [--patches-per-frame M]
        [--edge-ratio R]

``shipped`` names the shipped model. Per weights: the mean ATE (Sim(3), `salientvo eval`'s
code, the CPU preset) over ``--trials`` trials on each sequence of the tuning set
(experiments/_common.py; rendered into ``--tuning`` unless it is there) and on
tartanair_hospital_p000 (320×240) and kitti_odometry_06_first51 (612×184); printed: a table
of the tuning set's geometric-mean ATE and the real sequences' ATE. ``--preset`` picks the
preset (default cpu); ``--patches-per-frame``, ``--patch-lifetime``, ``--keyframe-index``,
``--image-margin`` and ``--translation-damping`` override the preset's, ``--edge-ratio``
adds the salient selection's edge test (docs/experiments/aperture.md)
(docs/experiments/hidden-edges.md, docs/experiments/motion-model.md).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from _common import SEQUENCES
from salientvo.cli.evaluate import add_graph_options, graph_options
from salientvo.data.datasets import Dataset, find_sequences
from salientvo.eval.config import EvalConfig
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark
from salientvo.eval.tuning import tuning_sequences

REAL = (
    ("hospital", Dataset.TARTANAIR, "tartanair_hospital_p000", (320, 240)),
    ("kitti06", Dataset.KITTI, "kitti_odometry_06_first51/sequences/06", (612, 184)),
)


def mean_ates(sequences, config: EvalConfig, out: Path) -> dict[str, float]:
    run_benchmark(sequences, config, out)
    return {
        score.sequence: (score.ate_mean if score.ate_mean is not None else math.nan)
        for score in score_and_report(out)
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="+")
    parser.add_argument("--trials", type=int, default=1)
    parser.add_argument("--tuning", type=Path, default=Path("out/tuning"))
    parser.add_argument("--out", type=Path, default=Path("out/weights_ate"))
    add_graph_options(parser)
    parser.add_argument("--translation-damping", type=float, default=None)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--edge-ratio", type=float, default=None)
    args = parser.parse_args()
    graph = {
        "preset": args.preset,
        **graph_options(args),
        "translation_damping": args.translation_damping,
        "edge_ratio": args.edge_ratio,
    }
    tuning = tuning_sequences(args.tuning)
    print("| weights | tuning set, geometric mean m | hospital m | KITTI 06 m |")
    print("|---|---|---|---|")
    for index, weights in enumerate(args.weights):
        file = None if weights == "shipped" else weights
        out = args.out / f"w{index}"
        config = EvalConfig(weights=file, trials=args.trials, **graph)
        ates = mean_ates(tuning, config, out / "tuning")
        geometric = math.exp(sum(math.log(a) for a in ates.values()) / len(ates))
        real = []
        for name, dataset, folder, size in REAL:
            sequences = find_sequences(dataset, SEQUENCES / folder)
            config = EvalConfig(weights=file, trials=args.trials, resize=size, **graph)
            scores = mean_ates(sequences, config, out / name)
            real.append(next(iter(scores.values())))
        print(f"| {weights} | {geometric:.3f} | {real[0]:.3f} | {real[1]:.3f} |", flush=True)


if __name__ == "__main__":
    main()
