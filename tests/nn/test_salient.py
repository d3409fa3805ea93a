import math

import pytest
import torch

from salientvo.nn.salient import (
    SalientConfig,
    box_sum_limit,
    image_edges,
    salient_scores,
    select_mixed,
    select_random,
    select_salient,
)


def test_scores_by_hand_on_a_small_tensor():
    F = torch.zeros(1, 2, 3, 3)
    F[0, 0, 1, 1] = 2.0
    F[0, 1, 0, 0] = 1.0
    F[0, 1, 2, 2] = -5.0  # ReLU makes it 0
    s = salient_scores(F)[0]
    # centre, channel 0: α = e²/(e² + 8·e⁰) over the 9 neighbours, β = 2/2 = 1
    assert float(s[1, 1]) == pytest.approx(math.exp(2) / (math.exp(2) + 8), rel=1e-6)
    # corner, channel 1: only 4 neighbours inside the map: α = e/(e + 3), β = 1
    assert float(s[0, 0]) == pytest.approx(math.e / (math.e + 3), rel=1e-6)
    # elsewhere every F is 0, so β = 0
    assert float(s[0, 1]) == 0.0 and float(s[2, 2]) == 0.0
    # β is the channel ratio: a pixel where another channel is larger scores less
    G = torch.zeros(1, 2, 3, 3)
    G[0, 0, 1, 1], G[0, 1, 1, 1] = 1.0, 2.0
    alpha0 = math.e / (math.e + 8)
    alpha1 = math.exp(2) / (math.exp(2) + 8)
    assert float(salient_scores(G)[0, 1, 1]) == pytest.approx(
        max(alpha0 * 0.5, alpha1 * 1.0), rel=1e-6
    )


def test_scores_are_stable_for_large_activations():
    F = torch.full((1, 4, 8, 8), 500.0)  # exp(500) overflows float32
    F[0, 2, 3, 3] = 800.0
    s = salient_scores(F)
    assert bool(torch.isfinite(s).all())
    assert float(s[0, 3, 3]) == pytest.approx(1.0)


def test_the_feature_map_decides_not_the_image():
    # A feature map with isolated peaks where the "image" would be flat: exactly those
    # positions are selected, in order of their scores.
    F = torch.zeros(1, 8, 40, 40)
    peaks = [(10, 5, 3.0), (30, 30, 2.5), (5, 25, 2.0), (20, 12, 1.5)]
    for i, (y, x, v) in enumerate(peaks):
        F[0, i, y, x] = v
    sel = select_salient(F, SalientConfig(num_patches=4, nms_radius=4, cell=2))
    assert sel.coords[0].tolist() == [[x, y] for y, x, _ in peaks]
    assert int(sel.num_salient[0]) == 4 and int(sel.shortfall[0]) == 0


def test_selected_centres_lie_on_a_textured_square():
    torch.manual_seed(0)
    F = torch.zeros(1, 16, 60, 80)
    F[0, :, 20:40, 30:60] = torch.rand(16, 20, 30) * 3  # texture only inside the square
    sel = select_salient(F, SalientConfig(num_patches=20, nms_radius=1))
    x, y = sel.coords[0, :, 0], sel.coords[0, :, 1]
    assert bool(((x >= 29) & (x <= 60) & (y >= 19) & (y <= 40)).all())


def test_nms_radius_is_respected_and_shortfall_reported():
    torch.manual_seed(1)
    F = torch.rand(2, 32, 48, 64) * 4
    for radius in (1, 2, 4):
        config = SalientConfig(num_patches=60, nms_radius=radius, cell=2)
        sel = select_salient(F, config)
        for b in range(2):
            n = int(sel.num_salient[b])
            c = sel.coords[b, :n]
            d = (c[:, None] - c[None]).abs().amax(-1)
            d.fill_diagonal_(1e9)
            assert float(d.min()) > radius  # no two NMS survivors within the radius
            assert int(sel.shortfall[b]) == 60 - n
        assert sel.coords.shape == (2, 60, 2)
    # radius 4 on this map leaves fewer than 60 survivors: the rest is filled and reported
    assert int(select_salient(F, SalientConfig(num_patches=60, nms_radius=4)).shortfall.max()) > 0


@pytest.mark.parametrize(("height", "width", "radius"), [(120, 160, 4), (60, 80, 1)])
def test_k_patches_at_the_presets_resolutions(height, width, radius):
    F = torch.rand(1, 64, height, width)
    sel = select_salient(F, SalientConfig(num_patches=96, nms_radius=radius))
    assert sel.coords.shape == (1, 96, 2)
    assert int(sel.num_salient[0]) + int(sel.shortfall[0]) == 96
    border = 1
    assert bool((sel.coords >= border).all())
    assert bool(
        (sel.coords[..., 0] <= width - 1 - border).all()
        & (sel.coords[..., 1] <= height - 1 - border).all()
    )


def test_selection_is_deterministic_and_ties_break_by_raster_order():
    F = torch.ones(1, 4, 20, 20)  # every score equal
    a = select_salient(F, SalientConfig(num_patches=10, nms_radius=2))
    b = select_salient(F, SalientConfig(num_patches=10, nms_radius=2))
    assert torch.equal(a.coords, b.coords)
    keys = a.coords[0, :, 1] * 20 + a.coords[0, :, 0]
    assert keys.tolist() == sorted(keys.tolist())


