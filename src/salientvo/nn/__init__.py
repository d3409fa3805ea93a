"""Neural network parts: encoders, salient patch selection, correlation, update operator."""

from salientvo.nn.config import CPU_NETWORK, PAPER_NETWORK, NetworkConfig
from salientvo.nn.network import SalientVONet, WeightsError, load_weights, random_network

__all__ = [
    "CPU_NETWORK",
    "PAPER_NETWORK",
    "NetworkConfig",
    "SalientVONet",
    "WeightsError",
    "load_weights",
    "random_network",
]
