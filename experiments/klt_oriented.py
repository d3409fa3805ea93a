"""Does an oriented confidence save the odometry on hospital's tiled walls?

    python experiments/klt_oriented.py [klt | shipped | WEIGHTS ...] [--trials 6] [--out DIR]

The odometry (CPU preset) with the classical front end (``klt``: salientvo.eval.klt) or a
network (``shipped`` or a weights file) on tartanair_hospital_p000 (320×240) and
kitti_odometry_06_first51 (612×184), twice: with the per-axis Σ (the same weight on x and
y), and with each edge's Σ turned to the axes of the structure tensor at the patch centre
in its source image (Lucas-Kanade's information is that tensor): the mean of the two
weights across the strongest gradient, λmin/λmax of it along the weakest (along a
straight line: about none), handed to the bundle adjustment as the prediction's ``axes``.
For ``klt`` the oriented arm is the front end's default (``KLTConfig.oriented``), the
per-axis arm the front end with it off. Printed: the Sim(3) ATE (m) of each trial and
their mean.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import cv2
import torch

import salientvo.eval.run as run
from _common import SEQUENCES
from salientvo.data.datasets import find_sequences
from salientvo.eval.config import EvalConfig, Method
from salientvo.eval.klt import KLTConfig, Orientation, edge_orientation, structure_orientation
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark
from salientvo.vo.factory import OdometrySetup
from salientvo.vo.predictor import FlowPrediction, FlowPredictor, FlowRequest, feature_grid_of
from weights_ate import REAL

#: the name that picks the classical front end instead of weights
KLT = "klt"
#: side (image pixels) of the window the structure tensor sums over (Lucas-Kanade's)
STRUCTURE_WINDOW_PX = KLTConfig().window_px
STRUCTURE_SOBEL_PX = KLTConfig().structure_sobel_px


class Oriented:
    """Forwards to ``inner`` (a network's flow predictor); turns its Σ to the axes of the
    structure tensor at each patch centre in the source image: the mean of its two weights
    across the strongest gradient, λmin/λmax of that along the weakest."""

    def __init__(self, inner: FlowPredictor) -> None:
        self.inner = inner
        self.hidden_dim = inner.hidden_dim
        self.patch_radius = inner.patch_radius
        self.feature_grid = feature_grid_of(inner)
        self.orientation: dict[int, Orientation] = {}

    def add_frame(self, frame_id: int, image: torch.Tensor, generator: torch.Generator):
        centres = self.inner.add_frame(frame_id, image, generator)
        gray = cv2.cvtColor(image.permute(1, 2, 0).contiguous().numpy(), cv2.COLOR_RGB2GRAY)
        centres_px = self.feature_grid.feature_to_image(centres).double().numpy()
        self.orientation[frame_id] = structure_orientation(
            gray, centres_px, STRUCTURE_WINDOW_PX, STRUCTURE_SOBEL_PX
        )
        return centres

    def drop_frame(self, frame_id: int) -> None:
        self.inner.drop_frame(frame_id)
        self.orientation.pop(frame_id, None)

    def predict(self, request: FlowRequest) -> FlowPrediction:
        out = self.inner.predict(request)
        src, local = request.source_frames().numpy(), request.local_patches().numpy()
        edges = edge_orientation(self.orientation, src, local)
        confidence = out.weight.mean(1, keepdim=True)
        scale = torch.as_tensor(edges.scale, dtype=confidence.dtype)
        axes = torch.as_tensor(edges.axes, dtype=confidence.dtype)
        return replace(out, weight=confidence * scale, axes=axes)


def _track(weights: str | None, arm: str, trials: int, out: Path) -> None:
    for name, dataset, folder, size in REAL:
        method = Method.KLT if weights == KLT else Method.ODOMETRY
        file = None if weights in (KLT, "shipped") else weights
        config = EvalConfig(method=method.value, weights=file, trials=trials, resize=size)
        run_benchmark(find_sequences(dataset, SEQUENCES / folder), config, out / arm / name)
        (score,) = score_and_report(out / arm / name)
        ates = [t.ate_m for t in score.trials]
        cells = ", ".join("×" if a is None else f"{a:.3f}" for a in ates)
        print(f"| {weights} | {arm} | {name} | {cells} | {score.ate_mean:.3f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="*", default=[KLT], help="klt, shipped or files")
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--out", type=Path, default=Path("out/klt_oriented"))
    args = parser.parse_args()
    plain_klt, plain_build = run.KLTPredictor, run.build_odometry

    def per_axis_klt(num_patches: int):
        return plain_klt(num_patches, KLTConfig(oriented=False))

    def oriented_build(*a, **k) -> OdometrySetup:
        setup = plain_build(*a, **k)
        setup.odometry.predictor = Oriented(setup.odometry.predictor)
        return setup

    for index, weights in enumerate(args.weights):
        out = args.out / f"w{index}"
        run.KLTPredictor, run.build_odometry = per_axis_klt, plain_build
        _track(weights, "per-axis", args.trials, out)
        run.KLTPredictor, run.build_odometry = plain_klt, oriented_build
        _track(weights, "oriented", args.trials, out)
    run.KLTPredictor, run.build_odometry = plain_klt, plain_build


if __name__ == "__main__":
    main()
