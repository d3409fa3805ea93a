"""Training data in every layout the readers know, on small folders written here.

For each layout: which frames have a pose and which pose they get (association by
timestamp or index), and the intrinsics of a clip after resizing, all computed by hand.
Then the inputs training must refuse before its first step, each with one error naming
the file or folder.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from salientvo.data.images import write_png
from salientvo.data.sequence import DatasetFormatError
from salientvo.train.clips import load_clip, read_training_sequences
from salientvo.train.config import ClipConfig
from tests.data.test_oivio import write_oivio_sequence

#: written images are 64×48; clips are half that, so every intrinsic maps by
#: f' = f / 2 and c' = (c + ½) / 2 − ½ (pixel centres kept)
IMAGE_HW = (48, 64)
CLIP = ClipConfig(frames=2, max_pose_distance=8.0, height=24, width=32)


def _halved(fx: float, fy: float, cx: float, cy: float) -> tuple[float, ...]:
    return (fx / 2, fy / 2, (cx + 0.5) / 2 - 0.5, (cy + 0.5) / 2 - 0.5)


def _png(path: Path, value: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_png(path, np.full((*IMAGE_HW, 3), value, np.uint8))


def _clip_of(root: Path, frames: list[int]):
    (posed,) = read_training_sequences(root)
    clip = load_clip(posed, frames, CLIP, None, np.random.default_rng(0))
    assert clip.images.shape == (len(frames), 3, CLIP.height, CLIP.width)
    return posed, clip


def _x(posed) -> list[float]:
    return posed.T_world_cam.translation[:, 0].tolist()


# --- one pose per frame, by index ------------------------------------------------------


def test_tartanair_poses_by_index_in_the_camera_axes(tmp_path: Path) -> None:
    seq = tmp_path / "abandonedfactory" / "Easy" / "P000"
    for k in range(3):
        _png(seq / "image_left" / f"{k:06d}_left.png", 10 * k)
    # NED: k metres north (the camera's forward axis, z in the project's convention)
    (seq / "pose_left.txt").write_text("".join(f"{k} 0 0 0 0 0 1\n" for k in range(3)))
    (seq / "intrinsics.txt").write_text("40 41 31.5 23.5\n")
    posed, clip = _clip_of(tmp_path, [0, 2])
    assert posed.frames == (0, 1, 2)
    assert posed.T_world_cam.translation[:, 2].tolist() == pytest.approx([0, 1, 2])
    assert tuple(clip.intrinsics.tolist()) == pytest.approx(_halved(40, 41, 31.5, 23.5))
    assert clip.frames == (0, 2)
    assert clip.T_world_cam.translation[:, 2].tolist() == pytest.approx([0, 2])


def _yaw(deg: float, t: tuple[float, float, float]) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    M = np.eye(4)
    M[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    M[:3, 3] = t
    return M


def test_sevenscenes_poses_by_index_and_frames_without_a_pose_left_out(tmp_path: Path) -> None:
    seq = tmp_path / "redkitchen" / "seq-01"
    poses = {0: _yaw(0, (0, 0, 0)), 1: _yaw(30, (1, 0, 0)), 2: None, 3: _yaw(60, (3, 0, 0))}
    for k, pose in poses.items():
        _png(seq / f"frame-{k:06d}.color.png", 10 * k)
        if pose is not None:
            np.savetxt(seq / f"frame-{k:06d}.pose.txt", pose)
    (seq / "camera-intrinsics.txt").write_text("50 0 31.5\n0 52 23.5\n0 0 1\n")
    posed, clip = _clip_of(tmp_path, [1, 2])
    # frame 2 has no pose file: posed frame 2 is image 3
    assert posed.frames == (0, 1, 3) and _x(posed) == pytest.approx([0, 1, 3])
    assert clip.frames == (1, 3)
    R = clip.T_world_cam.matrix()[1, :3, :3].numpy()
    np.testing.assert_allclose(R, _yaw(60, (0, 0, 0))[:3, :3], atol=1e-12)
    assert tuple(clip.intrinsics.tolist()) == pytest.approx(_halved(50, 52, 31.5, 23.5))


def test_kitti_poses_by_line_and_the_p0_camera(tmp_path: Path) -> None:
    seq = tmp_path / "sequences" / "04"
    for k in range(3):
        _png(seq / "image_0" / f"{k:06d}.png", 10 * k)
    (seq / "calib.txt").write_text("P0: 45 0 31.5 0 0 46 23.5 0 0 0 1 0\n")
    (seq / "times.txt").write_text("0.0\n0.1\n0.2\n")
    (tmp_path / "poses").mkdir()
    rows = "".join(f"1 0 0 {k} 0 1 0 0 0 0 1 {2 * k}\n" for k in range(3))
    (tmp_path / "poses" / "04.txt").write_text(rows)
    posed, clip = _clip_of(tmp_path, [0, 1])
    assert posed.frames == (0, 1, 2) and _x(posed) == pytest.approx([0, 1, 2])
    assert posed.T_world_cam.translation[:, 2].tolist() == pytest.approx([0, 2, 4])
    assert tuple(clip.intrinsics.tolist()) == pytest.approx(_halved(45, 46, 31.5, 23.5))


# --- timestamps associated with a faster ground truth -----------------------------------


def test_tum_frames_take_the_nearest_pose_within_20_ms(tmp_path: Path) -> None:
    seq = tmp_path / "rgbd_dataset_freiburg3_test"
    stamps = [10.000, 10.033, 10.067, 10.100]
    lines = []
    for k, t in enumerate(stamps):
        _png(seq / "rgb" / f"{t:.3f}.png", 10 * k)
        lines.append(f"{t:.3f} rgb/{t:.3f}.png")
    (seq / "rgb.txt").write_text("# color images\n" + "\n".join(lines) + "\n")
    # 100 Hz ground truth from 10.004 to 10.074 (x = its time): 10.100 is 26 ms past it
    gt = [10.004 + 0.01 * i for i in range(8)]
    (seq / "groundtruth.txt").write_text("".join(f"{t:.3f} {t:.3f} 0 0 0 0 0 1\n" for t in gt))
    posed, clip = _clip_of(tmp_path, [0, 2])
    assert posed.frames == (0, 1, 2)
    # nearest: 10.004 (4 ms), 10.034 (1 ms), 10.064 (3 ms)
    assert _x(posed) == pytest.approx([10.004, 10.034, 10.064], abs=1e-9)
    # the Freiburg 3 camera's published intrinsics (at 640×480), scaled with the image
    assert tuple(clip.intrinsics.tolist()) == pytest.approx(_halved(535.4, 539.2, 320.1, 247.6))


#: a camera 0.1 m along the body's x axis
_EUROC_SENSOR = (
    "%YAML:1.0\nT_BS:\n  cols: 4\n  rows: 4\n"
    "  data: [1,0,0,0.1, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n"
    "intrinsics: [60, 61, 31.5, 23.5]\ndistortion_model: radial-tangential\n"
    "distortion_coefficients: [0, 0, 0, 0]\n"
)


def test_euroc_poses_from_the_200_hz_ground_truth_in_the_camera_frame(tmp_path: Path) -> None:
    cam = tmp_path / "MH_01" / "mav0" / "cam0"
    rows = ["#timestamp [ns],filename"]
    frame_ns = [1_000_000_000 + 50_000_000 * k for k in range(3)]  # 20 Hz
    for k, ns in enumerate(frame_ns):
        _png(cam / "data" / f"{ns}.png", 10 * k)
        rows.append(f"{ns},{ns}.png")
    (cam / "data.csv").write_text("\n".join(rows) + "\n")
    (cam / "sensor.yaml").write_text(_EUROC_SENSOR)
    gt = tmp_path / "MH_01" / "mav0" / "state_groundtruth_estimate0"
    gt.mkdir(parents=True)
    # 200 Hz from 1.003 s: the body at x = 10·(t − 1); frame 2 (1.100 s) is 2 ms from 1.098
    gt_ns = [1_003_000_000 + 5_000_000 * i for i in range(20)]
    body = [f"{ns},{10 * (ns * 1e-9 - 1):.6f},0,0,1,0,0,0" for ns in gt_ns]
    (gt / "data.csv").write_text("#t,x,y,z,qw,qx,qy,qz\n" + "\n".join(body) + "\n")
    posed, clip = _clip_of(tmp_path, [0, 2])
    assert posed.frames == (0, 1, 2)
    # nearest ground truth 1.003, 1.048, 1.098 s; the camera 0.1 m ahead of the body
    assert _x(posed) == pytest.approx([0.03 + 0.1, 0.48 + 0.1, 0.98 + 0.1], abs=1e-6)
    assert tuple(clip.intrinsics.tolist()) == pytest.approx(_halved(60, 61, 31.5, 23.5))


def test_an_image_folder_with_a_tum_pose_file_and_a_calibration(tmp_path: Path) -> None:
    seq = tmp_path / "my_robot"
    for k in range(4):
        _png(seq / "images" / f"{k:04d}.png", 10 * k)
    (seq / "calib.txt").write_text("70 71 31.5 23.5\n")
    (seq / "timestamps.txt").write_text("0.0\n0.5\n1.0\n1.5\n")
    # poses for 0.0, 0.51 (10 ms off) and 1.5 only; 1.0 has none within 20 ms
    (seq / "groundtruth.txt").write_text(
        "0.0 0 0 0 0 0 0 1\n0.51 1 0 0 0 0 0 1\n0.97 2 0 0 0 0 0 1\n1.5 3 0 0 0 0 0 1\n"
    )
    posed, clip = _clip_of(tmp_path, [1, 2])
    assert posed.frames == (0, 1, 3) and _x(posed) == pytest.approx([0, 1, 3])
    assert clip.frames == (1, 3)
    assert tuple(clip.intrinsics.tolist()) == pytest.approx(_halved(70, 71, 31.5, 23.5))


def test_distorted_frames_are_undistorted_before_resizing(tmp_path: Path) -> None:
    seq = tmp_path / "fisheyeish"
    for k in range(2):
        _png(seq / "images" / f"{k:04d}.png", 100)
    (seq / "calib.txt").write_text("70 71 31.5 23.5 -0.2 0.05 0 0\n")
    (seq / "groundtruth.txt").write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n")
    (seq / "timestamps.txt").write_text("0\n1\n")
    _, clip = _clip_of(tmp_path, [0, 1])
    # undistortion keeps the pinhole intrinsics; the resize halves them
    assert tuple(clip.intrinsics.tolist()) == pytest.approx(_halved(70, 71, 31.5, 23.5))
    # a uniform image stays uniform inside (the border may be filled)
    centre = clip.images[0, :, 8:16, 12:20]
    assert torch.allclose(centre, torch.full_like(centre, 100.0), atol=1.0)


# --- refused before any training step --------------------------------------------------


def test_positions_only_ground_truth_is_refused(tmp_path: Path) -> None:
    write_oivio_sequence(tmp_path / "MN_015_GV_01")
    with pytest.raises(DatasetFormatError, match="MN_015_GV_01: the ground truth holds positions"):
        read_training_sequences(tmp_path)


def test_a_folder_in_no_known_layout_is_refused(tmp_path: Path) -> None:
    _png(tmp_path / "pictures" / "a.png", 0)
    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(DatasetFormatError, match="no sequences in a known layout"):
        read_training_sequences(tmp_path)
    with pytest.raises(DatasetFormatError, match="training data folder not found"):
        read_training_sequences(tmp_path / "absent")


def test_mismatched_pose_and_image_counts_name_the_pose_file(tmp_path: Path) -> None:
    seq = tmp_path / "P000"
    for k in range(3):
        _png(seq / "image_left" / f"{k:06d}_left.png", 0)
    (seq / "pose_left.txt").write_text("0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")
    with pytest.raises(DatasetFormatError, match=r"pose_left.txt: 2 poses for 3 images"):
        read_training_sequences(tmp_path)


def test_kitti_poses_beyond_the_images_are_refused(tmp_path: Path) -> None:
    seq = tmp_path / "sequences" / "00"
    for k in range(2):
        _png(seq / "image_0" / f"{k:06d}.png", 0)
    (seq / "calib.txt").write_text("P0: 45 0 31.5 0 0 46 23.5 0 0 0 1 0\n")
    (seq / "times.txt").write_text("0.0\n0.1\n")
    (tmp_path / "poses").mkdir()
    (tmp_path / "poses" / "00.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 3)
    with pytest.raises(DatasetFormatError, match=r"00.txt: 3 poses but 2 timestamps"):
        read_training_sequences(tmp_path)


def test_non_finite_poses_are_refused(tmp_path: Path) -> None:
    seq = tmp_path / "P000"
    for k in range(2):
        _png(seq / "image_left" / f"{k:06d}_left.png", 0)
    (seq / "pose_left.txt").write_text("0 0 0 0 0 0 1\nnan 0 0 0 0 0 1\n")
    with pytest.raises(DatasetFormatError, match=r"pose_left.txt:2: non-finite value"):
        read_training_sequences(tmp_path)


def test_non_rigid_poses_name_their_file(tmp_path: Path) -> None:
    seq = tmp_path / "fire"
    for k in range(2):
        _png(seq / f"frame-{k:06d}.color.png", 0)
        np.savetxt(seq / f"frame-{k:06d}.pose.txt", np.diag([1.0, 1.0, 1.0 + k, 1.0]))
    (seq / "camera-intrinsics.txt").write_text("50 0 31.5\n0 52 23.5\n0 0 1\n")
    with pytest.raises(DatasetFormatError, match=r"frame-000001.pose.txt: not a rigid"):
        read_training_sequences(tmp_path)
    folder = tmp_path / "other" / "cam"
    for k in range(2):
        _png(folder / "images" / f"{k}.png", 0)
    (folder / "calib.txt").write_text("70 71 31.5 23.5\n")
    (folder / "groundtruth.txt").write_text("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 2\n")
    with pytest.raises(DatasetFormatError, match=r"groundtruth.txt:2: quaternion norm"):
        read_training_sequences(tmp_path / "other")


def test_too_few_posed_frames_name_the_folder(tmp_path: Path) -> None:
    seq = tmp_path / "sparse"
    for k in range(3):
        _png(seq / "images" / f"{k}.png", 0)
    (seq / "calib.txt").write_text("70 71 31.5 23.5\n")
    (seq / "timestamps.txt").write_text("0\n1\n2\n")
    (seq / "groundtruth.txt").write_text("5 0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetFormatError, match=r"images: 0 of its 3 frames have a pose"):
        read_training_sequences(tmp_path, min_frames=2)


def test_non_finite_euroc_ground_truth_names_the_line(tmp_path: Path) -> None:
    cam = tmp_path / "V1" / "mav0" / "cam0"
    for k in range(2):
        _png(cam / "data" / f"{1000 + k}.png", 0)
    (cam / "data.csv").write_text("#t,f\n1000,1000.png\n1001,1001.png\n")
    (cam / "sensor.yaml").write_text(_EUROC_SENSOR)
    gt = tmp_path / "V1" / "mav0" / "state_groundtruth_estimate0"
    gt.mkdir(parents=True)
    (gt / "data.csv").write_text("#t,x,y,z,qw,qx,qy,qz\n1000,0,0,0,1,0,0,0\n1001,inf,0,0,1,0,0,0\n")
    with pytest.raises(DatasetFormatError, match=r"data.csv:3: non-finite value"):
        read_training_sequences(tmp_path)


def test_the_train_command_refuses_bad_data_in_one_line_before_writing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from salientvo.cli.main import main

    write_oivio_sequence(tmp_path / "data" / "MN_015_GV_01")
    out = tmp_path / "run"
    args = ["train", "pose", "--recipe", "micro", "--data", str(tmp_path / "data")]
    code = main([*args, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1
    assert "MN_015_GV_01: the ground truth holds positions only" in err
    assert not out.exists()
