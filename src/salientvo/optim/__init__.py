"""Optimisation: the weighted bundle adjustment layer."""

from salientvo.optim.ba import TRAINING_BA_CONFIG, BAConfig, BAResult, BAStatus, bundle_adjust

__all__ = ["TRAINING_BA_CONFIG", "BAConfig", "BAResult", "BAStatus", "bundle_adjust"]
