"""Finding the sequences of a dataset root (or one sequence folder) by its layout."""

from __future__ import annotations

from collections.abc import Callable
from enum import StrEnum
from pathlib import Path

from salientvo.data.euroc import read_euroc
from salientvo.data.folder import FOLDER_CALIBRATION, read_image_folder
from salientvo.data.kitti import read_kitti
from salientvo.data.sequence import DatasetFormatError, ImageSequence
from salientvo.data.tartanair import find_tartanair_sequences, read_tartanair
from salientvo.data.tum import read_tum


class Dataset(StrEnum):
    TARTANAIR = "tartanair"
    EUROC = "euroc"
    TUM = "tum"
    KITTI = "kitti"
    #: plain folders: images/ (or images), calib.txt, groundtruth.txt (TUM), timestamps.txt
    FOLDER = "folder"


def _children(root: Path, marker: Callable[[Path], bool]) -> list[Path]:
    if marker(root):
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and marker(p))


def find_sequences(
    dataset: Dataset | str, root: str | Path, names: list[str] | None = None
) -> list[ImageSequence]:
    root = Path(root)
    if not root.is_dir():
        raise DatasetFormatError(f"{root}: dataset folder not found")
    dataset = Dataset(dataset)
    if dataset is Dataset.TARTANAIR:
        folders, reader = find_tartanair_sequences(root), read_tartanair
    elif dataset is Dataset.EUROC:
        folders, reader = _children(root, lambda p: (p / "mav0").is_dir()), read_euroc
    elif dataset is Dataset.TUM:
        folders, reader = _children(root, lambda p: (p / "rgb.txt").is_file()), read_tum
    elif dataset is Dataset.FOLDER:
        folders, reader = (
            _children(root, lambda p: (p / FOLDER_CALIBRATION).is_file()),
            read_image_folder,
        )
    else:  # KITTI
        if (root / "image_0").is_dir():
            folders = [root]
        else:
            base = root / "sequences" if (root / "sequences").is_dir() else root
            folders = sorted(p for p in base.iterdir() if (p / "image_0").is_dir())
        reader = read_kitti
    if names:
        folders = [f for f in folders if f.name in names]
        missing = sorted(set(names) - {f.name for f in folders})
        if missing:
            raise DatasetFormatError(f"{root}: no {dataset} sequence named {', '.join(missing)}")
    if not folders:
        raise DatasetFormatError(f"{root}: no {dataset} sequences found")
    return [reader(f) for f in folders]
