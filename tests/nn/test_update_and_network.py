import pytest
import torch

from salientvo.nn.config import CPU_NETWORK, PAPER_NETWORK, NetworkConfig
from salientvo.nn.network import WeightsError, load_weights, random_network, save_weights
from salientvo.nn.update import SoftAggregate, track_neighbours

SMALL = NetworkConfig(feature_dim=16, context_dim=32, encoder_width=8)


def test_track_neighbours_find_the_same_patch_in_the_adjacent_frames():
    patch = torch.tensor([0, 0, 0, 1, 1, 2])
    target = torch.tensor([3, 4, 6, 4, 5, 2])
    prev, nxt = track_neighbours(patch, target)
    assert prev.tolist() == [-1, 0, -1, -1, 3, -1]
    assert nxt.tolist() == [1, -1, -1, 4, -1, -1]


def test_soft_aggregate_is_a_softmax_weighted_mean_per_group():
    torch.manual_seed(0)
    agg = SoftAggregate(4).double()
    x = torch.randn(6, 4, dtype=torch.float64)
    keys = torch.tensor([7, 3, 7, 7, 3, 9])
    got = agg(x, keys)
    for key in (3, 7, 9):
        members = keys == key
        w = torch.softmax(agg.g(x[members]), dim=0)
        expected = agg.h((agg.f(x[members]) * w).sum(0))
        torch.testing.assert_close(got[members], expected.expand(int(members.sum()), 4))


def test_update_operator_outputs_flow_and_weights_in_range():
    net = random_network(SMALL, seed=0)
    E = 40
    g = torch.Generator().manual_seed(1)
    out = net.update(
        torch.zeros(E, 32),
        torch.randn(E, 32, generator=g),
        torch.randn(E, SMALL.corr_features, generator=g),
        torch.randint(0, 4, (E,), generator=g),
        torch.randint(0, 6, (E,), generator=g),
        torch.randint(0, 10, (E,), generator=g),
    )
    assert out.delta.shape == (E, 2) and out.weight.shape == (E, 2) and out.hidden.shape == (E, 32)
    assert bool(((out.weight > 0) & (out.weight < 1)).all())


def test_encoders_give_quarter_resolution_maps():
    net = random_network(SMALL, seed=0)
    enc = net.encode(torch.randint(0, 256, (2, 3, 48, 64), dtype=torch.uint8))
    assert enc.matching.shape == (2, 16, 12, 16) and enc.context.shape == (2, 32, 12, 16)
    with pytest.raises(ValueError, match="multiples of 4"):
        net.encode(torch.zeros(1, 3, 50, 64))


def test_presets():
    assert (PAPER_NETWORK.feature_dim, PAPER_NETWORK.context_dim) == (128, 384)
    assert (CPU_NETWORK.feature_dim, CPU_NETWORK.context_dim) == (64, 128)
    assert PAPER_NETWORK.corr_features == 2 * 9 * 49
    assert NetworkConfig.from_json(CPU_NETWORK.to_json()) == CPU_NETWORK


def test_seeded_initialisation_is_reproducible():
    a, b, c = random_network(SMALL, 5), random_network(SMALL, 5), random_network(SMALL, 6)
    for (k, va), vb, _vc in zip(
        a.state_dict().items(), b.state_dict().values(), c.state_dict().values(), strict=True
    ):
        assert torch.equal(va, vb), k
    assert any(
        not torch.equal(va, vc)
        for va, vc in zip(a.state_dict().values(), c.state_dict().values(), strict=True)
        if va.numel() > 1
    )


def test_weights_round_trip_with_the_architecture_in_the_metadata(tmp_path):
    net = random_network(SMALL, 3)
    save_weights(net, tmp_path / "w.safetensors", metadata={"trained_on": "nothing"})
    back = load_weights(tmp_path / "w.safetensors")
    assert back.config == SMALL and back.training_size is None
    for k, v in net.state_dict().items():
        assert torch.equal(v, back.state_dict()[k])
    net.training_size = (320, 240)
    save_weights(net, tmp_path / "sized.safetensors")
    assert load_weights(tmp_path / "sized.safetensors").training_size == (320, 240)


def test_the_shipped_model_records_its_training_size():
    from salientvo.models import shipped_weights

    assert load_weights(shipped_weights(CPU_NETWORK)).training_size == (320, 240)


def test_a_bad_training_size_is_refused(tmp_path):
    from safetensors.torch import save_file

    state = random_network(SMALL, 0).state_dict()
    for bad in ("320", "0x240", "axb"):
        meta = {"salientvo.network": SMALL.to_json(), "salientvo.training_size": bad}
        save_file(state, str(tmp_path / "w.safetensors"), metadata=meta)
        with pytest.raises(WeightsError, match=r"invalid salientvo\.training_size"):
            load_weights(tmp_path / "w.safetensors")


def test_bad_weights_files_give_clear_errors(tmp_path):
    with pytest.raises(WeightsError, match="weights file not found"):
        load_weights(tmp_path / "none.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(WeightsError, match="not a readable safetensors"):
        load_weights(tmp_path / "junk.safetensors")
    torch.save({"a": torch.zeros(1)}, tmp_path / "pickled.pt")  # a pickle is never loaded
    with pytest.raises(WeightsError, match="not a readable safetensors"):
        load_weights(tmp_path / "pickled.pt")
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(tmp_path / "nometa.safetensors"))
    with pytest.raises(WeightsError, match=r"no 'salientvo\.network' architecture"):
        load_weights(tmp_path / "nometa.safetensors")
    # Tensors of another architecture under this one's metadata.
    state = {k: v for k, v in random_network(CPU_NETWORK, 0).state_dict().items()}
    save_file(
        state,
        str(tmp_path / "mismatch.safetensors"),
        metadata={"salientvo.network": SMALL.to_json()},
    )
    with pytest.raises(WeightsError, match=r"do not fit the architecture.*wrong shape"):
        load_weights(tmp_path / "mismatch.safetensors")
