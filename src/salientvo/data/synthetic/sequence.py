"""Render seeded synthetic sequences to disk in the TartanAir layout, cached and resumable.

A sequence folder holds::

    image_left/NNNNNN_left.png        8-bit RGB
    depth_left/NNNNNN_left_depth.npy  float32 z-depth in metres
    pose_left.txt                     TartanAir NED poses (tx ty tz qx qy qz qw)
    intrinsics.txt                    fx fy cx cy
    lighting.txt                      per frame: gain, lights off (0/1), over-exposed (0/1)
    synth_config.json                 the resolved configuration
    .complete                         written last

The same configuration gives the same bytes. Rendering an existing folder with the same
configuration does nothing (cached) or finishes the frames that are missing (resumed);
a folder holding another configuration is refused unless ``overwrite``.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from salientvo.data.images import write_png
from salientvo.data.synthetic.effects import (
    EffectsConfig,
    apply_photometric,
    frame_lighting,
    quantise,
)
from salientvo.data.synthetic.motion import (
    CameraPath,
    MotionConfig,
    MotionKind,
    NoPathError,
    generate_path,
)
from salientvo.data.synthetic.render import PinholeCamera, RenderConfig, render_colour, render_depth
from salientvo.data.synthetic.scene import SceneFamily, SceneOptions, build_scene
from salientvo.data.synthetic.textures import TextureLibrary
from salientvo.data.tartanair import write_pose_file
from salientvo.geometry.trajectory import atomic_write_text

CONFIG_FILE = "synth_config.json"
COMPLETE_FILE = ".complete"
#: a street is this much longer than the distance driven (metres)
STREET_MARGIN_M = 40.0
PREVIEW_FRAMES = 8
#: a dataset sequence whose scene has no path that keeps the clearance is redrawn with the
#: seed plus this stride times the retry (the seed used is recorded in its config file)
FALLBACK_SEED_STRIDE = 1_000_003
MAX_FALLBACK_SEEDS = 8
#: SynthConfig fields added after sequences were first rendered: written to the config file
#: only when they differ from their default
OPTIONAL_SINCE_FIRST_RELEASE = ("finishes",)


@dataclass(frozen=True)
class SynthConfig:
    frames: int = 100
    seed: int = 0
    scene: SceneFamily = SceneFamily.ROOM
    motion: MotionConfig = field(default_factory=MotionConfig)
    effects: EffectsConfig = field(default_factory=EffectsConfig)
    width: int = 640
    height: int = 480
    supersample: int = 2
    #: sub-frame renders averaged when motion blur is on
    blur_samples: int = 5
    #: a folder of photographs for textures (None: bundled and procedural textures)
    photos: str | None = None
    texture_count: int = 48
    #: fraction of surfaces drawn with procedural building finishes (pale plaster, panels,
    #: floor tiles: the look of real interiors), in [0, 1]
    finishes: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.finishes <= 1.0:
            raise ValueError(f"finishes must be in [0, 1], got {self.finishes}")
        if self.frames < 1:
            raise ValueError(f"frames must be positive, got {self.frames}")
        if self.width < 16 or self.height < 16:
            raise ValueError(f"image size must be at least 16x16, got {self.width}x{self.height}")
        if (
            MotionKind(self.motion.kind) is MotionKind.DRIVING
            and SceneFamily(self.scene) is not SceneFamily.STREET
        ):
            raise ValueError("driving motion needs the street scene")

    def camera(self) -> PinholeCamera:
        """TartanAir's camera (320, 320, 320, 240 at 640×480), scaled to the image width."""
        f = self.width / 2.0
        return PinholeCamera(self.width, self.height, f, f, self.width / 2.0, self.height / 2.0)

    def to_json(self) -> str:
        data = asdict(self)
        data["scene"] = str(self.scene)
        data["motion"]["kind"] = str(self.motion.kind)
        for name in OPTIONAL_SINCE_FIRST_RELEASE:
            if data[name] == getattr(SynthConfig, name):
                del data[name]  # so that folders rendered before the field stay valid caches
        return json.dumps(data, indent=2, sort_keys=True)

    @staticmethod
    def from_json(text: str) -> SynthConfig:
        data = json.loads(text)
        data["scene"] = SceneFamily(data["scene"])
        motion = data.pop("motion")
        motion["kind"] = MotionKind(motion["kind"])
        return SynthConfig(
            motion=MotionConfig(**motion), effects=EffectsConfig(**data.pop("effects")), **data
        )


