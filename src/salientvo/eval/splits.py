"""Evaluation splits: the paper's protocol per dataset, every setting named.

``--split paper`` follows the paper (§IV) and, where the paper says "the same as DPVO",
DPVO's evaluation scripts (princeton-vl/DPVO ``evaluate_tartan.py``,
``evaluate_euroc.py``, ``evaluate_tum.py``; the TUM script as of commit ``aa0c656``,
March 2023, the version the paper's DPVO figures date from; the current one runs TUM at
full resolution and stride 1) and DROID-SLAM's ``evaluation_scripts/test_tum.py``:

* all datasets: removal window 18 and NMS radius 4 (§IV-A), ATE after Sim(3)
  alignment (evo's ``--align --correct_scale``), association within evo's default
  0.01 s (DPVO's scripts keep evo's default);
* TartanAir: the monocular test split ME000–ME007, MH000–MH007 at 640×480, every frame;
* EuRoC: DPVO's 11 sequences, every second frame (stride 2), full resolution (752×480,
  already a multiple of 16, DPVO's crop); DPVO scores the camera estimate against the
  body (IMU) ground truth without the camera–body extrinsics T_BS, and so does this
  split (``camera_ground_truth = False``; the lever arm is about 7 cm on V1_01);
* TUM RGB-D: fr1 360, desk, desk2, floor, plant, room, rpy, teddy, xyz, every second
  frame, undistorted, resized to 352×256 and cropped by 16 px left and right and 8 px
  top and bottom, giving 320×240 (§IV-B: "resize ... 320×240 and skip each frame as
  DROID-SLAM and DPVO"), with NMS radius 1 for the downsampled frames (§IV-B);
* OIVIO: the nine sequences of the paper's table. The paper gives no OIVIO-specific
  setting (§IV: "the rest ... the same as DPVO", and DPVO has no OIVIO script), so here
  the frames are used as distributed (1280×720, undistorted), every frame, with the
  §IV-A settings; the ground truth is laser-tracker positions at 10 Hz, associated with
  the nearest 30 Hz frame (within half a frame period). These OIVIO choices are ours.

Every reader undistorts frames that have distortion coefficients (same intrinsics), so
"undistorted" is not a separate setting.
"""

from __future__ import annotations

from dataclasses import dataclass

from salientvo.data.datasets import Dataset
from salientvo.data.oivio import POSITION_MAX_DIFF_S
from salientvo.data.transform import ResizeCrop
from salientvo.geometry.metrics import DEFAULT_MAX_DIFF_S

PAPER_SPLIT = "paper"
#: §IV-A: "For evaluation, we set the NMS radius to 4 and the removal window size to 18."
PAPER_NMS_RADIUS = 4
PAPER_REMOVAL_WINDOW = 18
#: §IV-B: "Since the image is downsampled, the NMS radius is chosen as 1."
TUM_NMS_RADIUS = 1

TARTANAIR_TEST_SEQUENCES = tuple(f"ME{i:03d}" for i in range(8)) + tuple(
    f"MH{i:03d}" for i in range(8)
)
TARTANAIR_SIZE = (640, 480)

EUROC_SEQUENCES = (
    "MH_01_easy",
    "MH_02_easy",
    "MH_03_medium",
    "MH_04_difficult",
    "MH_05_difficult",
    "V1_01_easy",
    "V1_02_medium",
    "V1_03_difficult",
    "V2_01_easy",
    "V2_02_medium",
    "V2_03_difficult",
)
#: DPVO's evaluate_euroc.py: --stride 2
EUROC_STRIDE = 2

TUM_FR1_SCENES = ("360", "desk", "desk2", "floor", "plant", "room", "rpy", "teddy", "xyz")
TUM_SEQUENCES = tuple(f"rgbd_dataset_freiburg1_{scene}" for scene in TUM_FR1_SCENES)
#: DROID-SLAM's test_tum.py (``[::2]``) and DPVO's evaluate_tum.py of March 2023 (--stride 2)
TUM_STRIDE = 2
#: resized to (320 + 32) × (240 + 16), then 16 px and 8 px cropped from each side
TUM_RESIZE = (352, 256)
TUM_CROP = (16, 8)

