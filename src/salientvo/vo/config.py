"""Settings of the online odometry (the patch graph), and the presets.

Presets set the graph, not the network (the architecture comes from the weights file).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import StrEnum

from salientvo.optim.ba import BAConfig
from salientvo.vo.motion import check_damping


class PatchSelectionMode(StrEnum):
    SALIENT = "salient"
    RANDOM = "random"


#: The frame the keyframe test removes sits ``keyframe_index`` positions behind the newest,
#: the last kept frame before it one more. While frames are removed one after another,
#: only the newest frame's own edges can link the graph's recent part to that kept frame,
#: so a patch's edges must reach ``keyframe_index + 1`` positions back: a lifetime of
#: ``keyframe_index + 2`` frames, its own included
#: (docs/experiments/keyframe-connectivity.md).
KEYFRAME_LINK_SPAN = 2


@dataclass(frozen=True)
class VOConfig:
    patches_per_frame: int = 96
    #: a patch is linked to the frames within this many frames of its own
    patch_lifetime: int = 13
    #: the newest poses optimised by the bundle adjustment
    optimization_window: int = 10
    #: edges of patches from frames older than this (in keyframes) are removed
    removal_window: int = 18
    #: keyframe removal looks at the frame this far behind the newest
    keyframe_index: int = 4
    #: a keyframe is removed when its neighbours' mean flow is below this
    #: (pixels at the 1/4 feature resolution, DPVO's mix of full and translation-only flow)
    keyframe_threshold: float = 15.0
    #: damping of the constant-velocity motion model: the new frame's predicted motion is
    #: the last one's twist with its translation part scaled by ``translation_damping`` and
    #: its rotation part by ``rotation_damping`` (DPVO damps both by 0.5)
    translation_damping: float = 0.5
    rotation_damping: float = 0.5
    #: frames collected before the first optimisation, and its update count
    init_frames: int = 8
    init_iterations: int = 12
    updates_per_frame: int = 1
    #: before initialisation, a new frame whose median image motion since the last kept
    #: frame (Lucas-Kanade on corners) is below this many pixels at the 1/4 feature
    #: resolution (DPVO's motion-probe threshold) counts as static: it gets the previous pose
    static_flow: float = 2.0
    #: the newest frame is lost when the mean confidence of the edges into it is below this
    lost_confidence: float = 0.05
    #: ... and below this fraction of the median of the last ``lost_history_frames``
    #: tracked frames' (so that a network whose confidence is low everywhere, e.g. one
    #: that gives the many far-off edges of new patches almost none, is not lost on every
    #: frame: docs/experiments/confidence-calibration.md)
    lost_relative: float = 0.25
    lost_history_frames: int = 20
    #: after this many lost frames in a row the graph is started again from the last pose
    lost_frames_to_reset: int = 5
    selection: PatchSelectionMode = PatchSelectionMode.SALIENT
    nms_radius: int = 4
    #: salient selection only: None selects on the score alone (the paper); a ratio r
    #: lets patches on a straight image edge (structure tensor λ_max > r·λ_min) fill in
    #: only after every other survivor (nn.salient.image_edges, docs/experiments/aperture.md)
    edge_ratio: float | None = None
    #: seed of every random choice (random patches, initial inverse depths)
    seed: int = 0
    ba: BAConfig = field(default_factory=BAConfig)

    def __post_init__(self) -> None:
        if self.patches_per_frame < 1:
            raise ValueError("patches_per_frame must be positive")
        if not 1 <= self.optimization_window <= self.removal_window:
            raise ValueError("need 1 <= optimization_window <= removal_window")
        if self.patch_lifetime < 1 or self.patch_lifetime > self.removal_window:
            raise ValueError("need 1 <= patch_lifetime <= removal_window")
        check_damping(self.translation_damping, self.rotation_damping)
        if not 0 < self.lost_relative <= 1 or self.lost_history_frames < 1:
            raise ValueError("need 0 < lost_relative <= 1 and lost_history_frames >= 1")
        if self.init_frames < 2:
            raise ValueError("init_frames must be at least 2")
        if self.keyframe_index < 1 or self.keyframe_index + 1 >= self.init_frames:
            raise ValueError(
                "keyframe_index must be >= 1 and leave a frame after it within init_frames"
            )
        if self.keyframe_index >= self.optimization_window:
            # a removed keyframe must be a frame whose pose is still being optimised
            raise ValueError("keyframe_index must be below optimization_window")
        if self.patch_lifetime < self.keyframe_index + KEYFRAME_LINK_SPAN:
            raise ValueError(
                f"patch_lifetime ({self.patch_lifetime}) must be at least keyframe_index + "
                f"{KEYFRAME_LINK_SPAN} ({self.keyframe_index + KEYFRAME_LINK_SPAN}): with a "
                "shorter one, frames removed one after another by the keyframe test leave "
                "the newest frames without edges to the last kept frame, and their poses "
                "and scale drift free of the rest of the graph"
            )


#: the paper's evaluation settings (96 patches, NMS radius 4, removal window 18) on
#: DPVO's graph (optimisation window 10, patch lifetime 13, keyframe threshold 15)
PAPER_PRESET = VOConfig()
#: a lighter graph for CPUs: fewer patches, shorter windows, and a motion model that keeps
#: 0.9 of the last translation (DPVO: 0.5). With the shipped model's weak flow corrections
#: the motion model halves the ATE on held-out synthetic sequences, but the larger estimated
#: motion keeps more keyframes (more edges); 16 patches per frame (from 24) pay for that at
#: a 7 % cost in ATE (docs/experiments/cpu-preset.md, docs/experiments/motion-model.md;
#: experiments/motion_model_sweep.py)
CPU_PRESET = replace(
    PAPER_PRESET,
    patches_per_frame=16,
    patch_lifetime=8,
    optimization_window=7,
    removal_window=12,
    nms_radius=1,
    translation_damping=0.9,
    rotation_damping=0.5,
)
#: DPVO's settings (its config/default.yaml, what its demo and evaluation scripts load) on
#: this graph, for weights converted from DPVO (``salientvo convert --from dpvo``): 96
#: random patches, removal window 22, optimisation window 10, patch lifetime 13, keyframe
#: threshold 15 and the 0.5 motion damping (the paper preset's values where equal). DPVO
#: removes the frame 3 behind the newest (its KEYFRAME_INDEX 4 counts from the frame count,
#: ours from the newest frame): keyframe_index 3 removes the same frame. What still differs
#: from DPVO: docs/dpvo.md
DPVO_PRESET = replace(
    PAPER_PRESET,
    patches_per_frame=96,
    removal_window=22,
    optimization_window=10,
    patch_lifetime=13,
    keyframe_index=3,
    keyframe_threshold=15.0,
    translation_damping=0.5,
    rotation_damping=0.5,
    selection=PatchSelectionMode.RANDOM,
)
PRESETS = {"paper": PAPER_PRESET, "cpu": CPU_PRESET, "dpvo": DPVO_PRESET}
