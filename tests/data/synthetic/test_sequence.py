"""Determinism, caching, effects and motion of the synthetic sequences."""

import hashlib
from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from salientvo.data.synthetic import sequence as sequence_module
from salientvo.data.synthetic.effects import (
    LIGHTS_PRESET,
    EffectsConfig,
    frame_lighting,
    parse_effects,
)
from salientvo.data.synthetic.motion import MotionConfig, MotionKind, NoPathError, generate_path
from salientvo.data.synthetic.scene import SceneFamily, build_scene
from salientvo.data.synthetic.sequence import (
    FALLBACK_SEED_STRIDE,
    SynthConfig,
    dataset_configs,
    render_dataset_sequence,
    render_sequence,
    write_preview,
)
from salientvo.data.synthetic.textures import TextureLibrary
from salientvo.data.tartanair import read_tartanair
from salientvo.geometry.lie import SE3

SMALL = SynthConfig(frames=6, seed=3, width=96, height=72)


def digest(folder) -> dict[str, str]:
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def test_same_seed_gives_identical_bytes_and_another_seed_differs(tmp_path):
    render_sequence(SMALL, tmp_path / "a")
    render_sequence(SMALL, tmp_path / "b")
    render_sequence(replace(SMALL, seed=4), tmp_path / "c")
    a, b, c = digest(tmp_path / "a"), digest(tmp_path / "b"), digest(tmp_path / "c")
    assert a == b
    assert a["image_left/000000_left.png"] != c["image_left/000000_left.png"]
    assert a["pose_left.txt"] != c["pose_left.txt"]


def test_rendering_is_cached_and_resumes_after_an_interruption(tmp_path):
    out = tmp_path / "seq"
    first = render_sequence(SMALL, out)
    assert first.rendered == 6
    before = digest(out)
    assert render_sequence(SMALL, out).rendered == 0
    # Interrupted: the last frames and the completion marker are missing.
    (out / ".complete").unlink()
    for k in (4, 5):
        (out / "image_left" / f"{k:06d}_left.png").unlink()
    again = render_sequence(SMALL, out)
    assert again.rendered == 2
    assert digest(out) == before


def test_a_folder_with_another_configuration_is_refused(tmp_path):
    out = tmp_path / "seq"
    render_sequence(SMALL, out)
    with pytest.raises(FileExistsError, match="another configuration"):
        render_sequence(replace(SMALL, frames=7), out)
    assert render_sequence(replace(SMALL, frames=7), out, overwrite=True).rendered == 7


def test_config_round_trips_through_json():
    config = replace(
        SMALL, motion=MotionConfig(kind=MotionKind.HANDHELD, speed_mps=0.7), effects=LIGHTS_PRESET
    )
    assert SynthConfig.from_json(config.to_json()) == config


def test_writes_a_tartanair_folder_with_intrinsics_and_a_preview(tmp_path):
    out = tmp_path / "seq"
    render_sequence(SMALL, out)
    seq = read_tartanair(out)
    assert len(seq) == 6 and seq.image(0).shape == (72, 96, 3)
    assert (out / "intrinsics.txt").read_text().split() == ["48.0", "48.0", "48.0", "36.0"]
    sheet = write_preview(out, out / "preview.png")
    image = cv2.imread(str(sheet))
    assert image.shape[0] == 2 * 2 * 72  # two rows of (frame above its depth map)


# ----------------------------------------------------------------------------- effects


def render_pair(tmp_path, effects: EffectsConfig, **changes):
    """The same sequence with and without the effects (the geometry is identical)."""
    clean = replace(SMALL, frames=20, width=128, height=96, **changes)
    render_sequence(clean, tmp_path / "clean")
    render_sequence(replace(clean, effects=effects), tmp_path / "fx")
    return read_tartanair(tmp_path / "clean"), read_tartanair(tmp_path / "fx")


def test_lights_off_frames_are_darker_by_the_set_factor(tmp_path):
    effects = EffectsConfig(lights_off=0.8, lights_off_start=0.5, lights_off_length=0.25)
    clean, fx = render_pair(tmp_path, effects)
    lighting = frame_lighting(effects, 20, np.random.default_rng())
    assert lighting.lights_off.tolist() == [False] * 10 + [True] * 5 + [False] * 5
    for k in range(20):
        ratio = fx.image(k).astype(float).mean() / clean.image(k).astype(float).mean()
        expected = 0.2 if lighting.lights_off[k] else 1.0
        assert ratio == pytest.approx(expected, abs=0.03), k


def test_overexposure_saturates_and_low_light_is_noisy(tmp_path):
    effects = EffectsConfig(overexposure=1.0, overexposure_start=0.0, overexposure_length=1.0)
    clean, over = render_pair(tmp_path / "over", effects)
    saturated = np.mean([(over.image(k) == 255).mean() for k in range(0, 20, 5)])
    assert saturated > 0.2 > np.mean([(clean.image(k) == 255).mean() for k in range(0, 20, 5)])
    clean, dark = render_pair(tmp_path / "dark", EffectsConfig(low_light=1.0, noise=1.0))

    # Noise: neighbouring pixels differ much more than the clean (smooth) image's, relative
    # to the brightness.
    def roughness(img):
        g = img.astype(float).mean(axis=2)
        return np.abs(np.diff(g, axis=1)).mean() / max(g.mean(), 1.0)

    assert roughness(dark.image(3)) > 1.5 * roughness(clean.image(3))
    assert dark.image(3).mean() < 0.25 * clean.image(3).mean()


