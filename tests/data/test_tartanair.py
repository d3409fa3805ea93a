import shutil

import numpy as np
import pytest
import torch

from salientvo.data.sequence import DatasetFormatError
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from salientvo.data.tartanair import (
    NED_TO_CV,
    cv_to_ned,
    find_tartanair_sequences,
    ned_to_cv,
    read_pose_file,
    read_tartanair,
    write_pose_file,
)
from tests.data.synthetic.test_render_exactness import check_epipolar_geometry
from tests.helpers import shared_sequence


def test_ned_axes_map_to_camera_axes():
    # A NED body looking north (identity) is a camera whose z (forward) is world x_ned.
    T = ned_to_cv(np.eye(4)[None])[0]
    np.testing.assert_allclose(T, np.eye(4))
    # Body yawed 90° (facing east): forward = east = y_ned; in the cv world that is x_cv.
    yaw = np.eye(4)
    yaw[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    cam = ned_to_cv(yaw[None])[0]
    forward_world_cv = cam[:3, :3] @ np.array([0, 0, 1.0])
    np.testing.assert_allclose(forward_world_cv, NED_TO_CV @ np.array([0, 1.0, 0]), atol=1e-12)
    np.testing.assert_allclose(cv_to_ned(cam[None])[0], yaw, atol=1e-12)


def test_pose_file_round_trip(tmp_path):
    g = torch.Generator().manual_seed(0)
    from salientvo.geometry.lie import SE3

    T = SE3.exp(torch.randn(10, 6, generator=g, dtype=torch.float64)).matrix().numpy()
    write_pose_file(tmp_path / "pose_left.txt", T)
    back = ned_to_cv(read_pose_file(tmp_path / "pose_left.txt"))
    np.testing.assert_allclose(back, T, atol=1e-8)


def test_reads_the_shared_hospital_sequence():
    path = shared_sequence("tartanair_hospital_p000")
    seq = read_tartanair(path)
    assert len(seq) == 189 and len(seq.ground_truth) == 189
    assert seq.image_paths[0].suffix == ".jpg"
    assert seq.image(0).shape == (480, 640, 3)
    assert seq.calibration.intrinsics == (320.0, 320.0, 320.0, 240.0)
    # The camera path is 14.6 m long (data README).
    assert seq.ground_truth.path_length() == pytest.approx(14.6, abs=0.2)
    assert find_tartanair_sequences(path) == [path]


def test_hospital_ground_truth_agrees_with_its_images():
    """The NED → camera conversion is right on real TartanAir data: matched features satisfy
    the ground-truth epipolar geometry; inverted or axis-swapped poses do not."""
    seq = read_tartanair(shared_sequence("tartanair_hospital_p000"))
    check_epipolar_geometry(seq, [(20, 30), (40, 48), (60, 66)])


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("tartan") / "seq"
    render_sequence(SynthConfig(frames=4, seed=2, width=64, height=48), out)
    return out


def test_reads_the_renderer_output_with_depth(rendered):
    seq = read_tartanair(rendered)
    assert len(seq) == 4 and seq.depth_paths is not None
    assert seq.depth(0).shape == (48, 64) and seq.depth(0).dtype == np.float32
    assert seq.calibration.intrinsics == (32.0, 32.0, 32.0, 24.0)


def test_reads_the_test_split_layout(rendered, tmp_path):
    root = tmp_path / "tartanair_test"
    (root / "mono" / "ME000").mkdir(parents=True)
    (root / "mono_gt").mkdir()
    for i, p in enumerate(sorted((rendered / "image_left").glob("*.png"))):
        shutil.copy(p, root / "mono" / "ME000" / f"{i:06d}.png")
    shutil.copy(rendered / "pose_left.txt", root / "mono_gt" / "ME000.txt")
    seqs = find_tartanair_sequences(root)
    assert [s.name for s in seqs] == ["ME000"]
    seq = read_tartanair(seqs[0])
    train = read_tartanair(rendered)
    torch.testing.assert_close(
        seq.ground_truth.T_world_cam.data, train.ground_truth.T_world_cam.data
    )
    assert seq.depth_paths is None


def test_malformed_folders_give_clear_errors(rendered, tmp_path):
    with pytest.raises(DatasetFormatError, match="sequence folder not found"):
        read_tartanair(tmp_path / "missing")
    with pytest.raises(DatasetFormatError, match="not a TartanAir sequence"):
        read_tartanair(tmp_path)
    bad = tmp_path / "bad"
    shutil.copytree(rendered, bad)
    lines = (bad / "pose_left.txt").read_text().splitlines()
    (bad / "pose_left.txt").write_text("\n".join([*lines[:2], "1 2 3", *lines[3:]]) + "\n")
    with pytest.raises(DatasetFormatError, match=r"pose_left.txt:3: expected 7 values"):
        read_tartanair(bad)
    (bad / "pose_left.txt").write_text("\n".join(lines[:3]) + "\n")
    with pytest.raises(DatasetFormatError, match="3 poses for 4 images"):
        read_tartanair(bad)
    for p in (bad / "image_left").iterdir():
        p.unlink()
    with pytest.raises(DatasetFormatError, match="no images found"):
        read_tartanair(bad)
