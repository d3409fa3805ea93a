"""One sequence folder of any layout, found by its layout (``salientvo run --sequence``)."""

from pathlib import Path

import pytest

from salientvo.data.datasets import Dataset, read_sequence_folder
from salientvo.data.sequence import DatasetFormatError
from salientvo.data.synthetic.sequence import SynthConfig, render_sequence
from tests.cli.test_eval_cli import write_tum_sequence


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("layouts")
    for name in ("a", "b"):
        render_sequence(SynthConfig(frames=3, seed=1, width=64, height=48), root / "two" / name)
    render_sequence(SynthConfig(frames=3, seed=1, width=64, height=48), root / "one" / "only")
    return root


def test_a_sequence_folder_is_read_in_its_layout(rendered: Path, tmp_path: Path) -> None:
    layout, sequence = read_sequence_folder(rendered / "two" / "a")
    assert layout is Dataset.TARTANAIR and len(sequence) == 3
    assert sequence.ground_truth is not None and len(sequence.ground_truth) == 3
    layout, sequence = read_sequence_folder(write_tum_sequence(tmp_path / "fr1"))
    assert layout is Dataset.TUM and len(sequence) == 9
    assert sequence.timestamps[1] - sequence.timestamps[0] == pytest.approx(1 / 30, abs=1e-5)


def test_a_dataset_root_of_one_sequence_is_that_sequence(rendered: Path) -> None:
    layout, sequence = read_sequence_folder(rendered / "one")
    assert layout is Dataset.TARTANAIR and sequence.name == "only"


def test_other_folders_are_refused_by_name(rendered: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetFormatError, match=r"a tartanair dataset of 2 sequences \(a, b\)"):
        read_sequence_folder(rendered / "two")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetFormatError, match="not a sequence folder of a known layout"):
        read_sequence_folder(tmp_path / "empty")
    with pytest.raises(DatasetFormatError, match="sequence folder not found"):
        read_sequence_folder(tmp_path / "none")
