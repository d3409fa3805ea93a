"""The renderer's images, depth, poses and intrinsics agree with each other, read back
through the TartanAir reader (so the reader's conventions are tested too)."""

import math
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
import torch

from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.geometry.lie import SE3
from tests.helpers import SHARED_DATA

PHOTOS = SHARED_DATA / "photos"
#: The check: the median apparent misalignment, |I_i(p) - I_j(p')| / |∇I_i(p)| in pixels,
#: of the pixels p of frame i (where the image has texture, away from depth edges, and
#: visible in frame j) at the positions p' that depth, poses and intrinsics predict in
#: frame j. Correct correspondences still differ by bilinear resampling of antialiased
#: 8-bit images: seen 0.12-0.19 px. A pose 1 cm off moves room-scale points (2-6 m) by
#: 0.5-1.6 px at f = 320 (seen: ≥ 0.36 px); 0.5° moves every point by 2.8 px.
MISALIGNMENT_BOUND_PX = 0.25
#: pixels with less image gradient than this (levels per pixel) carry no information
MIN_GRADIENT = 8.0
#: the check needs at least this fraction of the image to be usable
MIN_USED_FRACTION = 0.02
#: images must have at least this mean gradient (levels / pixel): a flat image would agree
#: with any pose.
MIN_TEXTURE = 4.0


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    config = SynthConfig(
        frames=12,
        seed=4,
        scene=SceneFamily.ROOM,
        motion=MotionConfig(kind=MotionKind.WALK),
        photos=str(PHOTOS) if PHOTOS.is_dir() else None,
    )
    out = tmp_path_factory.mktemp("room")
    render_sequence(config, out)
    return read_tartanair(out)


def grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)


@dataclass(frozen=True)
class Check:
    misalignment_px: float
    used_fraction: float

    @property
    def passes(self) -> bool:
        return (
            self.used_fraction >= MIN_USED_FRACTION and self.misalignment_px < MISALIGNMENT_BOUND_PX
        )


def reprojection_check(seq, i: int, j: int, T_world_cam: SE3) -> Check:
    fx, fy, cx, cy = seq.calibration.intrinsics
    Ii, Ij = grey(seq.image(i)), grey(seq.image(j))
    Di, Dj = seq.depth(i), seq.depth(j)
    h, w = Di.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    X = np.stack([(u - cx) / fx * Di, (v - cy) / fy * Di, Di], -1).reshape(-1, 3)
    T_ji = T_world_cam[j].inv().compose(T_world_cam[i])
    Xj = T_ji.act(torch.as_tensor(X)).numpy()
    z = Xj[:, 2].reshape(h, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        uj = (fx * Xj[:, 0].reshape(h, w) / z + cx).astype(np.float32)
        vj = (fy * Xj[:, 1].reshape(h, w) / z + cy).astype(np.float32)
    inside = (z > 0.1) & (uj > 1) & (uj < w - 2) & (vj > 1) & (vj < h - 2)
    # Visible in frame j: the depth seen there is the predicted depth (not occluded).
    depth_at = cv2.remap(Dj, uj, vj, cv2.INTER_NEAREST)
    visible = inside & (np.abs(depth_at - z) < 0.01 * z)
    # Away from depth edges, where antialiased colours mix two surfaces (inverse depth is
    # affine on each plane, so its Laplacian vanishes except at edges).
    edges = cv2.dilate(
        (np.abs(cv2.Laplacian(1.0 / Di, cv2.CV_32F)) > 1e-3).astype(np.uint8), np.ones((5, 5))
    )
    gx = cv2.Sobel(Ii, cv2.CV_32F, 1, 0, ksize=3) / 8
    gy = cv2.Sobel(Ii, cv2.CV_32F, 0, 1, ksize=3) / 8
    gradient = np.hypot(gx, gy)
    mask = visible & (edges == 0) & (gradient > MIN_GRADIENT)
    if not mask.any():
        return Check(float("inf"), 0.0)
    error = np.abs(Ii - cv2.remap(Ij, uj, vj, cv2.INTER_LINEAR))
    return Check(float(np.median(error[mask] / gradient[mask])), float(mask.mean()))


def test_images_are_textured(sequence):
    for k in (0, 5, 11):
        g = grey(sequence.image(k))
        texture = np.abs(np.diff(g, axis=1)).mean() + np.abs(np.diff(g, axis=0)).mean()
        assert texture > MIN_TEXTURE


@pytest.mark.parametrize(("i", "j"), [(0, 3), (4, 9), (11, 6)])
def test_depth_poses_and_intrinsics_reproject_pixels_onto_the_same_surface(sequence, i, j):
    check = reprojection_check(sequence, i, j, sequence.ground_truth.T_world_cam)
    assert check.passes, check


@pytest.mark.parametrize(
    "perturbation",
    [
        [0.01, 0, 0, 0, 0, 0],  # 1 cm sideways
        [0, 0, 0.01, 0, 0, 0],  # 1 cm forwards
        [0, 0, 0, 0, math.radians(0.5), 0],  # 0.5° of yaw
        [0, 0, 0, math.radians(0.5), 0, 0],  # 0.5° of pitch
    ],
)
def test_a_slightly_wrong_pose_fails_the_same_check(sequence, perturbation):
    T = sequence.ground_truth.T_world_cam.data.clone()
    T[3] = SE3(T[3]).retract(torch.tensor(perturbation, dtype=torch.float64)).data
    check = reprojection_check(sequence, 0, 3, SE3(T))
    assert not check.passes, check


def test_inverted_poses_fail_the_check(sequence):
    check = reprojection_check(sequence, 0, 3, sequence.ground_truth.T_world_cam.inv())
    assert not check.passes, check


def feature_matches(img_a: np.ndarray, img_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SIFT matches (Lowe's ratio test) that are consistent with one epipolar geometry."""
    sift = cv2.SIFT_create(4000, contrastThreshold=0.01)
    ka, da = sift.detectAndCompute(cv2.cvtColor(img_a, cv2.COLOR_RGB2GRAY), None)
    kb, db = sift.detectAndCompute(cv2.cvtColor(img_b, cv2.COLOR_RGB2GRAY), None)
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
    matches = [m for m, n in (p for p in pairs if len(p) == 2) if m.distance < 0.8 * n.distance]
    pa = np.float64([ka[m.queryIdx].pt for m in matches])
    pb = np.float64([kb[m.trainIdx].pt for m in matches])
    # Drop mismatches with a RANSAC fundamental matrix estimated from the images alone; the
    # survivors follow the images' true geometry, whatever the ground truth says.
    _, inlier = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, 1.0, 0.999)
    keep = inlier[:, 0].astype(bool)
    assert keep.sum() > 50, "too few consistent matches"
    return pa[keep], pb[keep]


def camera_matrix(seq) -> np.ndarray:
    fx, fy, cx, cy = seq.calibration.intrinsics
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])


