"""``salientvo eval``: --split paper (dataset roots and single sequence folders), the
constant-pose baseline, OIVIO's positions-only ground truth, and clear errors."""

import json
import math

import numpy as np
import pytest
import torch

from salientvo.cli.main import main
from salientvo.eval.splits import OIVIO_SEQUENCES, TUM_SEQUENCES
from tests.data.test_oivio import write_oivio_sequence

TUM_FRAMES = 9


def write_tum_sequence(root, frames=TUM_FRAMES):
    """A TUM-layout sequence (empty images: enough for the baseline) moving along x."""
    (root / "rgb").mkdir(parents=True)
    rgb, gt = ["# color images"], ["# ground truth"]
    for k in range(frames):
        t = 1305031102.0 + k / 30
        (root / "rgb" / f"{t:.6f}.png").write_bytes(b"")
        rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
        gt.append(f"{t:.4f} {0.1 * k} 0 {0.01 * k * k} 0 0 0 1")
    (root / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (root / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    return root


def eval_args(dataset, root, out, *extra):
    return ["eval", "--dataset", dataset, "--root", str(root), "--out", str(out), *extra]


def test_paper_split_needs_its_sequences_and_says_which_are_missing(tmp_path, capsys):
    present = TUM_SEQUENCES[:2]
    for name in present:
        write_tum_sequence(tmp_path / "tum" / name)
    out = tmp_path / "results"
    assert main(eval_args("tum", tmp_path / "tum", out, "--split", "paper")) == 2
    err = capsys.readouterr().err
    assert err.startswith("salientvo eval: error: ")
    missing = err.split("named ")[1].split(" (")[0].split(", ")
    assert missing == list(TUM_SEQUENCES[2:])
    assert "pass --sequences to run a subset" in err and "Traceback" not in err
    assert not out.exists()
    # A subset, named explicitly, runs with the TUM protocol's settings.
    args = eval_args(
        "tum", tmp_path / "tum", out, "--split", "paper", "--method", "constant-pose",
        "--sequences", ",".join(present),
    )  # fmt: skip
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "RANDOM" not in captured.err  # no network in the baseline
    config = json.loads((out / "eval_config.json").read_text())
    expected = {
        "split": "paper", "dataset": "tum", "method": "constant-pose", "preset": "paper",
        "stride": 2, "resize": [352, 256], "crop": [16, 8], "nms_radius": 1,
        "removal_window": 18, "max_diff": 0.01,
    }  # fmt: skip
    assert {k: config[k] for k in expected} == expected
    for name in present:
        record = json.loads((out / name / "trial_0.json").read_text())
        assert record["status"] == "ok" and record["frames"] == math.ceil(TUM_FRAMES / 2)
    results = json.loads((out / "results.json").read_text())
    assert [r["posed"] for r in results["sequences"]] == [1.0, 1.0]
    # Resuming the same command redoes nothing.
    assert main(args) == 0
    assert capsys.readouterr().out.count("already done") == 2


def write_euroc_sequence(root, frames=8, lever_arm_m=0.1):
    cam = root / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    stamps = [1_403_715_274_000_000_000 + k * 50_000_000 for k in range(frames)]
    for s in stamps:
        (cam / "data" / f"{s}.png").write_bytes(b"")
    (cam / "data.csv").write_text("#t,f\n" + "".join(f"{s},{s}.png\n" for s in stamps))
    (cam / "sensor.yaml").write_text(
        f"T_BS:\n  data: [1,0,0,{lever_arm_m}, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n"
        "intrinsics: [458.6, 457.3, 367.2, 248.4]\ndistortion_coefficients: [0, 0, 0, 0]\n"
    )
    rows = [f"{s} {0.2 * k} {0.05 * k * k} 0 1 0 0 0" for k, s in enumerate(stamps)]
    (root / "V1_01_easy_groundtruth.txt").write_text("\n".join(rows) + "\n")
    return root


def test_one_sequence_folder_gets_the_split_settings(tmp_path, capsys):
    root = write_euroc_sequence(tmp_path / "my_clip")
    out = tmp_path / "results"
    args = eval_args("euroc", root, out, "--split", "paper", "--method", "constant-pose")
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "one sequence folder" in printed
    assert json.loads((out / "my_clip" / "trial_0.json").read_text())["frames"] == 4  # stride 2
    # Scored as DPVO scores EuRoC: against the body (IMU) ground truth, T_BS not applied.
    gt = np.loadtxt(out / "my_clip" / "groundtruth.txt")
    np.testing.assert_allclose(gt[:, 1], 0.2 * np.arange(8), atol=1e-12)
    # Without the split, the camera's ground truth (the 10 cm lever arm applied).
    assert main(eval_args("euroc", root, tmp_path / "plain", "--method", "constant-pose")) == 0
    camera = np.loadtxt(tmp_path / "plain" / "my_clip" / "groundtruth.txt")
    np.testing.assert_allclose(camera[:, 1] - gt[:, 1], 0.1, atol=1e-12)
    config = json.loads((tmp_path / "plain" / "eval_config.json").read_text())
    assert config["split"] is None and config["stride"] == 1 and config["preset"] == "cpu"


def test_oivio_positions_are_scored_by_ate_only(tmp_path, capsys):
    names = OIVIO_SEQUENCES[:2]
    for name in names:
        write_oivio_sequence(tmp_path / "oivio" / name, frames=12)
    out = tmp_path / "results"
    assert main(eval_args("oivio", tmp_path / "oivio", out, "--method", "constant-pose")) == 0
    results = json.loads((out / "results.json").read_text())
    assert [r["sequence"] for r in results["sequences"]] == sorted(names)
    row = results["sequences"][0]
    assert row["ground_truth"] == "positions" and row["rpe_m"] is None
    # Tracker positions every third frame: (0.1 k, -0.05 k, 1.5) for k = 0, 3, 6, 9.
    k = np.arange(0, 12, 3)
    positions = np.stack([0.1 * k, -0.05 * k, np.full(4, 1.5)], axis=1)
    spread = np.sqrt(((positions - positions.mean(0)) ** 2).sum(1).mean())
    assert row["ate_mean_m"] == pytest.approx(spread, rel=1e-9)
    table = (out / "results.md").read_text()
    assert f"| {names[0]} | {spread:.3f}‡ | {spread:.3f}‡ | – |" in table
    assert "no RPE: the ground truth has positions only" in table
    # The paper split wants all nine.
    capsys.readouterr()
    assert main(eval_args("oivio", tmp_path / "oivio", tmp_path / "o2", "--split", "paper")) == 2
    assert ", ".join(OIVIO_SEQUENCES[2:]) in capsys.readouterr().err


def test_a_precision_or_device_the_machine_lacks_is_one_clear_error(tmp_path, capsys):
    seq = write_tum_sequence(tmp_path / "rgbd_dataset_freiburg1_xyz")
    cases = [(["--precision", "float16"], "precision float16 needs a CUDA device")]
    if not torch.cuda.is_available():
        cases.append((["--device", "cuda"], "no CUDA device is available"))
    for extra, message in cases:
        out = tmp_path / "results"
        assert main(eval_args("tum", seq, out, *extra)) == 2
        err = capsys.readouterr().err
        assert err.startswith("salientvo eval: error: ") and message in err, err
        assert "Traceback" not in err and not out.exists()


def test_graph_settings_are_saved_with_the_run_and_a_bad_one_is_one_clear_error(tmp_path, capsys):
    seq = write_tum_sequence(tmp_path / "rgbd_dataset_freiburg1_xyz")
    out = tmp_path / "results"
    graph = ("--patch-lifetime", "3", "--keyframe-index", "1", "--image-margin", "0")
    graph += ("--patches-per-frame", "24")
    assert main(eval_args("tum", seq, out, "--method", "constant-pose", *graph)) == 0
    saved = json.loads((out / "eval_config.json").read_text())
    chosen = ("patch_lifetime", "keyframe_index", "image_margin_px", "patches_per_frame")
    assert tuple(saved[name] for name in chosen) == (3, 1, 0.0, 24)
    bad = tmp_path / "bad"
    wrong_settings = (
        (("--patch-lifetime", "0"), "patch_lifetime"),
        (("--patch-lifetime", "3"), "patch_lifetime"),  # the preset's keyframe index: 4
        (("--patches-per-frame", "0"), "patches_per_frame"),
    )
    for wrong, name in wrong_settings:
        assert main(eval_args("tum", seq, bad, *wrong)) == 2
        err = capsys.readouterr().err
        assert err.startswith("salientvo eval: error: ") and name in err, err
        assert "Traceback" not in err and not bad.exists()


def test_the_frame_size_policy_is_saved_and_cannot_override_a_split(tmp_path, capsys):
    seq = write_tum_sequence(tmp_path / "rgbd_dataset_freiburg1_xyz")
    baseline = ("--method", "constant-pose")
    assert main(eval_args("tum", seq, tmp_path / "auto", *baseline)) == 0
    assert json.loads((tmp_path / "auto" / "eval_config.json").read_text())["frame_size"] == "auto"
    assert main(eval_args("tum", seq, tmp_path / "fixed", *baseline, "--resize", "320x240")) == 0
    saved = json.loads((tmp_path / "fixed" / "eval_config.json").read_text())
    assert saved["frame_size"] == "320x240"
    capsys.readouterr()
    split = ("--split", "paper", "--resize", "none")
    assert main(eval_args("tum", seq, tmp_path / "split", *baseline, *split)) == 2
    assert "--resize conflicts with --split paper" in capsys.readouterr().err
    assert main(eval_args("tum", seq, tmp_path / "bad", *baseline, "--resize", "big")) == 2
    assert "WIDTHxHEIGHT" in capsys.readouterr().err


def test_eval_config_frame_transform_follows_the_policy():
    from salientvo.eval.config import EvalConfig

    assert EvalConfig(frame_size="auto").frame_transform(640, 480, (320, 240)).size == (320, 240)
    assert EvalConfig().frame_transform(640, 480, (320, 240)).is_identity  # library: native
    split = EvalConfig(resize=(352, 256), crop=(16, 8))
    assert split.frame_transform(640, 480, (320, 240)).size == (352, 256)
    with pytest.raises(ValueError, match="cannot be combined"):
        EvalConfig(resize=(352, 256), frame_size="auto")
