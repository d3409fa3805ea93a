"""How far a flow predictor corrects a displaced reprojection (evaluation only).

This reads rendered depth, so it runs on the renderer's sequences (or any TartanAir-layout
sequence with depth maps), never in training. For a frame pair (a, b), each patch the
predictor picks in frame a is reprojected into frame b with the true poses and the true
depth at its centre (the odometry's own model: one inverse depth per patch, every pixel of
the patch reprojected with it). The predictor then starts at that true position displaced by
``offset`` feature pixels in a random direction and runs ``iterations`` updates, each moving
the patch by the predicted δ and carrying the hidden state, with no bundle adjustment in
between. Reported: the median distance to the truth after each update, per offset.

A network that corrects flow brings a displacement within its correlation's reach close to
zero; one that predicts δ ≈ 0 leaves it where it started. The odometry can only recover the
motion its network corrects: this separates the network's flow from the rest of the system.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from salientvo.data.sequence import ImageSequence
from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges, reproject_patches
from salientvo.nn.grid import FEATURE_STRIDE, SALIENTVO_GRID, FeatureGrid
from salientvo.vo.predictor import FlowPredictor, FlowRequest, feature_grid_of

#: a patch whose rendered depth in frame b differs from its reprojected depth by more than
#: this fraction is occluded there (or on a depth edge) and is left out
OCCLUSION_TOLERANCE = 0.02


@dataclass(frozen=True)
class FlowCorrectionConfig:
    #: start displacements from the true reprojection (feature pixels, 1/4 resolution)
    offsets_px: tuple[float, ...] = (0.0, 1.0, 2.0, 4.0)
    iterations: int = 8
    #: frame b = frame a + frame_gap
    frame_gap: int = 1
    pairs_per_sequence: int = 4
    seed: int = 0

    def __post_init__(self) -> None:
        if self.iterations < 1 or self.frame_gap < 1 or self.pairs_per_sequence < 1:
            raise ValueError("iterations, frame_gap and pairs_per_sequence must be positive")
        if not self.offsets_px or min(self.offsets_px) < 0:
            raise ValueError("offsets_px must be non-empty and non-negative")


@dataclass(frozen=True)
class FlowCorrection:
    offsets_px: tuple[float, ...]
    #: per offset, the median distance (feature pixels) to the truth after each update
    median_error_px: tuple[tuple[float, ...], ...]
    #: patches measured (visible in both frames)
    patches: int

    def table(self) -> str:
        """A Markdown table: one row per offset, one column per update."""
        n = len(self.median_error_px[0])
        head = "| offset (px) | " + " | ".join(f"after {k + 1}" for k in range(n)) + " |"
        rule = "|---" * (n + 1) + "|"
        rows = [
            f"| {o:g} | " + " | ".join(f"{e:.2f}" for e in errors) + " |"
            for o, errors in zip(self.offsets_px, self.median_error_px, strict=True)
        ]
        return "\n".join([head, rule, *rows])


@dataclass(frozen=True)
class TrueReprojection:
    coords: torch.Tensor  # (M, P, P, 2) feature pixels in frame b
    visible: torch.Tensor  # (M,) bool


def _depth_at(depth: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Nearest-pixel samples of an (H, W) depth map at image pixels (K, 2); NaN outside."""
    h, w = depth.shape
    x = np.rint(uv[:, 0]).astype(int)
    y = np.rint(uv[:, 1]).astype(int)
    inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    out = np.full(len(uv), np.nan)
    out[inside] = depth[y[inside], x[inside]]
    return out


