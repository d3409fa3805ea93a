"""The synthetic tuning set: held-out renders for comparing networks and settings.

``salientvo synth --sequences 12 --seed 4 --frames 60 --size 320x240`` (seeds 40000-40011):
every scene family and motion, with effects, textures from the shared photos where they
are (``DEFAULT_PHOTOS``). No training or validation set of the shipped model uses it.
"""

from __future__ import annotations

from pathlib import Path

from salientvo.data.sequence import ImageSequence
from salientvo.data.synthetic.sequence import SynthConfig, render_dataset
from salientvo.data.synthetic.textures import DEFAULT_PHOTOS
from salientvo.data.tartanair import find_tartanair_sequences, read_tartanair

TUNING_SEED = 4
TUNING_SEQUENCES = 12
TUNING_FRAMES = 60
TUNING_SIZE = (320, 240)


def tuning_sequences(out: Path) -> list[ImageSequence]:
    """The tuning set, rendered into ``out`` (kept there: a second call only reads it)."""
    photos = str(DEFAULT_PHOTOS.resolve()) if DEFAULT_PHOTOS.is_dir() else None
    width, height = TUNING_SIZE
    base = SynthConfig(
        frames=TUNING_FRAMES, seed=TUNING_SEED, width=width, height=height, photos=photos
    )
    return [read_tartanair(r.path) for r in render_dataset(TUNING_SEQUENCES, base, out)]


def benchmark_sequences(root: Path | None, out: Path) -> list[ImageSequence]:
    """The TartanAir-layout sequences under ``root``, else the tuning set rendered into ``out``."""
    if root is None:
        return tuning_sequences(out)
    return [read_tartanair(p) for p in find_tartanair_sequences(root)]
