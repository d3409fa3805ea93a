"""``salientvo convert --from dpvo``: a DPVO checkpoint (DPVO's key names and shapes,
random values) → a weights file the odometry runs with the ``dpvo`` preset; every bad
checkpoint is refused in one line with exit status 2."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from salientvo.cli import run as run_command
from salientvo.cli.main import main
from salientvo.data.synthetic.motion import MotionConfig
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.geometry.trajectory import Trajectory
from salientvo.nn.config import DPVO_NETWORK
from salientvo.nn.network import load_weights
from salientvo.vo.config import DPVO_PRESET
from tests.nn.dpvo_state import dpvo_state_dict, save_dpvo_checkpoint

FRAMES = 10
#: frames per second of the rendered walk: enough motion per frame that no frame is static
#: and the graph initialises after 8 frames and tracks the last 2
FPS = 2.0


@pytest.fixture(scope="module")
def dpvo_state() -> dict[str, torch.Tensor]:
    return dpvo_state_dict(seed=0, prefix="module.")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, dpvo_state) -> Path:
    """As DPVO's released file: keys prefixed ``module.``, the 4 legacy tensors in."""
    return save_dpvo_checkpoint(tmp_path_factory.mktemp("dpvo") / "dpvo.pth", dpvo_state)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("convert") / "seq"
    config = SynthConfig(frames=FRAMES, seed=2, width=160, height=120, motion=MotionConfig(fps=FPS))
    render_sequence(config, out)
    (out / "calib.txt").write_text("80 80 80 60\n")
    return out


def convert(source: Path, out: Path) -> int:
    return main(["convert", "--from", "dpvo", str(source), "--out", str(out)])


def test_convert_then_run_with_the_dpvo_preset(checkpoint, sequence, tmp_path, capsys, monkeypatch):
    weights = tmp_path / "models" / "dpvo.safetensors"
    assert convert(checkpoint, weights) == 0
    out = capsys.readouterr().out
    assert "98 tensors, 3,532,549 values (keys prefixed 'module.')" in out
    assert "4 unused legacy tensors (update.lmbda.*) dropped" in out
    assert "94 tensors, 3,384,324 values" in out and "--preset dpvo" in out
    assert load_weights(weights).config == DPVO_NETWORK

    built = []
    build_odometry = run_command.build_odometry

    def recording_build(*args, **kwargs):
        built.append(build_odometry(*args, **kwargs))
        return built[-1]

    monkeypatch.setattr(run_command, "build_odometry", recording_build)
    trajectory = tmp_path / "traj.txt"
    args = ["run", "--images", str(sequence / "image_left"), "--calib", str(sequence / "calib.txt")]
    args += ["--out", str(trajectory), "--fps", str(FPS), "--weights", str(weights)]
    args += ["--preset", "dpvo"]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "RANDOM" not in captured.err and str(weights) in captured.out
    assert len(Trajectory.load_tum(trajectory)) == FRAMES
    # the preset as it is (random patches: `run` keeps the preset's selection), DPVO's grid
    vo = built[0].odometry
    assert vo.config == DPVO_PRESET and vo.grid == DPVO_NETWORK.feature_grid
    # initialised on the 8th frame (12 updates), then tracked frame by frame
    assert vo.initialised and len(vo.edge_counts) > DPVO_PRESET.init_iterations


def _expect_refusal(source: Path, out: Path, capsys, match: str) -> None:
    assert convert(source, out) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("salientvo convert: error: ") and "\n" not in err, err
    assert match in err, err
    assert out.is_dir() or not out.exists()  # nothing written


class Payload:
    """A pickled object that is not a tensor."""


def test_bad_checkpoints_are_refused_in_one_line(tmp_path, dpvo_state, capsys):
    out = tmp_path / "out.safetensors"
    missing = dict(dpvo_state)
    del missing["module.patchify.inet.conv2.bias"]
    cases = {
        "missing": (missing, "missing key 'patchify.inet.conv2.bias'"),
        "extra": ({**dpvo_state, "module.update.x": torch.zeros(1)}, "unknown key 'update.x'"),
        "shape": (
            {**dpvo_state, "module.update.d.1.weight": torch.zeros(3, 384)},
            "'update.d.1.weight' has shape (3, 384), DPVO's network has (2, 384)",
        ),
        "object": ({**dpvo_state, "module.extra": Payload()}, "refused"),
    }
    for name, (state, match) in cases.items():
        _expect_refusal(save_dpvo_checkpoint(tmp_path / f"{name}.pth", state), out, capsys, match)
    _expect_refusal(tmp_path / "absent.pth", out, capsys, "checkpoint not found")
    (tmp_path / "corrupt.pth").write_bytes(b"\x80\x02junk" * 10)
    _expect_refusal(tmp_path / "corrupt.pth", out, capsys, "not a")
    (tmp_path / "a_folder").mkdir()
    _expect_refusal(tmp_path / "missing.pth", tmp_path / "a_folder", capsys, "is a folder")


def test_the_command_prints_no_traceback_and_knows_only_dpvo(tmp_path):
    (tmp_path / "corrupt.pth").write_bytes(b"PK\x03\x04 not really a zip")
    command = [sys.executable, "-m", "salientvo", "convert", "--from", "dpvo"]
    proc = subprocess.run(
        [*command, str(tmp_path / "corrupt.pth"), "--out", str(tmp_path / "o.safetensors")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    other = [sys.executable, "-m", "salientvo", "convert", "--from", "droid", "x", "--out", "y"]
    proc = subprocess.run(other, capture_output=True, text=True)
    assert proc.returncode == 2 and "invalid choice: 'droid'" in proc.stderr
