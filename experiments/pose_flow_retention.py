"""Does pose training keep the flow pre-training taught? Short pose runs, measured as they go.

    python experiments/pose_flow_retention.py --init FLOW_WEIGHTS --data TRAIN_DIR
        [--variant identity|scale10|disturbed|spread|tracked] [--steps 200] [--every 50]
        [--tuning DIR] [--edges NAME ...] [--out out/pose_flow_retention]

A `small` pose stage (its full one-cycle schedule, so the first steps see the learning rate
the real run does) is run for ``--steps`` steps from ``--init`` (the flow pre-training's
weights), in chunks of ``--every``; after each chunk its weights go through
:mod:`salientvo.eval.flow` on the tuning set (``--tuning``, TartanAir layout with depth;
else the synthetic tuning set of experiments/_common.py): the median distance to the truth after
8 updates from displacements of 1, 2, 4 and 8 feature pixels. Variants of the pose stage:
``identity`` is `small`'s (DPVO's start); ``scale10`` clamps the alignment's scale at 10
(DPVO's clamp) instead of 100; ``disturbed`` starts from the disturbed ground truth
(`small-disturbed`'s ``PerturbedStart()``); ``spread`` multiplies each clip's noise by a
factor drawn from (0, 1), so some clips start near the truth; ``tracked`` also starts the
frames the unroll adds at the CPU preset's motion-model prediction. Validation is off.
With ``--edges`` the odometry also runs over those tuning sequences after each chunk and
prints :mod:`salientvo.eval.edge_flow`'s audit of its edges.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import torch

from salientvo.eval.edge_flow import audit_edges
from salientvo.eval.flow import FlowCorrectionConfig, flow_correction
from salientvo.eval.tuning import benchmark_sequences
from salientvo.train.config import PerturbedStart, PoseStageConfig
from salientvo.train.recipes import SMALL_RECIPE
from salientvo.train.stages import run_pose_stage
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import build_odometry

OFFSETS_PX = (1.0, 2.0, 4.0, 8.0)
#: the DPVO clamp the ``scale10`` variant tries
DPVO_MAX_SCALE = 10.0
#: the ``spread`` variant's per-clip noise factor range
SPREAD_NOISE_SCALE = (0.0, 1.0)
CHECKPOINT_WEIGHTS = Path("checkpoint") / "model.safetensors"


def variant_config(name: str) -> PoseStageConfig:
    pose = replace(SMALL_RECIPE.pose, validate_every=0)
    if name == "identity":
        return pose
    if name == "scale10":
        return replace(pose, max_scale=DPVO_MAX_SCALE)
    if name == "disturbed":
        return replace(pose, start=PerturbedStart())
    if name == "spread":
        return replace(pose, start=PerturbedStart(noise_scale=SPREAD_NOISE_SCALE))
    if name == "tracked":
        return replace(
            pose,
            start=PerturbedStart(added_frames_from_motion_model=True),
            translation_damping=CPU_PRESET.translation_damping,
            rotation_damping=CPU_PRESET.rotation_damping,
        )
    raise ValueError(f"unknown variant {name!r}")


def _after_8_updates(weights: Path | str, sequences) -> list[float]:
    setup = build_odometry(replace(CPU_PRESET, patches_per_frame=64), weights)
    config = FlowCorrectionConfig(offsets_px=OFFSETS_PX)
    result = flow_correction(setup.odometry.predictor, sequences, config)
    return [errors[-1] for errors in result.median_error_px]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--variant", default="disturbed")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--every", type=int, default=50)
    parser.add_argument("--tuning", type=Path, default=None)
    parser.add_argument("--edges", nargs="*", default=[], help="tuning sequences to audit")
    parser.add_argument("--out", type=Path, default=Path("out/pose_flow_retention"))
    args = parser.parse_args()
    torch.manual_seed(0)
    sequences = benchmark_sequences(args.tuning, args.out / "tuning")
    audited = [s for s in sequences if s.name in set(args.edges)]
    recipe = replace(SMALL_RECIPE, name=f"small-{args.variant}", pose=variant_config(args.variant))
    run_dir = args.out / args.variant
    print("| pose steps | " + " | ".join(f"from {o:g} px" for o in OFFSETS_PX) + " |")
    print("|---" * (len(OFFSETS_PX) + 1) + "|")
    errors = _after_8_updates(args.init, sequences)
    print("| 0 | " + " | ".join(f"{e:.2f}" for e in errors) + " |", flush=True)
    for done in range(args.every, args.steps + 1, args.every):
        run_pose_stage(
            recipe,
            "pose",
            args.data,
            run_dir,
            init=args.init,
            resume=done > args.every,
            stop_after=args.every,
        )
        weights = run_dir / CHECKPOINT_WEIGHTS
        errors = _after_8_updates(weights, sequences)
        print(f"| {done} | " + " | ".join(f"{e:.2f}" for e in errors) + " |", flush=True)
        if audited:
            predictor = build_odometry(CPU_PRESET, weights).odometry.predictor
            print(
                f"\nedges after {done} steps:\n",
                audit_edges(predictor, audited, CPU_PRESET).summary.table(),
                "\n",
                flush=True,
            )


if __name__ == "__main__":
    main()
