"""A classical flow predictor: corners and pyramidal Lucas-Kanade (OpenCV), an evaluation tool.

It takes the network's place in :class:`~salientvo.vo.odometry.VisualOdometry` on any
sequence, real ones included: each frame's patch centres are Shi-Tomasi corners, and an
edge's δ moves its current reprojection to where pyramidal Lucas-Kanade tracks the source
patch's centre in the target frame: link by link through the frames between (cached per
frame pair), then refined against the source image. Σ is 0 where a link fails its
forward-backward check (tracked back, it lands farther than ``fb_tolerance_px`` image pixels
from where it started) or the refinement moves the track too far, and otherwise a Cauchy
weight on the distance from the current reprojection. The odometry's geometry (graph,
keyframes, motion model, bundle adjustment) runs unchanged on top of it, so on sequences
without depth, where :class:`~salientvo.eval.oracle.FlowOracle` cannot answer, it separates
what the geometry can do with a classical front end from what the network gives.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from salientvo.nn.grid import feature_size, feature_to_image, image_to_feature
from salientvo.vo.predictor import FlowPrediction, FlowRequest

#: pyramid levels of the refinement against the source image (the chain is already near)
REFINE_LEVELS = 1
#: feature pixels kept clear of the feature map's border (as the network's selection)
BORDER_FEATURE_PX = 2


@dataclass(frozen=True)
class KLTConfig:
    #: Lucas-Kanade window side (image pixels)
    window_px: int = 21
    #: pyramid levels above the image (each halves it)
    pyramid_levels: int = 3
    #: forward-backward disagreement (image pixels) above which an edge gets Σ = 0
    fb_tolerance_px: float = 1.0
    #: Shi-Tomasi quality level relative to the frame's strongest corner
    corner_quality: float = 0.01
    #: least distance between two corners (image pixels)
    corner_distance_px: float = 8.0
    #: Cauchy scale of Σ on the distance between the track and the current reprojection
    #: (feature pixels; the bundle adjustment then reweights iteratively); None: Σ = 1
    robust_scale_px: float | None = 2.0
    #: refine each chained track against the source frame's image
    refine_from_source: bool = True
    #: a refinement that moves the chained track farther than this (image pixels) drops it
    refine_tolerance_px: float = 2.0


@dataclass(frozen=True)
class Track:
    uv: np.ndarray  # (M, 2) image pixels in the target frame
    ok: np.ndarray  # (M,) every link of the chain passed its check


class KLTPredictor:
    """Corners and Lucas-Kanade tracks answering the odometry's requests."""

    hidden_dim = 0
    patch_radius = 1

    def __init__(self, num_patches: int, config: KLTConfig | None = None) -> None:
        self.num_patches = num_patches
        self.config = config or KLTConfig()
        self.gray: dict[int, np.ndarray] = {}
        self.centres_px: dict[int, np.ndarray] = {}
        self.tracks: dict[tuple[int, int], Track] = {}
        c = self.config
        self.lk_params = {
            "winSize": (c.window_px, c.window_px),
            "maxLevel": c.pyramid_levels,
            "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
        }

    def add_frame(
        self, frame_id: int, image: torch.Tensor, generator: torch.Generator
    ) -> torch.Tensor:
        rgb = image.permute(1, 2, 0).contiguous().numpy()
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        h, w = feature_size(*gray.shape)
        lo = feature_to_image(torch.tensor([BORDER_FEATURE_PX, BORDER_FEATURE_PX]).float())
        hi = feature_to_image(
            torch.tensor([w - 1 - BORDER_FEATURE_PX, h - 1 - BORDER_FEATURE_PX]).float()
        )
        mask = np.zeros_like(gray)
        mask[int(lo[1]) : int(hi[1]) + 1, int(lo[0]) : int(hi[0]) + 1] = 255
        corners = cv2.goodFeaturesToTrack(
            gray,
            maxCorners=self.num_patches,
            qualityLevel=self.config.corner_quality,
            minDistance=self.config.corner_distance_px,
            mask=mask,
        )
        found = np.zeros((0, 2)) if corners is None else corners.reshape(-1, 2).astype(np.float64)
        missing = self.num_patches - len(found)
        if missing > 0:  # a textureless frame: the rest at random, as the network's fallback
            x = torch.randint(
                BORDER_FEATURE_PX, w - BORDER_FEATURE_PX, (missing,), generator=generator
            )
            y = torch.randint(
                BORDER_FEATURE_PX, h - BORDER_FEATURE_PX, (missing,), generator=generator
            )
            extra = feature_to_image(torch.stack([x, y], 1).double()).numpy()
            found = np.concatenate([found, extra])
        self.gray[frame_id] = gray
        self.centres_px[frame_id] = found
        return image_to_feature(torch.as_tensor(found)).float()

    def drop_frame(self, frame_id: int) -> None:
        # its tracks into other frames stay (their chains are done); as a source it is gone
        self.gray.pop(frame_id, None)
        self.centres_px.pop(frame_id, None)
        self.tracks = {k: v for k, v in self.tracks.items() if k[0] != frame_id}

    def _link(self, a: int, b: int, uv: np.ndarray) -> Track:
        """Where the points ``uv`` of frame a land in frame b (started where they are), and
        whether each passes the forward-backward check and stays in the image."""
        p0 = uv.astype(np.float32).reshape(-1, 1, 2)
        p1, ok1, _ = cv2.calcOpticalFlowPyrLK(
            self.gray[a], self.gray[b], p0, None, **self.lk_params
        )
        back, ok2, _ = cv2.calcOpticalFlowPyrLK(
            self.gray[b], self.gray[a], p1, None, **self.lk_params
        )
        fb = np.linalg.norm(back.reshape(-1, 2) - uv, axis=1)
        ok = (ok1.ravel() == 1) & (ok2.ravel() == 1) & (fb < self.config.fb_tolerance_px)
        h, w = self.gray[b].shape
        p1 = p1.reshape(-1, 2).astype(np.float64)
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
        return Track(p1, ok)

    def _refine(self, s: int, t: int, chained: Track) -> Track:
        """The chained track refined against frame s's own image (the links' drift removed):
        Lucas-Kanade from s to t started at the chained position, at the finest levels."""
        p0 = self.centres_px[s].astype(np.float32).reshape(-1, 1, 2)
        guess = chained.uv.astype(np.float32).reshape(-1, 1, 2)
        params = {**self.lk_params, "maxLevel": REFINE_LEVELS}
        p1, ok, _ = cv2.calcOpticalFlowPyrLK(
            self.gray[s],
            self.gray[t],
            p0,
            guess.copy(),
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            **params,
        )
        p1 = p1.reshape(-1, 2).astype(np.float64)
        moved = np.linalg.norm(p1 - chained.uv, axis=1)
        keep = chained.ok & (ok.ravel() == 1) & (moved < self.config.refine_tolerance_px)
        return Track(p1, keep)

    def _track(self, s: int, t: int) -> Track:
        """Frame s's patch centres tracked into frame t link by link through the frames held
        between them (small steps: where Lucas-Kanade holds), cached per frame pair."""
        key = (s, t)
        if key not in self.tracks:
            if s == t:
                centres = self.centres_px[s]
                self.tracks[key] = Track(centres, np.ones(len(centres), bool))
            else:
                step = 1 if t > s else -1
                between = [f for f in self.gray if (f - s) * step > 0 and (t - f) * step > 0]
                previous = (max if step > 0 else min)(between, default=s)
                start = self._track(s, previous)
                link = self._link(previous, t, start.uv)
                if previous != s and self.config.refine_from_source:
                    link = self._refine(s, t, link)
                self.tracks[key] = Track(link.uv, link.ok & start.ok)
        return self.tracks[key]

    def predict(self, request: FlowRequest) -> FlowPrediction:
        src = request.source_frames().numpy()
        tgt = request.target_frames().numpy()
        local = request.local_patches().numpy()
        centre_now = request.coords[:, 1, 1].numpy().astype(np.float64)
        target_px = np.zeros_like(centre_now)
        ok = np.zeros(len(src), bool)
        for s, t in set(zip(src.tolist(), tgt.tolist(), strict=True)):
            sel = np.flatnonzero((src == s) & (tgt == t))
            track = self._track(s, t)
            target_px[sel], ok[sel] = track.uv[local[sel]], track.ok[local[sel]]
        delta = image_to_feature(torch.as_tensor(target_px)).numpy() - centre_now
        delta = np.where(ok[:, None], delta, 0.0)
        confidence = ok.astype(np.float64)
        if self.config.robust_scale_px is not None:
            residual = np.linalg.norm(delta, axis=1) / self.config.robust_scale_px
            confidence /= 1.0 + residual**2
        weight = np.repeat(confidence[:, None], 2, axis=1)
        return FlowPrediction(
            delta=torch.as_tensor(delta, dtype=torch.float32),
            weight=torch.as_tensor(weight, dtype=torch.float32),
            hidden=torch.zeros(len(src), 0),
        )
