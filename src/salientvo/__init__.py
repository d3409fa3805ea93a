"""salientvo: salient sparse visual odometry with pose-only supervision.

The names most users need are importable from here (loaded on first use, so that
``import salientvo`` stays light):

* the odometry: :class:`VisualOdometry`, :func:`build_odometry`, :class:`VOConfig`,
  ``CPU_PRESET``, ``PAPER_PRESET``, ``DPVO_PRESET``, ``PRESETS``;
* its results: :class:`Trajectory`, :class:`SE3`, :class:`Sim3`;
* the optimiser: :func:`bundle_adjust`, :class:`BAConfig`;
* the network: :class:`SalientVONet`, :func:`load_weights`.

Layers, each importing only the ones before it: ``geometry`` (Lie groups, camera,
reprojection, alignment, trajectories and metrics) and ``nn`` (the network) → ``optim``
(weighted bundle adjustment) → ``vo`` (patch graph, update step, the online odometry) →
``data``, ``train``, ``eval``, ``viz`` → ``cli``.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name → the module that defines it
_EXPORTS = {
    "VisualOdometry": "salientvo.vo.odometry",
    "build_odometry": "salientvo.vo.factory",
    "VOConfig": "salientvo.vo.config",
    "CPU_PRESET": "salientvo.vo.config",
    "PAPER_PRESET": "salientvo.vo.config",
    "DPVO_PRESET": "salientvo.vo.config",
    "PRESETS": "salientvo.vo.config",
    "Trajectory": "salientvo.geometry.trajectory",
    "SE3": "salientvo.geometry.lie",
    "Sim3": "salientvo.geometry.lie",
    "bundle_adjust": "salientvo.optim.ba",
    "BAConfig": "salientvo.optim.ba",
    "SalientVONet": "salientvo.nn.network",
    "load_weights": "salientvo.nn.network",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'salientvo' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
