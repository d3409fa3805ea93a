"""Textures for the synthetic scenes.

Sources, best first: a folder of real photographs (the project's photo collection,
``../shared/data/photos``, when present; never frames of evaluation sequences); the
sample images bundled inside scikit-image's wheel (read from disk, nothing downloaded);
procedural textures (multi-octave value noise, bricks, tiles, stripes), so that a fresh
clone renders with no data at all.

Procedural *building finishes* can be in the library too, kept apart from the other
surfaces: painted plaster, ceiling panels, floor tiles, walls with a rail or skirting band,
terrazzo. They are what most of a real building's interior looks like (pale, nearly
uniform surfaces whose only features are seams, grout lines and edges) and what photo
textures lack; a scene draws them only when asked (``SceneOptions.finish_fraction``).

Every texture is stored with a mip-map pyramid (each level half the size of the last) so
the renderer can sample far surfaces without aliasing.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from salientvo.data.images import ImageReadError, list_images, read_rgb

#: textures are resized so that their longer side is at most this (pixels)
MAX_TEXTURE_SIDE = 512
#: the pyramid stops at this size
MIN_MIP_SIDE = 8
#: scikit-image's bundled photographs that make plausible surface textures
BUNDLED_SKIMAGE_IMAGES = (
    "brick.png", "grass.png", "gravel.png", "coffee.png", "chelsea.png", "astronaut.png",
    "rocket.jpg", "camera.png", "coins.png", "moon.png", "text.png", "page.png",
    "motorcycle_left.png", "hubble_deep_field.jpg", "color.png", "horse.png",
)  # fmt: skip
PROCEDURAL_SIZE = 256
#: how many building-finish textures a library holds
FINISH_COUNT = 10
#: seed stream of the finishes, apart from the other procedural textures' (which it leaves
#: unchanged)
FINISH_STREAM = 23
#: seam, grout and band-edge width of the finishes (texels of a PROCEDURAL_SIZE texture)
SEAM_TEXELS = 2.0
#: side of a terrazzo chip (texels)
CHIP_TEXELS = 2

#: the photos used for textures when the folder exists (relative to the working directory:
#: the shared photo collection beside a checkout)
DEFAULT_PHOTOS = Path("../shared/data/photos")
#: procedural textures are this fraction (1 / divisor) of a library, at least the minimum
PROCEDURAL_SHARE_DIVISOR = 4
MIN_PROCEDURAL_TEXTURES = 4


@dataclass(frozen=True)
class Texture:
    """An RGB float32 texture in [0, 1] with its mip pyramid (level 0 = full size)."""

    name: str
    levels: tuple[np.ndarray, ...]

    @staticmethod
    def from_rgb(name: str, rgb: np.ndarray) -> Texture:
        image = rgb.astype(np.float32) / 255.0 if rgb.dtype == np.uint8 else rgb.astype(np.float32)
        scale = MAX_TEXTURE_SIDE / max(image.shape[:2])
        if scale < 1.0:
            size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        levels = [np.ascontiguousarray(image)]
        while min(levels[-1].shape[:2]) >= 2 * MIN_MIP_SIDE:
            levels.append(cv2.pyrDown(levels[-1]))
        return Texture(name=name, levels=tuple(levels))

    @property
    def height(self) -> int:
        return self.levels[0].shape[0]

    @property
    def width(self) -> int:
        return self.levels[0].shape[1]

    def level_for(self, texels_per_pixel: float) -> tuple[np.ndarray, float]:
        """The pyramid level for a given minification and its scale relative to level 0."""
        level = int(np.clip(np.floor(np.log2(max(texels_per_pixel, 1.0))), 0, len(self.levels) - 1))
        return self.levels[level], 0.5**level


# --------------------------------------------------------------------- procedural


def _value_noise(rng: np.random.Generator, size: int, octaves: int = 5) -> np.ndarray:
    """Tileable multi-octave value noise in [0, 1], (size, size)."""
    out = np.zeros((size, size), np.float32)
    amplitude, total = 1.0, 0.0
    for octave in range(octaves):
        cells = 2 ** (octave + 2)
        grid = rng.random((cells, cells)).astype(np.float32)
        tiled = np.tile(grid, (3, 3))  # wrap around so the result tiles seamlessly
        big = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
        out += amplitude * big[size : 2 * size, size : 2 * size]
        total += amplitude
        amplitude *= 0.55
    out /= total
    return (out - out.min()) / max(float(out.max() - out.min()), 1e-6)


def _colourise(rng: np.random.Generator, grey: np.ndarray) -> np.ndarray:
    a, b = rng.random(3).astype(np.float32), rng.random(3).astype(np.float32)
    return (a[None, None] * (1.0 - grey[..., None]) + b[None, None] * grey[..., None]).astype(
        np.float32
    )


def _bricks(rng: np.random.Generator, size: int) -> np.ndarray:
    rows = int(rng.integers(6, 14))
    h = size // rows
    w = 2 * h
    img = np.zeros((size, size), np.float32)
    noise = _value_noise(rng, size, octaves=4)
    for r in range(rows):
        offset = (w // 2) * (r % 2)
        for c in range(-1, size // w + 2):
            x0 = c * w + offset
            img[r * h + 1 : (r + 1) * h - 1, max(0, x0 + 1) : min(size, x0 + w - 1)] = (
                0.5 + 0.5 * rng.random()
            )
    return _colourise(rng, np.clip(0.75 * img + 0.25 * noise, 0, 1))


def _tiles(rng: np.random.Generator, size: int) -> np.ndarray:
    n = int(rng.integers(4, 12))
    yy, xx = np.mgrid[0:size, 0:size]
    cells = ((yy * n // size) + (xx * n // size)) % 2
    grout = ((yy % (size // n)) < 2) | ((xx % (size // n)) < 2)
    grey = 0.35 + 0.4 * cells + 0.2 * _value_noise(rng, size, 3) - 0.3 * grout
    return _colourise(rng, np.clip(grey, 0, 1).astype(np.float32))


def _stripes(rng: np.random.Generator, size: int) -> np.ndarray:
    period = float(rng.uniform(8, 40))
    xx = np.arange(size, dtype=np.float32)[None, :].repeat(size, 0)
    grey = (
        0.5
        + 0.35 * np.sin(2 * np.pi * np.round(size / period) * xx / size)
        + 0.15 * _value_noise(rng, size, 3)
    )
    return _colourise(rng, np.clip(grey, 0, 1).astype(np.float32))


def _pale_colour(rng: np.random.Generator) -> np.ndarray:
    """A light, weakly saturated paint colour (RGB in [0, 1])."""
    value = rng.uniform(0.62, 0.95)
    hue = rng.random(3)
    saturation = rng.uniform(0.0, 0.2)
    return (value * (1.0 - saturation * (1.0 - hue))).astype(np.float32)


def _grid_lines(size: int, cells: int) -> np.ndarray:
    """(size, size) mask of the seams of a ``cells`` × ``cells`` grid (tileable)."""
    coords = np.arange(size, dtype=np.float32)
    line = (coords % (size / cells)) < SEAM_TEXELS
    return line[:, None] | line[None, :]


def _grid_cells(size: int, cells: int) -> np.ndarray:
    """(size, size) index of the cell of a ``cells`` × ``cells`` grid each texel lies in."""
    pitch = size / cells
    yy, xx = np.mgrid[0:size, 0:size]
    return (yy // pitch).astype(int) * cells + (xx // pitch).astype(int)


def _tinted(rng: np.random.Generator, grey: np.ndarray) -> np.ndarray:
    """A (size, size) brightness map in a pale paint colour, RGB in [0, 1]."""
    return np.clip(_pale_colour(rng)[None, None] * grey[..., None], 0, 1).astype(np.float32)


def _paint(rng: np.random.Generator, size: int) -> np.ndarray:
    """Painted plaster: one pale colour with a faint, low-frequency unevenness."""
    colour = _pale_colour(rng)
    unevenness = 1.0 + 0.04 * (_value_noise(rng, size, octaves=3) - 0.5)
    return np.clip(colour[None, None] * unevenness[..., None], 0, 1).astype(np.float32)


def _panels(rng: np.random.Generator, size: int) -> np.ndarray:
    """Suspended-ceiling or wall panels: pale squares, each a shade apart, dark seams."""
    cells = int(rng.integers(2, 7))
    shade = 1.0 + 0.03 * rng.standard_normal(cells * cells).astype(np.float32)
    grey = shade[_grid_cells(size, cells)]
    grey = grey * (1.0 + 0.02 * (_value_noise(rng, size, octaves=3) - 0.5))
    grey = np.where(_grid_lines(size, cells), rng.uniform(0.55, 0.8), grey)
    return _tinted(rng, grey)


def _floor_tiles(rng: np.random.Generator, size: int) -> np.ndarray:
    """Floor tiles: per-tile tone, a speckle, grout lines darker or lighter than the tile."""
    cells = int(rng.integers(3, 11))
    tone = 1.0 + 0.05 * rng.standard_normal(cells * cells).astype(np.float32)
    speckle = 0.04 * (rng.random((size, size)).astype(np.float32) - 0.5)
    grout = rng.choice([rng.uniform(0.45, 0.7), rng.uniform(1.05, 1.2)])
    grey = np.where(_grid_lines(size, cells), grout, tone[_grid_cells(size, cells)] + speckle)
    return _tinted(rng, grey)


def _banded_wall(rng: np.random.Generator, size: int) -> np.ndarray:
    """A painted wall with a band (a hand rail, a dado or skirting strip) of another
    colour along the texture's rows, edged by thin lines."""
    wall = _paint(rng, size)
    start = int(rng.integers(0, size))
    width = int(rng.uniform(0.05, 0.2) * size)
    into_band = (np.arange(size) - start) % size  # rows counted from the band's top edge
    band = into_band < width
    edges = (into_band < SEAM_TEXELS) | (np.abs(into_band - width) < SEAM_TEXELS)
    band_colour = _pale_colour(rng) * rng.uniform(0.6, 1.0)
    wall[band] = band_colour
    wall[edges] *= 0.6
    return np.clip(wall, 0, 1).astype(np.float32)


