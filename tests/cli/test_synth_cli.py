import subprocess
import sys

from salientvo.cli.main import main
from salientvo.data.tartanair import read_tartanair


def test_synth_renders_a_sequence_with_a_preview(tmp_path, capsys):
    out = tmp_path / "seq"
    args = ["synth", "--out", str(out), "--frames", "4", "--size", "80x60", "--scene", "corridor",
            "--motion", "handheld", "--effects", "lights,motion_blur=0.3"]  # fmt: skip
    assert main([*args, "--preview"]) == 0
    assert len(read_tartanair(out)) == 4
    assert (out / "preview.png").is_file()
    printed = capsys.readouterr().out
    assert "rendered 4 frames" in printed and "frames/s" in printed
    # Again: cached.
    assert main(args) == 0
    assert "cached" in capsys.readouterr().out


def test_synth_dataset(tmp_path):
    assert (
        main(
            [
                "synth",
                "--out",
                str(tmp_path),
                "--frames",
                "3",
                "--size",
                "64x48",
                "--sequences",
                "4",
            ]
        )
        == 0
    )
    names = sorted(p.name for p in tmp_path.iterdir())
    assert len(names) == 4 and {n.split("_")[1] for n in names} == {
        "room",
        "corridor",
        "street",
        "open",
    }


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "salientvo", "synth", *args], capture_output=True, text=True
    )


def test_bad_arguments_give_one_clear_line_and_no_traceback(tmp_path):
    cases = [
        (["--out", str(tmp_path / "a"), "--size", "64"], "size must be WIDTHxHEIGHT"),
        (["--out", str(tmp_path / "a"), "--effects", "fog"], "unknown effect 'fog'"),
        (["--out", str(tmp_path / "a"), "--frames", "0"], "--frames must be positive"),
        (
            ["--out", str(tmp_path / "a"), "--motion", "driving", "--scene", "room"],
            "driving motion needs the street",
        ),
        (["--out", str(tmp_path / "a"), "--photos", str(tmp_path / "none")], "folder not found"),
    ]
    for args, message in cases:
        proc = run(*args)
        assert proc.returncode == 2, proc.stderr
        assert message in proc.stderr
        assert "Traceback" not in proc.stderr
