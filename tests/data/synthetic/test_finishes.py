"""Procedural building finishes: kept apart in the texture library, drawn only when asked."""

import numpy as np
import pytest

from salientvo.data.synthetic.scene import SceneFamily, SceneOptions, build_scene
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.synthetic.textures import (
    FINISH_COUNT,
    FINISH_MAKERS,
    TextureLibrary,
    finish_textures,
    flat_share,
)
from salientvo.data.tartanair import read_tartanair


@pytest.fixture(scope="module")
def library() -> TextureLibrary:
    return TextureLibrary.build(None, seed=0, with_finishes=True)


def test_finishes_sit_between_the_surfaces_and_the_sky(library):
    assert library.finish_count == FINISH_COUNT
    finishes = range(library.surface_count, library.sky)
    assert all(library.textures[i].name.startswith("finish-") for i in finishes)
    others = range(library.surface_count)
    assert not any(library.textures[i].name.startswith("finish-") for i in others)
    rng = np.random.default_rng(0)
    assert all(library.pick(rng) < library.surface_count for _ in range(500))
    assert {library.pick_finish(rng) for _ in range(500)} == set(finishes)


def test_a_library_without_finishes_refuses_to_draw_one():
    plain = TextureLibrary.build(None, seed=0)
    assert plain.finish_count == 0
    with pytest.raises(ValueError, match="no building finishes"):
        plain.pick_finish(np.random.default_rng(0))


def test_finishes_are_pale_and_mostly_flat_with_seams(library):
    finishes = finish_textures(3)
    assert len({t.name.split("-")[1] for t in finishes}) == len(FINISH_MAKERS)
    for texture in finishes:
        image = texture.levels[0]
        assert image.dtype == np.float32 and image.min() >= 0.0 and image.max() <= 1.0
        assert image.mean() > 0.4, texture.name
        assert flat_share(image) > 0.85, texture.name
        if "paint" not in texture.name:  # seams, grout, band edges or chips
            assert flat_share(image) < 0.99, texture.name
    # The photos and the other procedural textures are busier (bundled: median 0.8).
    surfaces = [library.textures[i].levels[0] for i in range(library.surface_count)]
    assert np.median([flat_share(t) for t in surfaces]) < 0.85


def test_finishes_are_seeded():
    a, b, c = finish_textures(1), finish_textures(1), finish_textures(2)
    assert all(np.array_equal(x.levels[0], y.levels[0]) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x.levels[0], y.levels[0]) for x, y in zip(a, c, strict=True))


@pytest.mark.parametrize("family", [SceneFamily.ROOM, SceneFamily.CORRIDOR, SceneFamily.STREET])
def test_a_scene_draws_finishes_in_the_asked_fraction(library, family):
    def finish_share(fraction: float) -> float:
        scene = build_scene(family, library, seed=5, options=SceneOptions(finish_fraction=fraction))
        surfaces = [q for q in scene.quads if q.texture != library.sky]
        return np.mean([q.texture >= library.surface_count for q in surfaces])

    assert finish_share(0.0) == 0.0
    assert finish_share(1.0) == 1.0
    assert 0.0 < finish_share(0.5) < 1.0


def test_a_scene_without_finishes_is_the_scene_of_the_default_options(library):
    plain = build_scene(SceneFamily.ROOM, library, seed=9)
    zero = build_scene(SceneFamily.ROOM, library, seed=9, options=SceneOptions(finish_fraction=0))
    assert [q.texture for q in plain.quads] == [q.texture for q in zero.quads]
    assert all(
        np.array_equal(a.origin, b.origin) for a, b in zip(plain.quads, zero.quads, strict=True)
    )


def test_rendered_finishes_make_frames_mostly_flat(tmp_path):
    """Over a few seeds (a scene's layout changes with its draws, so one view proves
    little): with finishes everywhere, most of each frame is flat, more than without."""
    shares = {0.0: [], 1.0: []}
    for seed in (4, 5, 6, 7):
        for fraction, share in shares.items():
            config = SynthConfig(frames=2, seed=seed, width=128, height=96, finishes=fraction)
            out = tmp_path / f"{seed}_{fraction}"
            render_sequence(config, out)
            sequence = read_tartanair(out)
            share.append(np.mean([flat_share(sequence.image(k) / 255.0) for k in range(2)]))
    assert min(shares[1.0]) > 0.7
    assert np.mean(shares[1.0]) > np.mean(shares[0.0]) + 0.1


def test_the_config_keeps_finishes_and_writes_them_only_when_set():
    assert "finishes" not in SynthConfig().to_json()
    config = SynthConfig(finishes=0.6)
    assert '"finishes": 0.6' in config.to_json()
    assert SynthConfig.from_json(config.to_json()) == config
    with pytest.raises(ValueError, match="finishes must be in"):
        SynthConfig(finishes=1.5)
