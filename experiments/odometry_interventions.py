"""Which part limits the CPU odometry: the same runs with one part replaced or changed.

    python experiments/odometry_interventions.py [--weights FILE]
        [--dataset tartanair --root ROOT] [--resize W H] [--trials 3]
        [--variants none delta-gain:2 true-init true-rotation feature-gate:0.8]
        [--out out/odometry_interventions]

Without ``--root`` the 12-sequence synthetic tuning set (experiments/_common.py) is
rendered and used.
Every sequence is tracked ``--trials`` times (trial = the odometry's seed) with the CPU
preset and the same frame preparation as `salientvo eval`; printed per variant: the mean
ATE (Sim(3)) per sequence, the geometric mean of its ratio to the first variant's and on
how many sequences it is better, and the mean rotation error over 5 frames (degrees).

Variants (ground truth is used by the ``true-*`` ones only, as a diagnostic):

* ``none``: the odometry as it is.
* ``delta-gain:G``: the network's δ multiplied by G (does a stronger correction converge
  faster, or is the network calibrated to its own δ?).
* ``true-init``: before the initialisation's updates, the poses of its window set to the
  truth relative to the first frame, translated in units in which a mean step gives
  ``TRUE_INIT_STEP_PARALLAX_PX`` of parallax at the mean random initial inverse depth.
* ``true-rotation``: every new frame's predicted rotation (relative to the newest graph
  frame) replaced by the true one; the motion model's translation is kept.
* ``true-direction``: the same, and the predicted translation turned into the true
  direction (the motion model's length kept: the scale is the estimate's own).
* ``mean-weight``: every edge's confidence replaced by the mean confidence of the update
  (per axis): does the network's per-edge Σ help the BA, or would equal weights do?
* ``feature-gate:T``: each edge's confidence multiplied by sigmoid((c − T) / s), c the
  cosine similarity of the patch's matching features with the target frame's at the
  corrected position (reprojection + δ), s = ``FEATURE_GATE_SOFTNESS``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import torch
import torch.nn.functional as F

from salientvo.data.datasets import Dataset, find_sequences
from salientvo.data.folder import FramePreparer
from salientvo.data.sequence import ImageSequence
from salientvo.data.transform import ResizeCrop
from salientvo.eval.tuning import benchmark_sequences
from salientvo.geometry.lie import SE3
from salientvo.geometry.metrics import absolute_trajectory_error, rotation_over_window
from salientvo.nn.correlation import ZERO_BORDER
from salientvo.train.unroll import MEAN_INITIAL_INV_DEPTH
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import build_odometry
from salientvo.vo.graph import PatchGraph
from salientvo.vo.motion import DampedVelocityPrior
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import FlowPrediction, FlowRequest, NetworkPredictor

TRUE_INIT_STEP_PARALLAX_PX = 2.0
FEATURE_GATE_SOFTNESS = 0.05
#: frames over which the rotation error is measured
RPE_WINDOW = 5
VALUED_KINDS = ("delta-gain", "feature-gate")
KINDS = ("none", "true-init", "true-rotation", "true-direction", "mean-weight", *VALUED_KINDS)


@dataclass(frozen=True)
class Variant:
    kind: str
    value: float = 1.0

    @staticmethod
    def parse(text: str) -> Variant:
        kind, _, value = text.partition(":")
        if kind not in KINDS:
            raise argparse.ArgumentTypeError(f"unknown variant {text!r}")
        return Variant(kind, float(value) if value else 1.0)

    def __str__(self) -> str:
        return f"{self.kind}:{self.value:g}" if self.kind in VALUED_KINDS else self.kind


def feature_agreement(
    predictor: NetworkPredictor, request: FlowRequest, delta: torch.Tensor
) -> torch.Tensor:
    """(E,) cosine similarity of each edge's patch features with the target frame's
    matching features at the patch's corrected position (bilinear)."""
    ids = request.frame_ids
    # request.patch is the source position · M + local index, as in NetworkPredictor.predict
    patches = torch.cat([predictor.frames[i].patches for i in ids])[request.patch].float()
    coords = request.coords.float() + delta[:, None, None, :]  # (E, P, P, 2)
    score = torch.zeros(request.source.shape[0])
    for t in torch.unique(request.target).tolist():
        sel = request.target == t
        b = ZERO_BORDER
        level = predictor.frames[ids[t]].pyramid[0][b:-b, b:-b]  # (H, W, C)
        fmap = level.permute(2, 0, 1)[None].float()
        H, W = level.shape[:2]
        c = coords[sel]
        grid = torch.stack([c[..., 0] / (W - 1) * 2 - 1, c[..., 1] / (H - 1) * 2 - 1], dim=-1)
        sampled = F.grid_sample(fmap, grid.reshape(1, -1, 1, 2), align_corners=True)
        sampled = sampled[0, :, :, 0].reshape(fmap.shape[1], -1, *c.shape[1:3])
        score[sel] = F.cosine_similarity(
            sampled.permute(1, 0, 2, 3).flatten(1), patches[sel].flatten(1), dim=1
        )
    return score


