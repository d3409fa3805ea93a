"""Rendering speed of the synthetic sequences: frames per second, end to end.

    python benchmarks/bench_synth.py [--frames 40] [--size 640x480]

For each scene family: render a seeded sequence without motion blur (colour with 2×2
supersampling, exact depth, PNG and .npy writing, default walking or driving motion) into a
temporary folder, and report frames per second. Textures come from ../shared/data/photos
when present, else from the bundled images.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

from salientvo.cli.runtime import tune_allocator
from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence

PHOTOS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "photos"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--size", default="640x480")
    args = parser.parse_args()
    tune_allocator()
    width, height = (int(v) for v in args.size.split("x"))
    photos = str(PHOTOS) if PHOTOS.is_dir() else None
    print(f"{platform.machine()}, textures: {'photos' if photos else 'bundled'}, {width}x{height}")
    print("| scene | motion | frames | seconds | frames/s |\n|---|---|---|---|---|")
    for family in SceneFamily:
        kind = MotionKind.DRIVING if family is SceneFamily.STREET else MotionKind.WALK
        config = SynthConfig(
            frames=args.frames,
            seed=1,
            scene=family,
            motion=MotionConfig(kind=kind),
            width=width,
            height=height,
            photos=photos,
        )
        with tempfile.TemporaryDirectory() as tmp:
            tic = time.perf_counter()
            render_sequence(config, Path(tmp) / "seq")
            seconds = time.perf_counter() - tic
        print(
            f"| {family} | {kind} | {args.frames} | {seconds:.1f} | {args.frames / seconds:.1f} |"
        )


if __name__ == "__main__":
    main()
