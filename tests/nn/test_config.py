"""The architecture in the weights metadata: the settings added for DPVO's conventions
default to the behaviour before them, and files without them read as before."""

import json

import pytest
import torch
from safetensors.torch import save_file

from salientvo.nn.config import (
    CPU_NETWORK,
    DPVO_NETWORK,
    OPTIONAL_SINCE_FIRST_RELEASE,
    PAPER_NETWORK,
    CorrLevelCoords,
    NetworkConfig,
)
from salientvo.nn.network import WeightsError, load_weights, random_network

SMALL = NetworkConfig(feature_dim=16, context_dim=32, encoder_width=8)
#: the architecture JSON as files written before the DPVO settings hold it
FIRST_RELEASE_JSON = (
    '{"context_dim": 32, "corr_levels": [1, 4], "corr_radius": 3, "encoder_width": 8, '
    '"feature_dim": 16, "patch_radius": 1}'
)


def test_default_settings_are_left_out_of_the_json_so_old_files_read_the_same():
    assert SMALL.to_json() == FIRST_RELEASE_JSON
    assert NetworkConfig.from_json(FIRST_RELEASE_JSON) == SMALL
    old = NetworkConfig.from_json(FIRST_RELEASE_JSON)
    assert old.input_range == (-1.0, 1.0) and old.grid_offset == 1.5
    assert old.corr_level_coords is CorrLevelCoords.CENTRED
    assert not set(OPTIONAL_SINCE_FIRST_RELEASE) & set(json.loads(CPU_NETWORK.to_json()))


def test_dpvo_settings_round_trip():
    data = json.loads(DPVO_NETWORK.to_json())
    assert data["input_range"] == [-0.5, 1.5] and data["grid_offset"] == 0.0
    assert data["corr_level_coords"] == "scaled"
    back = NetworkConfig.from_json(DPVO_NETWORK.to_json())
    assert back == DPVO_NETWORK and hash(back) == hash(DPVO_NETWORK)
    assert back != PAPER_NETWORK


def test_an_oriented_confidence_round_trips_and_needs_a_footprint():
    oriented = NetworkConfig(
        feature_dim=16, context_dim=32, encoder_width=8, orientation_footprint=5
    )
    assert json.loads(oriented.to_json())["orientation_footprint"] == 5
    assert NetworkConfig.from_json(oriented.to_json()) == oriented and oriented.oriented
    assert not SMALL.oriented
    with pytest.raises(ValueError, match="orientation_footprint must be >= 0"):
        NetworkConfig(orientation_footprint=-1)


def test_the_shipped_model_has_todays_conventions():
    from salientvo.models import shipped_weights

    model = load_weights(shipped_weights(CPU_NETWORK))
    assert model.config == CPU_NETWORK and model.config.feature_grid.offset == 1.5


@pytest.mark.parametrize(
    "bad",
    [
        {"input_range": [1.0, 1.0]},
        {"input_range": [0.0]},
        {"corr_level_coords": "sideways"},
        {"grid_offset": float("nan")},
        {"no_such_setting": 1},
    ],
)
def test_bad_settings_in_a_file_are_refused(tmp_path, bad):
    data = {**json.loads(SMALL.to_json()), **bad}
    state = {k: v.contiguous() for k, v in random_network(SMALL, 0).state_dict().items()}
    save_file(
        state, str(tmp_path / "w.safetensors"), metadata={"salientvo.network": json.dumps(data)}
    )
    with pytest.raises(WeightsError, match="invalid architecture metadata"):
        load_weights(tmp_path / "w.safetensors")


def test_dpvo_input_range_changes_what_the_encoders_see():
    net = random_network(SMALL, 0)
    image = torch.full((1, 3, 16, 16), 255, dtype=torch.uint8)
    dpvo = random_network(
        NetworkConfig(**{**json.loads(SMALL.to_json()), "input_range": [-0.5, 1.5]}), 0
    )
    dpvo.load_state_dict(net.state_dict())
    with torch.no_grad():
        a, b = net.encode(image).context, dpvo.encode(image).context
        shifted = net.inet(torch.full((1, 3, 16, 16), 1.5))
    assert not torch.equal(a, b) and torch.equal(b, shifted)
