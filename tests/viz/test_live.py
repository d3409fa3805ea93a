import cv2
import numpy as np
import pytest

from salientvo.viz import live


def test_confidence_colours_span_the_frames_own_range():
    colours = live.confidence_colours(np.array([0.44, 0.45, 0.46, np.nan]))
    assert colours[0].tolist() == live.LOW_COLOUR.tolist()
    assert colours[2].tolist() == live.HIGH_COLOUR.tolist()
    assert colours[1].tolist() == ((live.LOW_COLOUR + live.HIGH_COLOUR) / 2).round().tolist()
    assert colours[3].tolist() == live.NO_EDGE_COLOUR.tolist()
    # nearly equal values: the middle of a 0.01-wide range about them
    equal = live.confidence_colours(np.array([0.5, 0.5]))
    assert (equal == ((live.LOW_COLOUR + live.HIGH_COLOUR) / 2).round()).all()


def test_without_rerun_the_run_command_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    from salientvo.cli.main import main

    def missing():
        raise live.ViewerUnavailableError("the viewer needs Rerun: pip install 'salientvo[viz]'")

    monkeypatch.setattr(live, "_rerun", missing)
    images = tmp_path / "images"
    images.mkdir()
    for k in range(2):
        cv2.imwrite(str(images / f"{k}.png"), np.full((64, 64, 3), 40 * k, np.uint8))
    (tmp_path / "calib.txt").write_text("50 50 32 32\n")
    args = ["run", "--images", str(images), "--calib", str(tmp_path / "calib.txt")]
    assert main([*args, "--out", str(tmp_path / "t.txt"), "--viz"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'salientvo[viz]'" in err and err.count("\n") == 1
    assert not (tmp_path / "t.txt").exists()


def test_a_missing_rerun_is_named(monkeypatch):
    import builtins

    real = builtins.__import__

    def blocked(name, *args, **kwargs):
        if name == "rerun":
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", blocked)
    with pytest.raises(live.ViewerUnavailableError, match=r"salientvo\[viz\]"):
        live._rerun()