@dataclass(frozen=True)
class RenderedSequence:
    path: Path
    frames: int
    rendered: int  # frames rendered by this call (0 when cached)


def frame_name(index: int) -> str:
    return f"{index:06d}_left"


def _scene_options(config: SynthConfig) -> SceneOptions:
    length = None
    if SceneFamily(config.scene) is SceneFamily.STREET:
        duration = config.frames / config.motion.fps
        length = config.motion.speed * duration + STREET_MARGIN_M
    return SceneOptions(
        textureless_fraction=config.effects.textureless,
        finish_fraction=config.finishes,
        street_length_m=length,
    )


def _is_cached(out: Path, config: SynthConfig) -> bool:
    """True when ``out`` already holds the finished sequence of ``config``."""
    config_path = out / CONFIG_FILE
    return (
        config_path.is_file()
        and config_path.read_text() == config.to_json()
        and (out / COMPLETE_FILE).is_file()
    )


def _prepare(out: Path, config: SynthConfig, overwrite: bool) -> None:
    """Make the folder ready for rendering ``config`` (not already finished)."""
    config_path = out / CONFIG_FILE
    if config_path.is_file():
        if config_path.read_text() != config.to_json():
            if not overwrite:
                raise FileExistsError(
                    f"{out} holds a sequence rendered with another configuration; "
                    "choose another folder or pass overwrite (--overwrite)"
                )
            for sub in ("image_left", "depth_left"):
                shutil.rmtree(out / sub, ignore_errors=True)
            (out / COMPLETE_FILE).unlink(missing_ok=True)
    elif out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} exists and is not a synthetic sequence folder")
    (out / "image_left").mkdir(parents=True, exist_ok=True)
    (out / "depth_left").mkdir(parents=True, exist_ok=True)
    atomic_write_text(config_path, config.to_json())


def _blurred_colour(scene, camera, path: CameraPath, frame: int, config: SynthConfig) -> np.ndarray:
    render_config = RenderConfig(supersample=config.supersample)
    exposure = config.effects.motion_blur
    t0 = path.frame_time(frame)
    if exposure <= 0 or config.blur_samples < 2:
        return render_colour(scene, camera, path.pose_at(t0), render_config)
    # The exposure is centred on the frame time; the image integrates the moving view.
    span = exposure / path.fps
    times = t0 + span * (np.linspace(0.0, 1.0, config.blur_samples) - 0.5)
    acc = np.zeros((camera.height, camera.width, 3), np.float32)
    for t in times:
        acc += render_colour(scene, camera, path.pose_at(float(t)), render_config)
    return acc / np.float32(len(times))


