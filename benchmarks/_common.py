"""What several benchmark scripts share: the shared real sequences and the synthetic tuning set.

Imported as ``from _common import ...``: a script run as ``python benchmarks/NAME.py`` has
its own folder on ``sys.path``, so no ``PYTHONPATH`` is needed.
"""

from __future__ import annotations

from pathlib import Path

from salientvo.cli.synth import DEFAULT_PHOTOS
from salientvo.data.sequence import ImageSequence
from salientvo.data.synthetic.sequence import SynthConfig, render_dataset
from salientvo.data.tartanair import find_tartanair_sequences, read_tartanair

#: the shared data beside the repository (see ../shared/data/README.md); never copied in
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
#: the shared real sequences (TartanAir hospital, KITTI 06, EuRoC V1_01, TUM fr3)
SEQUENCES = SHARED_DATA / "sequences"

#: the synthetic tuning set: `salientvo synth --sequences 12 --seed 4 --frames 60 --size
#: 320x240` (seeds 40000-40011), every scene family and motion, with effects; no training or
#: validation set of the shipped model uses it
TUNING_SEED = 4
TUNING_SEQUENCES = 12
TUNING_FRAMES = 60


def tuning_sequences(out: Path) -> list[ImageSequence]:
    """The tuning set, rendered into ``out`` (textures from ../shared/data/photos if present)."""
    photos = str(DEFAULT_PHOTOS.resolve()) if DEFAULT_PHOTOS.is_dir() else None
    base = SynthConfig(frames=TUNING_FRAMES, seed=TUNING_SEED, width=320, height=240, photos=photos)
    return [read_tartanair(r.path) for r in render_dataset(TUNING_SEQUENCES, base, out)]


def benchmark_sequences(root: Path | None, out: Path) -> list[ImageSequence]:
    """The TartanAir-layout sequences under ``root``, else the tuning set rendered into ``out``."""
    if root is None:
        return tuning_sequences(out)
    return [read_tartanair(p) for p in find_tartanair_sequences(root)]
