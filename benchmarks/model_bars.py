"""The shipped model against its bars, on data it never saw.

* tartanair_hospital_p000 (189 frames, resized to 320x240): ATE <= 0.34 m, 189/189 poses
* kitti_odometry_06_first51 (51 frames, resized to 612x184): ATE <= 0.08 m, 51/51
* euroc_v1_01_easy_first95 (nearly static, resized to 376x240): ATE < 1 cm
* the demo's `lights` sequence vs. the same scene and path in constant light: every frame
  posed and ATE <= 1.2x the constant-light ATE

Every figure is an ATE RMSE after Sim(3) alignment (the evaluation code of `salientvo eval`).

    python benchmarks/model_bars.py [--weights FILE] [--trials N] [--out DIR] [--method klt]
        [--patches-per-frame M] [--patch-lifetime N] [--keyframe-index K] [--image-margin PX]

(the last four replace the CPU preset's settings, as in `salientvo eval`; ``--method klt``
measures the odometry with the classical front end in the network's place, the reference
of docs/experiments/classical-front-end.md)
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import torch

from _common import SEQUENCES
from salientvo.cli.demo import demo_config
from salientvo.cli.evaluate import add_graph_options, graph_options
from salientvo.data.datasets import Dataset, find_sequences
from salientvo.data.synthetic.effects import EffectsConfig
from salientvo.data.synthetic.sequence import render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.eval.config import EvalConfig, Method
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark

LIGHTS_RATIO = 1.2
REAL = [
    # name, dataset, folder under the shared sequences, (width, height), ATE bar (m)
    ("tartanair_hospital_p000", Dataset.TARTANAIR, "tartanair_hospital_p000", (320, 240), 0.34),
    ("kitti_06_first51", Dataset.KITTI, "kitti_odometry_06_first51/sequences/06", (612, 184), 0.08),
    ("euroc_v1_01_easy_first95", Dataset.EUROC, "euroc_v1_01_easy_first95", (376, 240), 0.01),
]


def _score(sequences, config: EvalConfig, out: Path):
    run_benchmark(sequences, config, out)
    (score,) = score_and_report(out)
    trial = score.trials[0]
    ates = [t.ate_m for t in score.trials if t.ate_m is not None]
    return {
        "ate": max(ates) if len(ates) == len(score.trials) else None,
        "posed": min(t.posed_fraction for t in score.trials),
        "ms": trial.ms_per_frame,
        "status": ",".join(sorted({t.status for t in score.trials})),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the shipped CPU model")
    parser.add_argument("--trials", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("out/model_bars"))
    parser.add_argument(
        "--method", choices=[Method.ODOMETRY.value, Method.KLT.value], default="odometry"
    )
    add_graph_options(parser)
    args = parser.parse_args()
    graph = {**graph_options(args), "method": args.method}
    rows = []
    for name, dataset, folder, size, bar in REAL:
        root = SEQUENCES / folder
        if not root.is_dir():
            rows.append(f"| {name} | skipped: {root} absent | | | |")
            continue
        config = EvalConfig(weights=args.weights, trials=args.trials, resize=size, **graph)
        r = _score(find_sequences(dataset, root), config, args.out / name)
        ok = r["ate"] is not None and r["ate"] <= bar and r["posed"] == 1.0
        ate = "×" if r["ate"] is None else f"{r['ate']:.3f}"
        rows.append(
            f"| {name} | {ate} (worst of {args.trials}) | {r['posed']:.0%} | ≤ {bar} | "
            f"{'met' if ok else 'missed'} |"
        )
    lights = {}
    for label, effects in (("lights", None), ("constant light", EffectsConfig())):
        config = demo_config()
        if effects is not None:
            config = replace(config, effects=effects)
        folder = args.out / "synthetic" / label.replace(" ", "_")
        render_sequence(config, folder / "sequence")
        seq = read_tartanair(folder / "sequence")
        eval_config = EvalConfig(weights=args.weights, trials=args.trials, **graph)
        lights[label] = (_score([seq], eval_config, folder / "results"), seq)
    (a, seq_a), (b, seq_b) = lights["lights"], lights["constant light"]
    assert torch.equal(seq_a.ground_truth.T_world_cam.data, seq_b.ground_truth.T_world_cam.data)
    ratio = a["ate"] / b["ate"] if a["ate"] and b["ate"] else None
    ok = ratio is not None and ratio <= LIGHTS_RATIO and a["posed"] == 1.0
    rows.append(
        f"| demo scene, lights / constant light | {a['ate']:.3f} / {b['ate']:.3f} m "
        f"(ratio {ratio:.2f}) | {a['posed']:.0%} | ratio ≤ {LIGHTS_RATIO} | "
        f"{'met' if ok else 'missed'} |"
    )
    print("| sequence | ATE (m) | posed | bar | |")
    print("|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
