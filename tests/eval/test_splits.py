"""The paper split: every per-dataset setting, and how it resolves against the presets."""

from dataclasses import fields

import pytest

from salientvo.data.datasets import Dataset
from salientvo.eval.config import EvalConfig
from salientvo.eval.splits import PAPER_PROTOCOLS, SplitError, protocol
from salientvo.vo.config import PRESETS


def test_tartanair_test_split_at_640x480():
    p = protocol("paper", "tartanair")
    assert p.sequences == (
        *(f"ME00{i}" for i in range(8)),
        *(f"MH00{i}" for i in range(8)),
    )
    assert p.stride == 1 and p.frames.output_size(640, 480) == (640, 480)
    # A downsampled copy is brought back to the test split's resolution.
    assert p.frames.output_size(320, 240) == (640, 480)


def test_euroc_eleven_sequences_every_second_frame_scored_against_the_body():
    p = protocol("paper", "euroc")
    assert len(p.sequences) == 11 and len(set(p.sequences)) == 11
    assert {s[:2] for s in p.sequences} == {"MH", "V1", "V2"}
    assert p.sequences[0] == "MH_01_easy" and p.sequences[-1] == "V2_03_difficult"
    assert p.stride == 2 and not p.camera_ground_truth
    assert p.frames.is_identity  # 752×480 is already a multiple of 16
    assert p.frames.output_size(752, 480) == (752, 480)


def test_tum_fr1_at_320x240_with_nms_radius_1():
    p = protocol("paper", "tum")
    scenes = [s.removeprefix("rgbd_dataset_freiburg1_") for s in p.sequences]
    assert scenes == ["360", "desk", "desk2", "floor", "plant", "room", "rpy", "teddy", "xyz"]
    assert p.stride == 2 and p.nms_radius == 1
    assert p.frames.output_size(640, 480) == (320, 240)


def test_oivio_nine_ground_vehicle_sequences():
    p = protocol("paper", "oivio")
    assert len(p.sequences) == 9 and all("_GV_" in s for s in p.sequences)
    assert {s[:2] for s in p.sequences} == {"MN", "TN"}
    # 10 Hz tracker positions reach the nearest 30 Hz frame.
    assert p.max_diff_s == pytest.approx(1 / 60)


def test_every_dataset_uses_removal_window_18_and_nms_4_unless_downsampled():
    for dataset, p in PAPER_PROTOCOLS.items():
        assert p.dataset is dataset
        assert p.removal_window == 18
        assert p.nms_radius == (1 if dataset is Dataset.TUM else 4)


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("dataset", [d.value for d in PAPER_PROTOCOLS])
def test_split_settings_replace_only_their_fields_of_any_preset(preset, dataset):
    p = protocol("paper", dataset)
    config = EvalConfig(preset=preset, nms_radius=p.nms_radius, removal_window=p.removal_window)
    vo = config.vo_config(trial=2)
    base = PRESETS[preset]
    assert (vo.nms_radius, vo.removal_window, vo.seed) == (p.nms_radius, 18, 2)
    changed = {f.name for f in fields(vo) if getattr(vo, f.name) != getattr(base, f.name)}
    assert changed <= {"nms_radius", "removal_window", "seed"}


def test_unknown_split_or_uncovered_dataset():
    with pytest.raises(SplitError, match="unknown split 'fast'"):
        protocol("fast", "tum")
    with pytest.raises(SplitError, match=r"no kitti protocol .*tartanair, euroc, tum, oivio"):
        protocol("paper", "kitti")
