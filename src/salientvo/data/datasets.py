"""Finding the sequences of a dataset root (or one sequence folder) by its layout."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from functools import partial
from pathlib import Path

from salientvo.data.euroc import read_euroc
from salientvo.data.folder import FOLDER_CALIBRATION, read_image_folder
from salientvo.data.kitti import read_kitti
from salientvo.data.oivio import is_oivio_sequence, read_oivio
from salientvo.data.sequence import DatasetFormatError, ImageSequence
from salientvo.data.sevenscenes import is_sevenscenes_sequence, read_sevenscenes
from salientvo.data.tartanair import find_tartanair_sequences, read_tartanair
from salientvo.data.tum import read_tum


class Dataset(StrEnum):
    TARTANAIR = "tartanair"
    EUROC = "euroc"
    TUM = "tum"
    KITTI = "kitti"
    #: OIVIO: ASL layout with a husky0/ or handheld0/ platform folder, Leica positions
    OIVIO = "oivio"
    #: plain folders: images/ (or images), calib.txt, groundtruth.txt (TUM), timestamps.txt
    FOLDER = "folder"
    #: Microsoft 7-Scenes: frame-NNNNNN.color.jpg / .pose.txt, camera-intrinsics.txt
    SEVENSCENES = "7scenes"


@dataclass(frozen=True)
class SequenceFolders:
    folders: list[Path]
    reader: Callable[[Path], ImageSequence]
    #: ``root`` is itself one sequence (not a dataset root)
    single: bool


def _subfolders(folders: list[Path]) -> list[Path]:
    return sorted(c for f in folders for c in f.iterdir() if c.is_dir())


def _children(root: Path, marker: Callable[[Path], bool]) -> tuple[list[Path], bool]:
    """``root`` if it is a sequence, else its sequence subfolders, else those one level
    further down (a dataset's own grouping: 7-Scenes' ``scene/seq-01``, EuRoC's
    ``machine_hall/MH_01``)."""
    if marker(root):
        return [root], True
    level = [root]
    for _ in range(2):
        level = _subfolders(level)
        found = [p for p in level if marker(p)]
        if found:
            return found, False
    return [], False


def _kitti_folders(root: Path) -> tuple[list[Path], bool]:
    if (root / "image_0").is_dir():
        return [root], True
    base = root / "sequences" if (root / "sequences").is_dir() else root
    return sorted(p for p in base.iterdir() if (p / "image_0").is_dir()), False


def sequence_folders(
    dataset: Dataset | str, root: str | Path, apply_T_BS: bool = True
) -> SequenceFolders:
    """The sequence folders under ``root`` (or ``root`` itself) and their reader.

    ``apply_T_BS`` (EuRoC): camera ground truth (True) or the body's, as DPVO scores it."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetFormatError(f"{root}: dataset folder not found")
    dataset = Dataset(dataset)
    if dataset is Dataset.TARTANAIR:
        folders = find_tartanair_sequences(root)
        return SequenceFolders(folders, read_tartanair, folders == [root])
    if dataset is Dataset.KITTI:
        folders, single = _kitti_folders(root)
        return SequenceFolders(folders, read_kitti, single)
    markers: dict[Dataset, tuple[Callable[[Path], bool], Callable[[Path], ImageSequence]]] = {
        Dataset.EUROC: (
            lambda p: (p / "mav0").is_dir(),
            partial(read_euroc, apply_T_BS=apply_T_BS),
        ),
        Dataset.TUM: (lambda p: (p / "rgb.txt").is_file(), read_tum),
        Dataset.OIVIO: (is_oivio_sequence, read_oivio),
        Dataset.FOLDER: (lambda p: (p / FOLDER_CALIBRATION).is_file(), read_image_folder),
        Dataset.SEVENSCENES: (is_sevenscenes_sequence, read_sevenscenes),
    }
    marker, reader = markers[dataset]
    folders, single = _children(root, marker)
    return SequenceFolders(folders, reader, single)


def find_sequences(
    dataset: Dataset | str,
    root: str | Path,
    names: list[str] | tuple[str, ...] | None = None,
    apply_T_BS: bool = True,
) -> list[ImageSequence]:
    """Read the sequences of ``root`` (those named ``names``, in that order, if given)."""
    dataset = Dataset(dataset)
    found = sequence_folders(dataset, root, apply_T_BS)
    folders = found.folders
    if names:
        by_name = {f.name: f for f in folders}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise DatasetFormatError(f"{root}: no {dataset} sequence named {', '.join(missing)}")
        folders = [by_name[n] for n in names]
    if not folders:
        raise DatasetFormatError(f"{root}: no {dataset} sequences found")
    return [found.reader(f) for f in folders]


#: the layouts :func:`read_sequence_folder` tries, in order (the generic folder last)
SEQUENCE_LAYOUTS = (
    Dataset.TARTANAIR,
    Dataset.EUROC,
    Dataset.OIVIO,
    Dataset.TUM,
    Dataset.KITTI,
    Dataset.SEVENSCENES,
    Dataset.FOLDER,
)
#: sequences named when a dataset root is given instead of one of its sequences
NAMED_SEQUENCES = 3


def read_sequence_folder(path: str | Path) -> tuple[Dataset, ImageSequence]:
    """The one sequence in ``path`` (a sequence folder, or a dataset root that holds only
    one), in whichever layout the readers know (its frames, timestamps, calibration and
    ground truth), and that layout; an error naming the folder (and, for a dataset root
    of several, some of its sequences) otherwise."""
    root = Path(path)
    if not root.is_dir():
        raise DatasetFormatError(f"{root}: sequence folder not found")
    roots: list[tuple[Dataset, list[Path]]] = []
    for dataset in SEQUENCE_LAYOUTS:
        found = sequence_folders(dataset, root)
        if found.single:
            return dataset, found.reader(root)
        if found.folders:
            roots.append((dataset, found.folders))
    if roots:
        dataset, folders = roots[0]
        if len(folders) == 1:  # a dataset root holding one sequence: that one
            return dataset, sequence_folders(dataset, root).reader(folders[0])
        names = ", ".join(f.name for f in folders[:NAMED_SEQUENCES])
        more = "…" if len(folders) > NAMED_SEQUENCES else ""
        raise DatasetFormatError(
            f"{root}: a {dataset.value} dataset of {len(folders)} sequences ({names}{more}); "
            "give one sequence folder"
        )
    layouts = ", ".join(d.value for d in SEQUENCE_LAYOUTS)
    raise DatasetFormatError(f"{root}: not a sequence folder of a known layout ({layouts})")
