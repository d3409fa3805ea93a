"""Is the network's flow error on the odometry's edges oriented along image lines (the
aperture problem), and does the confidence know it?

    python experiments/aperture_error.py WEIGHTS [WEIGHTS ...] [--root DIR]
        [--patch-lifetime 3] [--image-margin 0] [--out out/aperture_error]
    python experiments/aperture_error.py WEIGHTS --selected-only [--root DIR]
    (either with [--edge-ratio R]: the salient selection's edge test)

The odometry (CPU preset with the given lifetime and margin) runs over each sequence with
its predictor wrapped as in :mod:`salientvo.eval.edge_flow`. For every visible edge
between two frames, the error of the network's target (current reprojection + δ) against
the true reprojection is split along the two eigenvectors of the image structure tensor
at the patch centre in its source frame (grey image gradients, summed over the patch's
footprint): *across* the dominant gradient direction (the direction a line constrains)
and *along* the line (the direction it does not). The tensor's anisotropy
``1 − λ_min / λ_max`` is 0 at a corner or blob and 1 on a straight edge.

Printed per weights and anisotropy bin, for edges whose residual before the update was
within ``REACH_PX`` feature pixels: the share of edges, the rms error along the line and
across it (feature px), the mean confidence (mean of the two per-axis weights), and the
median ratio of the weight in the line direction to the weight across it as the per-axis
weights express it (``w_x u_x² + w_y u_y²`` for a unit direction ``u``): about 1 where the
confidence does not tell the two directions apart. Also the per-sequence ATE.

``--selected-only`` runs no odometry: it prints, per sequence family, the distribution of
the anisotropy at the patches the network selects (every frame; the tuning set, and the
shared hospital and KITTI 06 clips at the sizes of experiments/weights_ate.py), to see
how much of a real sequence's patches sit on lines.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np
import torch
from scipy.ndimage import uniform_filter

from _common import SEQUENCES, cpu_preset_graph
from salientvo.data.datasets import find_sequences
from salientvo.data.folder import FramePreparer
from salientvo.data.sequence import ImageSequence
from salientvo.eval.config import EvalConfig
from salientvo.eval.edge_flow import EdgeAudit, audit_edges
from salientvo.eval.tuning import benchmark_sequences
from salientvo.nn.grid import FEATURE_STRIDE
from salientvo.vo.factory import build_odometry
from salientvo.vo.predictor import feature_grid_of
from weights_ate import REAL  # the shared clips and the sizes it runs them at

#: edges counted: the residual before the update within this many feature pixels
REACH_PX = 4.0
#: anisotropy bins (1 − λ_min / λ_max)
ANISOTROPY_EDGES = (0.0, 0.5, 0.8, 0.95, 1.0001)
#: a structure tensor this weak (mean squared grey gradient, grey in [0, 1]) has no
#: direction: such patches are left out
MIN_GRADIENT_ENERGY = 1e-6

RECORDS: list[np.ndarray] = []


def structure_tensor(image: np.ndarray, window_px: int) -> np.ndarray:
    """(H, W, 3) mean of gx², gx·gy, gy² over a window, for an (H, W, 3) uint8 image."""
    grey = image.astype(np.float64).mean(axis=2) / 255.0
    gy, gx = np.gradient(grey)
    products = (gx * gx, gx * gy, gy * gy)
    return np.stack([uniform_filter(p, size=window_px) for p in products], axis=2)


def directions_at(tensor: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`line_direction` of an (H, W, 3) tensor map at the nearest pixels to image
    points uv (K, 2)."""
    h, w = tensor.shape[:2]
    x = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
    y = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
    return line_direction(tensor[y, x])


