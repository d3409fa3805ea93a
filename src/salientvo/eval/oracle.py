"""A flow predictor that knows the truth (rendered depth and poses): an evaluation tool.

It takes the network's place in :class:`~salientvo.vo.odometry.VisualOdometry`: δ moves each
edge's reprojected patch centre to the true reprojection of that centre (Σ = 1), and Σ = 0
where the centre is occluded in the target frame, leaves it, or sits on a depth edge. With a
finite ``reach_px`` it also sees nothing (δ = 0, Σ = 0) where the true reprojection is
farther than that from the current one: a network's correlation window is bounded too. With
``noise_px`` each visible edge's δ gets seeded Gaussian noise of that standard deviation per
axis (a network's imprecision): drawn anew on every request, or with ``persistent_noise``
once per edge (source frame, patch, target frame) and kept for its life, as a network's
error at its fixed point. With ``lag`` δ removes only ``1 − lag`` of the residual (a
network that leaves a share of each correction undone). The odometry's geometry (graph,
keyframes, motion model, bundle adjustment) runs unchanged on top of it, so what it
measures is that geometry alone.
It needs sequences with depth maps (the renderer's, or TartanAir's).
"""

from __future__ import annotations

import numpy as np
import torch

from salientvo.data.sequence import ImageSequence
from salientvo.nn.grid import feature_size, feature_to_image, image_to_feature
from salientvo.vo.predictor import FlowPrediction, FlowRequest

#: relative inverse-depth disagreement that marks a depth edge or an occlusion
DEPTH_TOLERANCE = 0.02


