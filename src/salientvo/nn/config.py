"""Architecture configuration of the network (stored in every weights file)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace


@dataclass(frozen=True)
class NetworkConfig:
    #: channels of the matching features (correlated between frames)
    feature_dim: int = 128
    #: channels of the context features and of the update operator's hidden state
    context_dim: int = 384
    #: base width of the residual encoders (first stage; the second has twice as many)
    encoder_width: int = 32
    #: patches are (2·patch_radius + 1)² feature-map pixels
    patch_radius: int = 1
    #: the correlation looks at a (2·corr_radius + 1)² neighbourhood
    corr_radius: int = 3
    #: pyramid levels of the correlation, as pooling factors of the 1/4-resolution map
    #: (1 and 4: 1/4 and 1/16 of the image)
    corr_levels: tuple[int, ...] = (1, 4)

    def __post_init__(self) -> None:
        for name in ("feature_dim", "context_dim", "encoder_width"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be positive")
        if self.patch_radius < 0 or self.corr_radius < 0 or not self.corr_levels:
            raise ValueError("patch_radius and corr_radius must be >= 0 and corr_levels non-empty")

    @property
    def patch_size(self) -> int:
        return 2 * self.patch_radius + 1

    @property
    def corr_features(self) -> int:
        """Length of one edge's correlation vector."""
        window = (2 * self.corr_radius + 1) ** 2
        return len(self.corr_levels) * self.patch_size**2 * window

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> NetworkConfig:
        data = json.loads(text)
        data["corr_levels"] = tuple(data["corr_levels"])
        return NetworkConfig(**data)


#: the paper's (and DPVO's) network
PAPER_NETWORK = NetworkConfig()
#: a narrower network for real-time use on a CPU (features, context and encoders)
CPU_NETWORK = replace(PAPER_NETWORK, feature_dim=64, context_dim=128, encoder_width=16)
