"""Helpers shared by the tests."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

#: real sequences, beside the repository (see ../shared/data/README.md); never copied in
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SEQUENCES = SHARED_DATA / "sequences"

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def shared_sequence(name: str) -> Path:
    """Path of a shared real sequence, or skip the test with the reason."""
    path = SEQUENCES / name
    if not path.is_dir():
        pytest.skip(f"shared real data not available: {path} is absent")
    return path


class FixedCentresPredictor:
    """A stateless edge predictor's frame side: each frame's patch centres are given
    (``centres`` (N, M, 2), feature pixels); subclasses answer ``predict``."""

    hidden_dim = 0
    patch_radius = 1

    def __init__(self, centres: torch.Tensor) -> None:
        self.centres = centres

    def add_frame(self, frame_id: int, image: torch.Tensor, generator: torch.Generator):
        return self.centres[frame_id]

    def drop_frame(self, frame_id: int) -> None:
        pass


def central_difference(f, x: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    """Jacobian d f / d x (out_shape + x.shape[-1:]) by central differences along x's last axis."""
    columns = []
    for i in range(x.shape[-1]):
        dx = torch.zeros_like(x)
        dx[..., i] = h
        columns.append((f(x + dx) - f(x - dx)) / (2 * h))
    return torch.stack(columns, dim=-1)
