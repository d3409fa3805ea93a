"""The flow-correction measurement: true reprojections from rendered depth, and the update loop."""

import numpy as np
import pytest
import torch

from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.eval.flow import FlowCorrectionConfig, flow_correction, true_reprojection
from salientvo.nn.grid import feature_to_image, image_to_feature
from salientvo.vo.predictor import FlowPrediction, FlowRequest

PATCHES = 24
RADIUS = 1


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    config = SynthConfig(
        frames=6,
        seed=11,
        scene=SceneFamily.ROOM,
        motion=MotionConfig(kind=MotionKind.WALK),
        width=160,
        height=120,
    )
    root = tmp_path_factory.mktemp("flow") / "seq"
    render_sequence(config, root)
    return read_tartanair(root)


def grid_centres(image: torch.Tensor) -> torch.Tensor:
    """PATCHES integer feature-pixel centres spread over the frame, away from the border."""
    h, w = image.shape[-2] // 4, image.shape[-1] // 4
    x = torch.linspace(3, w - 4, 6).round()
    y = torch.linspace(3, h - 4, 4).round()
    return torch.cartesian_prod(x, y)


class FrozenPredictor:
    """Predicts δ = 0 everywhere: the displacement must stay what it was."""

    hidden_dim = 3
    patch_radius = RADIUS

    def add_frame(self, frame_id, image, generator):
        return grid_centres(image)

    def drop_frame(self, frame_id):
        pass

    def predict(self, request: FlowRequest) -> FlowPrediction:
        E = request.coords.shape[0]
        return FlowPrediction(torch.zeros(E, 2), torch.ones(E, 2), request.hidden + 1)


class TruthPredictor(FrozenPredictor):
    """Moves each patch centre onto its true reprojection at the first update, then holds;
    checks that the hidden state comes back from the previous update."""

    def __init__(self, sequence, pairs):
        self.sequence, self.pairs, self.ids = sequence, list(pairs), {}

    def add_frame(self, frame_id, image, generator):
        self.ids[frame_id] = self.pairs[frame_id // 2][frame_id % 2]
        return grid_centres(image)

    def predict(self, request):
        a, b = (self.ids[i] for i in request.frame_ids)
        centres = grid_centres(torch.zeros(3, *self.sequence.image(a).shape[:2]))
        truth = true_reprojection(self.sequence, a, b, centres, RADIUS).coords[:, 1, 1]
        first = bool((request.hidden == 0).all())
        assert first or bool((request.hidden == 1).all())
        delta = truth - request.coords[:, 1, 1] if first else torch.zeros_like(truth)
        return FlowPrediction(delta, torch.ones_like(delta), torch.ones_like(request.hidden))


def test_true_reprojection_matches_depth_and_poses(sequence):
    """Independent pinhole arithmetic in image pixels (float64) agrees with the module."""
    a, b = 1, 3
    centres = grid_centres(torch.zeros(3, 120, 160))
    truth = true_reprojection(sequence, a, b, centres, RADIUS)
    fx, fy, cx, cy = sequence.calibration.intrinsics
    uv = feature_to_image(centres.double()).numpy()
    depth = sequence.depth(a)[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
    X_a = np.c_[(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy, np.ones(len(uv))] * depth[:, None]
    T = sequence.ground_truth.T_world_cam.matrix().double().numpy()
    T_b_a = np.linalg.inv(T[b]) @ T[a]
    X_b = X_a @ T_b_a[:3, :3].T + T_b_a[:3, 3]
    uv_b = np.c_[fx * X_b[:, 0] / X_b[:, 2] + cx, fy * X_b[:, 1] / X_b[:, 2] + cy]
    expected = image_to_feature(torch.as_tensor(uv_b)).float()
    visible = truth.visible
    assert int(visible.sum()) >= PATCHES // 2
    assert torch.allclose(truth.coords[visible, 1, 1], expected[visible], atol=1e-3)
    # the patch's other pixels are reprojected too (not a copy of the centre's shift)
    assert truth.coords.shape == (PATCHES, 3, 3, 2)
    assert not torch.allclose(truth.coords[:, 0, 0], truth.coords[:, 1, 1])


def test_frozen_predictor_keeps_every_displacement(sequence):
    config = FlowCorrectionConfig(offsets_px=(0.0, 1.5, 4.0), iterations=3, pairs_per_sequence=2)
    result = flow_correction(FrozenPredictor(), [sequence], config)
    for offset, errors in zip(config.offsets_px, result.median_error_px, strict=True):
        assert errors == pytest.approx((offset,) * 3, abs=1e-5)
    assert result.patches > 0
    assert "| 4 |" in result.table()


def test_a_correct_update_removes_the_displacement(sequence):
    config = FlowCorrectionConfig(offsets_px=(2.0, 8.0), iterations=2, pairs_per_sequence=2)
    pairs = [(0, 1), (4, 5)]  # the starts np.linspace gives for 6 frames, gap 1, 2 pairs
    result = flow_correction(TruthPredictor(sequence, pairs), [sequence], config)
    for errors in result.median_error_px:
        assert errors == pytest.approx((0.0, 0.0), abs=1e-4)


@pytest.mark.parametrize(
    "bad", [{"iterations": 0}, {"frame_gap": 0}, {"offsets_px": ()}, {"offsets_px": (-1.0,)}]
)
def test_config_rejects_nonsense(bad):
    with pytest.raises(ValueError):
        FlowCorrectionConfig(**bad)


def test_sequence_shorter_than_the_gap_is_an_error(sequence):
    with pytest.raises(ValueError, match="shorter than the frame gap"):
        flow_correction(FrozenPredictor(), [sequence], FlowCorrectionConfig(frame_gap=10))
