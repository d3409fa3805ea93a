import pytest
import torch
import torch.nn.functional as F

from salientvo.nn import correlation as C


def reference(fmaps, levels, pf, patch, target, coords, radius):
    """Brute force with grid_sample (zeros outside), one lookup at a time."""
    out = []
    P = pf.shape[-1]
    for e in range(len(patch)):
        per_level = []
        for fmap, s in zip(fmaps, levels, strict=True):
            H, W = fmap.shape[-2:]
            vals = []
            for py in range(P):
                for px in range(P):
                    f = pf[patch[e], :, py, px]
                    x, y = (coords[e, py, px] - (s - 1) / 2) / s
                    for v in range(-radius, radius + 1):
                        for u in range(-radius, radius + 1):
                            gx = 2 * (x + u + 0.5) / W - 1
                            gy = 2 * (y + v + 0.5) / H - 1
                            grid = torch.tensor([[[[gx, gy]]]], dtype=fmap.dtype)
                            g = F.grid_sample(
                                fmap[target[e] : target[e] + 1], grid, align_corners=False
                            )
                            vals.append((g[0, :, 0, 0] * f).sum())
            per_level.append(torch.stack(vals))
        out.append(torch.cat(per_level))
    return torch.stack(out)


def test_correlation_equals_brute_force_including_out_of_image_lookups():
    torch.manual_seed(0)
    N, Cc, H, W = 3, 8, 16, 20
    fmap = torch.randn(N, Cc, H, W, dtype=torch.float64)
    levels = (1, 4)
    pyramid = C.feature_pyramid(fmap, levels)
    nchw = [fmap, F.avg_pool2d(fmap, 4, stride=4)]
    centres = torch.tensor([[3.0, 4.0], [10.0, 8.0], [18.0, 14.0]])
    pf = C.patch_features(fmap, torch.tensor([0, 1, 2]), centres, 1)
    patch = torch.tensor([0, 1, 2, 0, 2])
    target = torch.tensor([1, 2, 0, 2, 1])
    off = torch.stack(
        torch.meshgrid(torch.arange(-1.0, 2), torch.arange(-1.0, 2), indexing="xy"), -1
    )
    shift = torch.tensor([[0.3, -0.7], [2.25, 1.5], [-1.6, 0.1], [-3.2, -3.9], [1.0, 2.0]])
    coords = (centres[patch][:, None, None] + off[None] + shift[:, None, None]).to(torch.float64)
    coords[4] = coords[4] * 1.8 - 5  # a stretched patch: the pixel-by-pixel path
    got = C.correlate(pyramid, levels, pf, patch, target, coords, radius=3)
    want = reference(nchw, levels, pf, patch, target, coords, 3)
    assert got.shape == (5, 2 * 9 * 49)
    torch.testing.assert_close(got, want, atol=1e-10, rtol=1e-10)


def test_patch_features_are_read_at_the_centres():
    fmap = torch.arange(2 * 3 * 6 * 7, dtype=torch.float32).reshape(2, 3, 6, 7)
    pf = C.patch_features(fmap, torch.tensor([1]), torch.tensor([[2.0, 3.0]]), 1)
    assert torch.equal(pf[0], fmap[1, :, 2:5, 1:4])


def test_correlation_equals_brute_force_for_every_spread_of_the_patch_pixels():
    """Edges are grouped by how far their pixels spread (region size): exact regions for
    spreads 0 … 4, rounded-up regions for 5 … 16, pixel by pixel beyond (20): all match the
    brute force."""
    torch.manual_seed(1)
    fmap = torch.randn(2, 4, 24, 24, dtype=torch.float64)
    levels = (1,)
    pyramid = C.feature_pyramid(fmap, levels)
    centre = torch.tensor([[11.0, 12.0]])
    pf = C.patch_features(fmap, torch.tensor([0]), centre, 1)
    off = torch.stack(
        torch.meshgrid(torch.arange(-1.0, 2), torch.arange(-1.0, 2), indexing="xy"), -1
    )
    stretch = torch.tensor(
        [0.0, 0.4, 0.9, 1.4, 1.9, 2.4, 3.0, 3.4, 5.9, 8.0, 10.0], dtype=torch.float64
    )
    coords = centre.double()[:, None, None] + 0.3 + stretch[:, None, None, None] * off[None]
    base = torch.floor(coords).long().reshape(len(stretch), -1, 2)
    spreads = (base.amax(1) - base.amin(1)).amax(1)
    assert spreads.tolist() == [0, 1, 2, 3, 4, 5, 6, 7, 12, 16, 20]
    patch = torch.zeros(len(stretch), dtype=torch.long)
    target = torch.ones(len(stretch), dtype=torch.long)
    got = C.correlate(pyramid, levels, pf, patch, target, coords, radius=3)
    want = reference([fmap], levels, pf, patch, target, coords, 3)
    torch.testing.assert_close(got, want, atol=1e-10, rtol=1e-10)
    # Far outside the map (and partly outside: the region straddles the border).
    far = C.correlate(pyramid, levels, pf, patch[:2], target[:2], coords[:2] + 40.0, radius=3)
    assert torch.equal(far, torch.zeros_like(far))
    edge = coords[:1] + torch.tensor([12.0, -12.0], dtype=torch.float64)
    got = C.correlate(pyramid, levels, pf, patch[:1], target[:1], edge, radius=3)
    want = reference([fmap], levels, pf, patch[:1], target[:1], edge, 3)
    torch.testing.assert_close(got, want, atol=1e-10, rtol=1e-10)
    assert bool((want == 0).any()) and bool((want != 0).any())


