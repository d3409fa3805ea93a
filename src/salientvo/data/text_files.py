"""Reading a small text file (calibration, poses, timestamps) with one clear error."""

from __future__ import annotations

from pathlib import Path


def read_text_file(path: Path, error: type[Exception], missing: str = "file not found") -> str:
    """The text of ``path``; ``error`` with a message naming the file where it is a folder,
    missing (``missing``), binary or unreadable."""
    if not path.is_file():
        raise error(f"{path}: {'is a folder, not a file' if path.is_dir() else missing}")
    try:
        return path.read_text()
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file (binary content)") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
