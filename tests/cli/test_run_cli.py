"""``salientvo run`` end to end: outputs, determinism, interruption, and every bad input."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.geometry.trajectory import Trajectory
from salientvo.models import CPU_MODEL_FILE
from salientvo.nn.config import CPU_NETWORK
from salientvo.nn.network import random_network, save_weights
from tests.helpers import shared_sequence

FRAMES = 24


@pytest.fixture(scope="module")
def sequence(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "seq"
    render_sequence(SynthConfig(frames=FRAMES, seed=2, width=160, height=120), out)
    (out / "calib.txt").write_text("80 80 80 60\n")
    return out


def run_cli(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "salientvo", "run", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_writes_a_pose_for_every_frame_a_plot_and_a_point_cloud(sequence, tmp_path):
    out = tmp_path / "traj.txt"
    proc = run_cli(
        "--images",
        sequence / "image_left",
        "--calib",
        sequence / "calib.txt",
        "--out",
        out,
        "--fps",
        10,
        "--plot",
        tmp_path / "traj.png",
        "--save-ply",
        tmp_path / "points.ply",
    )
    assert proc.returncode == 0, proc.stderr
    # The CPU preset runs the shipped model by default.
    assert "RANDOM" not in proc.stderr and CPU_MODEL_FILE in proc.stdout
    traj = Trajectory.load_tum(out)
    assert len(traj) == FRAMES
    np.testing.assert_allclose(traj.timestamps.numpy(), np.arange(FRAMES) / 10.0)
    assert cv2.imread(str(tmp_path / "traj.png")) is not None
    ply = (tmp_path / "points.ply").read_text().splitlines()
    assert ply[0] == "ply" and int(ply[2].split()[-1]) > 0


def test_two_runs_give_identical_files_and_stride_is_reported(sequence, tmp_path):
    args = ["--images", sequence / "image_left", "--calib", sequence / "calib.txt"]
    a = run_cli(*args, "--out", tmp_path / "a.txt")
    b = run_cli(*args, "--out", tmp_path / "b.txt")
    assert a.returncode == 0 and b.returncode == 0
    assert (tmp_path / "a.txt").read_bytes() == (tmp_path / "b.txt").read_bytes()
    c = run_cli(*args, "--out", tmp_path / "c.txt", "--stride", 2)
    assert c.returncode == 0 and "--stride 2: every 2-th" in c.stdout
    assert len(Trajectory.load_tum(tmp_path / "c.txt")) == FRAMES // 2


def test_bfloat16_runs_on_the_cpu(sequence, tmp_path):
    args = ["--images", sequence / "image_left", "--calib", sequence / "calib.txt", "--fps", 10]
    a = run_cli(*args, "--out", tmp_path / "f32.txt")
    b = run_cli(*args, "--out", tmp_path / "bf16.txt", "--precision", "bfloat16")
    assert a.returncode == 0 and b.returncode == 0, b.stderr
    full = Trajectory.load_tum(tmp_path / "f32.txt").T_world_cam.translation
    half = Trajectory.load_tum(tmp_path / "bf16.txt").T_world_cam.translation
    assert len(half) == FRAMES and bool(torch.isfinite(half).all())
    assert not torch.equal(full, half)  # the network really ran in bfloat16


def test_weights_from_a_file(sequence, tmp_path):
    save_weights(random_network(CPU_NETWORK, seed=3), tmp_path / "w.safetensors")
    proc = run_cli(
        "--images",
        sequence / "image_left",
        "--calib",
        sequence / "calib.txt",
        "--out",
        tmp_path / "t.txt",
        "--weights",
        tmp_path / "w.safetensors",
        "--max-frames",
        12,
    )
    assert proc.returncode == 0, proc.stderr
    assert "RANDOM" not in proc.stderr
    assert len(Trajectory.load_tum(tmp_path / "t.txt")) == 12


def test_an_interrupted_run_leaves_a_valid_file_with_its_finished_poses(sequence, tmp_path):
    # Many copies of the frames, so the run is still going when it is killed.
    images = tmp_path / "many"
    images.mkdir()
    for k in range(200):
        os.link(sequence / "image_left" / f"{k % FRAMES:06d}_left.png", images / f"{k:06d}.png")
    out = tmp_path / "traj.txt"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "salientvo",
            "run",
            "--images",
            str(images),
            "--calib",
            str(sequence / "calib.txt"),
            "--out",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if out.is_file() and len(out.read_text().splitlines()) >= 20:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run finished before it could be interrupted"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    traj = Trajectory.load_tum(out)  # every line is a complete pose
    assert len(traj) >= 20
    assert bool(np.isfinite(traj.T_world_cam.data.numpy()).all())


def test_bad_inputs_give_one_clear_line_and_a_nonzero_exit(sequence, tmp_path):
    calib = sequence / "calib.txt"
    images = sequence / "image_left"
    (tmp_path / "empty").mkdir()
    (tmp_path / "calib3.txt").write_text("80 80 80\n")
    (tmp_path / "calib_neg.txt").write_text("-80 80 80 60\n")
    (tmp_path / "calib_nan.txt").write_text("80 x 80 60\n")
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    for k in range(3):
        os.link(images / f"{k:06d}_left.png", truncated / f"{k:06d}.png")
    (truncated / "000003.png").write_bytes((images / "000003_left.png").read_bytes()[:200])
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    os.link(images / "000000_left.png", mixed / "0.png")
    cv2.imwrite(str(mixed / "1.png"), np.zeros((64, 96, 3), np.uint8))
    (tmp_path / "video.mp4").write_bytes(b"not a video")
    (tmp_path / "ts.txt").write_text("0.0\n0.1\n")
    (tmp_path / "bad.safetensors").write_bytes(b"garbage")
    out = tmp_path / "o.txt"
    cases = [
        (["--images", tmp_path / "none", "--calib", calib], "no such folder or video file"),
        (["--images", tmp_path / "empty", "--calib", calib], "no images found"),
        (["--images", images, "--calib", tmp_path / "nocalib.txt"], "calibration file not found"),
        (["--images", images, "--calib", tmp_path / "calib3.txt"], "expected 4, 8 or 9 values"),
        (
            ["--images", images, "--calib", tmp_path / "calib_neg.txt"],
            "focal lengths must be positive",
        ),
        (["--images", images, "--calib", tmp_path / "calib_nan.txt"], "cannot parse"),
        (["--images", truncated, "--calib", calib], "000003.png: cannot decode"),
        (
            ["--images", mixed, "--calib", calib],
            "1.png: image is 96x64, but the first image was 160x120",
        ),
        (["--images", tmp_path / "video.mp4", "--calib", calib], "cannot open as a video"),
        (
            ["--images", images, "--calib", calib, "--timestamps", tmp_path / "ts.txt"],
            "2 timestamps for 24 images",
        ),
        (
            ["--images", images, "--calib", calib, "--weights", tmp_path / "nowhere.safetensors"],
            "weights file not found",
        ),
        (
            ["--images", images, "--calib", calib, "--weights", tmp_path / "bad.safetensors"],
            "not a readable safetensors",
        ),
        (
            ["--images", images, "--calib", calib, "--precision", "float16"],
            "precision float16 needs a CUDA device",
        ),
    ]
    for args, message in cases:
        proc = run_cli(*args, "--out", out)
        assert proc.returncode != 0, (args, proc.stdout)
        assert message in proc.stderr, (message, proc.stderr)
        assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_hospital_sequence_gives_189_poses_identically_twice(tmp_path):
    seq = shared_sequence("tartanair_hospital_p000")
    (tmp_path / "calib.txt").write_text("320 320 320 240\n")
    args = ["--images", seq / "image_left", "--calib", tmp_path / "calib.txt"]
    a = run_cli(*args, "--out", tmp_path / "a.txt")
    b = run_cli(*args, "--out", tmp_path / "b.txt")
    assert a.returncode == 0 and b.returncode == 0
    traj = Trajectory.load_tum(tmp_path / "a.txt")
    assert len(traj) == 189 and bool(np.isfinite(traj.T_world_cam.data.numpy()).all())
    assert (tmp_path / "a.txt").read_bytes() == (tmp_path / "b.txt").read_bytes()


def test_a_preset_without_shipped_weights_says_so_loudly(sequence, tmp_path):
    proc = run_cli(
        "--images",
        sequence / "image_left",
        "--calib",
        sequence / "calib.txt",
        "--out",
        tmp_path / "t.txt",
        "--preset",
        "paper",
        "--max-frames",
        10,
    )
    assert proc.returncode == 0, proc.stderr
    assert "RANDOM initialisation" in proc.stderr
