"""Reading images into a common form: RGB, uint8, whatever the file holds."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: PNG chunk framing: length (4 bytes), type (4), data, CRC (4)
PNG_CHUNK_OVERHEAD = 12
#: the embedded colour profile: OpenCV ignores it, and libpng prints a warning on stderr
#: for a malformed one (common in photos: "iCCP: known incorrect sRGB profile")
PNG_ICC_CHUNK = b"iCCP"


class ImageReadError(ValueError):
    """An image file is missing, unreadable or truncated; the message names the file."""


def to_rgb_uint8(image: np.ndarray) -> np.ndarray:
    """Grey, RGB or RGBA, 8 or 16 bit or float in [0, 1] → RGB uint8 (H, W, 3)."""
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3 or image.shape[2] not in (1, 3, 4):
        raise ValueError(
            f"expected an image of shape (H, W), (H, W, 3) or (H, W, 4), got {image.shape}"
        )
    if image.dtype == np.uint16:
        image = (image.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
    elif np.issubdtype(image.dtype, np.floating):
        image = (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise ValueError(f"unsupported image dtype {image.dtype}")
    if image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    return np.ascontiguousarray(image[:, :, :3])


def without_png_colour_profile(data: bytes) -> bytes:
    """PNG bytes without their ``iCCP`` chunks (the pixels are unchanged; OpenCV ignores
    colour profiles anyway); other bytes, or a PNG whose chunks do not parse, as given."""
    if not data.startswith(PNG_SIGNATURE) or PNG_ICC_CHUNK not in data:
        return data
    kept, offset = [data[: len(PNG_SIGNATURE)]], len(PNG_SIGNATURE)
    while offset + PNG_CHUNK_OVERHEAD <= len(data):
        length = int.from_bytes(data[offset : offset + 4], "big")
        end = offset + PNG_CHUNK_OVERHEAD + length
        if end > len(data):
            return data
        if data[offset + 4 : offset + 8] != PNG_ICC_CHUNK:
            kept.append(data[offset:end])
        offset = end
    kept.append(data[offset:])
    return b"".join(kept)


def read_rgb(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an image file as RGB uint8; a clear error names a missing or unreadable file."""
    path = Path(path)
    if not path.is_file():
        raise ImageReadError(f"{path}: image file not found")
    data = np.frombuffer(without_png_colour_profile(path.read_bytes()), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise ImageReadError(f"{path}: cannot decode image (unreadable, truncated or not an image)")
    if image.ndim == 3 and image.shape[2] >= 3:
        image = cv2.cvtColor(
            image, cv2.COLOR_BGRA2RGBA if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
        )
    return to_rgb_uint8(image)


def list_images(folder: str | os.PathLike[str], recursive: bool = True) -> list[Path]:
    """Image files in a folder, sorted by path; an error if the folder is missing."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: image folder not found")
    pattern = "**/*" if recursive else "*"
    return sorted(
        p for p in folder.glob(pattern) if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    )


def write_png(path: str | os.PathLike[str], rgb: np.ndarray) -> None:
    """Write an RGB uint8 image as PNG (written to a temporary name, then renamed)."""
    path = Path(path)
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(encoded.tobytes())
    os.replace(tmp, path)


def jitter_colour(
    rgb: np.ndarray,
    rng: np.random.Generator,
    hue_deg: float,
    saturation: float,
    contrast: float,
    brightness: float,
) -> np.ndarray:
    """One random colour change of float32 RGB in [0, 1], an image (H, W, 3) or a stack
    (N, H, W, 3): a hue shift within ±``hue_deg`` and a saturation gain within
    1 ± ``saturation`` (when either is on), then a contrast gain within 1 ± ``contrast``
    about ½ and a brightness offset within ±``brightness``; drawn in that order. Not
    clipped."""
    out = rgb
    if saturation > 0 or hue_deg > 0:
        frames = out.reshape(-1, *out.shape[-3:])
        hsv = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2HSV) for f in frames])  # H in degrees
        hsv[..., 0] = np.mod(hsv[..., 0] + rng.uniform(-hue_deg, hue_deg), 360.0)
        hsv[..., 1] = np.clip(hsv[..., 1] * (1 + rng.uniform(-saturation, saturation)), 0, 1)
        out = np.stack([cv2.cvtColor(f, cv2.COLOR_HSV2RGB) for f in hsv]).reshape(rgb.shape)
    gain = 1 + rng.uniform(-contrast, contrast)
    offset = rng.uniform(-brightness, brightness)
    return (out - 0.5) * gain + 0.5 + offset
