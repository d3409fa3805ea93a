"""Homography sequences for self-supervised pre-training (paper §III-B, eq. 4).

From one photo, a sample of N frames ``I^t = H^t(A^t(I^0))``: frame 0 is a crop of the
photo, frame t the photo seen through a homography ``H^t`` (frame-0 pixels → frame-t
pixels) whose translation, rotation, scale and perspective grow with t, after a random
appearance change ``A^t`` (brightness, contrast, saturation, hue, motion blur, noise).
Occluders are superpixel regions (SLIC, whose edges follow object boundaries) cut from
other photos and pasted over frames; each frame's occlusion mask is kept.

Correspondences between any two frames follow ``x_j = H^j (H^i)⁻¹ x_i``; the mask O is 0
where the point leaves either image, falls outside the photo, or is under an occluder in
either frame. Pixel coordinates have integer pixel centres.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from salientvo.data.images import ImageReadError, jitter_colour, list_images, read_rgb


@dataclass(frozen=True)
class HomographyConfig:
    frames: int = 5
    height: int = 240
    width: int = 320
    #: the photo is scaled so the crop of frame 0 covers this fraction of its shorter side,
    #: leaving real content around it for the later, moved frames
    crop_fraction: float = 0.75
    #: motion at the last frame: translation (fraction of the image size), rotation (deg),
    #: log-scale and perspective (per pixel); frame t gets t/(N-1) of it, with jitter
    max_translation: float = 0.2
    max_rotation_deg: float = 20.0
    max_log_scale: float = 0.25
    max_perspective: float = 4e-4
    jitter: float = 0.2
    # appearance changes A^t
    brightness: float = 0.25
    contrast: float = 0.25
    saturation: float = 0.3
    hue_deg: float = 8.0
    blur_probability: float = 0.3
    max_blur_px: int = 9
    noise_std: float = 0.01
    # occluders
    max_occluders: int = 2
    occluder_superpixels: int = 12
    occluder_size_fraction: float = 0.35

    def __post_init__(self) -> None:
        if self.frames < 2:
            raise ValueError(f"a homography sequence needs at least 2 frames, got {self.frames}")
        if self.height < 16 or self.width < 16:
            raise ValueError("image size must be at least 16x16")

    def without_augmentation(self) -> HomographyConfig:
        """Geometry only: no appearance change, no occluders."""
        from dataclasses import replace

        return replace(
            self,
            brightness=0.0,
            contrast=0.0,
            saturation=0.0,
            hue_deg=0.0,
            blur_probability=0.0,
            noise_std=0.0,
            max_occluders=0,
        )


@dataclass(frozen=True)
class HomographySample:
    images: torch.Tensor  # (N, 3, H, W) float32 in [0, 1]
    homographies: torch.Tensor  # (N, 3, 3) float64, frame-0 pixels → frame-t pixels; [0] = I
    occlusion: torch.Tensor  # (N, H, W) bool, True where an occluder covers the frame
    #: (N, H, W) bool, True where the frame shows the photo (inside it, not off its edge)
    photo_valid: torch.Tensor
    source: str

    @property
    def num_frames(self) -> int:
        return self.images.shape[0]

    def correspondences(
        self, i: int, j: int, points: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Positions in frame j of pixels (K, 2) of frame i, and the mask O (K,)."""
        H_ji = self.homographies[j] @ torch.linalg.inv(self.homographies[i])
        target = apply_homography(H_ji, points.to(torch.float64))
        h, w = self.images.shape[-2:]
        inside_i = _inside(points, w, h)
        inside_j = _inside(target, w, h)
        ok = inside_i & inside_j
        visible_i = _lookup(~self.occlusion[i] & self.photo_valid[i], points, ok)
        visible_j = _lookup(~self.occlusion[j] & self.photo_valid[j], target, ok)
        return target.to(points.dtype), ok & visible_i & visible_j


