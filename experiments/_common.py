"""What several experiment scripts share: the shared real sequences, the synthetic tuning set
and the rotation error over a few frames.

Imported as ``from _common import ...``: a script run as ``python experiments/NAME.py`` has
its own folder on ``sys.path``. The experiments import only the installed package and this
file (``benchmarks/_common.py`` holds the same tuning-set definition for the maintained
benchmarks).
"""

from __future__ import annotations

from pathlib import Path

import torch

from salientvo.cli.synth import DEFAULT_PHOTOS
from salientvo.data.sequence import ImageSequence
from salientvo.data.synthetic.sequence import SynthConfig, render_dataset
from salientvo.data.tartanair import find_tartanair_sequences, read_tartanair
from salientvo.geometry.lie import SE3
from salientvo.geometry.metrics import relative_pose_error
from salientvo.geometry.trajectory import Trajectory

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
#: frames over which the rotation error is measured
RPE_WINDOW = 5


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


def rotation_rpe_deg(reference: Trajectory, estimate: Trajectory) -> tuple[float, float]:
    """Mean rotation error over RPE_WINDOW frames (all pairs), and the reference's own mean
    rotation over as many frames (the error of an estimate that never turns); rotations do
    not depend on a global alignment, so none is applied."""
    error = relative_pose_error(reference, estimate, RPE_WINDOW, "none", all_pairs=True)
    still = Trajectory(reference.timestamps, SE3.identity(len(reference), dtype=torch.float64))
    motion = relative_pose_error(reference, still, RPE_WINDOW, "none", all_pairs=True)
    return error.rotation_deg.mean, motion.rotation_deg.mean