def render_sequence(
    config: SynthConfig,
    out: str | os.PathLike[str],
    overwrite: bool = False,
    on_frame: Callable[[int], None] | None = None,
) -> RenderedSequence:
    """Render (or finish, or reuse) the sequence of ``config`` in folder ``out``.

    Raises NoPathError, before anything is written, when the scene has no camera path
    that keeps the clearance."""
    out = Path(out)
    if _is_cached(out, config):
        return RenderedSequence(out, config.frames, 0)
    textures = TextureLibrary.build(
        config.photos,
        seed=config.seed,
        limit=config.texture_count,
        with_finishes=config.finishes > 0,
    )
    scene = build_scene(config.scene, textures, seed=config.seed, options=_scene_options(config))
    path = generate_path(scene, config.motion, config.frames, seed=config.seed + 1)
    _prepare(out, config, overwrite)
    camera = config.camera()
    poses = path.frame_poses()
    write_pose_file(out / "pose_left.txt", poses)
    atomic_write_text(out / "intrinsics.txt", " ".join(repr(v) for v in camera.intrinsics) + "\n")
    lighting = frame_lighting(
        config.effects, config.frames, np.random.default_rng([config.seed, 7])
    )
    rows = zip(lighting.gain, lighting.lights_off, lighting.overexposed, strict=True)
    atomic_write_text(
        out / "lighting.txt", "".join(f"{g:.6f} {int(o)} {int(x)}\n" for g, o, x in rows)
    )
    rendered = 0
    for k in range(config.frames):
        image_path = out / "image_left" / f"{frame_name(k)}.png"
        depth_path = out / "depth_left" / f"{frame_name(k)}_depth.npy"
        if not (image_path.is_file() and depth_path.is_file()):
            colour = _blurred_colour(scene, camera, path, k, config)
            rng = np.random.default_rng([config.seed, 11, k])
            image = quantise(
                apply_photometric(colour, float(lighting.gain[k]), config.effects, rng)
            )
            depth = render_depth(scene, camera, poses[k])
            _save_npy(depth_path, depth)
            write_png(image_path, image)
            rendered += 1
        if on_frame is not None:
            on_frame(k)
    atomic_write_text(out / COMPLETE_FILE, f"{config.frames}\n")
    return RenderedSequence(out, config.frames, rendered)


def _save_npy(path: Path, array: np.ndarray) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as handle:
        np.save(handle, array.astype(np.float32))
    os.replace(tmp, path)


# ---------------------------------------------------------------------- preview


def _depth_colour(depth: np.ndarray) -> np.ndarray:
    finite = np.isfinite(depth)
    d = np.where(finite, depth, np.nan)
    log = np.log(np.clip(d, 0.1, None))
    lo, hi = np.nanpercentile(log, 2), np.nanpercentile(log, 98)
    norm = np.nan_to_num((log - lo) / max(hi - lo, 1e-6), nan=1.0)
    grey = (255 * (1.0 - np.clip(norm, 0, 1))).astype(np.uint8)
    return cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)


