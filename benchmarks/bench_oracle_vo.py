"""Accuracy of the odometry's geometry with a flow oracle in place of the network.

    python benchmarks/bench_oracle_vo.py [--reach PX] [--noise PX] [--persistent-noise]
        [--lag SHARE] [--preset JSON]

For each (scene, motion), a seeded 100-frame synthetic sequence at 320×240 is tracked with
the CPU preset, the network replaced by the flow oracle of :mod:`salientvo.eval.oracle`
(true reprojections from the rendered depth and poses, Σ = 0 where occluded). Prints the
ATE after Sim(3) alignment, as metres and as a fraction of the path length, and the mean
rotation error over 5 frames (rotation RPE) against the mean rotation over 5 frames.

``--reach PX`` limits the oracle to true reprojections within PX feature pixels of the
current ones (beyond: δ = 0, Σ = 0), as a network's correlation window limits it;
``--noise PX`` adds seeded Gaussian noise of PX feature pixels per axis to every visible δ
(Σ stays 1), as a network's imprecision, drawn anew on every update or, with
``--persistent-noise``, once per edge and kept (a network's error at its fixed point);
``--lag SHARE`` has δ remove only 1 − SHARE of each residual;
``--preset JSON`` overrides fields of the CPU preset, e.g. '{"rotation_damping": 1.0}'.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from dataclasses import replace
from pathlib import Path

import torch

from salientvo.data.synthetic.effects import LIGHTS_PRESET, EffectsConfig
from salientvo.data.synthetic.motion import MotionConfig
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.eval.oracle import FlowOracle
from salientvo.geometry.metrics import (
    absolute_trajectory_error,
    rotation_over_window,
)
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.odometry import VisualOdometry

CASES = (
    ("room", "walk", EffectsConfig()),
    ("corridor", "forward", EffectsConfig()),
    ("room", "handheld", EffectsConfig()),
    ("corridor", "handheld", LIGHTS_PRESET),
    ("street", "driving", EffectsConfig()),
    ("open", "rotation", EffectsConfig()),
)
FRAMES = 100
RPE_WINDOW = 5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reach", type=float, default=math.inf, help="feature pixels")
    parser.add_argument("--noise", type=float, default=0.0, help="feature pixels per axis")
    parser.add_argument("--persistent-noise", action="store_true", help="one draw per edge")
    parser.add_argument("--lag", type=float, default=0.0, help="share of the residual left")
    parser.add_argument("--preset", type=json.loads, default={}, help="CPU preset overrides")
    args = parser.parse_args()
    preset = replace(CPU_PRESET, **args.preset)
    noise = f"{args.noise} px" + (" (persistent)" if args.persistent_noise else "")
    print(f"reach {args.reach} px, noise {noise}, lag {args.lag}, preset overrides {args.preset}\n")
    print(
        "| scene | motion | effects | path m | ATE m | ATE / path | rotation RPE / 5 frames (deg) |"
    )
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for k, (scene, kind, effects) in enumerate(CASES):
            config = SynthConfig(
                frames=FRAMES,
                seed=5,
                scene=scene,
                motion=MotionConfig(kind=kind),
                effects=effects,
                width=320,
                height=240,
            )
            render_sequence(config, Path(tmp) / str(k))
            seq = read_tartanair(Path(tmp) / str(k))
            oracle = FlowOracle(
                seq,
                preset.patches_per_frame,
                reach_px=args.reach,
                noise_px=args.noise,
                persistent_noise=args.persistent_noise,
                lag=args.lag,
            )
            vo = VisualOdometry(oracle, preset)
            K = torch.tensor(seq.calibration.intrinsics)
            for i in range(len(seq)):
                vo.track(
                    torch.from_numpy(seq.image(i)).permute(2, 0, 1), float(seq.timestamps[i]), K
                )
            estimate = vo.finish()
            ate = absolute_trajectory_error(seq.ground_truth, estimate, "sim3").translation.rmse
            rotation = rotation_over_window(seq.ground_truth, estimate, RPE_WINDOW)
            rpe, motion = rotation.error_deg, rotation.motion_deg
            length = seq.ground_truth.path_length()
            name = "lights" if effects == LIGHTS_PRESET else "none"
            share = f"{100 * ate / length:.3f} %"
            rotation = f"{rpe:.2f} of {motion:.2f}"
            row = f"| {scene} | {kind} | {name} | {length:.1f} | {ate:.4f} | {share} | {rotation} |"
            print(row, flush=True)


if __name__ == "__main__":
    main()
