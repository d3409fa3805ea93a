"""How precisely the network corrects flow on the pre-training's own data: homography
samples of the photos, against the flow gate's rendered pairs.

    python experiments/homography_floor.py WEIGHTS [WEIGHTS ...] [--photos DIR]
        [--samples 12] [--offsets 0 0.5 1 2 4] [--iterations 8] [--clean] [--adjacent]
        [--peak]

For each weights file, ``--samples`` homography samples (the `long-flow-near` recipe's
homography settings, seeded apart from any training run: the data generator's seed is
``SEED``), patches selected as its flow sub-stage selects them, edges between every
ordered frame pair. Each edge starts at its true position (every patch pixel under the
homography) displaced by ``offset`` feature pixels in a random direction and runs
``--iterations`` updates, δ applied and the hidden state carried, no gradient. Printed: the
median distance of the patch centre to its truth after each update, over the edges visible
in both frames, per offset (the table of benchmarks/flow_correction.py). ``--clean`` turns
the appearance changes, blur and occluders off (geometry alone); ``--adjacent`` keeps the
edges between neighbouring frames alone (the smallest warps of a sample); ``--peak`` takes
δ from the correlation's own peak (the finest level, parabola-refined) instead of the update
operator: how precisely the matching features alone locate the match.

If the network is as far off here as on rendered pairs (0.11-0.13 after 3 updates from 0
px), its floor is what it learnt, not a gap between the photos' planar warps and 3D scenes.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from recipes import LONG_FLOW_NEAR_RECIPE
from salientvo.data.homography import HomographyDataset
from salientvo.nn.correlation import correlate
from salientvo.nn.encoder import normalise_images
from salientvo.nn.network import load_weights
from salientvo.nn.structure import PIXEL_MAX
from salientvo.train.pretrain import flow_edges
from salientvo.train.unroll import select_patches

#: the data generator's seed (the training runs use their own seeds, 0 and 1)
SEED = 9173


def correlation_peak(corr: torch.Tensor, pixels: int, radius: int) -> torch.Tensor:
    """δ (E, 2) from the correlation alone: the peak of the finest level's window summed
    over the patch's pixels (they move together), refined by a parabola through it and its
    two neighbours along each axis (where both lie in the window)."""
    W = 2 * radius + 1
    window = corr[:, : pixels * W * W].reshape(-1, pixels, W, W).sum(1)  # (E, W, W): [y, x]
    flat = window.flatten(1).argmax(1)
    iy, ix = flat // W, flat % W
    E = window.shape[0]
    rows = torch.arange(E)

    def refine(at: torch.Tensor, values: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        inside = (at > 0) & (at < W - 1)
        lo, mid, hi = (
            values(at.clamp(1, W - 2) - 1),
            values(at.clamp(1, W - 2)),
            values(at.clamp(1, W - 2) + 1),
        )
        curve = lo - 2 * mid + hi
        step = torch.where(curve < 0, 0.5 * (lo - hi) / curve.clamp(max=-1e-12), 0.0)
        return torch.where(inside, step.clamp(-0.5, 0.5), 0.0)

    dx = refine(ix, lambda x: window[rows, iy, x])
    dy = refine(iy, lambda y: window[rows, y, ix])
    return torch.stack([ix - radius + dx, iy - radius + dy], 1).to(corr.dtype)


@torch.no_grad()
def sample_errors(
    model, sample, config, offsets, iterations, generator, adjacent: bool, peak: bool
) -> list[list[np.ndarray]]:
    """Per offset, per update: the centre errors (feature px) of the visible edges (of
    neighbouring frames only, if ``adjacent``); δ from the update operator, or from
    :func:`correlation_peak` if ``peak``."""
    images = sample.images * PIXEL_MAX
    fmap = model.fnet(normalise_images(images, model.config.input_range))
    cmap = model.inet(normalise_images(images))
    selection = select_patches(
        fmap, config.num_salient, config.num_random, config.nms_radius,
        model.config.patch_radius, generator,
    )  # fmt: skip
    setup = flow_edges(model, sample, fmap, cmap, selection.coords)
    net = model.config
    E = setup.true_centre.shape[0]
    P = net.patch_size
    centre = (P * P) // 2
    keep = setup.visible
    if adjacent:
        keep = keep & ((setup.edges.source - setup.edges.target).abs() == 1)
    out_errors = []
    for offset in offsets:
        angle = torch.rand(E, generator=generator) * (2 * torch.pi)
        shift = torch.stack([angle.cos(), angle.sin()], 1) * offset
        coords = (setup.true_coords + shift[:, None, :]).reshape(E, P, P, 2)
        hidden = torch.zeros(E, net.context_dim)
        per_update = []
        for _ in range(iterations):
            corr = correlate(
                setup.pyramid, net.corr_levels, setup.patches, setup.edges.patch,
                setup.edges.target, coords, net.corr_radius,
            )  # fmt: skip
            if peak:
                delta = correlation_peak(corr, P * P, net.corr_radius)
            else:
                out = model.update(
                    hidden, setup.context[setup.edges.patch], corr, setup.edges.source,
                    setup.edges.target, setup.edges.patch,
                )  # fmt: skip
                hidden, delta = out.hidden, out.delta
            coords = coords + delta[:, None, None, :]
            current = coords.reshape(E, P * P, 2)[:, centre]
            error = (setup.true_centre - current).norm(dim=-1)
            per_update.append(error[keep].numpy())
        out_errors.append(per_update)
    return out_errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="+", type=Path)
    parser.add_argument("--photos", type=Path, default=Path("../shared/data/photos"))
    parser.add_argument("--samples", type=int, default=12)
    parser.add_argument("--offsets", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0, 4.0])
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--clean", action="store_true")
    parser.add_argument(
        "--peak", action="store_true", help="δ from the correlation's peak, not the network"
    )
    parser.add_argument(
        "--adjacent", action="store_true", help="edges between neighbouring frames only"
    )
    args = parser.parse_args()
    config = LONG_FLOW_NEAR_RECIPE.flow
    homography = config.homography.without_augmentation() if args.clean else config.homography
    dataset = HomographyDataset(args.photos, homography, seed=SEED)
    photo_order = np.random.default_rng(SEED).permutation(len(dataset.paths))
    for weights in args.weights:
        model = load_weights(weights).eval()
        generator = torch.Generator().manual_seed(SEED)
        pooled = [[[] for _ in range(args.iterations)] for _ in args.offsets]
        for k in range(args.samples):
            sample = dataset.sample(k, int(photo_order[k]))
            errors = sample_errors(
                model,
                sample,
                config,
                args.offsets,
                args.iterations,
                generator,
                args.adjacent,
                args.peak,
            )
            for o, per_update in enumerate(errors):
                for u, e in enumerate(per_update):
                    pooled[o][u].append(e)
        n = sum(len(e) for e in pooled[0][0])
        kind = "clean" if args.clean else "augmented"
        if args.adjacent:
            kind += ", neighbouring frames only,"
        if args.peak:
            kind += " (δ: the correlation's peak)"
        print(f"\n{weights}: median distance to the truth (feature pixels), {n} edges,")
        print(f"{args.samples} {kind} homography samples\n")
        head = " | ".join(f"after {u + 1}" for u in range(args.iterations))
        print(f"| offset (px) | {head} |")
        print("|---" * (args.iterations + 1) + "|")
        for offset, per_update in zip(args.offsets, pooled, strict=True):
            cells = " | ".join(f"{np.median(np.concatenate(e)):.3f}" for e in per_update)
            print(f"| {offset:g} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
