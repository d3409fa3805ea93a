"""Training clips from sequences with poses, chosen from the poses alone (no depth).

DPVO picks clips with a flow graph computed from depth; here the spacing of a clip's frames
comes from the ground-truth poses only (see :class:`~salientvo.train.config.ClipConfig`).
Depth files, where a sequence has them, are never read.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from salientvo.data.images import jitter_colour, read_rgb
from salientvo.data.sequence import DatasetFormatError, ImageSequence
from salientvo.data.tartanair import find_tartanair_sequences, read_tartanair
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
    pose within ``max_diff`` seconds (the nearest). Frames without one are never used."""
    gt = sequence.ground_truth
    if gt is None:
        raise DatasetFormatError(f"{sequence.name}: the sequence has no ground-truth poses")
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


def read_training_sequences(root: str | os.PathLike[str]) -> list[ImageSequence]:
    """Every TartanAir-layout sequence with poses under ``root`` (the renderer's output or
    real TartanAir)."""
    folders = find_tartanair_sequences(root)
    sequences = [read_tartanair(f) for f in folders]
    sequences = [s for s in sequences if s.ground_truth is not None]
    if not sequences:
        raise DatasetFormatError(f"{root}: no TartanAir-layout sequences with poses found")
    return sequences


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
    """Resize to (height, width) (area interpolation when shrinking), with the intrinsics
    of :class:`~salientvo.data.transform.ResizeCrop`."""
    h, w = rgb.shape[:2]
    shrink = width < w or height < h
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    out = (
        cv2.resize(rgb, (width, height), interpolation=interp) if (w, h) != (width, height) else rgb
    )
    return out, ResizeCrop((width, height)).intrinsics(intrinsics, w, h)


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
    sequence: ImageSequence,
    frames: list[int],
    config: ClipConfig,
    augment: AugmentConfig | None,
    rng: np.random.Generator,
) -> TrainingClip:
    images = []
    intrinsics = sequence.calibration.intrinsics
    for f in frames:
        rgb, K = resize_with_intrinsics(
            read_rgb(sequence.image_paths[f]), intrinsics, config.height, config.width
        )
        images.append(rgb)
    stack = np.stack(images).astype(np.float32) / 255.0
    if augment is not None:
        stack = photometric_augment(stack, augment, rng)
    tensor = torch.from_numpy(stack * 255.0).permute(0, 3, 1, 2).contiguous()
    assert sequence.ground_truth is not None
    T = sequence.ground_truth.T_world_cam[torch.as_tensor(frames)]
    return TrainingClip(
        images=tensor,
        intrinsics=torch.tensor(K, dtype=torch.float32),
        T_world_cam=SE3(T.data.to(torch.float64)),
        sequence=sequence.name,
        frames=tuple(frames),
    )


def sequence_files(sequence: ImageSequence) -> list[Path]:
    """The files a clip of this sequence may read (for the training manifest)."""
    return list(sequence.image_paths)
