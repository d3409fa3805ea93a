"""Architecture configuration of the network (stored in every weights file)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from enum import StrEnum

from salientvo.nn.grid import DPVO_GRID_OFFSET, IMAGE_TO_FEATURE_OFFSET, FeatureGrid


class CorrLevelCoords(StrEnum):
    """Where a reprojection x (1/4-grid pixels) is looked up on a level pooled by s."""

    #: at (x − (s − 1)/2) / s: a pooled pixel sits at the centre of the pixels it averages
    CENTRED = "centred"
    #: at x / s (DPVO's lookup)
    SCALED = "scaled"


#: the fields added after the first weights files were written: a file without one has
#: the default (the behaviour before the field existed), and the weights metadata holds
#: them only where they differ from it, so that files written without them stay the same
OPTIONAL_SINCE_FIRST_RELEASE = (
    "input_range",
    "grid_offset",
    "corr_level_coords",
    "orientation_footprint",
)

#: the input range of salientvo's own networks (pixel values 0 … 255 → -1 … 1)
SALIENTVO_INPUT_RANGE = (-1.0, 1.0)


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
    #: (low, high): pixel values 0 … 255 reach the encoders scaled linearly onto this
    #: range (salientvo: -1 … 1; DPVO: 2·I/255 − 0.5, i.e. -0.5 … 1.5)
    input_range: tuple[float, float] = SALIENTVO_INPUT_RANGE
    #: feature pixel x is centred on image pixel 4x + grid_offset (salientvo: 1.5; DPVO: 0,
    #: feature intrinsics K/4); see salientvo.nn.grid
    grid_offset: float = IMAGE_TO_FEATURE_OFFSET
    #: the lookup of the pooled correlation levels (see :class:`CorrLevelCoords`)
    corr_level_coords: CorrLevelCoords = CorrLevelCoords.CENTRED
    #: the axes the confidence Σ (two weights per edge) applies along: 0, the image's x and
    #: y (the paper's); k ≥ 1, the principal axes of the image's structure tensor over the
    #: k×k feature pixels around the patch centre in its source frame, the strongest
    #: gradient's direction first (salientvo.nn.structure; the bundle adjustment's ``axes``)
    orientation_footprint: int = 0

    def __post_init__(self) -> None:
        for name in ("feature_dim", "context_dim", "encoder_width"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be positive")
        if self.orientation_footprint < 0:
            raise ValueError("orientation_footprint must be >= 0 (0: Σ on the image's x and y)")
        if self.patch_radius < 0 or self.corr_radius < 0 or not self.corr_levels:
            raise ValueError("patch_radius and corr_radius must be >= 0 and corr_levels non-empty")
        # The choices also come as plain values (the JSON of a weights file).
        object.__setattr__(self, "corr_levels", tuple(self.corr_levels))
        object.__setattr__(self, "input_range", tuple(float(v) for v in self.input_range))
        object.__setattr__(self, "corr_level_coords", CorrLevelCoords(self.corr_level_coords))
        if len(self.input_range) != 2:
            raise ValueError(f"input_range must be (low, high), got {self.input_range}")
        low, high = self.input_range
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"input_range must be finite with low < high, got {self.input_range}")
        if not math.isfinite(self.grid_offset):
            raise ValueError("grid_offset must be finite")

    @property
    def patch_size(self) -> int:
        return 2 * self.patch_radius + 1

    @property
    def corr_features(self) -> int:
        """Length of one edge's correlation vector."""
        window = (2 * self.corr_radius + 1) ** 2
        return len(self.corr_levels) * self.patch_size**2 * window

    @property
    def oriented(self) -> bool:
        """Whether the confidence applies along the image's structure-tensor axes."""
        return self.orientation_footprint > 0

    @property
    def feature_grid(self) -> FeatureGrid:
        """Where this network's feature pixels sit on the image."""
        return FeatureGrid(self.grid_offset)

    def to_json(self) -> str:
        data = asdict(self)
        data["corr_level_coords"] = str(self.corr_level_coords)
        for name in OPTIONAL_SINCE_FIRST_RELEASE:
            if getattr(self, name) == getattr(NetworkConfig, name):
                del data[name]
        return json.dumps(data, sort_keys=True)

    @staticmethod
    def from_json(text: str) -> NetworkConfig:
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("the architecture must be a JSON object")
        return NetworkConfig(**data)


#: the paper's (and DPVO's) network
PAPER_NETWORK = NetworkConfig()
#: a narrower network for real-time use on a CPU (features, context and encoders)
CPU_NETWORK = replace(PAPER_NETWORK, feature_dim=64, context_dim=128, encoder_width=16)
#: the paper network with DPVO's conventions, which cannot be folded into its weights:
#: DPVO's input range, its feature grid (K/4) and its lookup of the 1/16 correlation level
#: (the architecture of weights converted from DPVO: salientvo.nn.dpvo_checkpoint)
DPVO_NETWORK = replace(
    PAPER_NETWORK,
    input_range=(-0.5, 1.5),
    grid_offset=DPVO_GRID_OFFSET,
    corr_level_coords=CorrLevelCoords.SCALED,
)
