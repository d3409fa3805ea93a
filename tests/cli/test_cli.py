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
