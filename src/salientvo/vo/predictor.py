"""What the odometry asks of a flow predictor, and the network's implementation.

The odometry owns the geometry (poses, patch depths, the graph, the bundle adjustment);
a predictor owns the appearance: it picks each frame's patch centres and, for the edges
of the graph at their current reprojections, predicts the flow correction δ and the
confidence Σ. The network predictor below is the paper's; the training unroll has its own
(:class:`salientvo.train.unroll.ClipPredictor`, the features of a whole clip with their
gradient), and both compute their edges with :func:`predict_edges`;
:class:`salientvo.eval.oracle.FlowOracle` answers from ground truth. Coordinates are on the
feature grid (:mod:`salientvo.nn.grid`); a predictor whose feature pixels sit elsewhere on
the image than salientvo's default says where with a ``feature_grid`` attribute (the
network predictor: its architecture's, e.g. DPVO's K/4), which the odometry follows
(:func:`feature_grid_of`).
"""

from __future__ import annotations

import functools
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import torch

from salientvo.nn.correlation import RegionCache, correlate, feature_pyramid, patch_features
from salientvo.nn.grid import FEATURE_STRIDE, SALIENTVO_GRID, FeatureGrid
from salientvo.nn.network import SalientVONet
from salientvo.nn.precision import Precision, check_precision, network_precision
from salientvo.nn.salient import SalientConfig, image_edges, select_random, select_salient


@dataclass(frozen=True)
class FlowRequest:
    frame_ids: tuple[int, ...]  # permanent id of the frame at each graph position
    patches_per_frame: int
    source: torch.Tensor  # (E,) graph positions
    target: torch.Tensor  # (E,)
    patch: torch.Tensor  # (E,) patch index = source position · M + local index
    coords: torch.Tensor  # (E, P, P, 2) current reprojections (feature pixels)
    hidden: torch.Tensor  # (E, D)

    @functools.cached_property
    def _ids(self) -> torch.Tensor:
        """(n,) ``frame_ids`` as a tensor, made once per request."""
        return torch.tensor(self.frame_ids, dtype=torch.long, device=self.patch.device)

    def source_frames(self) -> torch.Tensor:
        """(E,) the permanent id of each edge's source frame."""
        return self._ids[self.source]

    def target_frames(self) -> torch.Tensor:
        """(E,) the permanent id of each edge's target frame."""
        return self._ids[self.target]

    def local_patches(self) -> torch.Tensor:
        """(E,) each edge's patch index within its source frame."""
        return self.patch % self.patches_per_frame


@dataclass(frozen=True)
class FlowPrediction:
    delta: torch.Tensor  # (E, 2) feature pixels
    weight: torch.Tensor  # (E, 2) in [0, 1]
    hidden: torch.Tensor  # (E, D)
    #: (E, 2, 2) the directions ``weight`` applies along, two orthonormal rows per edge
    #: (the bundle adjustment's ``axes``); None: the image's x and y
    axes: torch.Tensor | None = None


class EdgePredictor(Protocol):
    """What one update step needs: δ and Σ for the edges of a graph."""

    #: width of the per-edge hidden state (0 for stateless predictors)
    hidden_dim: int
    #: patches are (2·patch_radius + 1)² feature pixels
    patch_radius: int

    def predict(self, request: FlowRequest) -> FlowPrediction: ...


class FlowPredictor(EdgePredictor, Protocol):
    """What the online odometry needs: an edge predictor that also takes frames one by one."""

    def add_frame(
        self, frame_id: int, image: torch.Tensor, generator: torch.Generator
    ) -> torch.Tensor:
        """Take a new frame (3, H, W) uint8 and return its patch centres (M, 2)."""
        ...

    def drop_frame(self, frame_id: int) -> None:
        """Forget a frame that left the graph."""
        ...


def feature_grid_of(predictor: object) -> FeatureGrid:
    """The feature grid a predictor declares (``feature_grid``), else salientvo's default."""
    grid = getattr(predictor, "feature_grid", None)
    return grid if isinstance(grid, FeatureGrid) else SALIENTVO_GRID


