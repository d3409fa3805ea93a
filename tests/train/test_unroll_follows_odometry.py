"""The training unroll builds the graph the online odometry builds.

Both run the same frames with the same deterministic edge predictor from the same start
(identity poses, the same random first depths): the odometry with the settings under which
its schedule is the unroll's (no static frames, no keyframe removal, no retirement, no lost
frames, ``init_frames`` initialising updates, one update per later frame), the unroll with
the odometry's patch lifetime, motion model and BA settings. Their graphs must agree
exactly after every frame: frames, edges in order, poses and inverse depths.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from salientvo.geometry.lie import SE3
from salientvo.nn.grid import feature_intrinsics
from salientvo.train.recipes import MICRO_RECIPE
from salientvo.train.unroll import ClipUnroll, UnrollStart
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.graph import random_inv_depth
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import FlowPrediction, FlowRequest
from tests.helpers import FixedCentresPredictor

N, M, INIT = 9, 6, 4
HEIGHT, WIDTH = 64, 96
INTRINSICS = torch.tensor([60.0, 58.0, 47.5, 31.5])


class SmoothPredictor(FixedCentresPredictor):
    """δ and Σ as smooth functions of where each edge lands (no network, no state)."""

    def predict(self, request: FlowRequest) -> FlowPrediction:
        centre = request.coords[:, 1, 1]
        delta = 0.3 * torch.sin(0.7 * centre + request.source[:, None].float())
        weight = torch.sigmoid(torch.cos(0.3 * centre))
        hidden = request.hidden.new_zeros(request.hidden.shape)
        return FlowPrediction(delta=delta, weight=weight, hidden=hidden)


def _centres() -> torch.Tensor:
    generator = torch.Generator().manual_seed(3)
    x = torch.randint(2, WIDTH // 4 - 2, (N, M, 1), generator=generator)
    y = torch.randint(2, HEIGHT // 4 - 2, (N, M, 1), generator=generator)
    return torch.cat([x, y], dim=-1).float()


@pytest.mark.parametrize("lifetime", [3, 8])
def test_unroll_and_odometry_build_the_same_graph(lifetime: int) -> None:
    centres = _centres()
    vo_config = replace(
        CPU_PRESET,
        init_frames=INIT,
        init_iterations=INIT,
        updates_per_frame=1,
        keyframe_index=1,
        keyframe_threshold=0.0,  # never removes: the motion is never below 0
        patch_lifetime=lifetime,
        optimization_window=N,
        removal_window=N,
        lost_confidence=0.0,
        static_flow=0.0,
    )
    stage = replace(
        MICRO_RECIPE.pose,
        clip=replace(MICRO_RECIPE.pose.clip, frames=N),
        init_frames=INIT,
        updates=N,
        patch_lifetime=lifetime,
        translation_damping=vo_config.translation_damping,
        rotation_damping=vo_config.rotation_damping,
        ba=vo_config.ba,
    )
    odometry = VisualOdometry(SmoothPredictor(centres), vo_config)
    # The odometry's first depths: one draw of M per frame from its seeded generator.
    generator = torch.Generator().manual_seed(vo_config.seed)
    depths = torch.cat([random_inv_depth(M, generator) for _ in range(N)])
    start = UnrollStart(T_world_cam=SE3.identity(N).data, inv_depth=depths)
    K = feature_intrinsics(INTRINSICS)
    unroll = ClipUnroll(
        SmoothPredictor(centres), centres, K, start, stage, (HEIGHT // 4, WIDTH // 4)
    )
    image = torch.zeros(3, HEIGHT, WIDTH, dtype=torch.uint8)
    steps = unroll.steps()
    for frame in range(N):
        odometry.track(image, float(frame), INTRINSICS)
        if frame + 1 < INIT:
            continue
        for _ in range(INIT if frame + 1 == INIT else 1):
            next(steps)
        ours, theirs = unroll.graph, odometry.graph
        assert ours.frame_ids == theirs.frame_ids
        for name in ("source", "target", "local"):
            assert torch.equal(getattr(ours, name), getattr(theirs, name)), name
        assert torch.equal(torch.stack(ours.poses), torch.stack(theirs.poses))
        assert torch.equal(torch.cat(ours.inv_depth), torch.cat(theirs.inv_depth))
    assert len(unroll.graph) == N
    # The lifetime shapes the edges: no backward edge reaches further back than it.
    g = unroll.graph
    assert int((g.source - g.target).abs().max()) == lifetime - 1
