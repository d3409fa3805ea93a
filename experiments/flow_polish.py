"""More homography flow training for a network that has been through pose training.

    python experiments/flow_polish.py --init WEIGHTS --photos PHOTOS --out RUN \
        [--steps 600] [--lr 5e-5] [--seed 0] [--resume] [--stop-after N]

The `small` recipe's flow sub-stage (self-supervised: synthetic homographies of the photos,
the flow NLL over 6 updates, every parameter trained) run again from ``WEIGHTS`` with its
own step count and peak learning rate, without the feature sub-stage before it. The
question it serves: does a network whose δ is more precise on the odometry's edges track
better (docs/experiments/sub-pixel-error.md)? Writes RUN/config.json (the stage's settings
and the start weights) and RUN/weights.safetensors; ``--resume`` continues RUN's checkpoint.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import asdict, replace
from pathlib import Path

from salientvo.nn.network import load_weights
from salientvo.train.loop import train
from salientvo.train.recipes import SMALL_RECIPE
from salientvo.train.stages import PretrainTask


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", type=Path, required=True)
    parser.add_argument("--photos", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--lr", type=float, default=5e-5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--stop-after", type=int, default=None)
    args = parser.parse_args()
    flow = SMALL_RECIPE.flow
    stage = replace(flow, optim=replace(flow.optim, steps=args.steps, lr=args.lr, seed=args.seed))
    model = load_weights(args.init)
    model.training_size = (stage.homography.width, stage.homography.height)
    task = PretrainTask(model, stage, args.photos)
    args.out.mkdir(parents=True, exist_ok=True)
    record = {
        "stage": "flow-polish",
        "init": {
            "path": str(args.init.resolve()),
            "sha256": hashlib.sha256(args.init.read_bytes()).hexdigest(),
        },
        "settings": asdict(stage),
    }
    config_text = json.dumps(json.loads(json.dumps(record, default=str)), indent=2)
    (args.out / "config.json").write_text(config_text)
    result = train(task, stage.optim, args.out, args.resume, stop_after=args.stop_after)
    print(f"weights: {result.weights} ({result.steps_done} steps)")


if __name__ == "__main__":
    main()
