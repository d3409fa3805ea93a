"""The arithmetic precision of the network at inference.

``float32`` everywhere by default. ``float16`` (CUDA only) and ``bfloat16`` (CUDA, or CPUs
with bfloat16 units) run the encoders, the correlation and the update operator under
``torch.autocast``; the patch selection, the geometry and the bundle adjustment stay in
float32, and the network's outputs (flow, confidences, hidden state) are cast back to it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from enum import StrEnum

import torch


class Precision(StrEnum):
    FLOAT32 = "float32"
    BFLOAT16 = "bfloat16"
    FLOAT16 = "float16"

    @property
    def dtype(self) -> torch.dtype:
        return {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}[
            self.value
        ]


def check_precision(precision: Precision, device: torch.device) -> None:
    """Raise ValueError where the device cannot run the precision."""
    if precision is Precision.FLOAT16 and device.type != "cuda":
        raise ValueError(
            f"precision float16 needs a CUDA device (got {device.type}); "
            "use bfloat16 or float32 on a CPU"
        )


@contextlib.contextmanager
def network_precision(precision: Precision, device: torch.device) -> Iterator[None]:
    """Autocast to ``precision`` on ``device`` (nothing for float32)."""
    if precision is Precision.FLOAT32:
        yield
        return
    with torch.autocast(device_type=device.type, dtype=precision.dtype):
        yield
