"""Which of the network's two outputs costs on real video, δ or Σ: each swapped for the
classical front end's (salientvo.eval.klt) on the network's own patches.

    python experiments/klt_hybrid.py WEIGHTS [WEIGHTS ...] [--trials 2] [--out DIR]
        [--patch-lifetime N] [--keyframe-index K] [--image-margin PX]

``shipped`` names the shipped model. The odometry (CPU preset with the given graph
settings) tracks tartanair_hospital_p000 (320×240) and kitti_odometry_06_first51
(612×184) with the network choosing the patches (its salient selection) and one of:

* ``network``: the network's δ and Σ (the control);
* ``klt``: Lucas-Kanade's δ and Σ (forward-backward check, Cauchy weight) for the
  network's patches;
* ``network δ, klt Σ``: the network's δ, weighted by Lucas-Kanade's Σ;
* ``klt δ, network Σ``: Lucas-Kanade's δ where its check passes (elsewhere the network's),
  weighted by the network's Σ.

The network runs in every mode (its hidden state goes on as in the control). Printed: the
Sim(3) ATE (m, mean over trials) per mode, and each trial's trajectory under ``--out``.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from _common import SEQUENCES
from salientvo.cli.evaluate import add_graph_options, graph_options
from salientvo.data.datasets import find_sequences
from salientvo.data.folder import FramePreparer
from salientvo.data.sequence import ImageSequence
from salientvo.eval.config import EvalConfig
from salientvo.eval.klt import KLTPredictor
from salientvo.geometry.metrics import absolute_trajectory_error
from salientvo.vo.factory import PRESET_NETWORKS, build_odometry
from salientvo.vo.predictor import (
    FlowPrediction,
    FlowRequest,
    NetworkPredictor,
    feature_grid_of,
)
from weights_ate import REAL

MODES = ("network", "klt", "network δ, klt Σ", "klt δ, network Σ")


class Hybrid:
    """The network's patches; δ and Σ from the network, Lucas-Kanade or one of each."""

    def __init__(self, network: NetworkPredictor, mode: str) -> None:
        self.network = network
        self.klt = KLTPredictor(network.num_patches)
        self.mode = mode
        self.hidden_dim = network.hidden_dim
        self.patch_radius = network.patch_radius
        self.feature_grid = feature_grid_of(network)

    def add_frame(self, frame_id: int, image: torch.Tensor, generator: torch.Generator):
        centres = self.network.add_frame(frame_id, image, generator)
        self.klt.add_frame(frame_id, image, torch.Generator().manual_seed(0))
        self.klt.centres_px[frame_id] = self.feature_grid.feature_to_image(centres).double().numpy()
        return centres

    def drop_frame(self, frame_id: int) -> None:
        self.network.drop_frame(frame_id)
        self.klt.drop_frame(frame_id)

    def predict(self, request: FlowRequest) -> FlowPrediction:
        net = self.network.predict(request)
        if self.mode == "network":
            return net
        klt = self.klt.predict(request)
        if self.mode == "klt":
            return replace(net, delta=klt.delta, weight=klt.weight)
        if self.mode == "network δ, klt Σ":
            return replace(net, weight=klt.weight)
        passed = klt.weight[:, :1] > 0
        return replace(net, delta=torch.where(passed, klt.delta, net.delta))


def track(weights: str | None, seq: ImageSequence, config: EvalConfig, mode: str, trial: int):
    setup = build_odometry(
        config.vo_config(trial), weights, network_if_random=PRESET_NETWORKS[config.preset]
    )
    vo = setup.odometry
    vo.predictor = Hybrid(vo.predictor, mode)
    prepare = FramePreparer(seq.calibration)
    first = prepare(seq.image(0), str(seq.image_paths[0]))
    h, w = first.shape[:2]
    transform = config.frame_transform(w, h, setup.training_size)
    K = torch.tensor(transform.intrinsics(seq.calibration.intrinsics, w, h))
    for i in range(len(seq)):
        frame = prepare(seq.image(i), str(seq.image_paths[i]))
        image = torch.from_numpy(transform(frame)).permute(2, 0, 1).contiguous()
        vo.track(image, float(seq.timestamps[i]), K)
    return vo.finish()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="+")
    parser.add_argument("--trials", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("out/klt_hybrid"))
    add_graph_options(parser)
    args = parser.parse_args()
    graph = graph_options(args)
    print("| weights | sequence | " + " | ".join(MODES) + " |")
    print("|---|---|" + "---|" * len(MODES))
    for index, weights in enumerate(args.weights):
        file = None if weights == "shipped" else weights
        for name, dataset, folder, size in REAL:
            row = []
            for seq in find_sequences(dataset, SEQUENCES / folder):
                config = EvalConfig(weights=file, resize=size, **graph)
                for m, mode in enumerate(MODES):
                    ates = []
                    for trial in range(args.trials):
                        estimate = track(file, seq, config, mode, trial)
                        out = args.out / f"w{index}" / name / f"mode{m}_trial{trial}.txt"
                        out.parent.mkdir(parents=True, exist_ok=True)
                        estimate.save_tum(out)
                        error = absolute_trajectory_error(seq.ground_truth, estimate, "sim3")
                        ates.append(error.translation.rmse)
                    row.append(float(np.mean(ates)) if ates else math.nan)
            cells = " | ".join(f"{a:.3f}" for a in row)
            print(f"| {weights} | {name} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
