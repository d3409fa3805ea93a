"""Resizing and cropping frames: the intrinsics follow the image content."""

import numpy as np
import pytest

from salientvo.data.transform import ResizeCrop

WIDTH, HEIGHT = 640, 480
TUM = ResizeCrop(size=(352, 256), crop=(16, 8))
BLOB_SIGMA_PX = 4.0


def blob_image(x: float, y: float) -> np.ndarray:
    """A Gaussian blob centred at pixel (x, y) (pixel centres at integer coordinates)."""
    xs, ys = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    blob = np.exp(-((xs - x) ** 2 + (ys - y) ** 2) / (2 * BLOB_SIGMA_PX**2))
    return np.repeat((blob * 255.0)[..., None], 3, axis=2).astype(np.float32)


def centroid(image: np.ndarray) -> tuple[float, float]:
    w = image[..., 0].astype(np.float64)
    ys, xs = np.mgrid[: w.shape[0], : w.shape[1]]
    return float((w * xs).sum() / w.sum()), float((w * ys).sum() / w.sum())


def project(intrinsics, point):
    fx, fy, cx, cy = intrinsics
    return fx * point[0] / point[2] + cx, fy * point[1] / point[2] + cy


@pytest.mark.parametrize("point", [(0.3, -0.2, 2.0), (-0.9, 0.6, 3.0), (0.05, 0.1, 1.0)])
def test_points_land_where_the_new_intrinsics_project_them(point):
    K = (517.3, 516.5, 318.6, 255.3)
    x, y = project(K, point)
    out = TUM(blob_image(x, y))
    assert out.shape == (240, 320, 3)
    new_K = TUM.intrinsics(K, WIDTH, HEIGHT)
    got = centroid(out)
    want = project(new_K, point)
    assert got == pytest.approx(want, abs=0.03)
    # DPVO's and DROID-SLAM's c·s for the principal point is ~0.22 px off (not the centre
    # mapping OpenCV's resize uses): this check tells the two apart.
    dpvo_cx = K[2] * 352 / WIDTH - 16
    assert abs(got[0] - (new_K[0] * point[0] / point[2] + dpvo_cx)) > 0.15


def test_tum_protocol_intrinsics_by_hand():
    sx, sy = 352 / 640, 256 / 480
    fx, fy, cx, cy = TUM.intrinsics((517.3, 516.5, 318.6, 255.3), WIDTH, HEIGHT)
    assert (fx, fy) == pytest.approx((517.3 * sx, 516.5 * sy))
    assert cx == pytest.approx((318.6 + 0.5) * sx - 0.5 - 16)
    assert cy == pytest.approx((255.3 + 0.5) * sy - 0.5 - 8)
    assert TUM.output_size(WIDTH, HEIGHT) == (320, 240)


def test_identity_and_stride_multiples():
    same = ResizeCrop()
    assert same.is_identity and not TUM.is_identity
    image = np.arange(6 * 10 * 3, dtype=np.uint8).reshape(6, 10, 3)
    np.testing.assert_array_equal(same(image), image[:4, :8])  # multiples of 4
    assert same.intrinsics((1.0, 2.0, 3.0, 4.0), 10, 6) == (1.0, 2.0, 3.0, 4.0)
    cropped = ResizeCrop(crop=(1, 1))(image)
    np.testing.assert_array_equal(cropped, image[1:5, 1:9])


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="crop must be non-negative"):
        ResizeCrop(crop=(-1, 0))
    with pytest.raises(ValueError, match="resize target must be positive"):
        ResizeCrop(size=(0, 10))
    with pytest.raises(ValueError, match="leaves no image"):
        ResizeCrop(crop=(9, 9)).output_size(20, 20)


def test_working_size_keeps_the_aspect_at_about_the_training_area():
    from salientvo.data.transform import working_size

    train = (320, 240)
    assert working_size(640, 480, train) == (320, 240)  # hospital, TUM
    assert working_size(1224, 368, train) == (504, 152)  # KITTI 06: scale 0.4131
    assert working_size(752, 480, train) == (348, 220)  # EuRoC: scale 0.4608
    assert working_size(4000, 3000, train) == (320, 240)
    # up to 1.5 times the training area, and smaller frames: as they are (never scaled up)
    assert working_size(352, 256, train) == (352, 256)
    assert working_size(160, 120, train) == (160, 120)
    assert working_size(400, 300, train) == (320, 240)  # 1.56 times the area


def test_frame_size_choices_and_their_intrinsics():
    from salientvo.data.transform import FrameSize, FrameSizeMode

    auto = FrameSize.parse("auto")
    half = auto.transform(640, 480, (320, 240))
    assert half.size == (320, 240)
    # pixel centres map exactly: c' = (c + 1/2)·s − 1/2
    assert half.intrinsics((500.0, 501.0, 319.5, 239.5), 640, 480) == pytest.approx(
        (250.0, 250.5, 159.5, 119.5)
    )
    assert half(np.zeros((480, 640, 3), np.uint8)).shape == (240, 320, 3)
    assert auto.transform(640, 480, None).is_identity  # weights without a training size
    assert FrameSize.parse("none").transform(640, 480, (320, 240)).is_identity
    fixed = FrameSize.parse("400x300")
    assert fixed.mode is FrameSizeMode.FIXED and fixed.transform(640, 480, None).size == (400, 300)
    assert fixed.transform(400, 300, None).is_identity and str(fixed) == "400x300"
    for bad in ("big", "640", "2x2", "-3x4"):
        with pytest.raises(ValueError, match="auto', 'none' or WIDTHxHEIGHT"):
            FrameSize.parse(bad)