def _terrazzo(rng: np.random.Generator, size: int) -> np.ndarray:
    """Terrazzo or speckled linoleum: a pale ground with sparse small chips."""
    base = _paint(rng, size)
    chips = rng.random((size // CHIP_TEXELS, size // CHIP_TEXELS)) < rng.uniform(0.02, 0.08)
    chips = np.kron(chips, np.ones((CHIP_TEXELS, CHIP_TEXELS), bool))
    base[chips] *= rng.uniform(0.75, 0.9)
    return np.clip(base, 0, 1).astype(np.float32)


FINISH_MAKERS = (_paint, _panels, _floor_tiles, _banded_wall, _terrazzo)
#: a brightness step to a neighbouring texel below which a texel counts as flat
FLAT_STEP = 0.03


def flat_share(image: np.ndarray, step: float = FLAT_STEP) -> float:
    """The share of an RGB image's texels (values in [0, 1]) whose brightness steps to
    the right and the lower neighbour by less than ``step``: how featureless it is."""
    grey = image.astype(np.float64).mean(axis=-1)
    step_x = np.abs(np.diff(grey, axis=1))[:-1]
    step_y = np.abs(np.diff(grey, axis=0))[:, :-1]
    return float((np.maximum(step_x, step_y) < step).mean())


def finish_textures(
    seed: int, count: int = FINISH_COUNT, size: int = PROCEDURAL_SIZE
) -> list[Texture]:
    """Procedural building finishes (every kind of ``FINISH_MAKERS`` in turn), seeded."""
    rng = np.random.default_rng([seed, FINISH_STREAM])
    out = []
    for i in range(count):
        maker = FINISH_MAKERS[i % len(FINISH_MAKERS)]
        out.append(Texture.from_rgb(f"finish-{maker.__name__.lstrip('_')}-{i}", maker(rng, size)))
    return out


def sky_texture(seed: int, size: int = PROCEDURAL_SIZE) -> Texture:
    """Clouds over a blue sky: value noise blended between blue and white."""
    rng = np.random.default_rng([seed, 99])
    clouds = np.clip((_value_noise(rng, size, octaves=6) - 0.45) * 2.5, 0, 1)[..., None]
    blue = np.array([0.35, 0.55, 0.85], np.float32)
    white = np.array([0.95, 0.95, 0.97], np.float32)
    return Texture.from_rgb(
        "procedural-sky", (blue * (1 - clouds) + white * clouds).astype(np.float32)
    )


def procedural_textures(seed: int, count: int = 12, size: int = PROCEDURAL_SIZE) -> list[Texture]:
    rng = np.random.default_rng(seed)
    makers = (
        lambda: _colourise(rng, _value_noise(rng, size)),
        lambda: _bricks(rng, size),
        lambda: _tiles(rng, size),
        lambda: _stripes(rng, size),
    )
    return [Texture.from_rgb(f"procedural-{i}", makers[i % len(makers)]()) for i in range(count)]


def bundled_textures() -> list[Texture]:
    """scikit-image's bundled sample photographs (empty if scikit-image is not installed)."""
    try:
        import skimage
    except ImportError:
        return []
    folder = Path(skimage.__file__).parent / "data"
    out = []
    for name in BUNDLED_SKIMAGE_IMAGES:
        path = folder / name
        if path.is_file():
            try:
                out.append(Texture.from_rgb(f"skimage:{name}", read_rgb(path)))
            except ImageReadError:
                continue
    return out


def photo_textures(folder: str | os.PathLike[str], limit: int, seed: int) -> list[Texture]:
    """Up to ``limit`` photos of a folder, chosen by seed; unreadable files are skipped."""
    paths = list_images(folder)
    if not paths:
        return []
    rng = np.random.default_rng(seed)
    chosen = rng.permutation(len(paths))[: limit * 2]
    out: list[Texture] = []
    for index in chosen:
        try:
            out.append(Texture.from_rgb(str(paths[index]), read_rgb(paths[index])))
        except ImageReadError:
            continue
        if len(out) == limit:
            break
    return out


@dataclass(frozen=True)
class TextureLibrary:
    """Surface textures, then ``finish_count`` building finishes, then the sky (last)."""

    textures: tuple[Texture, ...]
    source: str
    finish_count: int = 0

    @property
    def sky(self) -> int:
        """Index of the sky texture (the last one)."""
        return len(self.textures) - 1

    def __len__(self) -> int:
        return len(self.textures)

    @property
    def surface_count(self) -> int:
        return len(self.textures) - 1 - self.finish_count

    def pick(self, rng: np.random.Generator) -> int:
        """A random surface texture (never a finish or the sky)."""
        return int(rng.integers(self.surface_count))

    def pick_finish(self, rng: np.random.Generator) -> int:
        """A random building finish."""
        if self.finish_count == 0:
            raise ValueError("this texture library has no building finishes")
        return self.surface_count + int(rng.integers(self.finish_count))

    @staticmethod
    def build(
        photos: str | os.PathLike[str] | None,
        seed: int,
        limit: int = 48,
        with_finishes: bool = False,
    ) -> TextureLibrary:
        """Photos from ``photos`` when it is a folder with images, else the bundled images;
        procedural textures are always mixed in (a quarter of the library); the building
        finishes, kept apart, only ``with_finishes`` (the other textures are the same
        either way)."""
        procedural = procedural_textures(
            seed, count=max(MIN_PROCEDURAL_TEXTURES, limit // PROCEDURAL_SHARE_DIVISOR)
        )
        tail = [*(finish_textures(seed) if with_finishes else []), sky_texture(seed)]
        finishes = len(tail) - 1
        if photos is not None and Path(photos).is_dir():
            photo = photo_textures(photos, limit, seed)
            if photo:
                return TextureLibrary(
                    tuple([*photo, *procedural, *tail]), f"photos:{photos}", finishes
                )
        bundled = bundled_textures()
        if bundled:
            return TextureLibrary(
                tuple([*bundled, *procedural, *tail]), "scikit-image bundled images", finishes
            )
        return TextureLibrary(
            tuple([*procedural_textures(seed, count=limit), *tail]), "procedural", finishes
        )
