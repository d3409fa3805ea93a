"""``salientvo synth``: render seeded synthetic sequences (TartanAir layout) to disk."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

from salientvo.cli.runtime import EXIT_INPUT
from salientvo.data.synthetic.effects import parse_effects
from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import (
    SynthConfig,
    dataset_configs,
    render_dataset_sequence,
    render_sequence,
    write_preview,
)
from salientvo.data.synthetic.textures import DEFAULT_PHOTOS


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"size must be WIDTHxHEIGHT, e.g. 640x480, got {text!r}"
        ) from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"size must be at least 16x16, got {text!r}")
    return w, h


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "synth",
        help="render a seeded synthetic sequence (or a dataset of them) in TartanAir layout",
        description=__doc__ + " Effects: a comma list of presets (lights, none) and effects "
        "(lights_off, illumination, overexposure, low_light, noise, flicker, motion_blur, "
        "textureless), each optionally =STRENGTH in [0, 1], e.g. 'lights,motion_blur=0.4'.",
    )
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--frames", type=int, default=100, help="frames per sequence")
    p.add_argument("--seed", type=int, default=0, help="scene, camera path and effects seed")
    p.add_argument(
        "--scene", choices=[f.value for f in SceneFamily], default="room", help="scene family"
    )
    p.add_argument(
        "--motion",
        choices=[k.value for k in MotionKind],
        default=None,
        help="camera motion (default: driving on a street, walk elsewhere)",
    )
    p.add_argument("--speed", type=float, default=None, help="camera speed in m/s")
    p.add_argument("--fps", type=float, default=10.0, help="frame rate of the camera path")
    p.add_argument("--effects", default="none", help="photometric effects (see above)")
    p.add_argument("--size", type=_size, default=(640, 480), help="WIDTHxHEIGHT (default 640x480)")
    p.add_argument(
        "--photos",
        type=Path,
        default=None,
        help=f"folder of photos for textures (default {DEFAULT_PHOTOS} if present)",
    )
    p.add_argument(
        "--finishes",
        type=float,
        default=0.0,
        help="fraction of surfaces drawn with procedural building finishes (painted plaster, "
        "ceiling panels, floor tiles), in [0, 1] (default 0)",
    )
    p.add_argument(
        "--sequences",
        type=int,
        default=1,
        help="render a dataset of this many varied sequences into OUT/NAME",
    )
    p.add_argument(
        "--preview", action="store_true", help="also write OUT/preview.png (a contact sheet)"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace a sequence rendered with other settings"
    )
    p.set_defaults(handler=main)


def _config(args: argparse.Namespace) -> SynthConfig:
    if args.frames < 1:
        raise ValueError("--frames must be positive")
    if args.sequences < 1:
        raise ValueError("--sequences must be positive")
    if args.speed is not None and args.speed <= 0:
        raise ValueError("--speed must be positive")
    scene = SceneFamily(args.scene)
    kind = (
        MotionKind(args.motion)
        if args.motion
        else (MotionKind.DRIVING if scene is SceneFamily.STREET else MotionKind.WALK)
    )
    photos = args.photos
    if photos is not None and not photos.is_dir():
        raise ValueError(f"--photos {photos}: folder not found")
    if photos is None and DEFAULT_PHOTOS.is_dir():
        photos = DEFAULT_PHOTOS
    width, height = args.size
    return SynthConfig(
        frames=args.frames,
        seed=args.seed,
        scene=scene,
        motion=MotionConfig(kind=kind, speed_mps=args.speed, fps=args.fps),
        effects=parse_effects(args.effects),
        width=width,
        height=height,
        photos=str(photos.resolve()) if photos is not None else None,
        finishes=args.finishes,
    )


def main(args: argparse.Namespace) -> int:
    try:
        config = _config(args)
    except ValueError as exc:
        print(f"salientvo synth: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    jobs = [("", config)] if args.sequences == 1 else dataset_configs(args.sequences, config)
    tic = time.perf_counter()
    total = 0
    for name, job in jobs:
        out = args.out / name if name else args.out
        with tqdm(total=job.frames, desc=name or out.name, unit="frame", leave=True) as bar:
            try:
                render = render_dataset_sequence if name else render_sequence
                result = render(job, out, overwrite=args.overwrite, on_frame=lambda _: bar.update())
            except (FileExistsError, RuntimeError) as exc:
                print(f"salientvo synth: error: {exc}", file=sys.stderr)
                return EXIT_INPUT
            bar.update(job.frames - bar.n)
        total += result.rendered
        if result.rendered == 0:
            print(f"{out}: already rendered with these settings (cached)")
        if args.preview:
            print(f"preview: {write_preview(out, out / 'preview.png')}")
    seconds = time.perf_counter() - tic
    if total:
        print(f"rendered {total} frames in {seconds:.1f} s ({total / seconds:.1f} frames/s)")
    return 0
