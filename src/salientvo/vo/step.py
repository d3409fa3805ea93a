"""One update step of the patch graph (paper §III-C), the same for inference and training.

Reproject every edge's patch at the current poses and depths, let the predictor correct
where it lands (δ) and say how much to trust it (Σ), then solve the weighted bundle
adjustment over poses and depths. The graph gets the predictor's hidden state and
confidences and the optimised poses and depths (detached: the next step starts from them
as data); the :class:`StepResult` keeps the BA's output with its autograd graph, so that a
training loss on it reaches δ and Σ.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import reproject_patches
from salientvo.optim.ba import BAConfig, BAStatus, bundle_adjust
from salientvo.vo.graph import GraphState, PatchGraph
from salientvo.vo.predictor import EdgePredictor, FlowPrediction, FlowRequest


@contextmanager
def timed(stage_seconds: dict[str, float] | None, stage: str) -> Iterator[None]:
    """Add the wall-clock seconds of the block to ``stage_seconds[stage]`` (if given)."""
    tic = time.perf_counter()
    try:
        yield
    finally:
        if stage_seconds is not None:
            stage_seconds[stage] += time.perf_counter() - tic


@dataclass(frozen=True)
class StepResult:
    #: the graph as the step found it (poses, depths, edges)
    state: GraphState
    #: the optimised (n,) poses and (n·M,) inverse depths, differentiable w.r.t. δ and Σ
    T_world_cam: SE3
    inv_depth: torch.Tensor
    #: (E, P, P, 2) the reprojections the step started from (feature pixels)
    coords: torch.Tensor
    prediction: FlowPrediction
    #: (E, 2) where the BA was asked to move each patch centre: centre + δ
    targets: torch.Tensor
    ba_status: BAStatus


def update_step(
    graph: PatchGraph,
    predictor: EdgePredictor,
    ba_config: BAConfig,
    image_size: tuple[int, int],
    free_poses: torch.Tensor | None = None,
    stage_seconds: dict[str, float] | None = None,
) -> StepResult:
    """One step on a graph with edges; ``image_size`` is the feature grid's (height, width)
    (the BA's image-margin rule), ``free_poses`` (n,) the poses the BA may move (default:
    all but the first)."""
    state = graph.state()
    radius = predictor.patch_radius
    P = 2 * radius + 1
    with timed(stage_seconds, "reprojection"):
        reprojection = reproject_patches(
            state.T_world_cam,
            state.intrinsics,
            state.centres,
            state.inv_depth,
            state.edges,
            radius=radius,
        )
    coords = reprojection.coords.reshape(-1, P, P, 2).detach()
    request = FlowRequest(
        tuple(graph.frame_ids),
        state.patches_per_frame,
        state.edges.source,
        state.edges.target,
        state.edges.patch,
        coords,
        graph.hidden,
    )
    with timed(stage_seconds, "flow prediction"):
        prediction = predictor.predict(request)
    weight = prediction.weight.to(graph.dtype)
    graph.hidden = prediction.hidden
    graph.weight = weight
    targets = (coords[:, P // 2, P // 2] + prediction.delta).to(graph.dtype)
    axes = None if prediction.axes is None else prediction.axes.to(graph.dtype)
    with timed(stage_seconds, "bundle adjustment"):
        result = bundle_adjust(
            state.T_world_cam,
            state.inv_depth,
            state.centres,
            state.intrinsics,
            state.edges,
            targets,
            weight,
            free_poses=free_poses,
            image_size=image_size,
            config=ba_config,
            axes=axes,
        )
    graph.set_poses_and_depths(SE3(result.T_world_cam.data.detach()), result.inv_depth.detach())
    return StepResult(
        state=state,
        T_world_cam=result.T_world_cam,
        inv_depth=result.inv_depth,
        coords=coords,
        prediction=prediction,
        targets=targets,
        ba_status=result.status,
    )
