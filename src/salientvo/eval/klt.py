"""A classical flow predictor: corners and pyramidal Lucas-Kanade (OpenCV), an evaluation tool.

It takes the network's place in :class:`~salientvo.vo.odometry.VisualOdometry` on any
sequence, real ones included: each frame's patch centres are Shi-Tomasi corners, and an
edge's δ moves its current reprojection to where pyramidal Lucas-Kanade tracks the source
patch's centre in the target frame: link by link through the frames between (cached per
frame pair), then refined against the source image. Σ is 0 where a link fails its
forward-backward check (tracked back, it lands farther than ``fb_tolerance_px`` image pixels
from where it started) or the refinement moves the track too far, and otherwise a Cauchy
weight on the distance from the current reprojection. That weight is oriented as
Lucas-Kanade's own information (the structure tensor of the source image around the patch
centre): in full across the strongest gradient, scaled by the tensor's λmin/λmax along the
weakest, so a corner counts in both directions and a patch on a straight image edge only
across it (the aperture problem; the bundle adjustment takes these axes). The odometry's
geometry (graph,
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
from salientvo.nn.structure import StructureTensor, principal_axes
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
    #: Σ on the axes of the source's structure tensor (else the same weight on x and y)
    oriented: bool = True
    #: Sobel aperture of the structure tensor's gradients (its window: ``window_px``)
    structure_sobel_px: int = 3


@dataclass(frozen=True)
class Orientation:
    """Where a frame's patch centres are sure: the structure tensor's eigenvectors and
    how much of the strongest direction's information the weakest has."""

    axes: np.ndarray  # (M, 2, 2) rows: the strongest gradient's direction, then the weakest
    #: (M, 2) the factor on the weight along each: 1 and λmin / λmax (0 and 0 in a window
    #: without gradient)
    scale: np.ndarray


def structure_orientation(
    gray: np.ndarray, centres_px: np.ndarray, window_px: int, sobel_px: int
) -> Orientation:
    """The structure tensor of ``gray`` (Sobel gradients, summed over a ``window_px``
    square) at each of ``centres_px`` (M, 2) (image pixels, rounded and kept inside the
    image), decomposed in closed form (:func:`salientvo.nn.structure.principal_axes`)."""
    image = gray.astype(np.float32)
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=sobel_px)
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=sobel_px)
    h, w = gray.shape
    uv = np.round(centres_px).astype(int)
    rows, cols = np.clip(uv[:, 1], 0, h - 1), np.clip(uv[:, 0], 0, w - 1)
    window = (window_px, window_px)

    def summed(product: np.ndarray) -> np.ndarray:
        box = cv2.boxFilter(product, -1, window, normalize=False, borderType=cv2.BORDER_REFLECT)
        return box[rows, cols].astype(np.float64)

    tensor = StructureTensor(
        *(torch.from_numpy(summed(product)) for product in (gx * gx, gx * gy, gy * gy))
    )
    principal = principal_axes(tensor)
    axes = principal.axes.numpy()
    lmax, lmin = principal.eigenvalues.numpy().T
    flat = lmax <= 0  # no gradient in the window: no information either way
    ratio = np.clip(lmin / np.where(flat, 1.0, lmax), 0.0, 1.0)
    scale = np.where(flat[:, None], 0.0, np.stack([np.ones_like(ratio), ratio], axis=1))
    return Orientation(axes, scale)


def edge_orientation(
    frames: dict[int, Orientation], source: np.ndarray, local: np.ndarray
) -> Orientation:
    """Each edge's orientation (E,): that of its patch (``local``, the index in its frame)
    in its source frame (``source``, ids into ``frames``)."""
    axes = np.zeros((len(source), 2, 2))
    scale = np.zeros((len(source), 2))
    for s in np.unique(source):
        sel = np.flatnonzero(source == s)
        axes[sel] = frames[int(s)].axes[local[sel]]
        scale[sel] = frames[int(s)].scale[local[sel]]
    return Orientation(axes, scale)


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
        self.orientation: dict[int, Orientation] = {}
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
        if self.config.oriented:
            self.orientation[frame_id] = structure_orientation(
                gray, found, self.config.window_px, self.config.structure_sobel_px
            )
        return image_to_feature(torch.as_tensor(found)).float()

    def drop_frame(self, frame_id: int) -> None:
        # its tracks into other frames stay (their chains are done); as a source it is gone
        self.gray.pop(frame_id, None)
        self.centres_px.pop(frame_id, None)
        self.orientation.pop(frame_id, None)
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
        axes = None
        if self.config.oriented:
            edges = edge_orientation(self.orientation, src, local)
            axes, weight = edges.axes, weight * edges.scale
        return FlowPrediction(
            delta=torch.as_tensor(delta, dtype=torch.float32),
            weight=torch.as_tensor(weight, dtype=torch.float32),
            hidden=torch.zeros(len(src), 0),
            axes=None if axes is None else torch.as_tensor(axes, dtype=torch.float32),
        )
