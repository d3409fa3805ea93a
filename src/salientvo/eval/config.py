"""The settings of an evaluation, and the layout of its results folder.

Layout of a results folder::

    RESULTS/eval_config.json                  the settings, and the resolved odometry settings
    RESULTS/<sequence>/groundtruth.txt        the reader's ground truth (TUM, camera-to-world)
    RESULTS/<sequence>/sequence.json          frames in the sequence, kind of ground truth
    RESULTS/<sequence>/trial_<k>.txt          the estimate of trial k (TUM)
    RESULTS/<sequence>/trial_<k>.json         frames, seconds, status of trial k
    RESULTS/results.json, results.md, results.csv, <sequence>.png

The runs (:mod:`salientvo.eval.run`) write the first five; scoring
(:mod:`salientvo.eval.score`) reads only them, and the report
(:mod:`salientvo.eval.report`) writes the last line.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

import torch

from salientvo.data.transform import FrameSize, FrameSizeMode, ResizeCrop
from salientvo.nn.precision import Precision, check_precision
from salientvo.vo.config import PRESETS, PatchSelectionMode, VOConfig

CONFIG_FILE = "eval_config.json"
SEQUENCE_FILE = "sequence.json"
GROUND_TRUTH_FILE = "groundtruth.txt"
#: the key of eval_config.json holding the derived settings (for reading, not for resuming)
RESOLVED_KEY = "resolved"


class Method(StrEnum):
    #: the online odometry (a weights file, or a seeded random network)
    ODOMETRY = "odometry"
    #: a trivial baseline: every frame at the identity pose
    CONSTANT_POSE = "constant-pose"
    #: the odometry with a classical front end (corners, Lucas-Kanade) in the network's place
    KLT = "klt"


@dataclass(frozen=True)
class EvalConfig:
    preset: str = "cpu"
    weights: str | None = None
    trials: int = 1
    stride: int = 1
    seed: int = 0
    device: str = "cpu"
    #: association tolerance between estimate and ground truth (seconds)
    max_diff: float = 0.02
    #: a run that poses fewer of its frames than this is a failure
    min_posed_fraction: float = 0.9
    method: Method = Method.ODOMETRY
    #: the split whose protocol set the settings below (None: none)
    split: str | None = None
    dataset: str | None = None
    #: (width, height) the undistorted frames are resized to, and (x, y) cropped per side
    resize: tuple[int, int] | None = None
    crop: tuple[int, int] = (0, 0)
    #: without a split's resize: the frame size policy (salientvo.data.transform.FrameSize:
    #: "auto", the weights' working size; "none"; or "WxH")
    frame_size: str = FrameSizeMode.NATIVE.value
    #: odometry settings replacing the preset's (None: the preset's)
    patches_per_frame: int | None = None
    nms_radius: int | None = None
    #: patch selection at inference (None: the preset's)
    selection: PatchSelectionMode | None = None
    removal_window: int | None = None
    #: frames a patch gets edges to, the keyframe test's frame (positions behind the
    #: newest), and the BA's image margin (None: the preset's)
    patch_lifetime: int | None = None
    keyframe_index: int | None = None
    image_margin_px: float | None = None
    #: the motion model's damping factors (None: the preset's)
    translation_damping: float | None = None
    rotation_damping: float | None = None
    #: the salient selection's edge test (None: the preset's)
    edge_ratio: float | None = None
    #: EuRoC: camera ground truth (T_BS applied) or, as DPVO, the body's
    camera_ground_truth: bool = True
    #: the network's arithmetic
    precision: Precision = Precision.FLOAT32

    def __post_init__(self) -> None:
        # The choices also come as their strings (eval_config.json, the command line);
        # an unknown one raises ValueError.
        object.__setattr__(self, "method", Method(self.method))
        object.__setattr__(self, "precision", Precision(self.precision))
        if self.selection is not None:
            object.__setattr__(self, "selection", PatchSelectionMode(self.selection))
        check_precision(self.precision, torch.device(self.device))
        FrameSize.parse(self.frame_size)  # ValueError for a bad one
        if not self.frames.is_identity and self.frame_size != FrameSizeMode.NATIVE.value:
            raise ValueError("a frame size policy cannot be combined with a split's resizing")
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}")
        if self.trials < 1 or self.stride < 1:
            raise ValueError("trials and stride must be positive")
        self.vo_config()  # the odometry overrides must make a valid configuration

    @property
    def frames(self) -> ResizeCrop:
        """The split's resizing and cropping (identity without a split)."""
        return ResizeCrop(self.resize, self.crop)

    def frame_transform(
        self, width: int, height: int, training_size: tuple[int, int] | None
    ) -> ResizeCrop:
        """The transform of ``width``×``height`` frames: the split's, else the frame size
        policy's for weights trained at ``training_size``."""
        if not self.frames.is_identity:
            return self.frames
        return FrameSize.parse(self.frame_size).transform(width, height, training_size)

    def vo_config(self, trial: int = 0) -> VOConfig:
        """The preset with this configuration's overrides and the trial's seed."""
        overrides = {
            name: value
            for name, value in (
                ("patches_per_frame", self.patches_per_frame),
                ("nms_radius", self.nms_radius),
                ("selection", self.selection),
                ("removal_window", self.removal_window),
                ("patch_lifetime", self.patch_lifetime),
                ("keyframe_index", self.keyframe_index),
                ("translation_damping", self.translation_damping),
                ("rotation_damping", self.rotation_damping),
                ("edge_ratio", self.edge_ratio),
            )
            if value is not None
        }
        preset = PRESETS[self.preset]
        if self.image_margin_px is not None:
            overrides["ba"] = replace(preset.ba, image_margin_px=self.image_margin_px)
        return replace(preset, seed=self.seed + trial, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """The settings and, under ``resolved``, the odometry settings they give."""
        data: dict[str, Any] = asdict(self)
        vo = asdict(self.vo_config()) if self.method is not Method.CONSTANT_POSE else None
        data[RESOLVED_KEY] = {"vo_config_trial_0": vo, "frames": asdict(self.frames)}
        return data

    @staticmethod
    def from_dict(data: dict[str, Any]) -> EvalConfig:
        """Read :meth:`to_dict`'s output (or an older file: missing fields get defaults)."""
        known = {f.name for f in fields(EvalConfig)}
        values = {k: v for k, v in data.items() if k in known}
        for key in ("resize", "crop"):
            if isinstance(values.get(key), list):
                values[key] = tuple(values[key])
        return EvalConfig(**values)

    @staticmethod
    def load(out: Path) -> EvalConfig:
        return EvalConfig.from_dict(json.loads((out / CONFIG_FILE).read_text()))


@dataclass(frozen=True)
class TrialPaths:
    """A trial's files in its sequence's folder."""

    #: the estimate (TUM)
    trajectory: Path
    #: the run's record (JSON: frames, seconds, status)
    record: Path


def trial_paths(folder: Path, trial: int) -> TrialPaths:
    return TrialPaths(folder / f"trial_{trial}.txt", folder / f"trial_{trial}.json")