def _cache_case(seed: int):
    torch.manual_seed(seed)
    fmap = torch.randn(3, 8, 24, 28)
    levels = (1, 4)
    pyramid = C.feature_pyramid(fmap, levels)
    centres = torch.tensor([[5.0, 6.0], [12.0, 9.0], [20.0, 16.0], [8.0, 18.0]])
    pf = C.patch_features(fmap, torch.tensor([0, 1, 2, 0]), centres, 1)
    off = torch.stack(
        torch.meshgrid(torch.arange(-1.0, 2), torch.arange(-1.0, 2), indexing="xy"), -1
    )
    return pyramid, levels, pf, centres, off


def test_region_cache_gives_the_same_correlation_and_reuses_unmoved_regions():
    pyramid, levels, pf, centres, off = _cache_case(1)
    patch = torch.tensor([0, 1, 2, 3, 0, 1])
    target = torch.tensor([1, 2, 0, 1, 2, 0])
    keys = torch.tensor([10, 11, 12, 13, 14, 15])
    shift = torch.tensor(
        [[0.3, -0.7], [2.25, 1.5], [-1.6, 0.1], [0.5, 0.5], [1.2, -2.1], [0.1, 0.2]]
    )
    coords = centres[patch][:, None, None] + off[None] + shift[:, None, None]
    cache = C.RegionCache()
    with torch.no_grad():
        first = C.correlate(pyramid, levels, pf, patch, target, coords, 3, cache=cache, keys=keys)
        assert torch.equal(first, C.correlate(pyramid, levels, pf, patch, target, coords, 3))
        assert (cache.reused, cache.computed) == (0, 12)
        # Next call: edge 10 moves within its pixel (reused), 11 moves by 2 pixels
        # (recomputed), 12 is gone, 16 is new; the others stay where they were.
        moved = coords.clone()
        moved[0] += 0.05
        moved[1] += 2.0
        keep = torch.tensor([0, 1, 3, 4, 5, 2])
        patch2, target2 = patch[keep], target[keep]
        keys2 = torch.tensor([10, 11, 13, 14, 15, 16])
        target2[-1] = 1  # the new edge: patch 2 into frame 1
        coords2 = moved[keep]
        second = C.correlate(
            pyramid, levels, pf, patch2, target2, coords2, 3, cache=cache, keys=keys2
        )
        plain = C.correlate(pyramid, levels, pf, patch2, target2, coords2, 3)
    assert torch.equal(second, plain)
    # Reused: edges 10, 13, 14 and 15 at both levels; computed: 11 and 16 at both.
    assert (cache.reused, cache.computed) == (8, 12 + 4)


def test_region_cache_discards_marked_keys_and_refuses_gradients():
    pyramid, levels, pf, centres, off = _cache_case(2)
    patch, target = torch.tensor([0, 1]), torch.tensor([1, 2])
    keys = torch.tensor([7, 8])
    coords = centres[patch][:, None, None] + off[None]
    cache = C.RegionCache()
    with torch.no_grad():
        C.correlate(pyramid, levels, pf, patch, target, coords, 3, cache=cache, keys=keys)
        cache.discard(lambda k: k == 7)
        C.correlate(pyramid, levels, pf, patch, target, coords, 3, cache=cache, keys=keys)
    assert (cache.reused, cache.computed) == (2, 6)  # edge 8's two levels reused
    with pytest.raises(ValueError, match="inference"):
        C.correlate(pyramid, levels, pf, patch, target, coords, 3, cache=cache, keys=keys)
