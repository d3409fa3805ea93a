"""Correlation of patch features with the neighbourhoods of their reprojections.

For an edge (patch k of frame i seen in frame j), every pixel p of the patch, reprojected
to ``x_p`` in frame j, is correlated with frame j's matching features at ``x_p + (u, v)``
for the integer offsets u, v ∈ [-r, r] (bilinear interpolation), at each pyramid level.
Lookups outside the feature map read zeros.

Bilinear interpolation is linear, so the (2r+1)² correlations of a pixel are bilinear
combinations of its dot products with the (2r+2)² integer-grid features around
``floor(x_p)``: those are computed (a gather and a dot product), then combined.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

#: edges processed at once (bounds the memory of the gathered features)
EDGE_CHUNK = 1024


def feature_pyramid(fmap: torch.Tensor, levels: tuple[int, ...]) -> list[torch.Tensor]:
    """Average-pooled copies of the 1/4-resolution map (N, C, H, W) for each factor s, stored
    channels-last, (N, H/s, W/s, C) contiguous, so that gathering a pixel's feature vector
    reads one contiguous row (the correlation is bound by these gathers)."""
    pooled = [fmap if s == 1 else F.avg_pool2d(fmap, s, stride=s) for s in levels]
    return [p.permute(0, 2, 3, 1).contiguous() for p in pooled]


def _gather(level: torch.Tensor, target: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Feature vectors (…, C) of the pixels ``index`` (E, …), flat y·W + x, of frames ``target``."""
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


#: extra margin (pixels) of the shared region for the spread of a patch's reprojected pixels
REGION_SLACK = 2


def _bilinear_window(dots: torch.Tensor, frac: torch.Tensor, radius: int) -> torch.Tensor:
    """(…, G, G) integer-grid dot products → (…, (2r+1)²) bilinear correlations."""
    fx = frac[..., 0, None, None]
    fy = frac[..., 1, None, None]
    # corr[v, u] at x + (u, v): interpolate between columns u, u+1, then rows v, v+1.
    cols = dots[..., :-1] + fx * (dots[..., 1:] - dots[..., :-1])
    return (cols[..., :-1, :] + fy * (cols[..., 1:, :] - cols[..., :-1, :])).flatten(-2)


def _level_correlation(
    fmap: torch.Tensor, feats: torch.Tensor, target: torch.Tensor, coords: torch.Tensor, radius: int
) -> torch.Tensor:
    """One level: feats (E, K, C), coords (E, K, 2) in this level's pixels → (E, K, (2r+1)²).

    The K pixels of a patch reproject close together, so their (2r+2)² integer grids lie in
    one shared S×S region around the patch: its features are gathered once per edge, dotted
    with the K pixel features in one batched matrix product, and each pixel's grid is then
    read out of the product. Edges whose pixels spread wider than the region are computed
    pixel by pixel.
    """
    _, H, W, _ = fmap.shape
    E, K, _ = coords.shape
    G = 2 * radius + 2
    base = torch.floor(coords)
    frac = coords - base
    ibase = base.long()
    lo = ibase.amin(dim=1)  # (E, 2)
    spread = (ibase.amax(dim=1) - lo).amax(dim=1)
    S = G + int(min(int(spread.max()) if E else 0, 2 * REGION_SLACK))
    fits = spread <= S - G
    origin = lo - radius  # region's top-left (x, y)
    offs = torch.arange(S, device=coords.device)
    rx = origin[:, 0, None, None] + offs[None, None, :]  # (E, 1, S)
    ry = origin[:, 1, None, None] + offs[None, :, None]  # (E, S, 1)
    inside = ((rx >= 0) & (rx < W) & (ry >= 0) & (ry < H)).reshape(E, S * S)
    index = (ry.clamp(0, H - 1) * W + rx.clamp(0, W - 1)).reshape(E, S * S)
    region = _gather(fmap, target, index)  # (E, S², C); outside the map: clamped, masked below
    dots = torch.bmm(feats, region.transpose(1, 2)) * inside[:, None, :]  # (E, K, S²)
    # Each pixel's grid inside the region.
    local = (ibase - lo[:, None, :]).clamp(0, S - G)  # (E, K, 2): grid start - region start
    g = torch.arange(G, device=coords.device)
    cell = (local[..., 1, None, None] + g[None, None, :, None]) * S + (
        local[..., 0, None, None] + g[None, None, None, :]
    )
    picked = torch.gather(dots, 2, cell.reshape(E, K, G * G)).reshape(E, K, G, G)
    out = _bilinear_window(picked, frac, radius)
    if not bool(fits.all()):
        wide = torch.nonzero(~fits).flatten()
        out[wide] = _pixelwise_correlation(fmap, feats[wide], target[wide], coords[wide], radius)
    return out


def _pixelwise_correlation(
    fmap: torch.Tensor, feats: torch.Tensor, target: torch.Tensor, coords: torch.Tensor, radius: int
) -> torch.Tensor:
    """The same correlation, each pixel's (2r+2)² grid gathered on its own (slower)."""
    _, H, W, _ = fmap.shape
    E, K, _ = coords.shape
    G = 2 * radius + 2
    base = torch.floor(coords)
    offs = torch.arange(-radius, radius + 2, device=coords.device)
    gx = base[..., 0].long()[..., None, None] + offs[None, None, None, :]
    gy = base[..., 1].long()[..., None, None] + offs[None, None, :, None]
    inside = (gx >= 0) & (gx < W) & (gy >= 0) & (gy < H)
    index = (gy.clamp(0, H - 1) * W + gx.clamp(0, W - 1)).reshape(E, K, G * G)
    grid = _gather(fmap, target, index)  # (E, K, G², C)
    dots = (grid * feats[:, :, None, :]).sum(-1).reshape(E, K, G, G) * inside
    return _bilinear_window(dots, coords - base, radius)


def correlate(
    pyramid: list[torch.Tensor],
    levels: tuple[int, ...],
    patch_feats: torch.Tensor,
    patch: torch.Tensor,
    target: torch.Tensor,
    coords: torch.Tensor,
    radius: int,
) -> torch.Tensor:
    """Correlation features (E, L · P² · (2r+1)²) of E edges.

    Args:
        pyramid: per level (N, H_l, W_l, C) matching features of all frames (from
            :func:`feature_pyramid`).
        patch_feats: (M, C, P, P) features of the patches.
        patch, target: (E,) the patch and the target frame of each edge.
        coords: (E, P, P, 2) reprojected patch pixels in level-0 (1/4 resolution) pixels.
    """
    E = patch.shape[0]
    M, C, P, _ = patch_feats.shape
    feats_all = patch_feats.reshape(M, C, P * P).permute(0, 2, 1)  # (M, P², C)
    out = []
    for start in range(0, E, EDGE_CHUNK):
        sl = slice(start, min(start + EDGE_CHUNK, E))
        feats = feats_all[patch[sl]]
        xy = coords[sl].reshape(-1, P * P, 2)
        per_level = []
        for fmap, s in zip(pyramid, levels, strict=True):
            # Level-s pixel i covers level-0 pixels s·i … s·i + s - 1 (centre s·i + (s-1)/2).
            xy_s = (xy - (s - 1) / 2.0) / s
            per_level.append(_level_correlation(fmap, feats, target[sl], xy_s, radius))
        out.append(torch.stack(per_level, dim=1).reshape(sl.stop - sl.start, -1))
    if not out:
        window = (2 * radius + 1) ** 2
        return patch_feats.new_zeros(0, len(levels) * P * P * window)
    return torch.cat(out, dim=0)
