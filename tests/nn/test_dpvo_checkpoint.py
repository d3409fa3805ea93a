"""DPVO checkpoints → salientvo weights: reading (weights-only), checking, the key table,
and the exactness of the three weight transforms."""

import hashlib
import io
import re
from pathlib import Path

import pytest
import torch
from safetensors import safe_open

from salientvo.nn.config import DPVO_NETWORK, CorrLevelCoords
from salientvo.nn.correlation import correlate, feature_pyramid, patch_features
from salientvo.nn.dpvo_checkpoint import (
    DPVO_KEY_MAP,
    DPVO_TENSORS,
    DPVO_VALUES,
    SOURCE_SHA256_KEY,
    CheckpointError,
    Transform,
    convert_dpvo_checkpoint,
    convert_dpvo_state,
    corr_columns_to_salientvo,
    read_dpvo_checkpoint,
)
from salientvo.nn.encoder import normalise_images
from salientvo.nn.network import SalientVONet, load_weights
from tests.nn.dpvo_state import LEGACY_SHAPES, dpvo_shapes, dpvo_state_dict, save_dpvo_checkpoint

DOC = Path(__file__).resolve().parents[2] / "docs" / "dpvo.md"


@pytest.fixture(scope="module")
def dpvo_state() -> dict[str, torch.Tensor]:
    return dpvo_state_dict(seed=0)


def test_the_table_maps_every_dpvo_tensor_onto_the_paper_network():
    shapes = dpvo_shapes()
    assert [m.dpvo for m in DPVO_KEY_MAP] == list(shapes)  # DPVO's state-dict order
    assert all(m.shape == shapes[m.dpvo] for m in DPVO_KEY_MAP)
    ours = SalientVONet(DPVO_NETWORK).state_dict()
    assert sorted(m.salientvo for m in DPVO_KEY_MAP) == sorted(ours)
    assert all(tuple(ours[m.salientvo].shape) == m.shape for m in DPVO_KEY_MAP)
    assert (DPVO_TENSORS, DPVO_VALUES) == (94, 3_384_324)
    legacy = sum(torch.Size(s).numel() for s in LEGACY_SHAPES.values())
    assert (DPVO_TENSORS + len(LEGACY_SHAPES), DPVO_VALUES + legacy) == (98, 3_532_549)


def test_the_documented_table_is_the_code_table():
    row = re.compile(r"^\| `([\w.]+)` \| `([\w.]+)` \| \(([\d, ]+)\) \| `([\w-]+)` \|$", re.M)
    rows = row.findall(DOC.read_text())
    documented = [
        (a, b, tuple(int(v) for v in s.split(",") if v.strip()), t) for a, b, s, t in rows
    ]
    assert documented == [(m.dpvo, m.salientvo, m.shape, str(m.transform)) for m in DPVO_KEY_MAP]


@pytest.mark.parametrize("prefix", ["", "module."])
def test_a_checkpoint_converts_with_or_without_the_parallel_prefix(tmp_path, dpvo_state, prefix):
    state = {prefix + k: v for k, v in dpvo_state.items()}
    source = save_dpvo_checkpoint(tmp_path / "dpvo.pth", state)
    report = convert_dpvo_checkpoint(source, tmp_path / "out" / "dpvo.safetensors")
    checkpoint = report.checkpoint
    assert (checkpoint.tensors_in_file, checkpoint.values_in_file) == (98, 3_532_549)
    assert (report.tensors_written, report.values_written) == (94, 3_384_324)
    assert checkpoint.parallel_prefix == bool(prefix)
    assert sorted(checkpoint.dropped_keys) == sorted(prefix + k for k in LEGACY_SHAPES)
    model = load_weights(report.output)
    assert model.config == DPVO_NETWORK and model.training_size == (640, 480)
    with safe_open(str(report.output), framework="pt") as handle:
        metadata = handle.metadata()
    assert metadata[SOURCE_SHA256_KEY] == hashlib.sha256(source.read_bytes()).hexdigest()
    assert metadata["salientvo.converted_from"] == "dpvo"
    loaded = model.state_dict()
    for m in DPVO_KEY_MAP:
        if m.transform is Transform.COPY:
            assert torch.equal(loaded[m.salientvo], dpvo_state[m.dpvo]), m.dpvo
    assert torch.equal(
        loaded["fnet.stem.0.weight"], dpvo_state["patchify.fnet.conv1.weight"][:, [2, 1, 0]]
    )
    assert torch.equal(loaded["inet.head.bias"], dpvo_state["patchify.inet.conv2.bias"] / 4)


def test_half_precision_checkpoints_convert_to_float32(tmp_path):
    state = dpvo_state_dict(seed=1, legacy=False, dtype=torch.float16)
    checkpoint = read_dpvo_checkpoint(save_dpvo_checkpoint(tmp_path / "half.pth", state))
    assert {t.dtype for t in checkpoint.state.values()} == {torch.float32}
    assert checkpoint.dropped_keys == ()