class InterventionPredictor:
    """The network predictor with its δ scaled or its confidence gated (see the variants)."""

    def __init__(self, inner: NetworkPredictor, variant: Variant) -> None:
        self.inner = inner
        self.variant = variant
        self.hidden_dim = inner.hidden_dim
        self.patch_radius = inner.patch_radius

    def add_frame(self, frame_id, image, generator):
        return self.inner.add_frame(frame_id, image, generator)

    def drop_frame(self, frame_id: int) -> None:
        self.inner.drop_frame(frame_id)

    def predict(self, request: FlowRequest) -> FlowPrediction:
        out = self.inner.predict(request)
        if self.variant.kind == "delta-gain":
            return FlowPrediction(out.delta * self.variant.value, out.weight, out.hidden)
        if self.variant.kind == "mean-weight":
            mean = out.weight.mean(dim=0, keepdim=True).expand_as(out.weight)
            return FlowPrediction(out.delta, mean.contiguous(), out.hidden)
        if self.variant.kind == "feature-gate":
            score = feature_agreement(self.inner, request, out.delta)
            gate = torch.sigmoid((score - self.variant.value) / FEATURE_GATE_SOFTNESS)
            gate[request.source == request.target] = 1.0  # a patch in its own frame
            return FlowPrediction(out.delta, out.weight * gate[:, None], out.hidden)
        return out


class TruePosePrior:
    """The odometry's pose prior with the truth put in (``true-rotation`` and
    ``true-direction``); frame ids are the sequence's frame indices."""

    def __init__(self, inner: DampedVelocityPrior, variant: Variant, truth: SE3) -> None:
        self.inner = inner
        self.variant = variant
        self.truth = SE3(truth.data.to(torch.float64))

    def __call__(self, graph: PatchGraph, frame_id: int, timestamp: float) -> torch.Tensor:
        pose = self.inner(graph, frame_id, timestamp)
        newest = SE3(graph.poses[-1])
        true_motion = self.truth[graph.frame_ids[-1]].inv().compose(self.truth[frame_id])
        motion = newest.inv().compose(SE3(pose))
        translation = motion.translation
        if self.variant.kind == "true-direction":
            direction = true_motion.translation / true_motion.translation.norm().clamp_min(1e-12)
            translation = translation.norm() * direction.to(pose.dtype)
        rotated = torch.cat([translation, true_motion.quaternion.to(pose.dtype)])
        return newest.compose(SE3(rotated)).data


