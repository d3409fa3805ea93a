"""Trained weights shipped inside the package (see MODEL_CARD.md beside them).

Weights are safetensors files with their architecture in the metadata; nothing here is
downloaded at run time.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from salientvo.nn.config import CPU_NETWORK, NetworkConfig

#: the default model of the CPU preset, trained with the ``small`` recipe and a second
#: refining stage on 30 frames/s renders (MODEL_CARD.md)
CPU_MODEL_FILE = "salientvo-cpu-small.safetensors"
#: architecture → shipped weights file name
SHIPPED_MODELS: dict[NetworkConfig, str] = {CPU_NETWORK: CPU_MODEL_FILE}


def shipped_weights(network: NetworkConfig) -> Path | None:
    """The shipped weights for an architecture, or None when none is shipped."""
    name = SHIPPED_MODELS.get(network)
    if name is None:
        return None
    path = Path(str(resources.files(__name__) / name))
    return path if path.is_file() else None