def line_direction(tensor: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per (K, 3) tensor: the unit direction of least gradient (K, 2), the anisotropy
    (K,) and the gradient energy λ_max + λ_min (K,)."""
    a, b, c = tensor[:, 0], tensor[:, 1], tensor[:, 2]
    half_trace = (a + c) / 2
    root = np.sqrt(((a - c) / 2) ** 2 + b**2)
    small, large = half_trace - root, half_trace + root
    # eigenvector of the small eigenvalue: (b, small − a), or (small − c, b)
    u = np.stack([b, small - a], axis=1)
    alt = np.stack([small - c, b], axis=1)
    use_alt = np.linalg.norm(u, axis=1) < np.linalg.norm(alt, axis=1)
    u[use_alt] = alt[use_alt]
    norm = np.linalg.norm(u, axis=1, keepdims=True)
    u = np.where(norm > 0, u / np.maximum(norm, 1e-300), np.array([[1.0, 0.0]]))
    anisotropy = 1.0 - small / np.maximum(large, 1e-300)
    return u, anisotropy, small + large


class ApertureAudit(EdgeAudit):
    """Records, per visible cross-frame edge within reach: anisotropy, error along the
    line and across it, mean weight, and the weight ratio line / across."""

    def __init__(self, inner, sequence) -> None:
        super().__init__(inner, sequence)
        self.tensors: dict[int, np.ndarray] = {}
        self.window_px = (2 * self.patch_radius + 1) * FEATURE_STRIDE

    def _directions(self, frame: int, local: torch.Tensor) -> np.ndarray:
        """(K, 4): line direction (2), anisotropy, gradient energy of the frame's patches."""
        if frame not in self.tensors:
            tensor = structure_tensor(self.sequence.image(frame), self.window_px)
            uv = self.feature_grid.feature_to_image(self.centres[frame].double()).numpy()
            u, anisotropy, energy = directions_at(tensor, uv)
            self.tensors[frame] = np.concatenate([u, anisotropy[:, None], energy[:, None]], 1)
        return self.tensors[frame][local.numpy()]

    def intervene(self, request, out, truth, visible):
        r = self.patch_radius
        ids = torch.tensor(request.frame_ids)
        src = ids[request.source]
        local = request.patch % request.patches_per_frame
        now = request.coords[:, r, r].float()
        keep = visible & (request.source != request.target)
        keep &= (truth - now).norm(dim=1) <= REACH_PX
        if not bool(keep.any()):
            return out
        error = (now + out.delta.float() - truth)[keep].double().numpy()
        weight = out.weight.float()[keep].double().numpy()
        rows = []
        for frame in torch.unique(src[keep]).tolist():
            mine = (src[keep] == frame).numpy()
            d = self._directions(frame, local[keep][torch.from_numpy(mine)])
            u = d[:, :2]
            across = np.stack([-u[:, 1], u[:, 0]], axis=1)
            e, w = error[mine], weight[mine]
            w_line = w[:, 0] * u[:, 0] ** 2 + w[:, 1] * u[:, 1] ** 2
            w_across = w[:, 0] * across[:, 0] ** 2 + w[:, 1] * across[:, 1] ** 2
            rows.append(
                np.stack(
                    [
                        d[:, 2],
                        d[:, 3],
                        (e * u).sum(1),
                        (e * across).sum(1),
                        w.mean(1),
                        w_line / np.maximum(w_across, 1e-12),
                    ],
                    axis=1,
                )
            )
        RECORDS.append(np.concatenate(rows))
        return out


def summarise(rows: np.ndarray) -> str:
    rows = rows[rows[:, 1] > MIN_GRADIENT_ENERGY]
    lines = [
        "| anisotropy | share | rms along line px | rms across px | mean weight | "
        "median weight line / across |",
        "|---|---|---|---|---|---|",
    ]
    for lo, hi in itertools.pairwise(ANISOTROPY_EDGES):
        sel = (rows[:, 0] >= lo) & (rows[:, 0] < hi)
        if not sel.any():
            continue
        r = rows[sel]
        lines.append(
            f"| {lo:.2f}-{min(hi, 1.0):.2f} | {sel.mean():.2f} | "
            f"{np.sqrt((r[:, 2] ** 2).mean()):.3f} | {np.sqrt((r[:, 3] ** 2).mean()):.3f} | "
            f"{r[:, 4].mean():.3f} | {np.median(r[:, 5]):.3f} |"
        )
    return "\n".join(lines) + f"\n(n = {len(rows)} edge updates)"


def selected_anisotropy(
    predictor, sequence: ImageSequence, resize: tuple[int, int] | None
) -> np.ndarray:
    """The anisotropy at the patches ``predictor`` selects on every frame of ``sequence``."""
    prepare = FramePreparer(sequence.calibration)
    config = EvalConfig(resize=resize)
    generator = torch.Generator().manual_seed(0)
    window_px = (2 * predictor.patch_radius + 1) * FEATURE_STRIDE
    grid = feature_grid_of(predictor)
    values = []
    for index in range(len(sequence)):
        frame = prepare(sequence.image(index), str(sequence.image_paths[index]))
        h, w = frame.shape[:2]
        image = config.frame_transform(w, h, None)(frame)
        centres = predictor.add_frame(index, torch.from_numpy(image).permute(2, 0, 1), generator)
        predictor.drop_frame(index)
        uv = grid.feature_to_image(centres.double()).numpy()
        _, anisotropy, energy = directions_at(structure_tensor(image, window_px), uv)
        values.append(anisotropy[energy > MIN_GRADIENT_ENERGY])
    return np.concatenate(values)


def anisotropy_shares(values: np.ndarray) -> str:
    counts = np.histogram(values, bins=ANISOTROPY_EDGES)[0]
    shares = counts / max(len(values), 1)
    return " | ".join(f"{share:.2f}" for share in shares)


def print_selected(weights: str, root: Path | None, out: Path, config) -> None:
    predictor = build_odometry(config, None if weights == "shipped" else weights)
    predictor = predictor.odometry.predictor
    bins = " | ".join(
        f"{lo:.2f}-{min(hi, 1.0):.2f}" for lo, hi in itertools.pairwise(ANISOTROPY_EDGES)
    )
    print(f"\n{weights}: share of the selected patches per anisotropy bin")
    print(f"| sequences | {bins} | median |")
    print("|---" * (len(ANISOTROPY_EDGES) + 1) + "|")
    tuning = np.concatenate(
        [selected_anisotropy(predictor, s, None) for s in benchmark_sequences(root, out)]
    )
    print(f"| tuning set | {anisotropy_shares(tuning)} | {np.median(tuning):.2f} |")
    for name, dataset, folder, size in REAL:
        sequence = find_sequences(dataset, SEQUENCES / folder)[0]
        values = selected_anisotropy(predictor, sequence, size)
        print(f"| {name} | {anisotropy_shares(values)} | {np.median(values):.2f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("weights", nargs="+")
    parser.add_argument("--root", type=Path, default=None)
    parser.add_argument("--patch-lifetime", type=int, default=3)
    parser.add_argument("--image-margin", type=float, default=0.0)
    parser.add_argument("--out", type=Path, default=Path("out/aperture_error"))
    parser.add_argument("--selected-only", action="store_true")
    parser.add_argument("--edge-ratio", type=float, default=None)
    args = parser.parse_args()
    torch.manual_seed(0)
    sequences = benchmark_sequences(args.root, args.out / "tuning")
    config = cpu_preset_graph(args.patch_lifetime, args.image_margin, edge_ratio=args.edge_ratio)
    if args.selected_only:
        for weights in args.weights:
            print_selected(weights, args.root, args.out / "tuning", config)
        return
    for weights in args.weights:
        RECORDS.clear()
        file = None if weights == "shipped" else weights
        predictor = build_odometry(config, file).odometry.predictor
        result = audit_edges(predictor, sequences, config, ApertureAudit)
        print(f"\n{weights}:\n{summarise(np.concatenate(RECORDS))}")
        ates = ", ".join(f"{name} {ate:.3f}" for name, ate in result.ate_m.items())
        print(f"ATE (m): {ates}", flush=True)


if __name__ == "__main__":
    main()
