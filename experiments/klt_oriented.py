"""Does an oriented confidence save the odometry on hospital's tiled walls?

    python experiments/klt_oriented.py [klt | shipped | WEIGHTS ...] [--trials 6] [--out DIR]

The odometry (CPU preset) with the classical front end (``klt``: salientvo.eval.klt) or a
network (``shipped`` or a weights file) on tartanair_hospital_p000 (320×240) and
kitti_odometry_06_first51 (612×184), twice: with the per-axis Σ as in `salientvo eval`,
and with each edge's Σ turned to the axes of the structure tensor at the patch centre in
its source image (Lucas-Kanade's information is that tensor): the mean of the two weights
across the strongest gradient, λmin/λmax of it along the weakest (along a straight line:
about none). The bundle adjustment takes
only per-axis weights, so this script rotates each edge's residual and Jacobian rows into
those axes inside the BA's linearisation (a patch of `salientvo.optim.ba._linearize` for
this run only). Printed: the Sim(3) ATE (m) of each trial and their mean.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import torch

import salientvo.eval.run as run
import salientvo.optim.ba as ba
from _common import SEQUENCES
from salientvo.data.datasets import find_sequences
from salientvo.eval.config import EvalConfig, Method
from salientvo.eval.report import score_and_report
from salientvo.eval.run import run_benchmark
from salientvo.vo.factory import OdometrySetup
from salientvo.vo.predictor import FlowPrediction, FlowPredictor, FlowRequest, feature_grid_of
from weights_ate import REAL

#: the name that picks the classical front end instead of weights
KLT = "klt"
#: side (image pixels) of the window the structure tensor sums over (Lucas-Kanade's)
STRUCTURE_WINDOW_PX = 21
#: the per-edge axes of the next bundle adjustment: (E, 2, 2) rows e_strong, e_weak
AXES: dict[str, torch.Tensor | None] = {"rows": None}


class Oriented:
    """Forwards to ``inner`` (a flow predictor); turns its Σ to the axes of the structure
    tensor at each patch centre in the source image: the mean of its two weights across
    the strongest gradient, λmin/λmax of that along the weakest."""

    def __init__(self, inner: FlowPredictor, window_px: int = STRUCTURE_WINDOW_PX) -> None:
        self.inner = inner
        self.hidden_dim = inner.hidden_dim
        self.patch_radius = inner.patch_radius
        self.feature_grid = feature_grid_of(inner)
        self.window_px = window_px
        self.tensor: dict[int, np.ndarray] = {}
        self.centres_px: dict[int, np.ndarray] = {}

    def add_frame(self, frame_id: int, image: torch.Tensor, generator: torch.Generator):
        centres = self.inner.add_frame(frame_id, image, generator)
        gray = cv2.cvtColor(image.permute(1, 2, 0).contiguous().numpy(), cv2.COLOR_RGB2GRAY)
        self.tensor[frame_id] = cv2.cornerEigenValsAndVecs(gray, self.window_px, 3)
        self.centres_px[frame_id] = self.feature_grid.feature_to_image(centres).double().numpy()
        return centres

    def drop_frame(self, frame_id: int) -> None:
        self.inner.drop_frame(frame_id)
        self.tensor.pop(frame_id, None)
        self.centres_px.pop(frame_id, None)

    def predict(self, request: FlowRequest) -> FlowPrediction:
        out = self.inner.predict(request)
        src = request.source_frames().numpy()
        local = request.local_patches().numpy()
        rows = np.zeros((len(src), 2, 2))
        ratio = np.zeros(len(src))
        for s in np.unique(src):
            sel = np.flatnonzero(src == s)
            uv = np.round(self.centres_px[s][local[sel]]).astype(int)
            h, w = self.tensor[s].shape[:2]
            x, y = np.clip(uv[:, 0], 0, w - 1), np.clip(uv[:, 1], 0, h - 1)
            t = self.tensor[s][y, x]  # (K, 6): λ1, λ2, x1, y1, x2, y2 (unsorted)
            first_strong = t[:, 0] >= t[:, 1]
            rows[sel, 0] = np.where(first_strong[:, None], t[:, 2:4], t[:, 4:6])
            rows[sel, 1] = np.where(first_strong[:, None], t[:, 4:6], t[:, 2:4])
            lmax = np.maximum(t[:, 0], t[:, 1])
            lmin = np.minimum(t[:, 0], t[:, 1])
            ratio[sel] = np.clip(lmin / np.maximum(lmax, 1e-12), 0.0, 1.0)
        AXES["rows"] = torch.as_tensor(rows, dtype=torch.float32)
        confidence = out.weight.mean(1)
        weight = torch.stack([confidence, confidence * torch.as_tensor(ratio).float()], 1)
        return replace(out, weight=weight)


_plain = ba._linearize


def _oriented_linearize(*args, **kwargs):
    lin = _plain(*args, **kwargs)
    rows = AXES["rows"]
    if rows is None:
        return lin
    R = rows.to(lin.residuals.dtype)
    return replace(
        lin,
        residuals=(R @ lin.residuals[:, :, None])[:, :, 0],
        J_source=R @ lin.J_source,
        J_target=R @ lin.J_target,
        J_inv_depth=(R @ lin.J_inv_depth[:, :, None])[:, :, 0],
    )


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

    def oriented_klt(num_patches: int) -> Oriented:
        return Oriented(plain_klt(num_patches))

    def oriented_build(*a, **k) -> OdometrySetup:
        setup = plain_build(*a, **k)
        setup.odometry.predictor = Oriented(setup.odometry.predictor)
        return setup

    for index, weights in enumerate(args.weights):
        out = args.out / f"w{index}"
        run.KLTPredictor, run.build_odometry, ba._linearize = plain_klt, plain_build, _plain
        _track(weights, "per-axis", args.trials, out)
        run.KLTPredictor, run.build_odometry, ba._linearize = (
            oriented_klt,
            oriented_build,
            _oriented_linearize,
        )
        _track(weights, "oriented", args.trials, out)


if __name__ == "__main__":
    main()