def true_window(truth: SE3) -> Callable[[PatchGraph], None]:
    """``true-init``: the initialisation window's poses set to the truth (see the module
    docstring) right before its updates."""
    truth = SE3(truth.data.to(torch.float64))

    def set_window(graph: PatchGraph) -> None:
        T = truth[torch.tensor(graph.frame_ids)]
        relative = T[:1].inv().compose(T)
        t = relative.translation
        step = (t[1:] - t[:-1]).norm(dim=-1).mean().clamp_min(1e-9)
        fx = float(graph.intrinsics[0][0])
        unit = TRUE_INIT_STEP_PARALLAX_PX / (fx * MEAN_INITIAL_INV_DEPTH)
        poses = torch.cat([t * (unit / step), relative.quaternion], dim=-1).to(graph.dtype)
        for i in range(len(graph)):
            graph.poses[i] = poses[i]

    return set_window


def intervention_odometry(predictor, config, variant: Variant, truth: SE3) -> VisualOdometry:
    prior = DampedVelocityPrior(config.translation_damping, config.rotation_damping)
    pose_prior = (
        TruePosePrior(prior, variant, truth)
        if variant.kind in ("true-rotation", "true-direction")
        else prior
    )
    # The first initialisation only (a restarted graph starts from its own estimate).
    set_window = true_window(truth) if variant.kind == "true-init" else None
    done = False

    def before_initialisation(graph: PatchGraph) -> None:
        nonlocal done
        if set_window is not None and not done:
            done = True
            set_window(graph)

    return VisualOdometry(
        predictor, config, pose_prior=pose_prior, before_initialisation=before_initialisation
    )


def track(seq: ImageSequence, variant: Variant, weights, seed: int, frames: ResizeCrop):
    config = replace(CPU_PRESET, seed=seed)
    inner = build_odometry(config, weights).odometry.predictor
    predictor = InterventionPredictor(inner, variant)
    odometry = intervention_odometry(predictor, config, variant, seq.ground_truth.T_world_cam)
    prepare = FramePreparer(seq.calibration)
    K = None
    for index in range(len(seq)):
        undistorted = prepare(seq.image(index), str(seq.image_paths[index]))
        if K is None:
            h, w = undistorted.shape[:2]
            K = torch.tensor(frames.intrinsics(seq.calibration.intrinsics, w, h))
        image = torch.from_numpy(frames(undistorted)).permute(2, 0, 1).contiguous()
        odometry.track(image, float(seq.timestamps[index]), K)
    return odometry.finish()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the shipped CPU model")
    parser.add_argument("--dataset", default="tartanair", choices=[d.value for d in Dataset])
    parser.add_argument("--root", type=Path, default=None)
    parser.add_argument("--resize", type=int, nargs=2, default=None, metavar=("W", "H"))
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--variants", type=Variant.parse, nargs="+", default=[Variant("none")])
    parser.add_argument("--out", type=Path, default=Path("out/odometry_interventions"))
    args = parser.parse_args()
    if args.root is None or args.dataset == "tartanair":
        sequences = benchmark_sequences(args.root, args.out / "tuning")
    else:
        sequences = find_sequences(args.dataset, args.root)
    frames = ResizeCrop(tuple(args.resize) if args.resize else None)
    reference: dict[str, float] | None = None
    for variant in args.variants:
        ates, rotation = {}, []
        for seq in sequences:
            trials = []
            for trial in range(args.trials):
                estimate = track(seq, variant, args.weights, trial, frames)
                ate = absolute_trajectory_error(seq.ground_truth, estimate, "sim3")
                trials.append(float(ate.translation.rmse))
                window = rotation_over_window(seq.ground_truth, estimate, RPE_WINDOW)
                rotation.append(window.error_deg)
            ates[seq.name] = sum(trials) / len(trials)
            print(f"{variant} {seq.name}: {ates[seq.name]:.3f} m", flush=True)
        reference = reference or ates
        ratio = math.exp(sum(math.log(ates[k] / reference[k]) for k in ates) / len(ates))
        better = sum(ates[k] < reference[k] for k in ates)
        print(
            f"== {variant}: ratio {ratio:.3f} ({better} of {len(ates)} better), rotation error "
            f"over 5 frames {sum(rotation) / len(rotation):.2f} deg",
            flush=True,
        )


if __name__ == "__main__":
    main()