def _refused(tmp_path: Path, state, match: str) -> str:
    path = tmp_path / "bad.pth"
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=match) as info:
        read_dpvo_checkpoint(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    return message


def test_a_missing_an_extra_or_a_misshaped_key_is_refused_by_name(tmp_path, dpvo_state):
    missing = {k: v for k, v in dpvo_state.items() if k != "update.gru.1.res.2.bias"}
    _refused(tmp_path, missing, r"missing key 'update\.gru\.1\.res\.2\.bias' \(1 of its 94")
    extra = {**dpvo_state, "module.update.extra.weight": torch.zeros(3)}
    _refused(tmp_path, extra, r"unknown key 'update\.extra\.weight' \(1 not in DPVO's network\)")
    shaped = {**dpvo_state, "update.corr.0.weight": torch.zeros(384, 881)}
    _refused(tmp_path, shaped, r"'update\.corr\.0\.weight' has shape \(384, 881\).*\(384, 882\)")
    integers = {**dpvo_state, "update.d.1.bias": torch.zeros(2, dtype=torch.long)}
    _refused(tmp_path, integers, r"'update\.d\.1\.bias' holds torch\.int64, not floats")
    nan = {**dpvo_state, "update.w.1.bias": torch.tensor([0.0, float("nan")])}
    _refused(tmp_path, nan, "non-finite")
    twice = {**dpvo_state, "module.update.d.1.bias": torch.zeros(2)}
    _refused(tmp_path, twice, "appears twice")


class Payload:
    """Not a tensor: unpickling it would need this class (and could run its code)."""


def test_pickles_of_anything_but_tensors_are_refused_without_running_them(tmp_path, dpvo_state):
    message = _refused(tmp_path, {**dpvo_state, "extra": Payload()}, "refused")
    assert "Payload" in message and "state_dict" in message
    _refused(tmp_path, {"model": dpvo_state}, r"key 'model' holds a dict, not a tensor")
    _refused(tmp_path, torch.zeros(3), "holds a Tensor, not a state dict")


def test_missing_and_corrupt_files_give_one_line(tmp_path, dpvo_state):
    with pytest.raises(CheckpointError, match="checkpoint not found"):
        read_dpvo_checkpoint(tmp_path / "none.pth")
    with pytest.raises(CheckpointError, match="is a folder"):
        read_dpvo_checkpoint(tmp_path)
    buffer = io.BytesIO()
    torch.save(dpvo_state, buffer)
    for name, data in {
        "truncated.pth": buffer.getvalue()[:5000],
        "zeros.pth": b"\x00" * 64,
        "empty.pth": b"",
        "text.pth": b"not a checkpoint\n",
    }.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(CheckpointError, match=r"not a (readable )?PyTorch checkpoint") as info:
            read_dpvo_checkpoint(tmp_path / name)
        assert "\n" not in str(info.value), name


def test_the_output_never_overwrites_the_checkpoint(tmp_path, dpvo_state):
    source = save_dpvo_checkpoint(tmp_path / "dpvo.pth", dpvo_state)
    with pytest.raises(CheckpointError, match="overwrite the checkpoint"):
        convert_dpvo_checkpoint(source, source)


# --------------------------------------------------------------------------- exactness


def _dpvo_index(ox: int, oy: int, py: int, px: int, level: int) -> int:
    return (((ox * 7 + oy) * 3 + py) * 3 + px) * 2 + level


def _our_index(ox: int, oy: int, py: int, px: int, level: int) -> int:
    return ((level * 3 + py) * 3 + px) * 49 + oy * 7 + ox


def _dpvo_layout(ours: torch.Tensor) -> torch.Tensor:
    """Our (E, 882) correlation features re-laid out in DPVO's order, entry by entry."""
    out = torch.empty_like(ours)
    for ox in range(7):
        for oy in range(7):
            for py in range(3):
                for px in range(3):
                    for level in range(2):
                        out[:, _dpvo_index(ox, oy, py, px, level)] = ours[
                            :, _our_index(ox, oy, py, px, level)
                        ]
    return out


def test_the_corr_permutation_gives_the_same_first_layer_output():
    g = torch.Generator().manual_seed(0)
    weight = torch.randn(384, 882, generator=g, dtype=torch.float64)
    ours = torch.randn(5, 882, generator=g, dtype=torch.float64)
    converted = corr_columns_to_salientvo(weight)
    torch.testing.assert_close(_dpvo_layout(ours) @ weight.T, ours @ converted.T)
    assert torch.equal(torch.sort(converted, dim=1).values, torch.sort(weight, dim=1).values)


def _bilinear_zero_outside(fmap: torch.Tensor, x: float, y: float) -> torch.Tensor:
    """(C,) bilinear sample of (C, H, W) at (x, y); integer corners outside read zero."""
    C, H, W = fmap.shape
    x0, y0 = int(torch.floor(torch.tensor(x))), int(torch.floor(torch.tensor(y)))
    dx, dy = x - x0, y - y0
    out = torch.zeros(C, dtype=fmap.dtype)
    for cx, wx in ((x0, 1 - dx), (x0 + 1, dx)):
        for cy, wy in ((y0, 1 - dy), (y0 + 1, dy)):
            if 0 <= cx < W and 0 <= cy < H:
                out += wx * wy * fmap[:, cy, cx]
    return out


def _dpvo_correlation(levels, gmap, patch, target, coords) -> torch.Tensor:
    """DPVO's correlation as its CUDA kernel defines it (a loop): level l (pooling s) is
    looked up at coords / s, offsets ox, oy in -3..3, features in DPVO's order."""
    E = len(patch)
    out = torch.zeros(E, 882, dtype=gmap.dtype)
    for e in range(E):
        for py in range(3):
            for px in range(3):
                feature = gmap[patch[e], :, py, px]
                for level, (fmap, s) in enumerate(zip(levels, (1, 4), strict=True)):
                    x, y = (coords[e, py, px] / s).tolist()
                    for ox in range(7):
                        for oy in range(7):
                            value = _bilinear_zero_outside(fmap[target[e]], x + ox - 3, y + oy - 3)
                            out[e, _dpvo_index(ox, oy, py, px, level)] = value @ feature
    return out


def test_dpvo_correlation_through_its_weight_equals_ours_through_the_converted_weight():
    g = torch.Generator().manual_seed(3)
    fmap = torch.randn(2, 6, 16, 20, generator=g, dtype=torch.float64)
    levels = [fmap, torch.nn.functional.avg_pool2d(fmap, 4, stride=4)]
    centres = torch.tensor([[3.0, 4.0], [12.0, 9.0], [18.0, 14.0]])
    gmap = patch_features(fmap, torch.tensor([0, 1, 1]), centres, 1)
    patch, target = torch.tensor([0, 1, 2, 0]), torch.tensor([1, 0, 0, 1])
    grid = torch.stack(
        torch.meshgrid(torch.arange(-1.0, 2), torch.arange(-1.0, 2), indexing="xy"), -1
    )
    shift = torch.tensor([[0.3, -0.7], [2.6, 1.5], [-1.4, 0.9], [-3.2, 6.1]])
    coords = (centres[patch][:, None, None] + grid + shift[:, None, None]).double()
    pyramid = feature_pyramid(fmap, (1, 4))
    ours = correlate(pyramid, (1, 4), gmap, patch, target, coords, 3, CorrLevelCoords.SCALED)
    theirs = _dpvo_correlation(levels, gmap, patch, target, coords)
    torch.testing.assert_close(_dpvo_layout(ours), theirs, rtol=1e-12, atol=1e-12)
    weight = torch.randn(384, 882, generator=g, dtype=torch.float64)
    torch.testing.assert_close(theirs @ weight.T, ours @ corr_columns_to_salientvo(weight).T)
    # salientvo's own lookup of the 1/16 level is elsewhere: not DPVO's values
    centred = correlate(pyramid, (1, 4), gmap, patch, target, coords, 3)
    assert not torch.allclose(_dpvo_layout(centred), theirs)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_the_stem_flip_and_head_quarter_make_rgb_features_equal_dpvo_bgr_features(
    dpvo_state, dtype
):
    """Our encoders with the converted weights on RGB = our encoders with DPVO's weights
    renamed only (no flip, no ÷4) on the same image as BGR, divided by 4 (DPVO's
    Patchifier), both with DPVO's input normalisation."""
    renamed = {m.salientvo: dpvo_state[m.dpvo] for m in DPVO_KEY_MAP}
    as_dpvo, converted = SalientVONet(DPVO_NETWORK), SalientVONet(DPVO_NETWORK)
    as_dpvo.load_state_dict(renamed)
    converted.load_state_dict(convert_dpvo_state(dpvo_state))
    as_dpvo, converted = as_dpvo.to(dtype).eval(), converted.to(dtype).eval()
    g = torch.Generator().manual_seed(5)
    rgb = torch.randint(0, 256, (2, 3, 32, 48), generator=g, dtype=torch.uint8)
    bgr = rgb.flip(1)
    x_rgb = normalise_images(rgb, DPVO_NETWORK.input_range).to(dtype)
    x_bgr = normalise_images(bgr, DPVO_NETWORK.input_range).to(dtype)
    tolerance = {"rtol": 1e-10, "atol": 1e-10} if dtype == torch.float64 else {}
    with torch.no_grad():
        for encoder in ("fnet", "inet"):
            got = getattr(converted, encoder)(x_rgb)
            want = getattr(as_dpvo, encoder)(x_bgr) / 4.0
            torch.testing.assert_close(got, want, **tolerance)


def test_dpvo_normalisation_is_dpvos_and_the_default_is_unchanged():
    images = torch.arange(256, dtype=torch.uint8).reshape(1, 1, 16, 16).expand(1, 3, 16, 16)
    assert torch.equal(normalise_images(images), images.float() / 127.5 - 1.0)
    dpvo = normalise_images(images, DPVO_NETWORK.input_range)
    torch.testing.assert_close(dpvo, 2 * (images.float() / 255.0) - 0.5, rtol=0, atol=2e-7)
    assert float(dpvo.min()) == -0.5 and float(dpvo.max()) == 1.5
