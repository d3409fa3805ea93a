"""A trajectory and point cloud as a COLMAP sparse model (text format), as DPVO offers.

The project layout COLMAP and the tools built on it (e.g. Gaussian-splatting trainers)
read: ``DIR/images/`` (the frames as the odometry saw them: undistorted, at the tracked
size) and ``DIR/sparse/0/{cameras,images,points3D}.txt``:

* one ``PINHOLE`` camera (``fx fy cx cy`` of the tracked frames);
* an image per posed frame, with COLMAP's pose, world to camera (``qw qx qy qz tx ty tz``),
  and the patch centres seen in it as its 2D points;
* a 3D point per patch, coloured, with its one observation (the frame it was selected in)
  as its track, and error 0 (no reprojection error is computed).

COLMAP puts the centre of the top-left pixel at (0.5, 0.5), this project (OpenCV's
convention) at (0, 0): principal points and 2D points are written shifted by half a pixel.
Poses are up to the odometry's scale.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import atomic_write_text

#: COLMAP's pixel centre offset from this project's (OpenCV's) convention
COLMAP_PIXEL_OFFSET = 0.5
CAMERA_ID = 1
SPARSE_DIR = Path("sparse") / "0"
IMAGES_DIR = "images"


@dataclass(frozen=True)
class PinholeCamera:
    width: int
    height: int
    #: fx fy cx cy in this project's pixel convention
    intrinsics: tuple[float, float, float, float]


@dataclass(frozen=True)
class ColmapPoints:
    points: np.ndarray  # (P, 3) world
    colours: np.ndarray  # (P, 3) uint8
    #: (P,) index of the image (into the model's images) each point is seen in
    images: np.ndarray
    pixels: np.ndarray  # (P, 2) where, this project's pixel convention


def _format(values: list[float]) -> str:
    return " ".join(repr(float(v)) for v in values)


def _cameras(camera: PinholeCamera) -> str:
    fx, fy, cx, cy = camera.intrinsics
    params = [fx, fy, cx + COLMAP_PIXEL_OFFSET, cy + COLMAP_PIXEL_OFFSET]
    return (
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        f"{CAMERA_ID} PINHOLE {camera.width} {camera.height} {_format(params)}\n"
    )


def _points_by_image(points: ColmapPoints, count: int) -> list[np.ndarray]:
    """For each of ``count`` images, the indices of the points seen in it, ascending."""
    order = np.argsort(points.images, kind="stable")
    bounds = np.searchsorted(points.images[order], np.arange(count + 1))
    return [order[bounds[i] : bounds[i + 1]] for i in range(count)]


def _images(
    names: list[str], T_world_cam: SE3, by_image: list[np.ndarray], points: ColmapPoints
) -> str:
    cam_from_world = SE3(T_world_cam.data.to(torch.float64)).inv()
    t = cam_from_world.translation.numpy()
    q = cam_from_world.quaternion.numpy()  # x y z w
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
    ]
    for i, name in enumerate(names):
        pose = [q[i, 3], q[i, 0], q[i, 1], q[i, 2], *t[i]]
        lines.append(f"{i + 1} {_format(pose)} {CAMERA_ID} {name}")
        observations = [
            f"{_format(list(points.pixels[p] + COLMAP_PIXEL_OFFSET))} {p + 1}" for p in by_image[i]
        ]
        lines.append(" ".join(observations))
    return "\n".join(lines) + "\n"


def _points(by_image: list[np.ndarray], points: ColmapPoints) -> str:
    lines = [
        "# 3D point list with one line of data per point:",
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
    ]
    # a point's index among its image's 2D points: its rank among the points of that image
    rank = np.zeros(len(points.images), dtype=np.int64)
    for seen in by_image:
        rank[seen] = np.arange(len(seen))
    for p in range(len(points.points)):
        r, g, b = (int(v) for v in points.colours[p])
        xyz = _format(list(points.points[p]))
        lines.append(f"{p + 1} {xyz} {r} {g} {b} 0 {int(points.images[p]) + 1} {rank[p]}")
    return "\n".join(lines) + "\n"


def write_colmap_model(
    folder: str | os.PathLike[str],
    camera: PinholeCamera,
    names: list[str],
    T_world_cam: SE3,
    points: ColmapPoints,
) -> Path:
    """Write ``folder/sparse/0/*.txt`` for images ``names`` (files in ``folder/images``)
    with poses ``T_world_cam`` (camera to world, one per name); the model's folder."""
    if len(names) != T_world_cam.data.shape[0]:
        raise ValueError(f"{len(names)} image names for {T_world_cam.data.shape[0]} poses")
    if len(points.points) and (points.images.min() < 0 or points.images.max() >= len(names)):
        raise ValueError("a point is seen in an image the model does not have")
    sparse = Path(folder) / SPARSE_DIR
    sparse.mkdir(parents=True, exist_ok=True)
    atomic_write_text(sparse / "cameras.txt", _cameras(camera))
    by_image = _points_by_image(points, len(names))
    atomic_write_text(sparse / "images.txt", _images(names, T_world_cam, by_image, points))
    atomic_write_text(sparse / "points3D.txt", _points(by_image, points))
    return sparse


class ColmapImages:
    """Writes the tracked frames into ``folder/images`` as they come, and keeps their
    names for the model."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.names: list[str] = []

    def add(self, stem: str, rgb: np.ndarray) -> None:
        images = self.folder / IMAGES_DIR
        images.mkdir(parents=True, exist_ok=True)
        name = f"{stem}.png"
        if not cv2.imwrite(str(images / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{images / name}: cannot write the image")
        self.names.append(name)
