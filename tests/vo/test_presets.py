"""The presets: the ``dpvo`` preset follows DPVO's config/default.yaml on this graph, and
the odometry takes its feature grid from the network (DPVO's weights: K/4)."""

from dataclasses import fields

import pytest
import torch

from salientvo.nn.config import DPVO_NETWORK, PAPER_NETWORK
from salientvo.nn.network import random_network
from salientvo.vo.config import DPVO_PRESET, PAPER_PRESET, PRESETS, PatchSelectionMode
from salientvo.vo.factory import PRESET_NETWORKS
from salientvo.vo.graph import PatchGraph
from salientvo.vo.keyframes import redundant_keyframe
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import NetworkPredictor

#: DPVO's config/default.yaml (859bbbf), in this graph's names
DPVO_DEFAULT_YAML = {
    "patches_per_frame": 96,  # PATCHES_PER_FRAME
    "removal_window": 22,  # REMOVAL_WINDOW
    "optimization_window": 10,  # OPTIMIZATION_WINDOW
    "patch_lifetime": 13,  # PATCH_LIFETIME
    "keyframe_threshold": 15.0,  # KEYFRAME_THRESH
    "translation_damping": 0.5,  # MOTION_DAMPING (the whole twist)
    "rotation_damping": 0.5,
    "selection": PatchSelectionMode.RANDOM,  # CENTROID_SEL_STRAT: RANDOM
    "keyframe_index": 3,  # KEYFRAME_INDEX 4, counted from the frame count (see below)
}


def test_the_dpvo_preset_is_dpvos_defaults_on_the_paper_preset():
    assert PRESETS["dpvo"] is DPVO_PRESET and PRESET_NETWORKS["dpvo"] == DPVO_NETWORK
    for name, value in DPVO_DEFAULT_YAML.items():
        assert getattr(DPVO_PRESET, name) == value, name
    for f in fields(DPVO_PRESET):
        if f.name not in DPVO_DEFAULT_YAML:
            assert getattr(DPVO_PRESET, f.name) == getattr(PAPER_PRESET, f.name), f.name


def _still_graph(frames: int) -> PatchGraph:
    graph = PatchGraph(hidden_dim=0)
    centres = torch.tensor([[5.0, 5.0], [9.0, 7.0]])
    K = torch.tensor([20.0, 20.0, 10.0, 8.0])
    identity = torch.tensor([0.0, 0, 0, 0, 0, 0, 1])
    for f in range(frames):
        graph.add_frame(f, float(f), identity, K, centres, torch.ones(2))
    return graph


@pytest.mark.parametrize("frames", [8, 12])
def test_keyframe_index_3_removes_the_frame_dpvo_removes(frames):
    """DPVO (dpvo.py, keyframe()): with n frames, newest n - 1, it tests frame
    n - KEYFRAME_INDEX = n - 4, i.e. 3 behind the newest, between n - 5 and n - 3."""
    graph = _still_graph(frames)  # no motion: the tested frame is always redundant
    k = redundant_keyframe(graph, DPVO_PRESET.keyframe_index, DPVO_PRESET.keyframe_threshold)
    n = frames
    assert k == n - 4 == (n - 1) - 3


def test_the_odometry_uses_the_networks_feature_grid():
    K = torch.tensor([80.0, 80.0, 80.0, 60.0])
    image = torch.randint(0, 256, (3, 64, 96), generator=torch.Generator().manual_seed(0))
    image = image.to(torch.uint8)
    for network, expected in (
        (DPVO_NETWORK, K / 4),
        (PAPER_NETWORK, torch.tensor([20.0, 20.0, (80 - 1.5) / 4, (60 - 1.5) / 4])),
    ):
        predictor = NetworkPredictor(random_network(network), 8, salient=False, nms_radius=1)
        vo = VisualOdometry(predictor, DPVO_PRESET)
        vo.track(image, 0.0, K)
        assert torch.equal(vo.graph.intrinsics[0], expected)
        confidence = vo.patch_confidence(0)
        grid = network.feature_grid
        assert torch.equal(confidence.centres, grid.feature_to_image(vo.graph.centres[0]))