def epipolar_distance_px(
    pa: np.ndarray, pb: np.ndarray, T_ba: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """Symmetric point-to-epipolar-line distance of matches under the essential matrix of
    the relative pose ``T_ba`` (maps camera a into camera b)."""
    t = T_ba[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    K_inv = np.linalg.inv(K)
    F = K_inv.T @ (tx @ T_ba[:3, :3]) @ K_inv
    ha = np.c_[pa, np.ones(len(pa))]
    hb = np.c_[pb, np.ones(len(pb))]
    lb = ha @ F.T  # lines in image b
    la = hb @ F  # lines in image a
    r = np.abs(np.sum(hb * lb, axis=1))
    return 0.5 * (r / np.hypot(lb[:, 0], lb[:, 1]) + r / np.hypot(la[:, 0], la[:, 1]))


def epipolar_residual(seq, i: int, j: int, T_world_cam: SE3) -> float:
    """Median epipolar distance (px) of feature matches between frames i and j."""
    pa, pb = feature_matches(seq.image(i), seq.image(j))
    T_ji = T_world_cam[j].inv().compose(T_world_cam[i]).matrix().numpy()
    return float(np.median(epipolar_distance_px(pa, pb, T_ji, camera_matrix(seq))))


#: matched features lie within this median distance of the ground-truth epipolar lines
#: (SIFT keypoints are localised to a fraction of a pixel; seen 0.2-0.5 px on correct poses)
EPIPOLAR_BOUND_PX = 1.0


def axis_swapped(T: SE3) -> SE3:
    """The camera axes x and z exchanged: a plausible-looking convention error."""
    S = torch.tensor(
        [[0.0, 0, 1, 0], [0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=torch.float64
    )
    S[1, 1] = -1.0  # keep it a proper rotation
    return SE3.from_matrix(T.matrix() @ S)


def check_epipolar_geometry(
    seq, pairs, bound: float = EPIPOLAR_BOUND_PX, control_factor: float = 3.0
) -> None:
    """Matches fit the ground truth's epipolar geometry within ``bound``; inverted and
    axis-swapped poses miss it by more than ``control_factor`` times that."""
    T = seq.ground_truth.T_world_cam
    for i, j in pairs:
        assert epipolar_residual(seq, i, j, T) < bound
        assert epipolar_residual(seq, i, j, T.inv()) > control_factor * bound
        assert epipolar_residual(seq, i, j, axis_swapped(T)) > control_factor * bound


def test_matched_features_satisfy_the_ground_truth_epipolar_geometry(sequence):
    check_epipolar_geometry(sequence, [(0, 4), (3, 8), (5, 11), (2, 9)])


def test_relative_pose_recovered_from_the_images_agrees_with_the_ground_truth(sequence):
    # A pair with a clear baseline. (Essential-matrix estimation itself is unreliable on
    # near-planar views or short baselines under large rotation, even where the epipolar
    # residual of the ground truth is 0.1-0.2 px: that test above is the stronger one.)
    i, j = 0, 6
    K = camera_matrix(sequence)
    pa, pb = feature_matches(sequence.image(i), sequence.image(j))
    E, inliers = cv2.findEssentialMat(pa, pb, K, method=cv2.RANSAC, prob=0.9999, threshold=0.5)
    _, R, t, _ = cv2.recoverPose(E, pa, pb, K, mask=inliers)
    T_ji = sequence.ground_truth.T_world_cam[j].inv().compose(sequence.ground_truth.T_world_cam[i])
    M = T_ji.matrix().numpy()
    rotation_error = math.degrees(np.linalg.norm(cv2.Rodrigues(R @ M[:3, :3].T)[0]))
    assert rotation_error < 1.0
    cos = float(t[:, 0] @ M[:3, 3] / np.linalg.norm(M[:3, 3]))
    assert math.degrees(math.acos(np.clip(cos, -1, 1))) < 5.0