def write_preview(sequence_dir: str | os.PathLike[str], out_png: str | os.PathLike[str]) -> Path:
    """A contact sheet: evenly spaced frames with their depth maps and lighting state."""
    from salientvo.data.images import read_rgb

    folder = Path(sequence_dir)
    images = sorted((folder / "image_left").glob("*.png"))
    if not images:
        raise FileNotFoundError(f"{folder}: no rendered frames to preview")
    lighting = (
        np.loadtxt(folder / "lighting.txt", ndmin=2)
        if (folder / "lighting.txt").is_file()
        else None
    )
    picks = np.unique(np.linspace(0, len(images) - 1, PREVIEW_FRAMES).round().astype(int))
    tiles = []
    for k in picks:
        rgb = read_rgb(images[k])
        depth = np.load(folder / "depth_left" / f"{images[k].stem}_depth.npy")
        label = f"frame {k}"
        if lighting is not None:
            gain, off, over = lighting[k]
            label += (
                f"  gain {gain:.2f}"
                + ("  LIGHTS OFF" if off else "")
                + ("  OVER-EXPOSED" if over else "")
            )
        top = rgb.copy()
        cv2.putText(
            top, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 0), 2, cv2.LINE_AA
        )
        tiles.append(np.concatenate([top, _depth_colour(depth)], axis=0))
    columns = 4
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)]
    sheet = np.concatenate(rows, axis=0)
    scale = min(1.0, 2400 / sheet.shape[1])
    if scale < 1:
        sheet = cv2.resize(sheet, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    out_png = Path(out_png)
    write_png(out_png, sheet)
    return out_png


# ---------------------------------------------------------------------- datasets


#: effect mixes drawn for dataset sequences (name, configuration)
DATASET_EFFECTS: tuple[tuple[str, EffectsConfig], ...] = (
    ("clean", EffectsConfig()),
    ("clean", EffectsConfig()),
    ("lights", EffectsConfig(lights_off=0.85, overexposure=0.5, flicker=0.1, noise=0.2)),
    ("blur", EffectsConfig(motion_blur=0.6)),
    ("lowlight", EffectsConfig(low_light=0.7, noise=0.6)),
    ("illumination", EffectsConfig(illumination=0.5)),
    ("flicker", EffectsConfig(flicker=0.25)),
    ("textureless", EffectsConfig(textureless=0.4)),
)
MOTIONS_BY_SCENE = {
    SceneFamily.ROOM: (
        MotionKind.WALK,
        MotionKind.ROTATION,
        MotionKind.HANDHELD,
        MotionKind.FORWARD,
    ),
    SceneFamily.CORRIDOR: (
        MotionKind.FORWARD,
        MotionKind.WALK,
        MotionKind.HANDHELD,
        MotionKind.ROTATION,
    ),
    SceneFamily.STREET: (
        MotionKind.DRIVING,
        MotionKind.DRIVING,
        MotionKind.FORWARD,
        MotionKind.HANDHELD,
    ),
    SceneFamily.OPEN: (
        MotionKind.WALK,
        MotionKind.FORWARD,
        MotionKind.ROTATION,
        MotionKind.HANDHELD,
    ),
}


def dataset_configs(count: int, base: SynthConfig) -> list[tuple[str, SynthConfig]]:
    """``count`` varied sequence configurations (scene family, motion, effects), seeded by
    ``base.seed``; every family and effect mix recurs."""
    rng = np.random.default_rng([base.seed, 3])
    families = list(SceneFamily)
    out = []
    for i in range(count):
        family = families[i % len(families)]
        motions = MOTIONS_BY_SCENE[family]
        kind = motions[(i // len(families)) % len(motions)]
        effect_name, effects = DATASET_EFFECTS[int(rng.integers(len(DATASET_EFFECTS)))]
        speed = float(rng.uniform(0.6, 1.5))
        motion = replace(base.motion, kind=kind, speed_mps=MotionConfig(kind=kind).speed * speed)
        config = replace(
            base, scene=family, motion=motion, effects=effects, seed=base.seed * 10_000 + i
        )
        out.append((f"{i:04d}_{family}_{kind}_{effect_name}", config))
    return out


def render_dataset_sequence(
    config: SynthConfig,
    out: str | os.PathLike[str],
    overwrite: bool = False,
    on_frame: Callable[[int], None] | None = None,
) -> RenderedSequence:
    """Render one sequence of a dataset; where its scene has no path that keeps the
    clearance, redraw scene and path with fallback seeds (``FALLBACK_SEED_STRIDE``) so that a
    dataset of any size renders. The seed used is the one in the folder's config file."""
    for retry in range(MAX_FALLBACK_SEEDS + 1):
        attempt = replace(config, seed=config.seed + retry * FALLBACK_SEED_STRIDE)
        try:
            return render_sequence(attempt, out, overwrite=overwrite, on_frame=on_frame)
        except NoPathError as exc:
            error = exc
    raise NoPathError(f"{error} (tried {MAX_FALLBACK_SEEDS} fallback seeds)")


def render_dataset(
    count: int,
    base: SynthConfig,
    root: str | os.PathLike[str],
    overwrite: bool = False,
    on_sequence: Callable[[str, RenderedSequence], None] | None = None,
) -> list[RenderedSequence]:
    """Render ``count`` varied sequences into ``root``/NAME (each cached and resumable)."""
    results = []
    for name, config in dataset_configs(count, base):
        result = render_dataset_sequence(config, Path(root) / name, overwrite=overwrite)
        results.append(result)
        if on_sequence is not None:
            on_sequence(name, result)
    return results