def apply_homography(H: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Map points (K, 2) by a 3×3 homography."""
    p = torch.cat([points, torch.ones_like(points[:, :1])], dim=1) @ H.T
    return p[:, :2] / p[:, 2:]


def _inside(points: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """Within the image: pixel centres span [0, W-1] × [0, H-1]; a point is inside when it
    is within the area of the image's pixels, [-0.5, W-0.5) × [-0.5, H-0.5)."""
    x, y = points[:, 0], points[:, 1]
    return (
        (x >= -0.5)
        & (x < width - 0.5)
        & (y >= -0.5)
        & (y < height - 0.5)
        & torch.isfinite(x)
        & torch.isfinite(y)
    )


def _lookup(mask: torch.Tensor, points: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
    """The mask at the nearest pixel of each point (False where not ``ok``)."""
    h, w = mask.shape
    x = points[:, 0].round().clamp(0, w - 1).long()
    y = points[:, 1].round().clamp(0, h - 1).long()
    return mask[y, x] & ok


# --------------------------------------------------------------------- generation


def _centred(H: np.ndarray, cx: float, cy: float) -> np.ndarray:
    T = np.array([[1, 0, cx], [0, 1, cy], [0, 0, 1.0]])
    return T @ H @ np.linalg.inv(T)


def random_homographies(config: HomographyConfig, rng: np.random.Generator) -> np.ndarray:
    """(N, 3, 3) homographies of frame-0 pixels, frame 0 the identity, motion growing with t."""
    n, h, w = config.frames, config.height, config.width
    direction = rng.uniform(
        -1, 1, 6
    )  # a coherent motion: translation x/y, rotation, scale, perspective x/y
    out = [np.eye(3)]
    for t in range(1, n):
        f = t / (n - 1)
        p = f * (direction + config.jitter * rng.uniform(-1, 1, 6))
        tx, ty = p[0] * config.max_translation * w, p[1] * config.max_translation * h
        angle = np.radians(p[2] * config.max_rotation_deg)
        scale = np.exp(p[3] * config.max_log_scale)
        px, py = p[4] * config.max_perspective, p[5] * config.max_perspective
        c, s = np.cos(angle), np.sin(angle)
        A = np.array([[scale * c, -scale * s, tx], [scale * s, scale * c, ty], [0, 0, 1.0]])
        P = np.array([[1, 0, 0], [0, 1, 0], [px, py, 1.0]])
        out.append(_centred(A @ P, (w - 1) / 2, (h - 1) / 2))
    return np.stack(out)


def _appearance(
    image: np.ndarray, config: HomographyConfig, rng: np.random.Generator
) -> np.ndarray:
    """A^t on a float32 RGB image in [0, 1]."""
    c = config
    out = jitter_colour(image, rng, c.hue_deg, c.saturation, c.contrast, c.brightness)
    if config.blur_probability > 0 and rng.random() < config.blur_probability:
        length = int(rng.integers(3, max(config.max_blur_px, 3) + 1))
        kernel = np.zeros((length, length), np.float32)
        kernel[length // 2, :] = 1.0 / length
        angle = rng.uniform(0, 180)
        M = cv2.getRotationMatrix2D(((length - 1) / 2, (length - 1) / 2), angle, 1.0)
        kernel = cv2.warpAffine(kernel, M, (length, length))
        kernel /= max(kernel.sum(), 1e-6)
        out = cv2.filter2D(out, -1, kernel, borderType=cv2.BORDER_REFLECT)
    if config.noise_std > 0:
        out = out + rng.normal(0, config.noise_std, out.shape).astype(np.float32)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def _occluder(
    photo: np.ndarray, config: HomographyConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A superpixel region of a photo: its pixels (h, w, 3) and mask (h, w)."""
    from skimage.segmentation import slic

    side = max(8, int(config.occluder_size_fraction * min(config.height, config.width)))
    ph, pw = photo.shape[:2]
    scale = max(side / min(ph, pw), 1.0)
    if scale > 1:
        photo = cv2.resize(photo, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
        ph, pw = photo.shape[:2]
    y0, x0 = int(rng.integers(0, ph - side + 1)), int(rng.integers(0, pw - side + 1))
    crop = photo[y0 : y0 + side, x0 : x0 + side]
    labels = slic(crop, n_segments=config.occluder_superpixels, compactness=10, start_label=0)
    # One superpixel and its neighbours: a region whose outline follows image edges.
    seed_label = labels[side // 2, side // 2]
    core = labels == seed_label
    ring = cv2.dilate(core.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & ~core
    neighbours = np.unique(labels[ring])
    chosen = rng.choice(
        neighbours, size=min(len(neighbours), int(rng.integers(0, 4))), replace=False
    )
    mask = core | np.isin(labels, chosen)
    return crop, mask


def _paste(
    image: np.ndarray, occlusion: np.ndarray, pixels: np.ndarray, mask: np.ndarray, rng
) -> None:
    h, w = image.shape[:2]
    side = mask.shape[0]
    y = int(rng.integers(-side // 2, h - side // 2))
    x = int(rng.integers(-side // 2, w - side // 2))
    ys, xs = slice(max(y, 0), min(y + side, h)), slice(max(x, 0), min(x + side, w))
    my, mx = slice(ys.start - y, ys.stop - y), slice(xs.start - x, xs.stop - x)
    region = mask[my, mx]
    image[ys, xs][region] = pixels[my, mx][region]
    occlusion[ys, xs] |= region


def make_sample(
    photo: np.ndarray,
    config: HomographyConfig,
    rng: np.random.Generator,
    occluder_photos: list[np.ndarray] | None = None,
    source: str = "",
) -> HomographySample:
    """Build one sample from an RGB uint8 photo (and photos to cut occluders from)."""
    h, w = config.height, config.width
    src = photo.astype(np.float32) / 255.0
    # Scale the photo so that frame 0 is a central crop with content all around it.
    scale = max(
        w / (config.crop_fraction * src.shape[1]), h / (config.crop_fraction * src.shape[0])
    )
    src = cv2.resize(
        src,
        None,
        fx=scale,
        fy=scale,
        interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR,
    )
    sh, sw = src.shape[:2]
    offset = np.array([[1, 0, (sw - w) / 2], [0, 1, (sh - h) / 2], [0, 0, 1.0]])  # frame 0 → photo
    H = random_homographies(config, rng)
    valid_src = np.ones((sh, sw), np.uint8)
    images, occlusions, valid = [], [], []
    for t in range(config.frames):
        to_frame = H[t] @ np.linalg.inv(offset)  # photo pixels → frame-t pixels
        appearance = _appearance(src, config, rng)
        frame = cv2.warpPerspective(
            appearance, to_frame, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        inside = cv2.warpPerspective(
            valid_src, to_frame, (w, h), flags=cv2.INTER_NEAREST, borderValue=0
        ).astype(bool)
        occlusion = np.zeros((h, w), bool)
        if occluder_photos and config.max_occluders > 0:
            for _ in range(int(rng.integers(0, config.max_occluders + 1))):
                other = occluder_photos[int(rng.integers(len(occluder_photos)))]
                pixels, mask = _occluder(other, config, rng)
                _paste(frame, occlusion, pixels.astype(np.float32) / 255.0, mask, rng)
        images.append(frame)
        occlusions.append(occlusion)
        valid.append(inside)
    return HomographySample(
        images=torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).contiguous(),
        homographies=torch.from_numpy(H),
        occlusion=torch.from_numpy(np.stack(occlusions)),
        photo_valid=torch.from_numpy(np.stack(valid)),
        source=source,
    )


class HomographyDataset(torch.utils.data.Dataset):
    """Homography samples from a folder of photos; sample k is the same for a seed.

    Photo k % len(photos) is the base of sample k; occluders come from other photos.
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        config: HomographyConfig | None = None,
        seed: int = 0,
        length: int | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.paths = list_images(self.folder)
        if not self.paths:
            raise ImageReadError(f"{self.folder}: no images found (looked for png/jpg/… files)")
        self.config = config or HomographyConfig()
        self.seed = seed
        self.length = length if length is not None else len(self.paths)

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> HomographySample:
        if not 0 <= index < self.length:
            raise IndexError(index)
        return self.sample(index, index % len(self.paths))

    def sample(self, index: int, photo: int) -> HomographySample:
        """Sample ``index`` (its seed) built on photo number ``photo``."""
        rng = np.random.default_rng([self.seed, index])
        path = self.paths[photo]
        photo = read_rgb(path)
        occluders = []
        if self.config.max_occluders > 0 and len(self.paths) > 1:
            for k in rng.choice(len(self.paths), size=min(3, len(self.paths)), replace=False):
                if self.paths[int(k)] != path:
                    occluders.append(read_rgb(self.paths[int(k)]))
        return make_sample(photo, self.config, rng, occluders, source=str(path))
