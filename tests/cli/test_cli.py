import os
import platform
import subprocess
import sys

import pytest

from salientvo import __version__
from salientvo.cli.main import main
from salientvo.cli.runtime import tune_allocator


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"salientvo {__version__}"
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "selfcheck" in capsys.readouterr().out


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "usage: salientvo" in capsys.readouterr().out


def test_selfcheck_passes_and_reports_the_error(capsys):
    assert main(["selfcheck"]) == 0
    out = capsys.readouterr().out
    assert "selfcheck PASSED" in out
    assert "pose error 5.00 cm, 3.00 deg" in out


def test_unknown_command_is_a_usage_error_without_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "salientvo", "fly"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert "invalid choice: 'fly'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_allocator_tuning_applies_on_glibc():
    applied = tune_allocator()
    if sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc":
        assert applied
    else:
        assert not applied


def test_deterministic_algorithms_are_switched_on_for_cuda_only(monkeypatch):
    from salientvo.cli import runtime

    calls = []
    monkeypatch.setattr(runtime.torch, "use_deterministic_algorithms", calls.append)
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    assert runtime.deterministic_cuda("cpu") is False and calls == []
    assert "CUBLAS_WORKSPACE_CONFIG" not in os.environ
    assert runtime.deterministic_cuda("cuda:0") is True and calls == [True]
    assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == runtime.CUBLAS_WORKSPACE


def _help(capsys, *command: str) -> str:
    with pytest.raises(SystemExit) as info:
        main([*command, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


def test_help_shows_defaults_and_no_docstring_markup(capsys):
    run = _help(capsys, "run")
    assert "(default: cpu)" in run and "(default: 0)" in run  # --preset, --skip
    assert "(default: None)" not in run
    score = _help(capsys, "score")
    assert "(default: 0.01)" in score  # --max-diff
    for text in (run, score, _help(capsys, "eval"), _help(capsys, "train")):
        assert "``" not in text and ":func:" not in text


def test_each_training_stage_shows_its_own_options_and_every_recipe(capsys):
    pose = _help(capsys, "train", "pose")
    assert "--flow-gate-every" in pose and "--val" in pose
    pretrain = _help(capsys, "train", "pretrain")
    assert "--flow-gate-every" not in pretrain and "a folder of photos" in pretrain
    for text in (pose, pretrain):
        assert "small            the shipped CPU model" in text
        assert "experiments/train_experimental.py" in text


def test_indented_help_blocks_stay_as_written():
    from salientvo.cli.runtime import HelpFormatter, plain_text

    assert plain_text("``a`` and :func:`b` and `c`") == "a and b and c"
    text = "A long paragraph " * 8 + "\n\n  kept   as\n  written\n\nend"
    filled = HelpFormatter("prog")._fill_text(text, 40, "")
    assert "\n  kept   as\n  written\n" in filled
    assert max(len(line) for line in filled.splitlines()) <= 40
