import itertools

import cv2
import numpy as np
import pytest
import torch

from salientvo.data.homography import (
    HomographyConfig,
    HomographyDataset,
    apply_homography,
    make_sample,
    random_homographies,
)
from salientvo.data.images import ImageReadError
from tests.helpers import SHARED_DATA

CONFIG = HomographyConfig(frames=5)


def checkerboard(square: int = 24, size=(480, 640)) -> np.ndarray:
    yy, xx = np.mgrid[0 : size[0], 0 : size[1]]
    board = (((yy // square) + (xx // square)) % 2).astype(np.float32)
    board = cv2.GaussianBlur(board, (0, 0), 1.2)  # a camera-like edge, so corners are smooth
    return np.repeat((40 + 180 * board)[..., None], 3, axis=2).astype(np.uint8)


def corners(image: torch.Tensor) -> np.ndarray:
    grey = (image.permute(1, 2, 0).numpy().mean(axis=2) * 255).astype(np.float32)
    found = cv2.goodFeaturesToTrack(grey, 400, 0.05, 10, blockSize=7)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(grey, found, (5, 5), (-1, -1), criteria)[:, 0].astype(np.float64)


@pytest.mark.parametrize(("i", "j"), [(0, 2), (0, 4), (1, 3), (4, 2)])
def test_checkerboard_corners_land_where_the_homographies_say(i, j):
    sample = make_sample(checkerboard(), CONFIG.without_augmentation(), np.random.default_rng(3))
    ci, cj = corners(sample.images[i]), corners(sample.images[j])
    predicted, valid = sample.correspondences(i, j, torch.as_tensor(ci))
    predicted = predicted.numpy()
    h, w = sample.images.shape[-2:]
    margin = 8
    inner = valid.numpy() & (predicted[:, 0] > margin) & (predicted[:, 0] < w - margin)
    inner &= (predicted[:, 1] > margin) & (predicted[:, 1] < h - margin)
    assert inner.sum() > 50
    nearest = np.linalg.norm(predicted[inner, None] - cj[None], axis=-1).min(axis=1)
    assert np.median(nearest) < 0.1 and np.percentile(nearest, 95) < 0.25  # sub-pixel
    # Half a pixel off is already too far: the check resolves sub-pixel errors.
    shifted = predicted[inner] + np.array([0.5, 0.0])
    assert np.median(np.linalg.norm(shifted[:, None] - cj[None], axis=-1).min(axis=1)) > 0.3


def test_mask_is_zero_exactly_outside_the_image_and_under_occluders():
    rng = np.random.default_rng(0)
    photos = [rng.integers(0, 256, (300, 400, 3), dtype=np.uint8) for _ in range(3)]
    config = HomographyConfig(frames=4, max_occluders=2, max_translation=0.35)
    sample = make_sample(photos[0], config, np.random.default_rng(1), photos[1:])
    h, w = sample.images.shape[-2:]
    yy, xx = torch.meshgrid(
        torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij"
    )
    pts = torch.stack([xx.reshape(-1), yy.reshape(-1)], 1)
    for i, j in ((0, 3), (2, 1)):
        target, mask = sample.correspondences(i, j, pts)
        outside = (
            (target[:, 0] < -0.5)
            | (target[:, 0] >= w - 0.5)
            | (target[:, 1] < -0.5)
            | (target[:, 1] >= h - 0.5)
        )
        assert outside.any() and not mask[outside].any()
        occluded_i = sample.occlusion[i].reshape(-1)
        assert occluded_i.any() and not mask[occluded_i].any()
        tx = target[:, 0].round().clamp(0, w - 1).long()
        ty = target[:, 1].round().clamp(0, h - 1).long()
        occluded_j = sample.occlusion[j][ty, tx] & ~outside
        assert occluded_j.any() and not mask[occluded_j].any()
        off_photo = ~sample.photo_valid[i].reshape(-1) | (~sample.photo_valid[j][ty, tx] & ~outside)
        expected = ~outside & ~occluded_i & ~occluded_j & ~off_photo
        assert torch.equal(mask, expected)
        assert mask.float().mean() > 0.3


def test_motion_grows_with_the_frame_index():
    config = HomographyConfig(frames=6, jitter=0.0)
    grid = torch.tensor(
        [[x, y] for x in (0.0, 160.0, 319.0) for y in (0.0, 120.0, 239.0)], dtype=torch.float64
    )
    for seed in range(5):
        H = torch.as_tensor(random_homographies(config, np.random.default_rng(seed)))
        assert torch.equal(H[0], torch.eye(3, dtype=torch.float64))
        moved = [float((apply_homography(H[t], grid) - grid).norm(dim=1).mean()) for t in range(6)]
        assert all(a < b for a, b in itertools.pairwise(moved))


def test_appearance_changes_frames_but_not_geometry():
    photo = checkerboard()
    plain = make_sample(photo, CONFIG.without_augmentation(), np.random.default_rng(5))
    varied = make_sample(
        photo, HomographyConfig(frames=5, max_occluders=0), np.random.default_rng(5)
    )
    assert torch.equal(plain.homographies, varied.homographies)
    assert not torch.allclose(plain.images[1:], varied.images[1:], atol=0.02)


def write_photos(folder, count=3):
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for k in range(count):
        cv2.imwrite(str(folder / f"p{k}.png"), rng.integers(0, 256, (200, 260, 3), dtype=np.uint8))


def test_dataset_is_seeded_and_reads_grey_rgba_and_16_bit_photos(tmp_path):
    write_photos(tmp_path)
    cv2.imwrite(str(tmp_path / "grey.png"), np.full((200, 260), 90, np.uint8))
    cv2.imwrite(str(tmp_path / "rgba.png"), np.full((200, 260, 4), 90, np.uint8))
    cv2.imwrite(str(tmp_path / "deep.png"), np.full((200, 260), 40000, np.uint16))
    config = HomographyConfig(frames=3, height=64, width=80)
    a, b = HomographyDataset(tmp_path, config, seed=1), HomographyDataset(tmp_path, config, seed=1)
    c = HomographyDataset(tmp_path, config, seed=2)
    assert len(a) == 6
    for k in range(len(a)):
        x, y = a[k], b[k]
        assert torch.equal(x.images, y.images) and torch.equal(x.homographies, y.homographies)
        assert torch.equal(x.occlusion, y.occlusion)
        assert x.images.shape == (3, 3, 64, 80) and x.images.dtype == torch.float32
    assert not torch.equal(a[0].homographies, c[0].homographies)


def test_dataset_errors_name_the_folder_or_file(tmp_path):
    with pytest.raises(ImageReadError, match="no images found"):
        HomographyDataset(tmp_path)
    (tmp_path / "broken.jpg").write_bytes(b"\xff\xd8\xff garbage")
    ds = HomographyDataset(tmp_path, HomographyConfig(frames=2, height=32, width=32))
    with pytest.raises(ImageReadError, match=r"broken\.jpg"):
        ds[0]


def test_samples_from_the_shared_photos():
    folder = SHARED_DATA / "photos"
    if not folder.is_dir():
        pytest.skip(f"shared photos not available: {folder} is absent")
    ds = HomographyDataset(folder, HomographyConfig(frames=4), seed=0, length=3)
    for k in range(3):
        sample = ds[k]
        assert sample.images.shape == (4, 3, 240, 320)
        assert 0.05 < float(sample.images.mean()) < 0.95