def test_flicker_varies_the_gain_from_frame_to_frame():
    gains = frame_lighting(EffectsConfig(flicker=0.2), 400, np.random.default_rng(0)).gain
    log = np.log(gains)
    assert 0.15 < log.std() < 0.35
    assert np.corrcoef(log[:-1], log[1:])[0, 1] > 0.3  # correlated like an exposure loop
    assert frame_lighting(EffectsConfig(), 400, np.random.default_rng(0)).gain.std() == 0


def sharpness(img: np.ndarray) -> float:
    return float(cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var())


def test_motion_blur_grows_with_speed(tmp_path):
    ratios = []
    for speed in (0.3, 2.5):
        motion = MotionConfig(kind=MotionKind.FORWARD, speed_mps=speed)
        clean, blurred = render_pair(
            tmp_path / f"v{speed}", EffectsConfig(motion_blur=1.0), motion=motion
        )
        ratios.append(
            np.mean(
                [sharpness(blurred.image(k)) / sharpness(clean.image(k)) for k in range(5, 20, 3)]
            )
        )
    slow, fast = ratios
    assert fast < slow < 1.0
    assert fast < 0.8 * slow


def test_textureless_surfaces_remove_texture(tmp_path):
    clean, flat = render_pair(tmp_path, EffectsConfig(textureless=1.0))
    grad = lambda img: np.abs(np.diff(img.astype(float), axis=1)).mean()  # noqa: E731
    assert grad(flat.image(0)) < 0.5 * grad(clean.image(0))


def test_effects_parser():
    assert parse_effects("lights") == LIGHTS_PRESET
    assert parse_effects("lights,flicker=0.3").flicker == 0.3
    assert parse_effects("motion-blur").motion_blur == 0.5
    with pytest.raises(ValueError, match="unknown effect 'fog'"):
        parse_effects("fog")
    with pytest.raises(ValueError, match="must be in"):
        parse_effects("noise=2")


# ------------------------------------------------------------------------------ motion


@pytest.fixture(scope="module")
def textures():
    return TextureLibrary.build(None, seed=0)


@pytest.mark.parametrize("family", list(SceneFamily))
def test_paths_keep_clear_of_geometry_and_move_at_the_set_speed(textures, family):
    from salientvo.data.synthetic.scene import SceneOptions

    kinds = [MotionKind.WALK, MotionKind.FORWARD, MotionKind.ROTATION, MotionKind.HANDHELD]
    if family is SceneFamily.STREET:
        kinds.append(MotionKind.DRIVING)
    for kind in kinds:
        config = MotionConfig(kind=kind)
        scene = build_scene(family, textures, seed=7, options=SceneOptions(street_length_m=200.0))
        path = generate_path(scene, config, frames=120, seed=1)
        # Every sub-frame sample (the motion-blur poses too) keeps its distance.
        assert scene.clearance(path.positions).min() >= config.clearance_m
        poses = path.frame_poses()
        speed = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).mean() * config.fps
        assert 0.5 * config.speed < speed < 1.1 * config.speed, (kind, speed)
        T = SE3.from_matrix(torch.as_tensor(poses))
        turn = np.degrees(T[:-1].inv().compose(T[1:]).log()[:, 3:].norm(dim=-1).numpy())
        assert turn.max() < 20.0  # no jumps


def test_dataset_configs_cover_every_family_and_differ():
    configs = dataset_configs(8, SMALL)
    assert {c.scene for _, c in configs} == set(SceneFamily)
    assert len({c.seed for _, c in configs}) == 8
    assert all(name.split("_")[1] == c.scene for name, c in configs)


def test_a_scene_without_a_path_writes_nothing_and_a_dataset_redraws_it(tmp_path, monkeypatch):
    real = sequence_module.generate_path

    def no_path_for_the_first_seed(scene, config, frames, seed):
        if seed == SMALL.seed + 1:
            raise NoPathError("no path (test)")
        return real(scene, config, frames, seed=seed)

    monkeypatch.setattr(sequence_module, "generate_path", no_path_for_the_first_seed)
    with pytest.raises(NoPathError):
        render_sequence(SMALL, tmp_path / "single")
    assert not (tmp_path / "single").exists()
    # A dataset sequence falls back to the next seed, recorded in its config file, and a
    # second run finds it cached.
    result = render_dataset_sequence(SMALL, tmp_path / "seq")
    assert result.rendered == SMALL.frames
    written = SynthConfig.from_json((tmp_path / "seq" / "synth_config.json").read_text())
    assert written == replace(SMALL, seed=SMALL.seed + FALLBACK_SEED_STRIDE)
    assert render_dataset_sequence(SMALL, tmp_path / "seq").rendered == 0


def test_a_dataset_sequence_that_fits_no_seed_is_a_clear_error(tmp_path):
    cramped = replace(SMALL, motion=MotionConfig(clearance_m=50.0))
    with pytest.raises(NoPathError, match="fallback seeds"):
        render_dataset_sequence(cramped, tmp_path / "seq")
    assert not (tmp_path / "seq").exists()


def test_gradual_illumination_follows_a_smooth_cycle():
    gains = frame_lighting(EffectsConfig(illumination=0.5), 100, np.random.default_rng(1)).gain
    assert gains.min() == pytest.approx(0.5, abs=0.02) and gains.max() == pytest.approx(
        1.5, abs=0.02
    )
    assert np.abs(np.diff(gains)).max() < 0.05  # gradual, no jumps
