"""Correlation of patch features with the neighbourhoods of their reprojections.

For an edge (patch k of frame i seen in frame j), every pixel p of the patch, reprojected
to ``x_p`` in frame j, is correlated with frame j's matching features at ``x_p + (u, v)``
for the integer offsets u, v ∈ [-r, r] (bilinear interpolation), at each pyramid level.
Lookups outside the feature map read zeros: each level is stored with a border of zeros
one pixel wide, and every lookup outside the map is clamped onto that border.

Bilinear interpolation is linear, so the (2r+1)² correlations of a pixel are bilinear
combinations of its dot products with the (2r+2)² integer-grid features around
``floor(x_p)``: those are computed (a gather and a dot product), then combined.

At inference most edges of one update were also in the previous one, and most of them
still read the same integer-grid region (a pose or depth step moves a reprojection by a
fraction of a pixel): a :class:`RegionCache` keeps each edge's dot products from one call
to the next, so that only edges whose region moved are gathered and multiplied again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from salientvo.nn.config import CorrLevelCoords
from salientvo.nn.pool import avg_pool2d

#: edges processed at once (bounds the memory of the gathered features)
EDGE_CHUNK = 2048


#: width (pixels) of the zero border around each stored pyramid level
ZERO_BORDER = 1


def feature_pyramid(fmap: torch.Tensor, levels: tuple[int, ...]) -> list[torch.Tensor]:
    """Average-pooled copies of the 1/4-resolution map (N, C, H, W) for each factor s, stored
    channels-last with a zero border, (N, H/s + 2, W/s + 2, C) contiguous, so that gathering
    a pixel's feature vector reads one contiguous row (the correlation is bound by these
    gathers) and a lookup outside the map reads the border."""
    pooled = [fmap if s == 1 else avg_pool2d(fmap, s, stride=s) for s in levels]
    b = ZERO_BORDER
    return [F.pad(p.permute(0, 2, 3, 1), (0, 0, b, b, b, b)).contiguous() for p in pooled]


def _flat_index(level: torch.Tensor, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Flat index y·W + x into a stored level (zero border included) of the map pixels
    (x, y); pixels outside the map are clamped onto the zero border."""
    _, H, W, _ = level.shape
    b = ZERO_BORDER
    return (y + b).clamp(0, H - 1) * W + (x + b).clamp(0, W - 1)


