"""``salientvo demo`` works from the package alone (no shared data) and writes its outputs."""

from __future__ import annotations

from salientvo.cli.main import main


def test_demo_renders_tracks_and_reports(tmp_path, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames", "14"]) == 0
    text = capsys.readouterr().out
    assert "14/14 frames posed" in text and "frames/s" in text and "ATE" in text
    for name in ("trajectory.txt", "trajectory.png", "patches.png"):
        assert (out / name).stat().st_size > 0
    assert len((out / "trajectory.txt").read_text().splitlines()) == 14


def test_demo_rejects_too_few_frames(tmp_path, capsys) -> None:
    assert main(["demo", "--out", str(tmp_path), "--frames", "3"]) == 2
    assert "error" in capsys.readouterr().err