def _bilinear(values: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples of an (H, W) map at pixels (K, 2), and whether the 4 taps agree."""
    h, w = values.shape
    x0 = np.clip(np.floor(uv[:, 0]).astype(int), 0, w - 2)
    y0 = np.clip(np.floor(uv[:, 1]).astype(int), 0, h - 2)
    fx = np.clip(uv[:, 0] - x0, 0, 1)
    fy = np.clip(uv[:, 1] - y0, 0, 1)
    taps = np.stack(
        [values[y0, x0], values[y0, x0 + 1], values[y0 + 1, x0], values[y0 + 1, x0 + 1]], 1
    )
    out = (
        (1 - fx) * (1 - fy) * taps[:, 0]
        + fx * (1 - fy) * taps[:, 1]
        + (1 - fx) * fy * taps[:, 2]
        + fx * fy * taps[:, 3]
    )
    # Inverse depth is affine in the pixel on a plane: the four taps of one plane satisfy
    # t00 + t11 = t01 + t10, and bilinear interpolation is then exact. A depth edge breaks it.
    curvature = np.abs(taps[:, 0] + taps[:, 3] - taps[:, 1] - taps[:, 2]) / np.maximum(
        np.abs(out), 1e-9
    )
    return out, curvature < DEPTH_TOLERANCE


class FlowOracle:
    """The true flow of a sequence with depth maps, answering the odometry's requests."""

    hidden_dim = 0
    patch_radius = 1

    def __init__(
        self,
        sequence: ImageSequence,
        num_patches: int,
        reach_px: float = float("inf"),
        noise_px: float = 0.0,
        seed: int = 0,
        persistent_noise: bool = False,
        lag: float = 0.0,
    ) -> None:
        if not 0.0 <= lag <= 1.0:
            raise ValueError(f"lag must be in [0, 1], got {lag}")
        self.sequence = sequence
        self.reach_px = reach_px
        self.noise_px = noise_px
        self.persistent_noise = persistent_noise
        self.lag = lag
        self.edge_noise: dict[tuple[int, int, int], np.ndarray] = {}
        self.rng = np.random.default_rng(seed)
        self.num_patches = num_patches
        self.T = sequence.ground_truth.T_world_cam.matrix().numpy()
        fx, fy, cx, cy = sequence.calibration.intrinsics
        self.K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        self.inv_depth: dict[int, np.ndarray] = {}
        self.centres: dict[int, np.ndarray] = {}

    def add_frame(
        self, frame_id: int, image: torch.Tensor, generator: torch.Generator
    ) -> torch.Tensor:
        h, w = feature_size(*image.shape[-2:])
        x = torch.randint(2, w - 2, (self.num_patches,), generator=generator)
        y = torch.randint(2, h - 2, (self.num_patches,), generator=generator)
        centres = torch.stack([x, y], 1).float()
        with np.errstate(divide="ignore"):
            self.inv_depth[frame_id] = 1.0 / self.sequence.depth(frame_id).astype(np.float64)
        self.centres[frame_id] = centres.numpy().astype(np.float64)
        return centres

    def _noise(self, src: np.ndarray, local: np.ndarray, tgt: np.ndarray) -> np.ndarray:
        """(E, 2) noise of the request's edges: fresh, or each edge's own."""
        if not self.persistent_noise:
            return self.rng.normal(0.0, self.noise_px, (len(src), 2))
        rows = []
        for key in zip(src.tolist(), local.tolist(), tgt.tolist(), strict=True):
            if key not in self.edge_noise:
                self.edge_noise[key] = self.rng.normal(0.0, self.noise_px, 2)
            rows.append(self.edge_noise[key])
        return np.stack(rows) if rows else np.zeros((0, 2))

    def drop_frame(self, frame_id: int) -> None:
        self.inv_depth.pop(frame_id, None)

    def predict(self, request: FlowRequest) -> FlowPrediction:
        src = request.source_frames().numpy()
        tgt = request.target_frames().numpy()
        local = request.local_patches().numpy()
        centre_now = request.coords[:, 1, 1].numpy().astype(np.float64)
        uv = np.stack(
            [
                feature_to_image(torch.as_tensor(self.centres[s][k])).numpy()
                for s, k in zip(src, local, strict=True)
            ]
        )
        d_src = np.empty(len(src))
        ok = np.ones(len(src), bool)
        for s in np.unique(src):
            sel = src == s
            d_src[sel], ok[sel] = _bilinear(self.inv_depth[s], uv[sel])
        rays = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(self.K).T
        X = rays / d_src[:, None]
        target_uv = np.empty_like(uv)
        for s, t in set(zip(src.tolist(), tgt.tolist(), strict=True)):
            sel = (src == s) & (tgt == t)
            T_ts = np.linalg.inv(self.T[t]) @ self.T[s]
            Xt = X[sel] @ T_ts[:3, :3].T + T_ts[:3, 3]
            z = Xt[:, 2]
            proj = Xt @ self.K.T
            target_uv[sel] = proj[:, :2] / proj[:, 2:]
            h, w = self.inv_depth[t].shape
            inside = (z > 0.05) & (target_uv[sel, 0] > 0) & (target_uv[sel, 0] < w - 1)
            inside &= (target_uv[sel, 1] > 0) & (target_uv[sel, 1] < h - 1)
            seen, flat = _bilinear(self.inv_depth[t], target_uv[sel])
            visible = (
                inside & flat & (np.abs(seen - 1.0 / np.maximum(z, 1e-9)) < DEPTH_TOLERANCE * seen)
            )
            ok[sel] &= visible
        target = image_to_feature(torch.as_tensor(target_uv)).numpy()
        ok &= np.linalg.norm(target - centre_now, axis=1) <= self.reach_px
        delta = (1.0 - self.lag) * (target - centre_now)
        if self.noise_px > 0:
            delta = delta + self._noise(src, local, tgt)
        delta = np.where(ok[:, None], delta, 0.0)
        weight = np.repeat(ok[:, None].astype(np.float64), 2, axis=1)
        return FlowPrediction(
            delta=torch.as_tensor(delta, dtype=torch.float32),
            weight=torch.as_tensor(weight, dtype=torch.float32),
            hidden=torch.zeros(len(src), 0),
        )
