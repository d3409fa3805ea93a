"""How far off the epipolar line the network's targets land on the odometry's own edges, on
any sequence with ground-truth poses (no depth needed).

    python experiments/epipolar_edge_error.py WEIGHTS [WEIGHTS ...] [--tuning DIR]
        [--patch-lifetime N] [--keyframe-index K] [--image-margin PX]
        [--only hospital|kitti06|tuning ...] [--grayscale]

``shipped`` names the shipped model, ``klt`` the classical front end (corners and
Lucas-Kanade tracks, `salientvo.eval.klt`) in the network's place. The odometry (CPU preset
with the given graph settings) tracks tartanair_hospital_p000 (320×240),
kitti_odometry_06_first51 (612×184) and the tuning set (experiments/_common.py; rendered
into ``--tuning`` unless it is there) with its predictor wrapped: for every edge between
two frames and every update, the Sampson distance (feature pixels) of the patch centre in
its source frame and its target (current reprojection + δ) under the true relative pose,
before the δ (the current reprojection) and after. Only the error across the epipolar line
is seen (the error along it needs depth), and the line's direction comes from the true
translation, so edges whose frames moved less than ``MIN_BASELINE`` of the sequence's
median step are left out.

Printed per weights and sequence family: the median distance before and after, the share
of edges landing within 0.5 feature pixels of their line, the confidence-weighted mean
distance after (the mean of each edge's two weights), and the same mean weighted by each
edge's information across its line (what the BA sees of the error measured: the weights on
their axes, x and y or an oriented confidence's, projected on the line's normal); then the
median before and after of the edges into the newest frame alone (where the odometry's
start is the motion model's guess: how much of its error δ takes out), and the medians
before → after by the target frame's age (frames since it arrived: 1, 2, 3 or more; the
start there is the bundle adjustment's reprojection after the earlier updates, so a δ that
keeps its targets shows the same after as the age before). ``--grayscale`` feeds every
frame as its luminance in all three channels (as a monochrome camera's frames reach the
network), ``--only`` audits those sequence families alone.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import torch

from _common import SEQUENCES
from salientvo.cli.evaluate import add_graph_options, graph_options
from salientvo.data.datasets import find_sequences
from salientvo.data.folder import FramePreparer
from salientvo.data.sequence import ImageSequence
from salientvo.eval.config import EvalConfig
from salientvo.eval.klt import KLTPredictor
from salientvo.eval.tuning import tuning_sequences
from salientvo.geometry.epipolar import fundamental_matrix, sampson_distance
from salientvo.geometry.lie import SE3
from salientvo.vo.factory import PRESET_NETWORKS, OdometrySetup, build_odometry
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import FlowPrediction, FlowPredictor, FlowRequest, feature_grid_of
from weights_ate import REAL

#: the weights name that audits the classical front end (salientvo.eval.klt) instead
KLT = "klt"
#: edges whose frames' true baseline is below this share of the median step are left out
MIN_BASELINE = 0.25
#: "on the line": within this many feature pixels
ON_LINE_PX = 0.5
#: the sequence families: the real ones of weights_ate.REAL and the rendered tuning set
TUNING = "tuning"
FAMILIES = (*(name for name, *_ in REAL), TUNING)
#: the target frame's ages (frames since it arrived) reported one by one; older ones pooled
AGES = (1, 2, 3)


class EpipolarAudit:
    """Forwards to ``inner``; records each edge's Sampson distances under the true poses."""

    def __init__(self, inner: FlowPredictor, T_world_cam: SE3, intrinsics: torch.Tensor):
        self.inner = inner
        self.hidden_dim = inner.hidden_dim
        self.patch_radius = inner.patch_radius
        self.feature_grid = feature_grid_of(inner)
        self.T_world_cam = T_world_cam
        self.K = self.feature_grid.intrinsics(intrinsics.double())
        steps = (T_world_cam[1:].translation - T_world_cam[:-1].translation).norm(dim=1)
        self.min_baseline = MIN_BASELINE * float(steps.median())
        #: (frames, M, 2) each frame's patch centres (feature pixels), filled as they come
        self.centres: torch.Tensor | None = None
        #: (E, 5): before, after, confidence, information across the line, the target
        #: frame's age (frames since it arrived; 0: the newest)
        self.rows: list[np.ndarray] = []

    def add_frame(self, frame_id: int, image: torch.Tensor, generator: torch.Generator):
        centres = self.inner.add_frame(frame_id, image, generator)
        if self.centres is None:
            frames = self.T_world_cam.shape[0]
            self.centres = torch.zeros(frames, *centres.shape, dtype=torch.float64)
        self.centres[frame_id] = centres.double()
        return centres

    def drop_frame(self, frame_id: int) -> None:
        self.inner.drop_frame(frame_id)

    def predict(self, request: FlowRequest) -> FlowPrediction:
        out = self.inner.predict(request)
        ids = torch.tensor(request.frame_ids)
        src, tgt = ids[request.source], ids[request.target]
        local = request.patch % request.patches_per_frame
        T_i, T_j = self.T_world_cam[src], self.T_world_cam[tgt]
        T_j_i = T_j.inv().compose(T_i)
        keep = (src != tgt) & (T_j_i.translation.norm(dim=1) > self.min_baseline)
        if bool(keep.any()):
            x_i = self.centres[src, local]
            r = self.patch_radius
            now = request.coords[:, r, r].double()
            F = fundamental_matrix(T_j_i, self.K.expand(len(src), 4), self.K.expand(len(src), 4))
            before = sampson_distance(F, x_i, now)
            after = sampson_distance(F, x_i, now + out.delta.double())
            weight = out.weight.double().mean(1)
            across = _across_line_weight(F, x_i, out)
            age = (ids.max() - tgt).double()
            rows = torch.stack([before, after, weight, across, age], 1)
            self.rows.append(rows[keep].numpy())
        return out


