"""OIVIO reader: tiny fixture folders in its published layout, and their errors."""

import numpy as np
import pytest
import torch

from salientvo.data.datasets import Dataset, find_sequences, sequence_folders
from salientvo.data.oivio import find_platform, read_oivio, read_positions
from salientvo.data.sequence import DatasetFormatError, GroundTruthKind

FRAME_NS = 33_333_333  # 30 Hz
START_NS = 1_565_000_000_000_000_000
SENSOR_YAML = (
    "%YAML:1.0\nsensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n"
    "  data: [0.9998664, -0.0004085695, -0.0163398, -0.010594,\n"
    "         -0.01634012, -0.0007861392, -0.9998662, -0.06035109,\n"
    "         0.0003956694, 0.9999996, -0.0007927102, -0.008747597,\n"
    "         0.0, 0.0, 0.0, 1.0]\n"
    "rate_hz: 30\nresolution: [1280, 720]\ncamera_model: pinhole\n"
    "intrinsics: [639.2645, 639.5627, 635.7686, 355.1494]\n"
    "distortion_model: radial-tangential\n"
    "distortion_coefficients: [-0.04087948, 0.03006104, 0.0, 0.0]\n"
)


def write_oivio_sequence(root, platform="husky0", frames=6, leica=True):
    """An OIVIO-layout sequence: ``root/<platform>/cam0`` (+ ``leica0``) with empty images."""
    cam = root / platform / "cam0"
    (cam / "data").mkdir(parents=True)
    lines = ["#timestamp [ns],filename"]
    for k in range(frames):
        stamp = START_NS + k * FRAME_NS
        (cam / "data" / f"{stamp}.png").write_bytes(b"")
        lines.append(f"{stamp},{stamp}.png")
    (cam / "data.csv").write_text("\n".join(lines) + "\n")
    (cam / "sensor.yaml").write_text(SENSOR_YAML)
    if leica:
        gt = root / platform / "leica0"
        gt.mkdir()
        rows = ["#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m]"]
        for k in range(0, frames, 3):  # 10 Hz: every third frame
            rows.append(f"{START_NS + k * FRAME_NS},{0.1 * k},{-0.05 * k},1.5")
        (gt / "data.csv").write_text("\n".join(rows) + "\n")
    return root


def test_reads_a_ground_vehicle_sequence(tmp_path):
    root = write_oivio_sequence(tmp_path / "MN_015_GV_01")
    seq = read_oivio(root)
    assert seq.name == "MN_015_GV_01" and len(seq) == 6
    assert seq.ground_truth_kind is GroundTruthKind.POSITIONS
    # float64 seconds since the epoch resolve about 0.2 µs
    np.testing.assert_allclose(np.diff(seq.timestamps), FRAME_NS * 1e-9, atol=1e-6)
    assert seq.calibration.intrinsics == (639.2645, 639.5627, 635.7686, 355.1494)
    assert seq.calibration.distortion == (-0.04087948, 0.03006104, 0.0, 0.0, 0.0)
    gt = seq.ground_truth
    # Positions at 10 Hz, in seconds like the frames, rotations the identity placeholder.
    assert len(gt) == 2
    assert float(gt.timestamps[1] - gt.timestamps[0]) == pytest.approx(0.1, abs=1e-6)
    assert float(gt.timestamps[0]) == pytest.approx(float(seq.timestamps[0]), abs=1e-9)
    torch.testing.assert_close(
        gt.positions[1], torch.tensor([0.3, -0.15, 1.5], dtype=torch.float64)
    )
    torch.testing.assert_close(
        gt.T_world_cam.quaternion, torch.tensor([[0.0, 0, 0, 1]] * 2, dtype=torch.float64)
    )
    # The platform folder itself may be given; the name is still the sequence's.
    assert read_oivio(root / "husky0").name == "MN_015_GV_01"
    assert find_platform(root) == root / "husky0"


def test_hand_held_sequences_and_ones_without_tracker_data(tmp_path):
    root = write_oivio_sequence(tmp_path / "TN_015_HH_01", platform="handheld0", leica=False)
    seq = read_oivio(root)
    assert len(seq) == 6 and seq.ground_truth is None