@dataclass(frozen=True)
class EdgeFeatures:
    """The features the edges of a request read, stacked over its graph positions."""

    pyramid: list[torch.Tensor]  # per level (n, H_l, W_l, C) channels-last
    patches: torch.Tensor  # (n·M, C, P, P)
    context: torch.Tensor  # (n·M, D)
    #: (n·M, 2, 2) the axes of each patch's confidence (None: the image's x and y)
    axes: torch.Tensor | None = None


#: bits of an edge key (:func:`edge_keys`) for the target frame's id and the patch's index
#: in its frame; the source frame's id takes the bits above them
KEY_FRAME_BITS = 26
KEY_PATCH_BITS = 10
_KEY_SOURCE_SHIFT = KEY_FRAME_BITS + KEY_PATCH_BITS


def edge_keys(request: FlowRequest) -> torch.Tensor | None:
    """One int64 key per edge of ``request`` that names it across requests (source frame
    id, the patch's index in its frame, target frame id), for the correlation's
    :class:`~salientvo.nn.correlation.RegionCache`; None where an id does not fit the
    key's bits."""
    ids = request.frame_ids
    if not ids or min(ids) < 0 or max(ids) >= 1 << KEY_FRAME_BITS:
        return None
    if request.patches_per_frame > 1 << KEY_PATCH_BITS:
        return None
    source, local = request.source_frames(), request.local_patches()
    return (source << _KEY_SOURCE_SHIFT) | (local << KEY_FRAME_BITS) | request.target_frames()


def keys_of_frame(frame_id: int) -> Callable[[torch.Tensor], torch.Tensor]:
    """Marks the edge keys with ``frame_id`` as their source or target frame."""
    target_mask = (1 << KEY_FRAME_BITS) - 1
    return lambda keys: (
        ((keys >> _KEY_SOURCE_SHIFT) == frame_id) | ((keys & target_mask) == frame_id)
    )


def predict_edges(
    network: SalientVONet,
    features: EdgeFeatures,
    request: FlowRequest,
    stage_seconds: dict[str, float] | None = None,
    head_grad_clip: float | None = None,
    region_cache: RegionCache | None = None,
) -> FlowPrediction:
    """Correlate every edge at its reprojection and run the update operator (adding the
    wall-clock seconds of both to ``stage_seconds``, where given; ``head_grad_clip``: see
    :class:`~salientvo.nn.update.UpdateOperator`; ``region_cache``: reuse the correlation's
    work from the previous request, inference only)."""
    config = network.config
    tic = time.perf_counter()
    corr = correlate(
        features.pyramid,
        config.corr_levels,
        features.patches,
        request.patch,
        request.target,
        request.coords,
        config.corr_radius,
        config.corr_level_coords,
        region_cache,
        edge_keys(request) if region_cache is not None else None,
    )
    toc = time.perf_counter()
    out = network.update(
        request.hidden,
        features.context[request.patch],
        corr,
        request.source,
        request.target,
        request.patch,
        head_grad_clip=head_grad_clip,
    )
    if stage_seconds is not None:
        stage_seconds["correlation"] += toc - tic
        stage_seconds["update operator"] += time.perf_counter() - toc
    axes = None if features.axes is None else features.axes[request.patch]
    return FlowPrediction(delta=out.delta, weight=out.weight, hidden=out.hidden, axes=axes)


@dataclass
class _FrameFeatures:
    pyramid: list[torch.Tensor]  # per level (H_l, W_l, C) channels-last
    patches: torch.Tensor  # (M, C, P, P)
    context: torch.Tensor  # (M, D)
    axes: torch.Tensor | None  # (M, 2, 2) of the confidence (None: the image's x and y)