def _gather(level: torch.Tensor, target: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Feature vectors (…, C) of the stored pixels ``index`` (E, …) of frames ``target``."""
    N, H, W, C = level.shape
    flat_index = target.reshape(-1, *([1] * (index.ndim - 1))) * (H * W) + index
    rows = level.reshape(N * H * W, C).index_select(0, flat_index.reshape(-1))
    return rows.reshape(*index.shape, C)


def patch_features(
    fmap: torch.Tensor, frame: torch.Tensor, centres: torch.Tensor, radius: int
) -> torch.Tensor:
    """Features (M, C, P, P) of the patches with integer centres (M, 2) (x, y) in frames (M,)."""
    N, C, H, W = fmap.shape
    r = torch.arange(-radius, radius + 1, device=fmap.device)
    x = centres[:, 0].round().long()[:, None, None] + r[None, None, :]
    y = centres[:, 1].round().long()[:, None, None] + r[None, :, None]
    if bool((x.min() < 0) | (y.min() < 0) | (x.max() >= W) | (y.max() >= H)):
        raise ValueError("patch centres too close to the border of the feature map")
    flat = fmap.reshape(N, C, H * W).permute(0, 2, 1)  # (N, HW, C)
    picked = flat[frame[:, None, None], y * W + x]  # (M, P, P, C)
    return picked.permute(0, 3, 1, 2).contiguous()


#: the region sizes edges are grouped by, as bounds of the spread of their pixels: exact
#: for the small spreads of most edges, coarser beyond
SPREAD_BUCKETS = (0, 1, 2, 3, 4, 6, 8, 12, 16)


@dataclass(frozen=True)
class _CachedRegions:
    keys: torch.Tensor  # (n,) edge keys
    lo: torch.Tensor  # (n, 2) each region's origin (its patch pixels' minimum)
    dots: torch.Tensor  # (n, K, S²) integer-grid dot products over the region


@dataclass(frozen=True)
class _SortedRegions:
    regions: _CachedRegions
    sorted_keys: torch.Tensor  # (n,) the keys in increasing order
    rows: torch.Tensor  # (n,) the row of ``regions`` each sorted key names


class RegionCache:
    """The integer-grid dot products of the regions that edges were last correlated in,
    kept from one :func:`correlate` call to the next (inference only: they carry no
    gradient).

    Edges are named by caller-given int64 keys, one per edge, that must stand for the same
    patch features and target frame features for as long as an entry with that key is
    kept: the caller discards the entries of a frame whose features it replaces
    (:meth:`discard`; those of a frame it drops cannot be asked for until it comes
    again). At the next call an edge with the same key, level, region size and origin
    reuses its dot products (the same numbers the gather and product would give); every
    other edge computes them. A call keeps only its own edges' entries.
    """

    def __init__(self) -> None:
        self._entries: dict[tuple[int, int], _SortedRegions] = {}
        self._next: dict[tuple[int, int], list[_CachedRegions]] | None = None
        #: edges (summed over levels) whose dot products were reused / computed, all calls
        self.reused = 0
        self.computed = 0

    def discard(self, stale: Callable[[torch.Tensor], torch.Tensor]) -> None:
        """Drop the entries whose keys ``stale`` (keys (n,) → (n,) bool) marks."""
        for name, entry in list(self._entries.items()):
            old = entry.regions
            drop = stale(old.keys)
            if bool(drop.any()):
                keep = ~drop
                kept = _CachedRegions(old.keys[keep], old.lo[keep], old.dots[keep])
                self._entries[name] = _sorted(kept)

    def _begin(self) -> None:
        self._next = {}

    def _commit(self) -> None:
        assert self._next is not None
        entries = {}
        for name, parts in self._next.items():
            if len(parts) == 1:
                regions = parts[0]
            else:
                regions = _CachedRegions(
                    torch.cat([part.keys for part in parts]),
                    torch.cat([part.lo for part in parts]),
                    torch.cat([part.dots for part in parts]),
                )
            entries[name] = _sorted(regions)
        self._entries = entries
        self._next = None

    def _dots(
        self,
        name: tuple[int, int],
        keys: torch.Tensor,
        lo: torch.Tensor,
        compute: Callable[[torch.Tensor], torch.Tensor],
    ) -> torch.Tensor:
        """The dot products (E, K, S²) of E edges of one level and region size ``name``:
        reused where the previous call had the edge's key with the same origin, else
        ``compute(mask)`` for the edges of ``mask``."""
        assert self._next is not None
        E = keys.shape[0]
        hit = torch.zeros(E, dtype=torch.bool, device=keys.device)
        entry = self._entries.get(name)
        if entry is not None and entry.sorted_keys.numel():
            n = entry.sorted_keys.numel()
            at = torch.searchsorted(entry.sorted_keys, keys).clamp(max=n - 1)
            row = entry.rows[at]
            old = entry.regions
            hit = (old.keys[row] == keys) & (old.lo[row] == lo).all(dim=1)
        n_hit = int(hit.sum())
        if E and n_hit == E:
            dots = old.dots[row]
        else:
            fresh = compute(~hit)
            if n_hit == 0:
                dots = fresh
            else:
                dots = fresh.new_empty(E, *fresh.shape[1:])
                dots[~hit] = fresh
                dots[hit] = old.dots[row[hit]].to(fresh.dtype)
        self.reused += n_hit
        self.computed += E - n_hit
        self._next.setdefault(name, []).append(_CachedRegions(keys, lo, dots))
        return dots


def _sorted(regions: _CachedRegions) -> _SortedRegions:
    order = torch.argsort(regions.keys)
    return _SortedRegions(regions, regions.keys[order], order)


def _bilinear_window(dots: torch.Tensor, frac: torch.Tensor, radius: int) -> torch.Tensor:
    """(…, G, G) integer-grid dot products → (…, (2r+1)²) bilinear correlations."""
    frac = frac.to(dots.dtype)  # lerp's weight: the dots' dtype (lower under autocast)
    fx = frac[..., 0, None, None]
    fy = frac[..., 1, None, None]
    # corr[v, u] at x + (u, v): interpolate between columns u, u+1, then rows v, v+1.
    cols = torch.lerp(dots[..., :-1], dots[..., 1:], fx)
    return torch.lerp(cols[..., :-1, :], cols[..., 1:, :], fy).flatten(-2)


def _level_correlation(
    fmap: torch.Tensor,
    feats: torch.Tensor,
    target: torch.Tensor,
    coords: torch.Tensor,
    radius: int,
    cache: RegionCache | None = None,
    keys: torch.Tensor | None = None,
    level: int = 0,
) -> torch.Tensor:
    """One level: feats (E, K, C), coords (E, K, 2) in this level's pixels → (E, K, (2r+1)²).

    The K pixels of a patch reproject close together, so their (2r+2)² integer grids lie in
    one shared S×S region around the patch: its features are gathered once per edge, dotted
    with the K pixel features in one batched matrix product, and each pixel's grid is then
    read out of the product. S = 2r+2 + the spread of the patch's pixels (the largest
    difference of their integer coordinates), rounded up to one of ``SPREAD_BUCKETS``, so
    edges are grouped by it. Where a region would hold more pixels than the K grids
    together (S² > K·(2r+2)²), the edge is computed pixel by pixel. With a ``cache``
    (and the edges' ``keys``), the regions' dot products are reused where they can be.
    """
    E, K, _ = coords.shape
    G = 2 * radius + 2
    base = torch.floor(coords)
    ibase = base.long()
    # Floor is monotonic: the floor of the extremes (float reductions are the fast ones).
    lo = torch.floor(coords.amin(dim=1)).long()  # (E, 2)
    spread = (torch.floor(coords.amax(dim=1)).long() - lo).amax(dim=1)
    region_limit = math.isqrt(K * G * G) - G
    bounds = [b for b in SPREAD_BUCKETS if b <= region_limit]
    bucket = torch.bucketize(spread, torch.tensor(bounds, device=coords.device))
    order = torch.argsort(bucket, stable=True)
    counts = torch.bincount(bucket, minlength=len(bounds) + 1).tolist()
    out = coords.new_empty(E, K, (2 * radius + 1) ** 2)
    start = 0
    for i, count in enumerate(counts):
        if count == 0:
            continue
        group = order[start : start + count]
        start += count
        if i < len(bounds):
            S = G + bounds[i]
            f, t, g_lo = feats[group], target[group], lo[group]
            if cache is None or keys is None:
                dots = _region_dots(fmap, f, t, g_lo, radius, S)
            else:
                dots = cache._dots(
                    (level, S),
                    keys[group],
                    g_lo,
                    lambda m, f=f, t=t, g_lo=g_lo, S=S: _region_dots(
                        fmap, f[m], t[m], g_lo[m], radius, S
                    ),
                )
            result = _region_window(dots, coords[group] - base[group], ibase[group], g_lo, radius)
        else:
            result = _pixelwise_correlation(
                fmap, feats[group], target[group], coords[group], radius
            )
        out[group] = result.to(out.dtype)
    return out


def _region_dots(
    fmap: torch.Tensor,
    feats: torch.Tensor,
    target: torch.Tensor,
    lo: torch.Tensor,
    radius: int,
    S: int,
) -> torch.Tensor:
    """Dot products (E, K, S²) of the edges' K pixel features (E, K, C) with the S×S
    region of their target frames whose top-left is ``lo`` (E, 2) - radius."""
    E = feats.shape[0]
    offs = torch.arange(S, device=lo.device)
    rx = (lo[:, 0, None] - radius + offs)[:, None, :]  # (E, 1, S) the region's columns
    ry = (lo[:, 1, None] - radius + offs)[:, :, None]  # (E, S, 1) and rows
    region = _gather(fmap, target, _flat_index(fmap, rx, ry).reshape(E, S * S))  # (E, S², C)
    if E == 1:
        # A batch of one takes another kernel, whose sums may differ in the last bit: two
        # copies keep every edge's products the same whichever edges it is computed with
        # (which the region cache relies on).
        return torch.bmm(feats.expand(2, -1, -1), region.expand(2, -1, -1).transpose(1, 2))[:1]
    return torch.bmm(feats, region.transpose(1, 2))


def _region_window(
    dots: torch.Tensor,
    frac: torch.Tensor,
    ibase: torch.Tensor,
    lo: torch.Tensor,
    radius: int,
) -> torch.Tensor:
    """Each pixel's (2r+1)² bilinear correlations out of its region's dot products (E, K,
    S²): the pixel's integer coordinates ``ibase`` (E, K, 2) lie within the region whose
    origin is ``lo`` (E, 2); ``frac`` (E, K, 2) their fractional parts."""
    E, K, S2 = dots.shape
    S = math.isqrt(S2)
    G = 2 * radius + 2
    # Each pixel's grid inside the region: its start (grid start - region start, in
    # [0, spread]) plus the grid's offsets.
    local = ibase - lo[:, None, :]  # (E, K, 2)
    start = local[..., 1] * S + local[..., 0]  # (E, K)
    g = torch.arange(G, device=ibase.device)
    grid = (g[:, None] * S + g[None, :]).reshape(-1)  # (G²,)
    cell = start[..., None] + grid
    picked = torch.gather(dots, 2, cell.reshape(E, K, G * G)).reshape(E, K, G, G)
    return _bilinear_window(picked, frac, radius)


def _pixelwise_correlation(
    fmap: torch.Tensor, feats: torch.Tensor, target: torch.Tensor, coords: torch.Tensor, radius: int
) -> torch.Tensor:
    """The same correlation, each pixel's (2r+2)² grid gathered on its own (slower)."""
    E, K, _ = coords.shape
    G = 2 * radius + 2
    base = torch.floor(coords)
    offs = torch.arange(-radius, radius + 2, device=coords.device)
    gx = base[..., 0].long()[..., None, None] + offs[None, None, None, :]
    gy = base[..., 1].long()[..., None, None] + offs[None, None, :, None]
    index = _flat_index(fmap, gx, gy).reshape(E * K, G * G)
    grid = _gather(fmap, target.repeat_interleave(K), index)  # (E·K, G², C)
    dots = torch.bmm(grid, feats.reshape(E * K, -1, 1)).reshape(E, K, G, G)
    return _bilinear_window(dots, coords - base, radius)


def level_coordinates(xy: torch.Tensor, factor: int, rule: CorrLevelCoords) -> torch.Tensor:
    """Level-0 (1/4-grid) coordinates → coordinates on the level pooled by ``factor``.

    ``CENTRED``: level-s pixel i averages level-0 pixels s·i … s·i + s - 1, whose centre is
    s·i + (s-1)/2, so x maps to (x - (s-1)/2) / s. ``SCALED``: x / s (DPVO's lookup).
    """
    if rule == CorrLevelCoords.SCALED:
        return xy / factor
    return (xy - (factor - 1) / 2.0) / factor


def correlate(
    pyramid: list[torch.Tensor],
    levels: tuple[int, ...],
    patch_feats: torch.Tensor,
    patch: torch.Tensor,
    target: torch.Tensor,
    coords: torch.Tensor,
    radius: int,
    level_coords: CorrLevelCoords = CorrLevelCoords.CENTRED,
    cache: RegionCache | None = None,
    keys: torch.Tensor | None = None,
) -> torch.Tensor:
    """Correlation features (E, L · P² · (2r+1)²) of E edges, ordered (level, patch row,
    patch column, window row = y offset, window column = x offset), the last fastest.

    Args:
        pyramid: per level (N, H_l + 2, W_l + 2, C) matching features of all frames, with
            their zero border (from :func:`feature_pyramid`).
        patch_feats: (M, C, P, P) features of the patches.
        patch, target: (E,) the patch and the target frame of each edge.
        coords: (E, P, P, 2) reprojected patch pixels in level-0 (1/4 resolution) pixels.
        level_coords: how those become coordinates on a pooled level
            (:func:`level_coordinates`).
        cache, keys: a :class:`RegionCache` and the edges' keys (E,) int64 in it: the
            regions' dot products are reused from the cache's previous call where they can
            be (the result is the same); inference only.
    """
    if cache is not None and torch.is_grad_enabled():
        raise ValueError("the correlation's region cache is for inference (no gradient)")
    E = patch.shape[0]
    M, C, P, _ = patch_feats.shape
    feats_all = patch_feats.reshape(M, C, P * P).permute(0, 2, 1)  # (M, P², C)
    use_cache = cache is not None and keys is not None
    if use_cache:
        cache._begin()
    out = []
    for start in range(0, E, EDGE_CHUNK):
        sl = slice(start, min(start + EDGE_CHUNK, E))
        feats = feats_all[patch[sl]]
        xy = coords[sl].reshape(-1, P * P, 2)
        chunk_keys = keys[sl] if use_cache else None
        per_level = []
        for level, (fmap, s) in enumerate(zip(pyramid, levels, strict=True)):
            xy_s = level_coordinates(xy, s, level_coords)
            per_level.append(
                _level_correlation(fmap, feats, target[sl], xy_s, radius, cache, chunk_keys, level)
            )
        out.append(torch.stack(per_level, dim=1).reshape(sl.stop - sl.start, -1))
    if use_cache:
        cache._commit()
    if not out:
        window = (2 * radius + 1) ** 2
        return patch_feats.new_zeros(0, len(levels) * P * P * window)
    return torch.cat(out, dim=0)
