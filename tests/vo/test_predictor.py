"""The network predictor's precision option (bfloat16 runs on any CPU; float16 needs CUDA)."""

from dataclasses import replace

import pytest
import torch

from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.models import shipped_weights
from salientvo.nn.config import CPU_NETWORK
from salientvo.nn.network import load_weights, random_network
from salientvo.nn.precision import Precision
from salientvo.nn.salient import image_edges
from salientvo.nn.structure import patch_axes as structure_patch_axes
from salientvo.vo.predictor import FlowRequest, NetworkPredictor

M = 24


def _predict(network, images, precision: Precision, salient: bool):
    predictor = NetworkPredictor(network, M, salient=salient, nms_radius=1, precision=precision)
    generator = torch.Generator().manual_seed(0)
    centres = torch.cat([predictor.add_frame(i, im, generator) for i, im in enumerate(images)])
    source = torch.tensor([0] * M + [1] * M)
    target = 1 - source
    patch = source * M + torch.arange(M).repeat(2)
    grid = torch.arange(-1.0, 2.0)
    offsets = torch.stack(torch.meshgrid(grid, grid, indexing="xy"), -1)
    coords = centres[patch][:, None, None] + offsets + 0.3
    hidden = torch.zeros(2 * M, network.config.context_dim)
    request = FlowRequest((0, 1), M, source, target, patch, coords, hidden)
    return centres, predictor.predict(request)


def _two_frames(tmp_path) -> list[torch.Tensor]:
    """Frames 0 and 2 (3, 240, 320) of a rendered sequence."""
    render_sequence(SynthConfig(frames=3, seed=1, width=320, height=240), tmp_path / "seq")
    seq = read_tartanair(tmp_path / "seq")
    return [torch.from_numpy(seq.image(i)).permute(2, 0, 1).contiguous() for i in (0, 2)]


def test_bfloat16_predictions_are_float32_and_close_to_the_float32_ones(tmp_path):
    images = _two_frames(tmp_path)
    network = load_weights(shipped_weights(CPU_NETWORK))
    # Random patches (the same generator): the same centres, so the flows compare.
    centres32, full = _predict(network, images, Precision.FLOAT32, salient=False)
    centres16, half = _predict(network, images, Precision.BFLOAT16, salient=False)
    assert torch.equal(centres32, centres16)
    for name in ("delta", "weight", "hidden"):
        assert getattr(half, name).dtype == torch.float32
    assert not torch.equal(full.delta, half.delta)
    # bfloat16 features are ~1 % off (8-bit mantissa through 10 convolutions); most edges'
    # flow moves by hundredths of a pixel, a few (measured: 10 %) by up to about a pixel.
    error = (full.delta - half.delta).abs()
    assert float(error.median()) < 0.05
    assert float((error < 0.5).float().mean()) > 0.8
    assert float((full.weight - half.weight).abs().median()) < 0.02
    # Salient patches: near-ties of the score may swap, most centres stay.
    salient32, _ = _predict(network, images, Precision.FLOAT32, salient=True)
    salient16, _ = _predict(network, images, Precision.BFLOAT16, salient=True)
    same = (salient32[:, None] == salient16[None]).all(-1).any(1)
    assert float(same.float().mean()) > 0.8


def test_an_oriented_network_gives_each_edge_its_source_patch_axes(tmp_path):
    images = _two_frames(tmp_path)
    shipped = load_weights(shipped_weights(CPU_NETWORK))
    _, plain = _predict(shipped, images, Precision.FLOAT32, salient=True)
    assert plain.axes is None  # the paper's Σ: on x and y
    oriented = load_weights(shipped_weights(CPU_NETWORK))
    oriented.config = replace(CPU_NETWORK, orientation_footprint=5)
    centres, out = _predict(oriented, images, Precision.FLOAT32, salient=True)
    # the same weights: the same δ and Σ, now with axes
    assert torch.equal(out.delta, plain.delta) and torch.equal(out.weight, plain.weight)
    assert out.axes is not None and out.axes.shape == (2 * M, 2, 2)
    identity = torch.eye(2).expand(2 * M, 2, 2)
    assert torch.allclose(out.axes @ out.axes.transpose(1, 2), identity, atol=1e-6)
    # edge e's axes are those of its source patch in its source image
    expected = torch.cat(
        [
            structure_patch_axes(im[None], centres[i * M : (i + 1) * M][None], 4, 5)[0]
            for i, im in enumerate(images)
        ]
    )
    assert torch.equal(out.axes, expected)
    assert not torch.allclose(out.axes, identity)  # real images have oriented structure


