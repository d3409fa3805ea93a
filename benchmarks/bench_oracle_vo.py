"""Accuracy of the odometry's geometry with a flow oracle in place of the network.

    PYTHONPATH=. python benchmarks/bench_oracle_vo.py

For each (scene, motion), a seeded 100-frame synthetic sequence at 320×240 is tracked with
the CPU preset, the network replaced by the test suite's flow oracle (true reprojections
from the rendered depth and poses, Σ = 0 where occluded). Prints the ATE after Sim(3)
alignment, as metres and as a fraction of the path length.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import torch
from tests.vo.oracle import FlowOracle

from salientvo.data.synthetic.effects import LIGHTS_PRESET, EffectsConfig
from salientvo.data.synthetic.motion import MotionConfig
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.geometry.metrics import absolute_trajectory_error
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


def main() -> None:
    print("| scene | motion | effects | path m | ATE m | ATE / path |\n|---|---|---|---|---|---|")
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
            vo = VisualOdometry(FlowOracle(seq, CPU_PRESET.patches_per_frame), CPU_PRESET)
            K = torch.tensor(seq.calibration.intrinsics)
            for i in range(len(seq)):
                vo.track(
                    torch.from_numpy(seq.image(i)).permute(2, 0, 1), float(seq.timestamps[i]), K
                )
            ate = absolute_trajectory_error(seq.ground_truth, vo.finish(), "sim3").translation.rmse
            length = seq.ground_truth.path_length()
            name = "lights" if effects == LIGHTS_PRESET else "none"
            share = f"{100 * ate / length:.3f} %"
            print(f"| {scene} | {kind} | {name} | {length:.1f} | {ate:.4f} | {share} |", flush=True)


if __name__ == "__main__":
    main()
