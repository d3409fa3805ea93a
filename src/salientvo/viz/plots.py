"""Trajectory plots (PNG): a top view and a side view, estimate against reference.

The project's camera convention has y pointing down, so "top" is the x-z plane seen from
above (-y) and "side" the z-(-y) plane, for a camera that starts level.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from salientvo.geometry.trajectory import Trajectory

#: resolution of the saved figures
FIGURE_DPI = 110


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (imported when first plotting)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike[str]) -> Path:
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=FIGURE_DPI)
    _pyplot().close(fig)
    return path


#: the narrowest confidence range the patch picture's colours span
MIN_CONFIDENCE_SPAN = 0.01
#: axis unit of a trajectory drawn without ground truth (monocular: up to scale)
UNSCALED_UNIT = "the estimate's units, up to scale"


def plot_trajectory(
    estimate: Trajectory,
    path: str | os.PathLike[str],
    reference: Trajectory | None = None,
    title: str = "",
    unit: str = "m",
) -> Path:
    """Top and side views of ``estimate`` (and ``reference``, drawn under it), with start
    and end marked; axes in ``unit`` (metres for an estimate aligned to a reference)."""
    plt = _pyplot()
    est = estimate.positions.numpy()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    views = (("top view", 0, 2, "x", "z"), ("side view", 2, 1, "z", "-y"))
    for ax, (name, a, b, la, lb) in zip(axes, views, strict=True):
        sign_b = -1.0 if lb.startswith("-") else 1.0
        if reference is not None:
            ref = reference.positions.numpy()
            ax.plot(ref[:, a], sign_b * ref[:, b], color="0.5", lw=2, label="ground truth")
        ax.plot(est[:, a], sign_b * est[:, b], color="tab:blue", lw=1.5, label="estimate")
        ax.plot(est[:1, a], sign_b * est[:1, b], "o", color="tab:green", label="start")
        ax.plot(est[-1:, a], sign_b * est[-1:, b], "s", color="tab:red", label="end")
        ax.set_title(name)
        ax.set_xlabel(f"{la} ({unit})")
        ax.set_ylabel(f"{lb} ({unit})")
        ax.axis("equal")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def write_ply(
    path: str | os.PathLike[str], points: np.ndarray, colours: np.ndarray | None = None
) -> Path:
    """An ASCII PLY point cloud: points (N, 3), colours (N, 3) uint8."""
    path = Path(path)
    points = np.asarray(points, dtype=np.float64)
    header = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(points)}",
        "property float x",
        "property float y",
        "property float z",
    ]
    if colours is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    lines = header
    if colours is None:
        lines += [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in points]
    else:
        lines += [
            f"{x:.6f} {y:.6f} {z:.6f} {r} {g} {b}"
            for (x, y, z), (r, g, b) in zip(points, colours, strict=True)
        ]
    path.write_text("\n".join(lines) + "\n")
    return path


def confidence_range(confidence: np.ndarray) -> tuple[float, float]:
    """The range a frame's patch colours span: its finite confidences' own (widened to
    ``MIN_CONFIDENCE_SPAN`` about them when they are nearly equal; (0, 1) with none)."""
    finite = confidence[np.isfinite(confidence)]
    if not finite.size:
        return (0.0, 1.0)
    low, high = float(finite.min()), float(finite.max())
    if high - low < MIN_CONFIDENCE_SPAN:
        middle = (low + high) / 2
        return (middle - MIN_CONFIDENCE_SPAN / 2, middle + MIN_CONFIDENCE_SPAN / 2)
    return (low, high)


def plot_patch_confidence(
    image: np.ndarray,
    centres: np.ndarray,
    confidence: np.ndarray,
    path: str | os.PathLike[str],
    patch_px: float,
    title: str = "",
) -> Path:
    """A frame (H, W, 3) uint8 with its patches (centres (M, 2) image pixels, squares of
    ``patch_px``) coloured by their confidence over the frame's own range (grey: no edge
    yet), each labelled with its value; the colour bar gives the range."""
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    h, w = image.shape[:2]
    fig, ax = plt.subplots(figsize=(8, 8 * h / w + 0.6))
    ax.imshow(image)
    cmap = plt.get_cmap("RdYlGn")
    norm = plt.Normalize(*confidence_range(confidence))
    half = patch_px / 2
    for (x, y), c in zip(centres, confidence, strict=True):
        colour = "0.6" if not np.isfinite(c) else cmap(norm(float(c)))
        ax.add_patch(
            Rectangle(
                (x - half, y - half), patch_px, patch_px, fill=False, edgecolor=colour, lw=1.8
            )
        )
        if np.isfinite(c):
            ax.text(x, y - half - 1, f"{c:.2f}", color=colour, fontsize=6, ha="center", va="bottom")
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=norm)
    fig.colorbar(mappable, ax=ax, fraction=0.035, pad=0.02, label="confidence (mean Σ), this frame")
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return _save(fig, path)
