"""``salientvo train``'s refusals: one line, exit status 2, nothing left behind."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from salientvo.cli.main import main
from salientvo.data.images import write_png


@pytest.fixture
def posed_folder(tmp_path: Path) -> Path:
    seq = tmp_path / "data" / "P000"
    (seq / "image_left").mkdir(parents=True)
    for k in range(8):
        write_png(seq / "image_left" / f"{k:06d}_left.png", np.zeros((48, 64, 3), np.uint8))
    (seq / "pose_left.txt").write_text("".join(f"{k} 0 0 0 0 0 1\n" for k in range(8)))
    return tmp_path / "data"


def _train(capsys, *args: str) -> tuple[int, str]:
    code = main(["train", "pose", "--recipe", "micro", *args])
    return code, capsys.readouterr().err.strip()


def test_an_out_that_cannot_be_a_folder_is_refused(posed_folder, tmp_path, capsys) -> None:
    (tmp_path / "a_file").write_text("")
    code, err = _train(capsys, "--data", str(posed_folder), "--out", str(tmp_path / "a_file"))
    assert code == 2 and err.splitlines() == [err]
    assert "--out" in err and "a_file is not a folder" in err


def test_resume_without_a_checkpoint_leaves_nothing_behind(posed_folder, tmp_path, capsys) -> None:
    out = tmp_path / "run"
    code, err = _train(capsys, "--data", str(posed_folder), "--out", str(out), "--resume")
    assert code == 2 and "no checkpoint to resume from" in err
    assert not out.exists() or not any(out.iterdir())
