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


def _many_frames(sequence: Path, folder: Path, count: int = 2000) -> Path:
    """Many copies of the frames, so that a run is still going when it is stopped (a run
    of 200 copies once ended before the signal reached it)."""
    folder.mkdir()
    for k in range(count):
        os.link(sequence / "image_left" / f"{k % FRAMES:06d}_left.png", folder / f"{k:06d}.png")
    return folder


def _start_and_stop(sequence: Path, tmp_path: Path, signum: int, after_poses: int = 20):
    images = _many_frames(sequence, tmp_path / "many")
    out = tmp_path / "traj.txt"
    command = ["-m", "salientvo", "run", "--images", images, "--calib", sequence / "calib.txt"]
    proc = subprocess.Popen(
        [sys.executable, *map(str, command), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if out.is_file() and len(out.read_text().splitlines()) >= after_poses:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run finished before it could be stopped"
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    return proc.returncode, stderr, out


def test_a_killed_run_leaves_a_valid_file_with_its_final_poses(sequence, tmp_path):
    code, _, out = _start_and_stop(sequence, tmp_path, signal.SIGKILL)
    assert code == -signal.SIGKILL
    traj = Trajectory.load_tum(out)  # every line is a complete pose
    assert len(traj) >= 20
    assert bool(np.isfinite(traj.T_world_cam.data.numpy()).all())


@pytest.mark.parametrize(
    ("signum", "code", "reason"),
    [(signal.SIGINT, 130, "interrupted (SIGINT)"), (signal.SIGTERM, 143, "terminated (SIGTERM)")],
)
def test_an_interrupted_run_writes_every_pose_estimated_so_far(
    sequence, tmp_path, signum, code, reason
):
    returncode, stderr, out = _start_and_stop(sequence, tmp_path, signum)
    assert returncode == code, stderr
    assert reason in stderr and "Traceback" not in stderr
    header = out.read_text().splitlines()[0]
    assert header.startswith("# salientvo run stopped after") and reason in header
    # a pose for every frame tracked: the final ones and those still in the window
    tracked = int(header.split("after ")[1].split(" input frames")[0])
    traj = Trajectory.load_tum(out)
    assert len(traj) >= tracked - 1 and len(traj) > 20
    assert f"{len(traj)} poses" in header
    assert bool(np.isfinite(traj.T_world_cam.data.numpy()).all())


def _truncated_after(images: Path, folder: Path, good: int) -> Path:
    """A folder of the sequence's first ``good`` frames and then a truncated PNG."""
    folder.mkdir()
    for k in range(good):
        os.link(images / f"{k:06d}_left.png", folder / f"{k:06d}.png")
    (folder / f"{good:06d}.png").write_bytes((images / f"{good:06d}_left.png").read_bytes()[:200])
    return folder


def test_an_unreadable_frame_writes_the_poses_before_it(sequence, tmp_path):
    folder = _truncated_after(sequence / "image_left", tmp_path / "truncated", 12)
    out = tmp_path / "traj.txt"
    proc = run_cli("--images", folder, "--calib", sequence / "calib.txt", "--out", out)
    assert proc.returncode == 2
    assert "000012.png: cannot decode" in proc.stderr and "Traceback" not in proc.stderr
    assert out.read_text().startswith("# salientvo run stopped after 12 input frames")
    assert len(Trajectory.load_tum(out)) == 12


def test_a_run_that_fails_early_leaves_an_existing_trajectory_as_it_was(sequence, tmp_path):
    images = sequence / "image_left"
    calib = sequence / "calib.txt"
    out = tmp_path / "traj.txt"
    out.write_text("0 0 0 0 0 0 0 1\n")
    before = out.read_bytes()
    (tmp_path / "bad.safetensors").write_bytes(b"garbage")
    small = tmp_path / "small"
    small.mkdir()
    cv2.imwrite(str(small / "0.png"), np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "a_file").write_text("")
    cases = [
        (["--images", images, "--weights", tmp_path / "bad.safetensors"], "not a readable"),
        (["--images", small], "too small"),
        (["--images", images, "--plot", tmp_path / "a_file" / "p.png"], "is not a folder"),
        (["--images", images, "--save-ply", tmp_path], "is a folder, not a file"),
    ]
    for args, message in cases:
        proc = run_cli(*args, "--calib", calib, "--out", out)
        assert proc.returncode == 2 and message in proc.stderr, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert out.read_bytes() == before, args
    proc = run_cli("--images", images, "--calib", calib, "--out", tmp_path)
    assert proc.returncode == 2 and "--out" in proc.stderr and "is a folder" in proc.stderr


def test_a_video_that_ends_early_is_tracked_with_a_warning(sequence, tmp_path):
    video = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (160, 120))
    for k in range(FRAMES):
        writer.write(cv2.imread(str(sequence / "image_left" / f"{k:06d}_left.png")))
    writer.release()
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])
    out = tmp_path / "traj.txt"
    proc = run_cli("--images", video, "--calib", sequence / "calib.txt", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert f"of the {FRAMES} frames its header declares" in proc.stderr
    decoded = int(proc.stderr.split("the video ended after ")[1].split(" ")[0])
    assert 0 < decoded < FRAMES and len(Trajectory.load_tum(out)) == decoded


def test_bad_inputs_give_one_clear_line_and_a_nonzero_exit(sequence, tmp_path):
    calib = sequence / "calib.txt"
    images = sequence / "image_left"
    (tmp_path / "empty").mkdir()
    (tmp_path / "calib3.txt").write_text("80 80 80\n")
    (tmp_path / "calib_neg.txt").write_text("-80 80 80 60\n")
    (tmp_path / "calib_nan.txt").write_text("80 x 80 60\n")
    truncated = _truncated_after(images, tmp_path / "truncated", 3)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    os.link(images / "000000_left.png", mixed / "0.png")
    cv2.imwrite(str(mixed / "1.png"), np.zeros((64, 96, 3), np.uint8))
    (tmp_path / "video.mp4").write_bytes(b"not a video")
    (tmp_path / "ts.txt").write_text("0.0\n0.1\n")
    (tmp_path / "bad.safetensors").write_bytes(b"garbage")
    (tmp_path / "calib.bin").write_bytes(bytes(range(128, 256)))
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
        (["--images", images, "--calib", tmp_path / "calib.bin"], "not a text file"),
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


def test_ground_truth_is_scored_and_drawn_and_a_bad_one_refused_first(sequence, tmp_path):
    out, plot = tmp_path / "traj.txt", tmp_path / "traj.png"
    common = ["--images", sequence / "image_left", "--calib", sequence / "calib.txt"]
    # --fps 1: frame k at k s, as the TartanAir pose file's line index
    proc = run_cli(*common, "--out", out, "--fps", 1, "--gt", sequence / "pose_left.txt",
                   "--plot", plot)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert f"ATE (sim3) against {sequence / 'pose_left.txt'}: rmse" in proc.stdout
    assert plot.stat().st_size > 0
    (tmp_path / "gt.bin").write_bytes(bytes(range(128, 256)))
    out.write_text("keep\n")
    proc = run_cli(*common, "--out", out, "--fps", 1, "--gt", tmp_path / "gt.bin")
    assert proc.returncode == 2 and "--gt" in proc.stderr and "not a text file" in proc.stderr
    assert out.read_text() == "keep\n"


def test_a_calibration_file_for_another_image_size_is_refused_before_tracking(sequence, tmp_path):
    calib = tmp_path / "camchain.yaml"
    calib.write_text(
        "cam0:\n  camera_model: pinhole\n  intrinsics: [80, 80, 80, 60]\n"
        "  distortion_model: radtan\n  distortion_coeffs: [0, 0, 0, 0]\n  resolution: [320, 240]\n"
    )
    proc = run_cli("--images", sequence / "image_left", "--calib", calib, "--out", tmp_path / "t")
    assert proc.returncode == 2
    assert "image is 160x120, but the calibration is for 320x240 images" in proc.stderr
    assert proc.stderr.count("\n") == 1 and not (tmp_path / "t").exists()


def test_large_frames_are_tracked_at_the_working_size_unless_told_otherwise(tmp_path):
    out = tmp_path / "seq"
    render_sequence(SynthConfig(frames=3, seed=3, width=640, height=480), out)
    (out / "calib.txt").write_text("320 320 319.5 239.5\n")
    common = ["--images", out / "image_left", "--calib", out / "calib.txt", "--fps", 10]
    proc = run_cli(*common, "--out", tmp_path / "a.txt")
    assert proc.returncode == 0, proc.stderr
    assert "frames 640x480 tracked at 320x240 (the working size of weights trained at 320x240" in (
        proc.stdout
    )
    assert len(Trajectory.load_tum(tmp_path / "a.txt")) == 3  # the same frames' poses
    proc = run_cli(*common, "--out", tmp_path / "b.txt", "--resize", "none")
    assert proc.returncode == 0 and "frames tracked at 640x480" in proc.stdout
    proc = run_cli(*common, "--out", tmp_path / "c.txt", "--resize", "400x300")
    assert proc.returncode == 0 and "tracked at 400x300 (--resize)" in proc.stdout
    proc = run_cli(*common, "--out", tmp_path / "d.txt", "--resize", "huge")
    assert proc.returncode == 2 and "'auto', 'none' or WIDTHxHEIGHT" in proc.stderr


def test_a_colmap_project_holds_the_frames_and_the_trajectory(sequence, tmp_path):
    pycolmap = pytest.importorskip("pycolmap", reason="pycolmap (the test extra) is not installed")
    out, project = tmp_path / "traj.txt", tmp_path / "colmap"
    proc = run_cli("--images", sequence / "image_left", "--calib", sequence / "calib.txt",
                   "--out", out, "--fps", 10, "--save-colmap", project)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    model = pycolmap.Reconstruction(str(project / "sparse" / "0"))
    trajectory = Trajectory.load_tum(out)
    assert model.num_images() == FRAMES == len(trajectory)
    assert model.num_points3D() > 0
    names = sorted(p.name for p in (sequence / "image_left").iterdir())
    for k, name in enumerate(names):
        image = model.find_image_with_name(Path(name).stem + ".png")
        assert (project / "images" / image.name).is_file()
        T_cam_world = torch.linalg.inv(trajectory.T_world_cam.matrix()[k])[:3, :].numpy()
        assert np.allclose(image.cam_from_world().matrix(), T_cam_world, atol=1e-6)


def test_a_recorded_live_view_holds_every_frame(sequence, tmp_path):
    chunk = pytest.importorskip("rerun.chunk", reason="rerun-sdk (the viz extra) is not installed")
    recording = tmp_path / "run.rrd"
    proc = run_cli("--images", sequence / "image_left", "--calib", sequence / "calib.txt",
                   "--out", tmp_path / "t.txt", "--fps", 10, "--viz-save", recording)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert f"open it with: rerun {recording}" in proc.stdout
    rows: dict[str, int] = {}
    for piece in chunk.RrdReader(str(recording)).store().stream():
        rows[str(piece.entity_path)] = rows.get(str(piece.entity_path), 0) + piece.num_rows
    assert rows["/image"] == FRAMES and rows["/world/camera"] == FRAMES
    assert rows["/image/patches"] >= FRAMES - 1  # every frame once the graph has one
    assert rows["/world/points"] >= 2 and rows["/world/trajectory"] >= 2  # and at the end


def test_a_dataset_sequence_brings_its_calibration_times_and_ground_truth(sequence, tmp_path):
    out = tmp_path / "t.txt"
    proc = run_cli("--sequence", sequence, "--out", out, "--max-frames", 12)
    assert proc.returncode == 0, proc.stderr
    assert f"{sequence}: a tartanair sequence of {FRAMES} frames" in proc.stdout
    assert f"ATE (sim3) against the ground truth of {sequence}: rmse" in proc.stdout
    # TartanAir frames are timestamped by index
    assert Trajectory.load_tum(out).timestamps.tolist() == [float(k) for k in range(12)]
    proc = run_cli("--sequence", sequence, "--calib", sequence / "calib.txt", "--out", out)
    assert proc.returncode == 2 and "no --calib" in proc.stderr
    proc = run_cli("--images", sequence / "image_left", "--out", out)
    assert proc.returncode == 2 and "--images needs --calib" in proc.stderr
