import json
import os
import shutil

import pytest

from salientvo.cli.main import main
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("tartan")
    for name, seed in (("seqA", 1), ("seqB", 2)):
        render_sequence(SynthConfig(frames=12, seed=seed, width=96, height=72), root / name)
    return root


def eval_args(root, out, *extra):
    return [
        "eval",
        "--dataset",
        "tartanair",
        "--root",
        str(root),
        "--out",
        str(out),
        *map(str, extra),
    ]


def test_eval_writes_runs_tables_and_resumes(dataset, tmp_path, capsys):
    out = tmp_path / "results"
    assert main(eval_args(dataset, out, "--trials", 2)) == 0
    for name in ("seqA", "seqB"):
        for trial in (0, 1):
            assert (out / name / f"trial_{trial}.txt").is_file()
            record = json.loads((out / name / f"trial_{trial}.json").read_text())
            assert record["status"] == "ok" and record["frames"] == 12
        assert (out / name / "groundtruth.txt").is_file()
    results = json.loads((out / "results.json").read_text())
    assert [r["sequence"] for r in results["sequences"]] == ["seqA", "seqB"]
    assert (out / "results.md").read_text().startswith("| sequence |")
    assert len((out / "results.csv").read_text().splitlines()) == 3
    # Interrupted and resumed: finished runs are not redone.
    stamp = os.stat(out / "seqA" / "trial_0.txt").st_mtime_ns
    (out / "seqB" / "trial_1.json").unlink()
    capsys.readouterr()
    assert main(eval_args(dataset, out, "--trials", 2)) == 0
    printed = capsys.readouterr().out
    assert printed.count("already done") == 3 and "seqB trial 1: ok" in printed
    assert os.stat(out / "seqA" / "trial_0.txt").st_mtime_ns == stamp
    # Re-scoring reads only the results folder.
    assert main(["score", str(out)]) == 0
    # Another configuration into the same folder is refused.
    assert main(eval_args(dataset, out, "--trials", 3)) == 2


def test_a_crashing_run_is_a_failure_not_a_gap(dataset, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(dataset / "seqA", broken)
    (broken / "image_left" / "000005_left.png").write_bytes(b"garbage")
    out = tmp_path / "results"
    assert main(eval_args(broken, out)) == 0
    results = json.loads((out / "results.json").read_text())
    row = results["sequences"][0]
    assert row["ate_mean_m"] is None and row["trials_ok"] == "0/1"
    assert "crashed" in row["failures"][0] and "000005_left.png" in row["failures"][0]
    assert "| broken | × |" in (out / "results.md").read_text()


def test_eval_errors(dataset, tmp_path, capsys):
    assert main(eval_args(tmp_path / "none", tmp_path / "o")) == 2
    assert "dataset folder not found" in capsys.readouterr().err
    assert main(eval_args(dataset, tmp_path / "o", "--sequences", "nope")) == 2
    assert "no tartanair sequence named nope" in capsys.readouterr().err
    assert main(["score", str(tmp_path)]) == 2
    assert "not a results folder" in capsys.readouterr().err


def test_plain_folders_are_a_dataset_too(dataset, tmp_path):
    from salientvo.data.tartanair import read_tartanair

    seq = read_tartanair(dataset / "seqA")
    folder = tmp_path / "plain" / "walk"
    (folder / "images").mkdir(parents=True)
    for k, path in enumerate(seq.image_paths):
        shutil.copy(path, folder / "images" / f"frame{k}.png")  # natural order: frame2 < frame10
    (folder / "calib.txt").write_text(" ".join(map(str, seq.calibration.intrinsics)) + "\n")
    (folder / "timestamps.txt").write_text("".join(f"{k}\n" for k in range(len(seq))))
    seq.ground_truth.save_tum(folder / "groundtruth.txt")
    out = tmp_path / "results"
    assert (
        main(["eval", "--dataset", "folder", "--root", str(tmp_path / "plain"), "--out", str(out)])
        == 0
    )
    record = json.loads((out / "walk" / "trial_0.json").read_text())
    assert record == {**record, "status": "ok", "frames": len(seq)}
