"""The COLMAP export read back by COLMAP itself (pycolmap): poses, camera, points and the
pixel convention, on a problem with known answers."""

from pathlib import Path

import numpy as np
import pytest
import torch

from salientvo.data.colmap import ColmapPoints, PinholeCamera, write_colmap_model
from salientvo.geometry.lie import SE3
from tests.geometry.test_lie import random_se3_tangent

pycolmap = pytest.importorskip("pycolmap", reason="pycolmap (the test extra) is not installed")

INTRINSICS = (200.0, 210.0, 159.5, 119.5)


def _problem() -> tuple[SE3, ColmapPoints]:
    """Three poses and points back-projected from known pixels at known depths."""
    T_world_cam = SE3.exp(0.3 * random_se3_tangent(3, seed=4))
    rng = np.random.default_rng(0)
    images = np.array([0, 0, 1, 2, 2, 2])
    pixels = rng.uniform([10, 10], [310, 230], size=(6, 2))
    depth = rng.uniform(1.0, 5.0, size=6)
    fx, fy, cx, cy = INTRINSICS
    rays = np.stack([(pixels[:, 0] - cx) / fx, (pixels[:, 1] - cy) / fy, np.ones(6)], -1)
    in_cam = torch.as_tensor(rays * depth[:, None])
    world = SE3(T_world_cam.data[torch.as_tensor(images)]).act(in_cam).numpy()
    colours = rng.integers(0, 256, size=(6, 3)).astype(np.uint8)
    return T_world_cam, ColmapPoints(world, colours, images, pixels)


def test_colmap_reads_back_the_poses_points_and_pixels(tmp_path: Path) -> None:
    T_world_cam, points = _problem()
    names = ["a.png", "b.png", "c.png"]
    camera = PinholeCamera(320, 240, INTRINSICS)
    sparse = write_colmap_model(tmp_path, camera, names, T_world_cam, points)
    model = pycolmap.Reconstruction(str(sparse))
    assert model.num_images() == 3 and model.num_points3D() == 6
    camera = model.cameras[1]
    assert (camera.width, camera.height) == (320, 240)
    # COLMAP's pixel centres are half a pixel from OpenCV's
    assert list(camera.params) == pytest.approx([200.0, 210.0, 160.0, 120.0])
    for image_id, image in model.images.items():
        index = names.index(image.name)
        expected = SE3(T_world_cam.data[index : index + 1]).inv().matrix()[0, :3, :].numpy()
        assert np.allclose(image.cam_from_world().matrix(), expected, atol=1e-9)
        assert image_id == index + 1
    for point_id, point in model.points3D.items():
        p = point_id - 1
        assert np.allclose(point.xyz, points.points[p], atol=1e-9)
        assert tuple(point.color) == tuple(points.colours[p])
        (element,) = point.track.elements
        image = model.images[element.image_id]
        assert element.image_id == points.images[p] + 1
        observed = image.points2D[element.point2D_idx]
        assert observed.point3D_id == point_id
        assert np.allclose(observed.xy, points.pixels[p] + 0.5, atol=1e-9)
        # and COLMAP's own projection of the point lands on its 2D point
        in_cam = image.cam_from_world() * point.xyz
        assert np.allclose(camera.img_from_cam(in_cam), observed.xy, atol=1e-6)


def test_mismatched_inputs_are_refused(tmp_path: Path) -> None:
    T_world_cam, points = _problem()
    camera = PinholeCamera(320, 240, INTRINSICS)
    with pytest.raises(ValueError, match="2 image names for 3 poses"):
        write_colmap_model(tmp_path, camera, ["a", "b"], T_world_cam, points)
    far = ColmapPoints(points.points, points.colours, points.images + 5, points.pixels)
    with pytest.raises(ValueError, match="an image the model does not have"):
        write_colmap_model(tmp_path, camera, ["a", "b", "c"], T_world_cam, far)
