"""Training clips from sequences with poses, chosen from the poses alone (no depth).

DPVO picks clips with a flow graph computed from depth; here the spacing of a clip's frames
comes from the ground-truth poses only (see :class:`~salientvo.train.config.ClipConfig`).
Depth files, where a sequence has them, are never read.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from salientvo.data.datasets import Dataset, sequence_folders
from salientvo.data.folder import FramePreparer
from salientvo.data.images import jitter_colour, read_rgb
from salientvo.data.sequence import DatasetFormatError, GroundTruthKind, ImageSequence
from salientvo.data.transform import ResizeCrop
from salientvo.geometry.lie import SE3
from salientvo.train.config import AugmentConfig, ClipConfig

#: consecutive-frame motions below these count as none when normalising pose distances
MIN_MEAN_STEP_M = 1e-6
MIN_MEAN_STEP_RAD = 1e-6


@dataclass(frozen=True)
class TrainingClip:
    images: torch.Tensor  # (N, 3, H, W) float32 in [0, 255]
    intrinsics: torch.Tensor  # (4,) fx fy cx cy of the resized images
    T_world_cam: SE3  # (N,) ground truth, float64
    sequence: str
    frames: tuple[int, ...]


#: a frame takes the ground-truth pose nearest to it in time within this many seconds
#: (layouts whose ground truth is not one pose per frame: TUM, EuRoC, the image folder)
POSE_ASSOCIATION_MAX_DIFF_S = 0.02


@dataclass(frozen=True)
class PosedSequence:
    """A sequence's frames that have a pose, as the pose stages read them: ``frames``
    indexes ``sequence.image_paths``; ``T_world_cam`` (F,) are their poses."""

    sequence: ImageSequence
    frames: tuple[int, ...]
    T_world_cam: SE3

    @property
    def name(self) -> str:
        return self.sequence.name

    def __len__(self) -> int:
        return len(self.frames)


def posed_frames(
    sequence: ImageSequence, max_diff: float = POSE_ASSOCIATION_MAX_DIFF_S
) -> PosedSequence:
    """The frames of ``sequence`` with a pose: all of them where the ground truth has one
    pose per frame at the frame's timestamp, else those whose timestamp has a ground-truth
    pose within ``max_diff`` seconds (the nearest). Frames without one are never used. A
    ground truth of positions alone (OIVIO's tracker) is refused: its rotations are
    placeholders."""
    gt = sequence.ground_truth
    if gt is None:
        raise DatasetFormatError(f"{sequence.name}: the sequence has no ground-truth poses")
    if sequence.ground_truth_kind is not GroundTruthKind.POSES:
        raise DatasetFormatError(
            f"{sequence.name}: the ground truth holds positions only (no orientations); "
            "pose training needs full poses"
        )
    stamps = torch.as_tensor(sequence.timestamps, dtype=torch.float64)
    if len(gt) == len(sequence) and torch.allclose(gt.timestamps, stamps, rtol=0, atol=1e-9):
        frames, poses = tuple(range(len(sequence))), gt.T_world_cam
    else:
        nearest = torch.searchsorted(gt.timestamps, stamps).clamp(1, len(gt) - 1)
        before, after = gt.timestamps[nearest - 1], gt.timestamps[nearest]
        take_before = (stamps - before).abs() <= (after - stamps).abs()
        index = torch.where(take_before, nearest - 1, nearest) if len(gt) > 1 else nearest * 0
        close = (gt.timestamps[index] - stamps).abs() <= max_diff
        frames = tuple(int(i) for i in torch.nonzero(close).flatten())
        poses = gt.T_world_cam[index[close]]
    if not bool(torch.isfinite(poses.data).all()):
        raise DatasetFormatError(f"{sequence.name}: the ground truth holds non-finite poses")
    return PosedSequence(sequence, frames, SE3(poses.data.to(torch.float64)))


#: the layouts training data is looked for in, in this order (the first that has
#: sequences under a folder is its layout)
TRAINING_LAYOUTS = (
    Dataset.TARTANAIR,
    Dataset.SEVENSCENES,
    Dataset.TUM,
    Dataset.EUROC,
    Dataset.KITTI,
    Dataset.OIVIO,
    Dataset.FOLDER,
)


@dataclass(frozen=True)
class DataSource:
    """A folder of training sequences (any layout the readers know) and its sampling
    weight: a clip comes from this source with probability weight / total weight."""

    path: Path
    weight: float = 1.0

    def __post_init__(self) -> None:
        if not (self.weight > 0 and math.isfinite(self.weight)):
            raise ValueError(f"{self.path}: a source's weight must be positive")

    @staticmethod
    def parse(text: str) -> DataSource:
        """``PATH`` or ``PATH:WEIGHT``."""
        path, sep, weight = text.rpartition(":")
        if sep and path:
            try:
                value = float(weight)
            except ValueError:  # a colon in the path itself
                return DataSource(Path(text))
            return DataSource(Path(path), value)
        return DataSource(Path(text))


def find_posed_sequences(root: str | os.PathLike[str]) -> list[ImageSequence]:
    """The sequences under ``root`` (or ``root`` itself) in the first of
    ``TRAINING_LAYOUTS`` that has any; an error naming the folder when none does."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetFormatError(f"{root}: training data folder not found")
    for dataset in TRAINING_LAYOUTS:
        found = sequence_folders(dataset, root)
        if found.folders:
            return [found.reader(f) for f in found.folders]
    layouts = ", ".join(d.value for d in TRAINING_LAYOUTS)
    raise DatasetFormatError(f"{root}: no sequences in a known layout ({layouts})")


def read_training_sequences(
    root: str | os.PathLike[str], min_frames: int = 2
) -> list[PosedSequence]:
    """The posed frames (:func:`posed_frames`) of every sequence under ``root``; every
    sequence must have poses for at least ``min_frames`` frames (an error naming it)."""
    out = []
    for sequence in find_posed_sequences(root):
        posed = posed_frames(sequence)
        if len(posed) < min_frames:
            raise DatasetFormatError(
                f"{sequence.image_paths[0].parent}: {len(posed)} of its {len(sequence)} frames "
                f"have a pose; training needs at least {min_frames}"
            )
        out.append(posed)
    return out


def pose_distance_matrix(T_world_cam: SE3) -> np.ndarray:
    """(N, N) pose distances in units of the mean consecutive-frame motion."""
    t = T_world_cam.translation.detach().to(torch.float64)
    q = T_world_cam.quaternion.detach().to(torch.float64)
    dt = torch.cdist(t, t)
    dot = (q @ q.T).abs().clamp(max=1.0)
    angle = 2 * torch.arccos(dot)
    n = t.shape[0]
    idx = torch.arange(n - 1)
    step_t = max(float(dt[idx, idx + 1].mean()), MIN_MEAN_STEP_M) if n > 1 else 1.0
    step_r = max(float(angle[idx, idx + 1].mean()), MIN_MEAN_STEP_RAD) if n > 1 else 1.0
    return torch.maximum(dt / step_t, angle / step_r).numpy()


def sample_clip_frames(
    distances: np.ndarray, config: ClipConfig, rng: np.random.Generator
) -> list[int]:
    """Frame indices of one clip (see :class:`ClipConfig`)."""
    n = distances.shape[0]
    if n < config.frames:
        raise ValueError(f"a sequence of {n} frames is too short for clips of {config.frames}")
    # Start early enough that even one-frame steps fit.
    frames = [int(rng.integers(0, n - config.frames + 1))]
    while len(frames) < config.frames:
        i = frames[-1]
        left = config.frames - len(frames)  # frames still to add, after this one
        last_allowed = n - left  # keep room for one-frame steps
        ahead = np.arange(i + 1, last_allowed + 1)
        ok = ahead[distances[i, ahead] <= config.max_pose_distance]
        choices = ok if ok.size else ahead[:1]
        frames.append(int(rng.choice(choices)))
    return frames


def resize_with_intrinsics(
    rgb: np.ndarray, intrinsics: tuple[float, float, float, float], height: int, width: int
) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Scale to cover (height, width) and crop the rest evenly from both sides (area
    interpolation when shrinking), with the intrinsics that follow
    (:class:`~salientvo.data.transform.ResizeCrop`'s conventions). A frame of the target's
    aspect ratio is only resized."""
    h, w = rgb.shape[:2]
    scale = max(width / w, height / h)
    rw, rh = max(width, round(w * scale)), max(height, round(h * scale))
    shrink = rw < w or rh < h
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    out = cv2.resize(rgb, (rw, rh), interpolation=interp) if (w, h) != (rw, rh) else rgb
    dx, dy = (rw - width) // 2, (rh - height) // 2
    out = np.ascontiguousarray(out[dy : dy + height, dx : dx + width])
    fx, fy, cx, cy = ResizeCrop((rw, rh)).intrinsics(intrinsics, w, h)
    return out, (fx, fy, cx - dx, cy - dy)


def photometric_augment(
    images: np.ndarray, config: AugmentConfig, rng: np.random.Generator
) -> np.ndarray:
    """One colour jitter for the whole clip (N, H, W, 3) float32 in [0, 1], and greyscale
    with a probability (DPVO's augmentation)."""
    c = config
    out = jitter_colour(images, rng, c.hue_deg, c.saturation, c.contrast, c.brightness)
    if rng.random() < config.grayscale_probability:
        grey = out @ np.array([0.299, 0.587, 0.114], np.float32)
        out = np.repeat(grey[..., None], 3, axis=-1)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def load_clip(
    posed: PosedSequence,
    frames: list[int],
    config: ClipConfig,
    augment: AugmentConfig | None,
    rng: np.random.Generator,
) -> TrainingClip:
    """The clip of the posed frames ``frames`` (indices into ``posed``): undistorted,
    resized and cropped to the clip size, photometrically augmented, with their poses."""
    sequence = posed.sequence
    prepare = FramePreparer(sequence.calibration)
    images = []
    intrinsics = sequence.calibration.intrinsics
    for f in frames:
        path = sequence.image_paths[posed.frames[f]]
        rgb = read_rgb(path)
        if any(sequence.calibration.distortion):
            rgb = prepare(rgb, str(path))
        rgb, K = resize_with_intrinsics(rgb, intrinsics, config.height, config.width)
        images.append(rgb)
    stack = np.stack(images).astype(np.float32) / 255.0
    if augment is not None:
        stack = photometric_augment(stack, augment, rng)
    tensor = torch.from_numpy(stack * 255.0).permute(0, 3, 1, 2).contiguous()
    T = posed.T_world_cam[torch.as_tensor(frames)]
    return TrainingClip(
        images=tensor,
        intrinsics=torch.tensor(K, dtype=torch.float32),
        T_world_cam=SE3(T.data.to(torch.float64)),
        sequence=sequence.name,
        frames=tuple(posed.frames[f] for f in frames),
    )


def sequence_files(posed: PosedSequence) -> list[Path]:
    """The files a clip of this sequence may read (for the training manifest)."""
    return [posed.sequence.image_paths[f] for f in posed.frames]
