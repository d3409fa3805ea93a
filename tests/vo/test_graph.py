"""The patch graph's edges across keyframe removal, and the lifetime rule that keeps the
newest frames linked to the last kept frame (docs/experiments/keyframe-connectivity.md)."""

import pytest
import torch

from salientvo.vo.config import CPU_PRESET, KEYFRAME_LINK_SPAN, PRESETS, VOConfig
from salientvo.vo.graph import PatchGraph, new_frame_edges

M = 2  # patches per frame
REMOVALS = 12


def _add_frame(graph: PatchGraph, frame_id: int, lifetime: int) -> None:
    graph.add_frame(
        frame_id,
        float(frame_id),
        torch.tensor([0.0, 0, 0, 0, 0, 0, 1]),
        torch.tensor([100.0, 100, 50, 50]),
        torch.full((M, 2), 10.0),
        torch.ones(M),
    )
    graph.add_edges(new_frame_edges(len(graph), M, lifetime))


def _links_to_first_frame(lifetime: int, keyframe_index: int) -> int:
    """Edges between frame 0 and any other frame after the keyframe test has removed the
    frame ``keyframe_index`` behind the newest, frame after frame (a camera barely moving
    since frame 0, the last kept frame)."""
    graph = PatchGraph(hidden_dim=0)
    for frame_id in range(keyframe_index + 2):
        _add_frame(graph, frame_id, lifetime)
    for frame_id in range(keyframe_index + 2, keyframe_index + 2 + REMOVALS):
        candidate = len(graph) - 1 - keyframe_index
        assert candidate == 1  # frame 0, the last kept frame, sits just before it
        graph.remove_frame(candidate)
        _add_frame(graph, frame_id, lifetime)
    first = (graph.source == 0) != (graph.target == 0)
    return int(first.sum())


@pytest.mark.parametrize("keyframe_index", [1, 2, 4])
def test_a_lifetime_of_keyframe_index_plus_two_keeps_the_last_kept_frame_linked(
    keyframe_index,
):
    lifetime = keyframe_index + KEYFRAME_LINK_SPAN
    # Each of the keyframe_index + 1 frames after frame 0 (the newest included) sees frame
    # 0's patches and has its own patches seen in frame 0.
    assert _links_to_first_frame(lifetime, keyframe_index) == 2 * M * (keyframe_index + 1)
    # One frame less, and once the frames after it are gone frame 0 has no edge left: the
    # recent frames float free of it (and of every frame before it).
    assert _links_to_first_frame(lifetime - 1, keyframe_index) == 0


def test_the_configuration_refuses_a_lifetime_too_short_for_its_keyframe_index():
    k = CPU_PRESET.keyframe_index
    VOConfig(patch_lifetime=k + KEYFRAME_LINK_SPAN, keyframe_index=k)
    with pytest.raises(ValueError, match=r"patch_lifetime \(5\) must be at least keyframe_index"):
        VOConfig(patch_lifetime=5, keyframe_index=4)
    for config in PRESETS.values():
        assert config.patch_lifetime >= config.keyframe_index + KEYFRAME_LINK_SPAN