class NetworkPredictor:
    """The paper's predictor: encoders, salient (or random) patches, correlation, update."""

    def __init__(
        self,
        network: SalientVONet,
        num_patches: int,
        salient: bool,
        nms_radius: int,
        precision: Precision = Precision.FLOAT32,
        edge_ratio: float | None = None,
    ) -> None:
        self.network = network.eval()
        self.device = next(network.parameters()).device
        check_precision(precision, self.device)
        self.precision = precision
        self.config = network.config
        #: where the network's feature pixels sit on the image (its architecture's)
        self.feature_grid = network.config.feature_grid
        self.hidden_dim = network.config.context_dim
        self.patch_radius = network.config.patch_radius
        self.num_patches = num_patches
        self.salient = salient
        self.salient_config = SalientConfig(
            num_patches=num_patches, nms_radius=nms_radius, border=network.config.patch_radius
        )
        #: the salient selection's edge test (None: none; nn.salient.image_edges)
        self.edge_ratio = edge_ratio
        self.frames: dict[int, _FrameFeatures] = {}
        #: the correlation's work kept from one request to the next (None: not kept)
        self.region_cache: RegionCache | None = RegionCache()
        self._last_frame_id = -1
        self.last_shortfall = 0
        #: wall-clock seconds of the correlation and of the update operator (CPU timings)
        self.stage_seconds: dict[str, float] = defaultdict(float)

    @torch.no_grad()
    def add_frame(
        self, frame_id: int, image: torch.Tensor, generator: torch.Generator
    ) -> torch.Tensor:
        device = self.device
        pixels = image[None].to(device)
        with network_precision(self.precision, device):
            encoded = self.network.encode(pixels)
        fmap, cmap = encoded.matching, encoded.context
        if self.salient:
            edges = None
            if self.edge_ratio is not None:
                footprint = 2 * self.patch_radius + 1
                edges = image_edges(pixels, FEATURE_STRIDE, footprint, self.edge_ratio)
            selection = select_salient(fmap.float(), self.salient_config, edges)
        else:
            selection = select_random(
                tuple(fmap.shape[:1] + fmap.shape[2:]),
                self.num_patches,
                generator,
                border=self.patch_radius,
                device=device,
            )
        self.last_shortfall = int(selection.shortfall[0])
        centres = selection.coords[0]
        frame = torch.zeros(centres.shape[0], dtype=torch.long, device=device)
        pf = patch_features(fmap, frame, centres, self.patch_radius)
        ctx = patch_features(cmap, frame, centres, 0)[:, :, 0, 0]
        pyramid = [level[0] for level in feature_pyramid(fmap, self.config.corr_levels)]
        axes = self.network.patch_axes(pixels, centres[None])
        self.frames[frame_id] = _FrameFeatures(
            pyramid=pyramid, patches=pf, context=ctx, axes=None if axes is None else axes[0]
        )
        if frame_id <= self._last_frame_id and self.region_cache is not None:
            # An id seen before names new features now (a predictor serving a second
            # sequence): its cached regions are stale. A dropped frame's entries need no
            # discarding: no request can name it until it is added again.
            self.region_cache.discard(keys_of_frame(frame_id))
        self._last_frame_id = max(self._last_frame_id, frame_id)
        return centres.cpu()

    def drop_frame(self, frame_id: int) -> None:
        self.frames.pop(frame_id, None)

    @torch.no_grad()
    def predict(self, request: FlowRequest) -> FlowPrediction:
        device = self.device
        if request.coords.device != device:
            request = FlowRequest(
                request.frame_ids,
                request.patches_per_frame,
                request.source.to(device),
                request.target.to(device),
                request.patch.to(device),
                request.coords.to(device),
                request.hidden.to(device),
            )
        frames = [self.frames[i] for i in request.frame_ids]
        features = EdgeFeatures(
            pyramid=[
                torch.stack([f.pyramid[level] for f in frames])
                for level in range(len(self.config.corr_levels))
            ],
            patches=torch.cat([f.patches for f in frames]),
            context=torch.cat([f.context for f in frames]),
            axes=torch.cat([f.axes for f in frames]) if self.config.oriented else None,
        )
        with network_precision(self.precision, device):
            out = predict_edges(
                self.network,
                features,
                request,
                self.stage_seconds,
                region_cache=self.region_cache,
            )
        return FlowPrediction(
            delta=out.delta.float().cpu(),
            weight=out.weight.float().cpu(),
            hidden=out.hidden.float().cpu(),
            axes=None if out.axes is None else out.axes.float().cpu(),
        )