def _across_line_weight(F: torch.Tensor, x_i: torch.Tensor, out: FlowPrediction) -> torch.Tensor:
    """(E,) each edge's confidence along the normal of its epipolar line in the target
    frame (the line F·x_i): Σ_k w_k (a_k · n)² over its weights' axes a_k."""
    ones = torch.ones_like(x_i[:, :1])
    line = (F @ torch.cat([x_i, ones], 1)[:, :, None])[:, :2, 0]
    normal = line / line.norm(dim=1, keepdim=True).clamp_min(1e-12)
    axes = torch.eye(2).expand(len(normal), 2, 2) if out.axes is None else out.axes
    on_axes = (axes.double() @ normal[:, :, None])[:, :, 0]
    return (out.weight.double() * on_axes**2).sum(1)


def _odometry(weights: str | None, config: EvalConfig) -> OdometrySetup:
    """The odometry with these weights, or with the classical front end for ``klt``."""
    if weights == KLT:
        vo_config = config.vo_config(0)
        predictor = KLTPredictor(vo_config.patches_per_frame)
        return OdometrySetup(VisualOdometry(predictor, vo_config), KLT, random_weights=False)
    return build_odometry(
        config.vo_config(0), weights, network_if_random=PRESET_NETWORKS[config.preset]
    )


def luminance_rgb(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: the image's luminance in all three channels."""
    return cv2.cvtColor(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)


def audit(
    weights: str | None, seq: ImageSequence, config: EvalConfig, grayscale: bool = False
) -> np.ndarray:
    setup = _odometry(weights, config)
    vo = setup.odometry
    prepare = FramePreparer(seq.calibration)
    first = prepare(seq.image(0), str(seq.image_paths[0]))
    h, w = first.shape[:2]
    transform = config.frame_transform(w, h, setup.training_size)
    K = torch.tensor(transform.intrinsics(seq.calibration.intrinsics, w, h))
    truth = seq.ground_truth
    if truth is None or len(truth) != len(seq):
        raise SystemExit(f"{seq.name}: needs one ground-truth pose per frame")
    recorder = EpipolarAudit(vo.predictor, truth.T_world_cam, K)
    vo.predictor = recorder
    for i in range(len(seq)):
        frame = prepare(seq.image(i), str(seq.image_paths[i]))
        if grayscale:
            frame = luminance_rgb(frame)
        image = torch.from_numpy(transform(frame)).permute(2, 0, 1).contiguous()
        vo.track(image, float(seq.timestamps[i]), K)
    return np.concatenate(recorder.rows) if recorder.rows else np.zeros((0, 5))


def summary(rows: np.ndarray) -> str:
    before, after, weight, across, age = rows.T
    into_newest = age == 0
    by_age = []
    for a in AGES:
        sel = age >= a if a == AGES[-1] else age == a
        by_age.append(
            f"{np.median(before[sel]):.2f} → {np.median(after[sel]):.2f}" if sel.any() else "-"
        )
    weighted = float((weight * after).sum() / max(weight.sum(), 1e-12))
    across_weighted = float((across * after).sum() / max(across.sum(), 1e-12))
    return (
        f"{np.median(before):.2f} | {np.median(after):.2f} | "
        f"{(after < ON_LINE_PX).mean():.2f} | {weighted:.2f} | {across_weighted:.2f} | "
        f"{np.median(before[into_newest]):.2f} → {np.median(after[into_newest]):.2f} | "
        f"{' / '.join(by_age)} | {len(rows)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="+")
    parser.add_argument("--tuning", type=Path, default=Path("out/tuning"))
    parser.add_argument("--only", nargs="+", choices=[*FAMILIES], default=[*FAMILIES])
    parser.add_argument("--grayscale", action="store_true")
    add_graph_options(parser)
    args = parser.parse_args()
    graph = graph_options(args)
    print(
        "| weights | sequences | median before (px) | median after (px) | "
        f"share within {ON_LINE_PX} px | confidence-weighted mean after (px) | "
        "weighted by the information across the line (px) | into the newest frame: median "
        "before → after (px) | target frame 1 / 2 / ≥ 3 frames old: median before → after "
        "(px) | edge updates |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for weights in args.weights:
        file = None if weights == "shipped" else weights
        groups: dict[str, list[np.ndarray]] = defaultdict(list)
        for name, dataset, folder, size in REAL:
            if name not in args.only:
                continue
            for seq in find_sequences(dataset, SEQUENCES / folder):
                config = EvalConfig(weights=file, resize=size, **graph)
                groups[name].append(audit(file, seq, config, args.grayscale))
        if TUNING in args.only:
            for seq in tuning_sequences(args.tuning):
                config = EvalConfig(weights=file, **graph)
                groups["tuning set"].append(audit(file, seq, config, args.grayscale))
        for name, parts in groups.items():
            print(f"| {weights} | {name} | {summary(np.concatenate(parts))} |", flush=True)


if __name__ == "__main__":
    main()