def true_reprojection(
    sequence: ImageSequence,
    a: int,
    b: int,
    centres: torch.Tensor,
    radius: int,
    grid: FeatureGrid = SALIENTVO_GRID,
) -> TrueReprojection:
    """Frame a's patches with centres (M, 2) (feature pixels of ``grid``, default
    salientvo's) in frame b, from the rendered depth and the true poses; ``visible``: in
    front of b, inside its feature map and not occluded there."""
    if sequence.ground_truth is None:
        raise ValueError(f"sequence {sequence.name} has no ground-truth poses")
    K = grid.intrinsics(torch.tensor(sequence.calibration.intrinsics, dtype=torch.float64))
    centres = centres.to(torch.float64)
    centre_uv = grid.feature_to_image(centres).numpy()
    depth_map_a = sequence.depth(a)  # rendered at the image's size
    depth_a = _depth_at(depth_map_a, centre_uv)
    ok = np.isfinite(depth_a) & (depth_a > 0)
    inv_depth = torch.as_tensor(np.where(ok, 1.0 / np.where(ok, depth_a, 1.0), 1.0))
    T = sequence.ground_truth.T_world_cam[torch.tensor([a, b])]
    T = SE3(T.data.to(torch.float64))
    M = centres.shape[0]
    edges = Edges(
        torch.zeros(M, dtype=torch.long), torch.ones(M, dtype=torch.long), torch.arange(M)
    )
    proj = reproject_patches(T, K, centres, inv_depth, edges, radius)
    P = 2 * radius + 1
    coords = proj.coords.reshape(M, P, P, 2)
    centre = coords[:, radius, radius]
    h, w = (side / FEATURE_STRIDE for side in depth_map_a.shape)
    inside = (centre[:, 0] >= 0) & (centre[:, 0] <= w - 1) & (centre[:, 1] >= 0)
    inside &= centre[:, 1] <= h - 1
    # The depth the patch centre has in frame b (z_b / z_a · z_a), against what frame b's
    # depth map shows there.
    z_b = proj.depth_ratio[:, radius * P + radius] / inv_depth
    seen = torch.as_tensor(_depth_at(sequence.depth(b), grid.feature_to_image(centre).numpy()))
    unoccluded = (seen - z_b).abs() < OCCLUSION_TOLERANCE * z_b
    visible = torch.as_tensor(ok) & proj.valid.all(1) & inside & unoccluded
    return TrueReprojection(coords=coords.to(torch.float32), visible=visible)


def _start_directions(n: int, generator: torch.Generator) -> torch.Tensor:
    angle = torch.rand(n, generator=generator, dtype=torch.float64) * (2 * torch.pi)
    return torch.stack([angle.cos(), angle.sin()], 1).to(torch.float32)


def flow_correction(
    predictor: FlowPredictor, sequences: Sequence[ImageSequence], config: FlowCorrectionConfig
) -> FlowCorrection:
    """The predictor's correction of displaced true reprojections (see the module)."""
    generator = torch.Generator().manual_seed(config.seed)
    errors: list[list[list[torch.Tensor]]] = [
        [[] for _ in range(config.iterations)] for _ in config.offsets_px
    ]
    frame_id = 0
    for sequence in sequences:
        last = len(sequence) - 1 - config.frame_gap
        if last < 0:
            raise ValueError(f"sequence {sequence.name} is shorter than the frame gap")
        starts = np.linspace(0, last, config.pairs_per_sequence).round().astype(int)
        for a in starts:
            b = int(a) + config.frame_gap
            ids = (frame_id, frame_id + 1)
            frame_id += 2
            centres = predictor.add_frame(ids[0], _tensor_image(sequence, int(a)), generator)
            predictor.add_frame(ids[1], _tensor_image(sequence, b), generator)
            truth = true_reprojection(
                sequence, int(a), b, centres, predictor.patch_radius, feature_grid_of(predictor)
            )
            for k, offset in enumerate(config.offsets_px):
                _correct(predictor, ids, centres, truth, offset, generator, errors[k])
            for i in ids:
                predictor.drop_frame(i)
    medians = tuple(
        tuple(float(torch.cat(per_update).median()) for per_update in per_offset)
        for per_offset in errors
    )
    patches = sum(int(e.numel()) for e in errors[0][0])
    if patches == 0:
        raise ValueError("no patch was visible in both frames of any pair")
    return FlowCorrection(
        offsets_px=tuple(config.offsets_px), median_error_px=medians, patches=patches
    )


def _tensor_image(sequence: ImageSequence, index: int) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(sequence.image(index))).permute(2, 0, 1)


def _correct(
    predictor: FlowPredictor,
    ids: tuple[int, int],
    centres: torch.Tensor,
    truth: TrueReprojection,
    offset: float,
    generator: torch.Generator,
    errors: list[list[torch.Tensor]],
) -> None:
    """Run the updates from the displaced truth; append each update's errors (visible only)."""
    M = centres.shape[0]
    shift = _start_directions(M, generator) * offset
    coords = truth.coords + shift[:, None, None, :]
    hidden = torch.zeros(M, predictor.hidden_dim)
    source = torch.zeros(M, dtype=torch.long)
    target = torch.ones(M, dtype=torch.long)
    patch = torch.arange(M)
    centre = truth.coords.shape[1] // 2
    for per_update in errors:
        request = FlowRequest(ids, M, source, target, patch, coords, hidden)
        out = predictor.predict(request)
        coords = coords + out.delta[:, None, None, :]
        hidden = out.hidden
        miss = (coords[:, centre, centre] - truth.coords[:, centre, centre]).norm(dim=1)
        per_update.append(miss[truth.visible])
