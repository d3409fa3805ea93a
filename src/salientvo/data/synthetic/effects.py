"""Photometric challenges for rendered sequences, each switchable and with a strength.

All effects act on the rendered linear intensity image (float, [0, 1]) before it is
quantised to 8 bits, except motion blur (the renderer averages sub-frame renders over the
exposure) and textureless surfaces (a scene option). Strength 0 switches an effect off.

* ``lights_off``: the lights go off for a stretch (``lights_off_start``, a fraction of the
  sequence, for ``lights_off_length``), and on again: the image is multiplied by
  ``1 - lights_off`` there.
* ``illumination``: a gradual change of the scene brightness (the paper's meeting-room
  test, §IV-E): gain ``1 + illumination · sin`` over the sequence.
* ``overexposure``: a stretch where the gain is ``1 + 2·overexposure``, clipping highlights.
* ``low_light``: the whole sequence at gain ``1 - 0.85·low_light``, with shot noise.
* ``noise``: sensor noise: shot noise (Poisson, from a full-well capacity) and read noise.
* ``flicker``: auto-exposure flicker, a log-normal per-frame gain of spread ``flicker``.
* ``motion_blur``: the exposure time as a fraction of the frame interval.
* ``textureless``: the fraction of the scene's surfaces drawn in a flat colour.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

#: photo-electrons at full intensity; fewer electrons, more shot noise
FULL_WELL_ELECTRONS = 2000.0
#: read noise (in units of the full intensity) at noise strength 1
READ_NOISE = 0.02
#: noise strength added to frames whose gain is below DARK_GAIN
DARK_FRAME_NOISE = 0.5
DARK_GAIN = 0.5


@dataclass(frozen=True)
class EffectsConfig:
    lights_off: float = 0.0
    lights_off_start: float = 0.3
    lights_off_length: float = 0.15
    illumination: float = 0.0
    overexposure: float = 0.0
    overexposure_start: float = 0.6
    overexposure_length: float = 0.15
    low_light: float = 0.0
    noise: float = 0.0
    flicker: float = 0.0
    motion_blur: float = 0.0
    textureless: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"effect {f.name} must be in [0, 1], got {value}")

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


#: the illumination-robustness test: lights off for a stretch, back on, over-exposure and
#: auto-exposure flicker
LIGHTS_PRESET = EffectsConfig(lights_off=0.88, overexposure=0.6, flicker=0.12, noise=0.2)
PRESETS = {"none": EffectsConfig(), "lights": LIGHTS_PRESET}
STRENGTH_NAMES = ("lights_off", "illumination", "overexposure", "low_light", "noise", "flicker",
                  "motion_blur", "textureless")  # fmt: skip
DEFAULT_STRENGTH = 0.5


def parse_effects(text: str) -> EffectsConfig:
    """Parse ``lights,motion_blur=0.3,noise``: presets and effects, later entries override.

    An effect named without a value gets strength 0.5.
    """
    config = EffectsConfig()
    for token in filter(None, (t.strip() for t in text.split(","))):
        name, _, value = token.partition("=")
        name = name.strip().replace("-", "_")
        if name in PRESETS and not value:
            preset = PRESETS[name]
            changes = {
                k: v for k, v in preset.as_dict().items() if v != getattr(EffectsConfig(), k)
            }
            config = replace(config, **changes)
            continue
        if name not in STRENGTH_NAMES:
            known = ", ".join(sorted([*PRESETS, *STRENGTH_NAMES]))
            raise ValueError(f"unknown effect {name!r}; known: {known}")
        try:
            strength = float(value) if value else DEFAULT_STRENGTH
        except ValueError:
            raise ValueError(f"effect {name}: cannot parse strength {value!r}") from None
        config = replace(config, **{name: strength})
    return config


@dataclass(frozen=True)
class FrameLighting:
    """Per-frame gains (N,) and which frames have the lights off or are over-exposed."""

    gain: np.ndarray
    lights_off: np.ndarray
    overexposed: np.ndarray


def _stretch(n: int, start: float, length: float) -> np.ndarray:
    i = np.arange(n)
    first = round(start * n)
    last = round((start + length) * n)
    return (i >= first) & (i < max(last, first + 1))


def frame_lighting(
    config: EffectsConfig, num_frames: int, rng: np.random.Generator
) -> FrameLighting:
    n = num_frames
    gain = np.ones(n)
    off = (
        _stretch(n, config.lights_off_start, config.lights_off_length)
        if config.lights_off > 0
        else np.zeros(n, bool)
    )
    gain[off] *= 1.0 - config.lights_off
    over = (
        _stretch(n, config.overexposure_start, config.overexposure_length)
        if config.overexposure > 0
        else np.zeros(n, bool)
    )
    gain[over] *= 1.0 + 2.0 * config.overexposure
    if config.illumination > 0:
        phase = rng.uniform(0, 2 * np.pi)
        gain *= 1.0 + config.illumination * np.sin(2 * np.pi * np.arange(n) / max(n, 1) + phase)
    if config.low_light > 0:
        gain *= 1.0 - 0.85 * config.low_light
    if config.flicker > 0:
        # Temporally correlated log-normal jitter, as an auto-exposure hunting for a level.
        jitter = np.zeros(n)
        state = 0.0
        for k in range(n):
            state = 0.5 * state + config.flicker * rng.standard_normal()
            jitter[k] = state
        gain *= np.exp(jitter)
    return FrameLighting(gain=gain, lights_off=off, overexposed=over)


def apply_photometric(
    image: np.ndarray, gain: float, config: EffectsConfig, rng: np.random.Generator
) -> np.ndarray:
    """Gain, clipping and sensor noise for one frame; returns float32 in [0, 1]."""
    out = image.astype(np.float32) * np.float32(gain)
    # A dark frame is a noisy frame: the sensor's signal-to-noise ratio falls with the light.
    noise = config.noise + (DARK_FRAME_NOISE if gain < DARK_GAIN else 0.0)
    if noise > 0:
        electrons = np.clip(out, 0.0, None) * FULL_WELL_ELECTRONS
        shot = rng.poisson(electrons).astype(np.float32) / np.float32(FULL_WELL_ELECTRONS)
        out = out + (shot - out) * np.float32(min(noise, 1.0))
        out = out + rng.normal(0.0, READ_NOISE * noise, size=out.shape).astype(np.float32)
    return np.clip(out, 0.0, 1.0)


def quantise(image: np.ndarray) -> np.ndarray:
    """Float [0, 1] → uint8 with rounding."""
    return (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
