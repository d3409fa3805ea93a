"""Regression guard: the pose unroll's loss and gradient on fixed clips, bit for bit.

The shipped weights, the ``small`` recipe's pose and refine stages (and the pose stage
from the disturbed start with motion-model frames), on clips of a seeded render with a
fixed generator: the loss and the gradient's norm must equal the values recorded in
``tests/train/expected/unroll_loss.json`` on the recording machine
(``tests/vo/expected/fingerprint.json``; elsewhere: within a relative tolerance). A change
that is meant to alter the unroll rewrites the file (``pytest --update-expected``) in a
commit of its own, with its measured effect.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from salientvo.data.synthetic.motion import MotionConfig, MotionKind
from salientvo.data.synthetic.scene import SceneFamily
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import read_tartanair
from salientvo.models import shipped_weights
from salientvo.nn.network import load_weights
from salientvo.train.clips import load_clip, pose_distance_matrix, posed_frames, sample_clip_frames
from salientvo.train.config import PerturbedStart, PoseStageConfig
from salientvo.train.losses import ScaleMode
from salientvo.train.recipes import SMALL_RECIPE
from salientvo.train.unroll import pose_unroll_loss
from tests.vo.test_trajectory_regression import FINGERPRINT_FILE, machine_fingerprint

EXPECTED_FILE = Path(__file__).with_name("expected") / "unroll_loss.json"
#: off the recording machine: relative difference of loss and gradient norm that passes
FOREIGN_MACHINE_RTOL = 1e-3
CLIP_SEED = 7

CASES: dict[str, tuple[PoseStageConfig, ScaleMode]] = {
    "pose": (SMALL_RECIPE.pose, ScaleMode.NORMALISED),
    "pose-umeyama": (SMALL_RECIPE.pose, ScaleMode.UMEYAMA),
    "refine": (SMALL_RECIPE.refine, ScaleMode.UMEYAMA),
    "pose-disturbed-motion-model": (
        replace(
            SMALL_RECIPE.pose,
            start=PerturbedStart(added_frames_from_motion_model=True),
            translation_damping=0.9,
            rotation_damping=0.5,
        ),
        ScaleMode.NORMALISED,
    ),
}


@pytest.fixture(autouse=True)
def deterministic():
    """As the training loop runs: the backward of advanced indexing is not deterministic on
    several CPU threads otherwise."""
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    yield
    torch.use_deterministic_algorithms(previous)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory: pytest.TempPathFactory):
    config = SynthConfig(
        frames=24,
        seed=31,
        scene=SceneFamily.ROOM,
        motion=MotionConfig(kind=MotionKind.HANDHELD),
        width=320,
        height=240,
        supersample=1,
        texture_count=8,
        photos=None,
    )
    folder = tmp_path_factory.mktemp("unroll_regression") / "seq"
    render_sequence(config, folder)
    return read_tartanair(folder)


def _loss_and_gradient(sequence, config: PoseStageConfig, mode: ScaleMode) -> dict[str, float]:
    model = load_weights(shipped_weights(SMALL_RECIPE.network))
    model.train()
    rng = np.random.default_rng(CLIP_SEED)
    posed = posed_frames(sequence)
    frames = sample_clip_frames(pose_distance_matrix(posed.T_world_cam), config.clip, rng)
    clip = load_clip(posed, frames, config.clip, config.augment, rng)
    generator = torch.Generator().manual_seed(CLIP_SEED)
    out = pose_unroll_loss(model, clip, config, mode, generator)
    out.total.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    grad_norm = math.sqrt(sum(float(g.double().pow(2).sum()) for g in grads))
    return {"loss": float(out.total.detach()), "grad_norm": grad_norm, "edges": out.edges}


@pytest.mark.parametrize("name", list(CASES))
def test_unroll_loss_matches_recording(name: str, sequence, request) -> None:
    config, mode = CASES[name]
    got = _loss_and_gradient(sequence, config, mode)
    recorded = json.loads(EXPECTED_FILE.read_text()) if EXPECTED_FILE.is_file() else {}
    if request.config.getoption("--update-expected"):
        EXPECTED_FILE.parent.mkdir(exist_ok=True)
        recorded[name] = got
        EXPECTED_FILE.write_text(json.dumps(recorded, indent=2, sort_keys=True) + "\n")
        return
    expected = recorded[name]
    assert got["edges"] == expected["edges"]
    if json.loads(FINGERPRINT_FILE.read_text()) == machine_fingerprint():
        assert got == expected
    else:
        for key in ("loss", "grad_norm"):
            assert got[key] == pytest.approx(expected[key], rel=FOREIGN_MACHINE_RTOL)