def test_seconds_and_whitespace_are_accepted(tmp_path):
    path = tmp_path / "data.csv"
    path.write_text("# t x y z\n1565000000.0 0 0 0\n1565000000.1 1 2 3\n")
    gt = read_positions(path)
    assert gt.timestamps.tolist() == [1565000000.0, 1565000000.1]
    assert gt.positions[1].tolist() == [1.0, 2.0, 3.0]


def test_a_dataset_root_lists_its_sequences(tmp_path):
    for name in ("MN_050_GV_01", "MN_015_GV_01"):
        write_oivio_sequence(tmp_path / name)
    (tmp_path / "notes").mkdir()
    found = sequence_folders(Dataset.OIVIO, tmp_path)
    assert [p.name for p in found.folders] == ["MN_015_GV_01", "MN_050_GV_01"]
    assert not found.single
    assert sequence_folders(Dataset.OIVIO, tmp_path / "MN_015_GV_01").single
    seqs = find_sequences("oivio", tmp_path, ["MN_050_GV_01", "MN_015_GV_01"])
    assert [s.name for s in seqs] == ["MN_050_GV_01", "MN_015_GV_01"]  # the order asked
    with pytest.raises(DatasetFormatError, match="no oivio sequence named TN_100_GV_01"):
        find_sequences("oivio", tmp_path, ["MN_015_GV_01", "TN_100_GV_01"])


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (
            "#t,x,y,z\n1565000000000000000,0,0,0\n1565000000100000000,1,2\n",
            r"data\.csv:3: expected at least 4 values, got 3",
        ),
        ("#t,x,y,z\n1565000000000000000,0,zero,0\n", r"data\.csv:2: cannot parse a number"),
        (
            "#t,x,y,z\n1565000000000000000,0,0,0\n1565000000100000000,nan,0,0\n",
            r"data\.csv:3: non-finite value",
        ),
        (
            "1565000000100000000,0,0,0\n1565000000000000000,1,0,0\n",
            r"data\.csv:2: timestamps must increase",
        ),
        ("#timestamp [ns],x,y,z\n", r"data\.csv: no ground-truth positions"),
    ],
)
def test_malformed_ground_truth_names_the_file_and_line(tmp_path, content, message):
    root = write_oivio_sequence(tmp_path / "MN_015_GV_01")
    (root / "husky0" / "leica0" / "data.csv").write_text(content)
    with pytest.raises(DatasetFormatError, match=message) as info:
        read_oivio(root)
    assert "leica0" in str(info.value)


def test_malformed_camera_folders(tmp_path):
    root = write_oivio_sequence(tmp_path / "MN_015_GV_01")
    cam = root / "husky0" / "cam0"
    (cam / "data.csv").write_text(f"#t,f\n{START_NS},{START_NS}.png\n{START_NS + 1},gone.png\n")
    with pytest.raises(DatasetFormatError, match=r"cam0/data\.csv: listed image gone\.png"):
        read_oivio(root)
    (cam / "data.csv").write_text(f"#t,f\n{START_NS},{START_NS}.png\n12x,{START_NS}.png\n")
    with pytest.raises(DatasetFormatError, match=r"cam0/data\.csv:3: cannot parse a number"):
        read_oivio(root)
    (cam / "data.csv").write_text(f"{START_NS},{START_NS}.png\n")
    (cam / "sensor.yaml").unlink()
    with pytest.raises(DatasetFormatError, match=r"cam0/sensor\.yaml: calibration file not found"):
        read_oivio(root)
    (cam / "data.csv").unlink()
    with pytest.raises(DatasetFormatError, match="not an OIVIO sequence"):
        read_oivio(root)
    with pytest.raises(DatasetFormatError, match="sequence folder not found"):
        read_oivio(tmp_path / "absent")


def test_two_unknown_platform_folders_are_ambiguous(tmp_path):
    root = tmp_path / "SEQ"
    write_oivio_sequence(root, platform="robot_a")
    write_oivio_sequence(root, platform="robot_b")
    with pytest.raises(DatasetFormatError, match=r"several platform folders .*robot_a, robot_b"):
        read_oivio(root)
