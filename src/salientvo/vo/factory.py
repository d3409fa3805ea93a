"""Building the odometry from a weights file (or a seeded random network) and a preset."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import torch

from salientvo.geometry.lie import SE3
from salientvo.models import shipped_weights
from salientvo.nn.config import CPU_NETWORK, DPVO_NETWORK, PAPER_NETWORK, NetworkConfig
from salientvo.nn.network import load_weights, random_network
from salientvo.nn.precision import Precision
from salientvo.vo.config import PatchSelectionMode, VOConfig
from salientvo.vo.odometry import VisualOdometry
from salientvo.vo.predictor import NetworkPredictor

#: the architecture a preset uses when no weights file is given
PRESET_NETWORKS: dict[str, NetworkConfig] = {
    "paper": PAPER_NETWORK,
    "cpu": CPU_NETWORK,
    "dpvo": DPVO_NETWORK,
}
RANDOM_WEIGHTS_WARNING = (
    "WARNING: no weights file: running a network with a seeded RANDOM initialisation. "
    "Its trajectories are not meaningful; pass --weights FILE with trained weights."
)


@dataclass(frozen=True)
class OdometrySetup:
    odometry: VisualOdometry
    #: where the weights came from ("random init (seed S)" or the file)
    weights: str
    random_weights: bool
    #: (width, height) the weights were trained at, where the file records it
    training_size: tuple[int, int] | None = None


def build_odometry(
    config: VOConfig,
    weights: str | os.PathLike[str] | None,
    device: torch.device | str = "cpu",
    network_if_random: NetworkConfig = CPU_NETWORK,
    on_final_pose: Callable[[int, float, SE3], None] | None = None,
    precision: Precision = Precision.FLOAT32,
) -> OdometrySetup:
    """The odometry for a preset's config with these weights (None: the shipped model of
    ``network_if_random``'s architecture, else a seeded random network) on ``device``.
    ``precision`` other than float32 runs the network under autocast (float16: CUDA only;
    ValueError otherwise)."""
    if weights is None:
        weights = shipped_weights(network_if_random)
    if weights is None:
        network = random_network(network_if_random, seed=config.seed).to(device)
        label, random_weights = f"random init (seed {config.seed})", True
    else:
        network = load_weights(weights, device=device)
        label, random_weights = str(weights), False
    predictor = NetworkPredictor(
        network,
        config.patches_per_frame,
        salient=config.selection is PatchSelectionMode.SALIENT,
        nms_radius=config.nms_radius,
        precision=precision,
        edge_ratio=config.edge_ratio,
    )
    return OdometrySetup(
        VisualOdometry(predictor, config, on_final_pose=on_final_pose),
        label,
        random_weights,
        network.training_size,
    )
