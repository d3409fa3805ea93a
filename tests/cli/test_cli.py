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