OIVIO_SEQUENCES = (
    "MN_015_GV_01",
    "MN_050_GV_01",
    "MN_100_GV_01",
    "MN_015_GV_02",
    "MN_050_GV_02",
    "MN_100_GV_02",
    "TN_015_GV_01",
    "TN_050_GV_01",
    "TN_100_GV_01",
)


class SplitError(ValueError):
    """An unknown split, or a dataset the split has no protocol for."""


@dataclass(frozen=True)
class DatasetProtocol:
    """How one dataset is evaluated in a split."""

    dataset: Dataset
    #: the sequences (folder names) of the split, in the paper's table order
    sequences: tuple[str, ...]
    #: every ``stride``-th frame is tracked
    stride: int
    #: resizing and cropping after undistortion
    frames: ResizeCrop
    nms_radius: int
    removal_window: int
    #: association tolerance between estimate and ground truth (seconds)
    max_diff_s: float
    #: EuRoC: ground truth of the camera (T_BS applied, True) or, as DPVO, of the body (IMU)
    camera_ground_truth: bool = True


PAPER_PROTOCOLS: dict[Dataset, DatasetProtocol] = {
    Dataset.TARTANAIR: DatasetProtocol(
        dataset=Dataset.TARTANAIR,
        sequences=TARTANAIR_TEST_SEQUENCES,
        stride=1,
        frames=ResizeCrop(size=TARTANAIR_SIZE),
        nms_radius=PAPER_NMS_RADIUS,
        removal_window=PAPER_REMOVAL_WINDOW,
        max_diff_s=DEFAULT_MAX_DIFF_S,
    ),
    Dataset.EUROC: DatasetProtocol(
        dataset=Dataset.EUROC,
        sequences=EUROC_SEQUENCES,
        stride=EUROC_STRIDE,
        frames=ResizeCrop(),
        nms_radius=PAPER_NMS_RADIUS,
        removal_window=PAPER_REMOVAL_WINDOW,
        max_diff_s=DEFAULT_MAX_DIFF_S,
        camera_ground_truth=False,
    ),
    Dataset.TUM: DatasetProtocol(
        dataset=Dataset.TUM,
        sequences=TUM_SEQUENCES,
        stride=TUM_STRIDE,
        frames=ResizeCrop(size=TUM_RESIZE, crop=TUM_CROP),
        nms_radius=TUM_NMS_RADIUS,
        removal_window=PAPER_REMOVAL_WINDOW,
        max_diff_s=DEFAULT_MAX_DIFF_S,
    ),
    Dataset.OIVIO: DatasetProtocol(
        dataset=Dataset.OIVIO,
        sequences=OIVIO_SEQUENCES,
        stride=1,
        frames=ResizeCrop(),
        nms_radius=PAPER_NMS_RADIUS,
        removal_window=PAPER_REMOVAL_WINDOW,
        max_diff_s=POSITION_MAX_DIFF_S,
    ),
}

SPLITS: dict[str, dict[Dataset, DatasetProtocol]] = {PAPER_SPLIT: PAPER_PROTOCOLS}


def protocol(split: str, dataset: Dataset | str) -> DatasetProtocol:
    """The protocol of ``dataset`` in ``split``, or a :class:`SplitError` saying why not."""
    if split not in SPLITS:
        raise SplitError(f"unknown split {split!r} (known: {', '.join(sorted(SPLITS))})")
    protocols = SPLITS[split]
    dataset = Dataset(dataset)
    if dataset not in protocols:
        covered = ", ".join(d.value for d in protocols)
        raise SplitError(f"the {split} split has no {dataset} protocol (it covers {covered})")
    return protocols[dataset]
