"""The shipped model: a small safetensors file of the CPU architecture, the default of the
CPU preset, trained on nothing that is evaluated on."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors import safe_open

from salientvo.data.tartanair import read_tartanair
from salientvo.models import CPU_MODEL_FILE, shipped_weights
from salientvo.nn.config import CPU_NETWORK, PAPER_NETWORK
from salientvo.nn.network import load_weights
from salientvo.vo.config import CPU_PRESET
from salientvo.vo.factory import build_odometry
from tests.helpers import SEQUENCES, shared_sequence

MAX_SIZE_MB = 25
MANIFEST = (
    Path(__file__).resolve().parents[2]
    / "src"
    / "salientvo"
    / "models"
    / (CPU_MODEL_FILE.replace(".safetensors", ".manifest.json"))
)
#: the shared evaluation sequences' names (training on any of them would void its figures)
EVALUATION_NAMES = (
    "tartanair_hospital_p000",
    "kitti_odometry_06_first51",
    "euroc_v1_01_easy_first95",
    "tum_fr3_long_office_household_17",
)


def test_the_shipped_model_is_small_and_of_the_cpu_architecture() -> None:
    path = shipped_weights(CPU_NETWORK)
    assert path is not None and path.name == CPU_MODEL_FILE
    assert path.stat().st_size < MAX_SIZE_MB * 2**20
    assert load_weights(path).config == CPU_NETWORK
    assert shipped_weights(PAPER_NETWORK) is None


def test_the_cpu_preset_runs_the_shipped_model_by_default() -> None:
    setup = build_odometry(CPU_PRESET, None)
    assert not setup.random_weights and setup.weights.endswith(CPU_MODEL_FILE)


def test_the_training_manifest_holds_no_evaluation_sequence() -> None:
    manifest = json.loads(MANIFEST.read_text())
    text = json.dumps(manifest)
    assert manifest["photos"] and manifest["sequences"]
    assert "shared/data/sequences" not in text and str(SEQUENCES) not in text
    for name in EVALUATION_NAMES:
        assert name not in text


def test_the_manifest_and_the_weights_name_the_same_stages() -> None:
    manifest = json.loads(MANIFEST.read_text())
    with safe_open(str(shipped_weights(CPU_NETWORK)), "pt") as weights:
        stages = json.loads(weights.metadata()["salientvo.stages"])
    assert stages == manifest["stages"]
    assert all(stage["steps"] > 0 for stage in stages.values())
    # a scene rendered at two frame rates is two training sequences of one name, and
    # datasets of two seeds share names: a sequence is its name, frame rate and seed
    for key in ("sequences", "validation"):
        keys = [(s["name"], s["fps"], s["seed"]) for s in manifest[key]]
        assert len(keys) == len(set(keys))
        assert all(fps > 0 and isinstance(seed, int) for _, fps, seed in keys)


@pytest.mark.slow
def test_the_shipped_model_poses_every_hospital_frame() -> None:
    seq = read_tartanair(shared_sequence("tartanair_hospital_p000"))
    vo = build_odometry(CPU_PRESET, None).odometry
    K = torch.tensor(seq.calibration.intrinsics)
    for i in range(len(seq)):
        vo.track(torch.from_numpy(seq.image(i)).permute(2, 0, 1).contiguous(), float(i), K)
    trajectory = vo.finish()
    assert len(trajectory) == len(seq) == 189
    assert bool(torch.isfinite(trajectory.T_world_cam.data).all())
