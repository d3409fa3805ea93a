"""Accuracy of candidate CPU-preset graphs (patches per frame, lifetime, window) with the
shipped model: ATE after Sim(3) alignment, one trial, the code of `salientvo eval`.

    python experiments/cpu_preset_sweep.py --val HELD_OUT_DIR [--out DIR]

Sequences: tartanair_hospital_p000 at 320×240 and KITTI 06 (first 51 frames) at 612×184
from ../shared/data/sequences, and the held-out synthetic sequences of the shipped model.
Prints one markdown table (the patch-count table of docs/experiments/cpu-preset.md). The variants
are registered as extra presets of this process only (a benchmark, not the library).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from _common import SEQUENCES
from salientvo.data.datasets import Dataset, find_sequences
from salientvo.eval.config import EvalConfig
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark
from salientvo.train.clips import find_posed_sequences
from salientvo.vo.config import CPU_PRESET, PRESETS
from salientvo.vo.factory import PRESET_NETWORKS

BASE = replace(CPU_PRESET, patches_per_frame=48)
VARIANTS = {
    "48 patches": BASE,
    "24 patches": replace(BASE, patches_per_frame=24),
    "32 patches": replace(BASE, patches_per_frame=32),
    "48 patches, lifetime 6, window 5": replace(BASE, patch_lifetime=6, optimization_window=5),
    "32 patches, lifetime 6, window 6": replace(
        BASE, patches_per_frame=32, patch_lifetime=6, optimization_window=6
    ),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--val", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=Path("out/cpu_preset_sweep"))
    args = parser.parse_args()
    groups = [
        (find_sequences(Dataset.TARTANAIR, SEQUENCES / "tartanair_hospital_p000"), (320, 240)),
        (
            find_sequences(Dataset.KITTI, SEQUENCES / "kitti_odometry_06_first51/sequences/06"),
            (612, 184),
        ),
        (find_posed_sequences(args.val), None),
    ]
    header = None
    for i, (label, config) in enumerate(VARIANTS.items()):
        name = f"sweep{i}"
        PRESETS[name], PRESET_NETWORKS[name] = config, PRESET_NETWORKS["cpu"]
        cells, names = [], []
        for g, (sequences, size) in enumerate(groups):
            out = args.out / name / str(g)
            run_benchmark(sequences, EvalConfig(preset=name, resize=size), out)
            for score in score_and_report(out):
                ate = score.trials[0].ate_m
                names.append(score.sequence)
                cells.append("×" if ate is None else f"{ate:.3f}")
        if header is None:
            header = "| CPU preset | " + " | ".join(names) + " |"
            print(header + "\n|" + "---|" * (len(names) + 1))
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
