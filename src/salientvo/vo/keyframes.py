"""Keyframe removal (DPVO's rule): a frame whose neighbours barely moved is redundant.

The frame ``keyframe_index`` behind the newest is removed when the mean flow (feature
pixels) of its predecessor's patches into its successor and back, a mix of the full flow
and the flow with the rotation removed, is below ``keyframe_threshold``.
"""

from __future__ import annotations

import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges, reproject_patches
from salientvo.vo.graph import PatchGraph

#: DPVO's mix of full and translation-only flow in the keyframe test
KEYFRAME_FLOW_BETA = 0.5


def keyframe_motion(graph: PatchGraph, k: int) -> float:
    """The mean flow between the neighbours of the frame at position k (see the module
    docstring). One reprojection: the rotation-free flows go into two extra frames, the
    target's position with the source's orientation."""
    state = graph.state()
    T, centres, inv_depth, K = (
        state.T_world_cam,
        state.centres,
        state.inv_depth,
        state.intrinsics,
    )
    M = state.patches_per_frame
    a, b, n = k - 1, k + 1, len(T)
    data = T.data
    extra = torch.stack(
        [torch.cat([data[b, :3], data[a, 3:]]), torch.cat([data[a, :3], data[b, 3:]])]
    )
    src = torch.tensor([a, b, a, b]).repeat_interleave(M)
    tgt = torch.tensor([b, a, n, n + 1]).repeat_interleave(M)
    patch = src * M + torch.arange(M).repeat(4)
    moved = reproject_patches(
        SE3(torch.cat([data, extra])),
        torch.cat([K, K[[b, a]]]),
        centres,
        inv_depth,
        Edges(src, tgt, patch),
        radius=0,
    )
    flow = (moved.coords[:, 0] - centres[patch]).norm(dim=-1).reshape(4, M).mean(dim=1)
    full, rotation_free = 0.5 * (flow[0] + flow[1]), 0.5 * (flow[2] + flow[3])
    return float(KEYFRAME_FLOW_BETA * full + (1 - KEYFRAME_FLOW_BETA) * rotation_free)


def redundant_keyframe(graph: PatchGraph, keyframe_index: int, threshold: float) -> int | None:
    """The position of the frame to remove, or None."""
    k = len(graph) - keyframe_index - 1
    if k < 1 or k + 1 >= len(graph):
        return None
    return k if keyframe_motion(graph, k) < threshold else None