def test_random_and_mixed_selection_are_seeded():
    F = torch.rand(1, 8, 30, 40)
    r1 = select_random((1, 30, 40), 32, torch.Generator().manual_seed(3))
    r2 = select_random((1, 30, 40), 32, torch.Generator().manual_seed(3))
    assert torch.equal(r1.coords, r2.coords)
    m = select_mixed(F, 12, 4, torch.Generator().manual_seed(4), SalientConfig(nms_radius=1))
    assert m.coords.shape == (1, 16, 2) and int(m.num_salient[0]) == 12
    # the salient part comes from the NMS survivors
    pool = select_salient(F, SalientConfig(num_patches=300, nms_radius=1))
    survivors = {tuple(c) for c in pool.coords[0, : int(pool.num_salient[0])].tolist()}
    assert all(tuple(c) in survivors for c in m.coords[0, :12].tolist())
    assert bool(torch.isnan(m.scores[0, 12:]).all())


def _reference_scores(F: torch.Tensor) -> torch.Tensor:
    """Eq. 1-3 in float64 by a log-sum-exp over explicit neighbourhoods."""
    Fp = torch.relu(F.double())
    H, W = Fp.shape[-2:]
    padded = torch.nn.functional.pad(Fp, (1, 1, 1, 1), value=float("-inf"))
    shifts = torch.stack(
        [padded[:, :, dy : dy + H, dx : dx + W] for dy in range(3) for dx in range(3)], 2
    )
    alpha = torch.exp(Fp - torch.logsumexp(shifts, dim=2))
    beta = Fp / (Fp.amax(dim=1, keepdim=True) + 1e-6)
    return (alpha * beta).amax(dim=1)


@pytest.mark.parametrize("peak", [8.0, 60.0, 300.0])
def test_both_ways_of_computing_alpha_match_the_definition(peak):
    """Below ``box_sum_limit`` (float32: 67) α comes from a box sum, above it from a
    log-sum-exp: both equal the float64 definition."""
    torch.manual_seed(0)
    F = torch.randn(2, 6, 11, 13) * 3
    F[1, 4, 5, 6] = peak
    assert (peak <= box_sum_limit(torch.float32)) == (peak < 100)
    torch.testing.assert_close(
        salient_scores(F).double(), _reference_scores(F), rtol=1e-5, atol=1e-7
    )


def _image(height: int, width: int) -> torch.Tensor:
    return torch.zeros(1, 3, height, width, dtype=torch.uint8)


def test_image_edges_marks_a_straight_edge_not_a_corner_nor_a_flat_area():
    image = _image(48, 48)
    image[:, :, 24:, :] = 255  # a horizontal edge across the whole image
    image[:, :, :12, 36:] = 255  # and a bright square whose corner is at (36, 12)
    edges = image_edges(image, stride=4, footprint=3, ratio=10.0)[0]
    assert edges.shape == (12, 12)
    assert bool(edges[6, 2]) and bool(edges[5, 6])  # on the horizontal line
    assert not bool(edges[2, 9])  # the corner of the square: both gradients
    assert not bool(edges[1, 1])  # flat: no gradient at all is no edge
    # a diagonal edge is an edge too: the test does not depend on the axes
    diagonal = _image(48, 48)
    rows, cols = torch.meshgrid(torch.arange(48), torch.arange(48), indexing="ij")
    diagonal[:, :, rows > cols] = 255
    assert bool(image_edges(diagonal, 4, 3, 10.0)[0, 6, 6])


def test_image_edges_ratio_is_the_eigenvalue_ratio():
    # f = 255 (k (x − c)(y − c) + m x) with c the centre of feature pixel (2, 2)'s footprint
    # (image pixels 4..15): central differences are exact for it, Σ gx·gy vanishes over the
    # footprint, and λ_max / λ_min = 1 + n m² / (k² S) with n = 144 pixels and
    # S = Σ (y − c)² = 12 · 143: here 5 by the choice of m
    k, c, n, S = 0.01, 9.5, 144, 12 * 143
    m = math.sqrt(4 * k * k * S / n)
    y, x = torch.meshgrid(
        torch.arange(24, dtype=torch.float64), torch.arange(24, dtype=torch.float64), indexing="ij"
    )
    f = 255 * (k * (x - c) * (y - c) + m * x)
    image = f.expand(1, 3, 24, 24)
    assert not bool(image_edges(image, 4, 3, 5.5)[0, 2, 2])
    assert bool(image_edges(image, 4, 3, 4.5)[0, 2, 2])
    saddle = (255 * k * (x - c) * (y - c)).expand(1, 3, 24, 24)  # λ_max = λ_min
    assert not bool(image_edges(saddle, 4, 3, 1.5)[0, 2, 2])
    with pytest.raises(ValueError):
        image_edges(image, 4, 3, 0.5)


def test_edge_candidates_only_fill_in_after_every_other_survivor():
    F = torch.zeros(1, 4, 20, 20)
    F[0, 0, 5, 5] = 3.0  # the best peak, on an "edge"
    F[0, 1, 5, 14] = 2.0
    F[0, 2, 14, 5] = 1.0
    config = SalientConfig(num_patches=2, nms_radius=2, cell=2)
    assert select_salient(F, config).coords[0].tolist() == [[5, 5], [14, 5]]
    edges = torch.zeros(1, 20, 20, dtype=torch.bool)
    edges[0, 5, 5] = True
    chosen = select_salient(F, config, edges).coords[0].tolist()
    assert chosen == [[14, 5], [5, 14]]
    # asked for every cell, the edge candidate comes back, after every survivor
    every = select_salient(F, SalientConfig(num_patches=100, nms_radius=2, cell=2), edges)
    chosen = every.coords[0].tolist()
    assert chosen[:2] == [[14, 5], [5, 14]]
    assert chosen.index([5, 5]) >= int(every.num_salient[0])
    with pytest.raises(ValueError, match="must match"):
        select_salient(F, config, edges[:, :10])