def test_float16_on_a_cpu_is_refused():
    network = load_weights(shipped_weights(CPU_NETWORK))
    with pytest.raises(ValueError, match="float16 needs a CUDA device"):
        NetworkPredictor(network, M, salient=True, nms_radius=1, precision=Precision.FLOAT16)


def _request(centres: torch.Tensor, hidden_dim: int) -> FlowRequest:
    source = torch.tensor([0] * M + [1] * M)
    patch = source * M + torch.arange(M).repeat(2)
    grid = torch.arange(-1.0, 2.0)
    offsets = torch.stack(torch.meshgrid(grid, grid, indexing="xy"), -1)
    coords = centres[patch][:, None, None] + offsets + 0.3
    return FlowRequest((0, 1), M, source, 1 - source, patch, coords, torch.zeros(2 * M, hidden_dim))


def test_a_frame_id_added_again_does_not_reuse_the_old_frames_correlation(tmp_path):
    render_sequence(SynthConfig(frames=5, seed=2, width=320, height=240), tmp_path / "seq")
    seq = read_tartanair(tmp_path / "seq")
    images = [torch.from_numpy(seq.image(i)).permute(2, 0, 1).contiguous() for i in (0, 2, 4)]
    network = load_weights(shipped_weights(CPU_NETWORK))
    D = network.config.context_dim
    generator = torch.Generator().manual_seed(0)
    reused = NetworkPredictor(network, M, salient=True, nms_radius=1)
    first = [reused.add_frame(i, images[i], generator) for i in (0, 1)]
    reused.predict(_request(torch.cat(first), D))
    # Frame id 1 now names another image (as when one predictor serves two sequences).
    again = reused.add_frame(1, images[2], generator)
    request = _request(torch.cat([first[0], again]), D)
    got = reused.predict(request)
    fresh = NetworkPredictor(network, M, salient=True, nms_radius=1)
    fresh.add_frame(0, images[0], generator)
    fresh.add_frame(1, images[2], generator)
    want = fresh.predict(request)
    assert torch.equal(got.delta, want.delta) and torch.equal(got.weight, want.weight)
    assert reused.region_cache.computed > 0


def test_the_region_cache_leaves_the_trajectory_bit_identical(tmp_path):
    from salientvo.vo.config import CPU_PRESET
    from salientvo.vo.factory import build_odometry

    render_sequence(SynthConfig(frames=24, seed=3, width=320, height=240), tmp_path / "seq")
    seq = read_tartanair(tmp_path / "seq")
    K = torch.tensor(seq.calibration.intrinsics)
    trajectories, caches = [], []
    for keep in (True, False):
        vo = build_odometry(CPU_PRESET, None).odometry
        if not keep:
            vo.predictor.region_cache = None
        for i in range(len(seq)):
            vo.track(torch.from_numpy(seq.image(i)).permute(2, 0, 1), float(seq.timestamps[i]), K)
        trajectories.append(vo.finish().T_world_cam.data)
        caches.append(vo.predictor.region_cache)
    assert torch.equal(trajectories[0], trajectories[1])
    cache = caches[0]
    assert cache.reused > cache.computed > 0  # most edges' regions stay from update to update


def test_the_edge_test_keeps_patches_off_straight_image_edges():
    """With ``edge_ratio`` no selected centre sits where the image is a straight edge, on a
    frame of white panels with dark lines and a few corners (what the hospital clip has);
    without it the selection is the paper's."""
    image = torch.full((3, 96, 128), 230, dtype=torch.uint8)
    image[:, 30:32, :] = 40  # long horizontal lines
    image[:, 70:72, :] = 40
    image[:, :, 60:62] = 40  # one vertical line: four crossings
    network = random_network(CPU_NETWORK, seed=0)
    generator = torch.Generator().manual_seed(0)
    edges = image_edges(image[None], 4, 2 * network.config.patch_radius + 1, 10.0)[0]
    picks = {}
    for ratio in (None, 10.0):
        predictor = NetworkPredictor(network, 8, salient=True, nms_radius=1, edge_ratio=ratio)
        centres = predictor.add_frame(0, image, generator).long()
        picks[ratio] = edges[centres[:, 1], centres[:, 0]]
    assert int(picks[10.0].sum()) == 0
    assert int(picks[None].sum()) > 0  # a random network's salient patches do sit on lines
