"""Trajectory plots (PNG): a top view and a side view, estimate against reference.

The project's camera convention has y pointing down, so "top" is the x-z plane seen from
above (-y) and "side" the z-(-y) plane, for a camera that starts level.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from salientvo.geometry.trajectory import Trajectory


def plot_trajectory(
    estimate: Trajectory,
    path: str | os.PathLike[str],
    reference: Trajectory | None = None,
    title: str = "",
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    est = estimate.positions.numpy()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    views = (("top view", 0, 2, "x", "z"), ("side view", 2, 1, "z", "-y"))
    for ax, (name, a, b, la, lb) in zip(axes, views, strict=True):
        sign_b = -1.0 if lb.startswith("-") else 1.0
        if reference is not None:
            ref = reference.positions.numpy()
            ax.plot(ref[:, a], sign_b * ref[:, b], color="0.5", lw=2, label="reference")
        ax.plot(est[:, a], sign_b * est[:, b], color="tab:blue", lw=1.5, label="estimate")
        ax.plot(est[:1, a], sign_b * est[:1, b], "o", color="tab:green", label="start")
        ax.set_title(name)
        ax.set_xlabel(la)
        ax.set_ylabel(lb)
        ax.axis("equal")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
