"""Camera input for ``salientvo run``: an image folder or a video, and a calibration file.

* Image folders: PNG/JPG (and other common formats) in natural sort order (``frame2`` before
  ``frame10``); grey or colour. Timestamps come from a timestamps file (one per image),
  else from numbers in the file names (TUM-style seconds, ``1341847980.722988.png``, or
  EuRoC-style nanoseconds, ``1403715274312143104.png``), else from the frame index and
  the frame rate.
* Videos (anything OpenCV's FFmpeg backend opens): frames with the video's own timestamps.
* Calibration: a text file ``fx fy cx cy [k1 k2 p1 p2 [k3]]`` in pixels of the input
  images, or an OpenCV, Kalibr, ORB-SLAM3 or EuRoC file (salientvo.data.calibration);
  with distortion coefficients the images are undistorted (same intrinsics). Where the
  file states an image size, the frames must have it.

Frames are cropped at the right and bottom to multiples of the network's stride (4),
which leaves the intrinsics unchanged.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from salientvo.data import calibration as calibration_files
from salientvo.data.calibration import CalibrationError, CalibrationFile
from salientvo.data.images import IMAGE_SUFFIXES, ImageReadError, read_rgb
from salientvo.data.sequence import Calibration, DatasetFormatError, ImageSequence
from salientvo.data.transform import SIZE_MULTIPLE
from salientvo.geometry.trajectory import Trajectory, TrajectoryFormatError

#: a number in a file name larger than this is a timestamp in nanoseconds
NANOSECOND_THRESHOLD = 1e14
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
DEFAULT_FPS = 30.0


class InputError(ValueError):
    """Bad camera input: the message names the file (and line) and what is wrong."""


def read_calibration_file(path: str | os.PathLike[str]) -> CalibrationFile:
    """A calibration file in any format :mod:`salientvo.data.calibration` reads."""
    try:
        return calibration_files.read_calibration_file(path)
    except CalibrationError as exc:
        raise InputError(str(exc)) from None


def read_calibration(path: str | os.PathLike[str]) -> Calibration:
    return read_calibration_file(path).calibration


def natural_key(path: Path) -> list[object]:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def _name_timestamp(path: Path) -> float | None:
    match = re.fullmatch(r"(\d+(?:\.\d+)?)", path.stem)
    if match is None:
        return None
    value = float(match.group(1))
    return value * 1e-9 if value > NANOSECOND_THRESHOLD else value


def read_timestamps_file(path: str | os.PathLike[str], count: int) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: timestamps file not found")
    values = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.split("#")[0].strip()
        if not line:
            continue
        try:
            values.append(float(line.split()[0].replace(",", "")))
        except ValueError:
            raise InputError(f"{path}:{number}: cannot parse a timestamp from {line!r}") from None
    if len(values) != count:
        raise InputError(f"{path}: {len(values)} timestamps for {count} images")
    return np.asarray(values, dtype=np.float64)


@dataclass(frozen=True)
class Frame:
    index: int  # position in the input (before striding)
    timestamp: float
    image: np.ndarray  # (H, W, 3) uint8 RGB, cropped to multiples of 4, undistorted


class FramePreparer:
    """Checks that frames keep one size, undistorts them (same intrinsics) and crops them
    to multiples of the network's stride."""

    def __init__(
        self, calibration: Calibration, calibrated_size: tuple[int, int] | None = None
    ) -> None:
        self.calibration = calibration
        #: (width, height) the calibration file states, or None
        self.calibrated_size = calibrated_size
        self.size: tuple[int, int] | None = None
        self._maps: tuple[np.ndarray, np.ndarray] | None = None

    def __call__(self, rgb: np.ndarray, name: str) -> np.ndarray:
        h, w = rgb.shape[:2]
        if self.size is None:
            self.size = (h, w)
            if h < 32 or w < 32:
                raise InputError(f"{name}: image of {w}x{h} pixels is too small")
            if self.calibrated_size is not None and self.calibrated_size != (w, h):
                cw, ch = self.calibrated_size
                raise InputError(
                    f"{name}: image is {w}x{h}, but the calibration is for {cw}x{ch} images "
                    "(calibrate at the input size, or scale fx fy cx cy to it)"
                )
        elif (h, w) != self.size:
            raise InputError(
                f"{name}: image is {w}x{h}, but the first image was {self.size[1]}x{self.size[0]}"
            )
        if any(self.calibration.distortion):
            if self._maps is None:
                c = self.calibration
                K = np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1.0]])
                self._maps = cv2.initUndistortRectifyMap(
                    K, np.array(c.distortion), None, K, (w, h), cv2.CV_32FC1
                )
            rgb = cv2.remap(rgb, *self._maps, cv2.INTER_LINEAR)
        return np.ascontiguousarray(rgb[: h - h % SIZE_MULTIPLE, : w - w % SIZE_MULTIPLE])


@dataclass(frozen=True)
class VideoEndedEarly:
    """A video that stopped decoding before the frame count its header gives."""

    decoded: int
    declared: int


class CameraInput:
    """Frames of an image folder or a video, undistorted and cropped. After iterating a
    video, ``video_ended_early`` says whether it stopped before its declared length."""

    def __init__(
        self,
        source: str | os.PathLike[str] | ImageSequence,
        calibration: Calibration,
        timestamps: str | os.PathLike[str] | None = None,
        fps: float | None = None,
        stride: int = 1,
        skip: int = 0,
        max_frames: int | None = None,
        calibrated_size: tuple[int, int] | None = None,
    ) -> None:
        sequence = source if isinstance(source, ImageSequence) else None
        self.source = sequence.image_paths[0].parent if sequence is not None else Path(source)
        self.calibration = calibration
        if stride < 1 or skip < 0 or (max_frames is not None and max_frames < 1):
            raise InputError("--stride must be >= 1, --skip >= 0 and --max-frames >= 1")
        if fps is not None and fps <= 0:
            raise InputError("--fps must be positive")
        self.stride, self.skip, self.max_frames = stride, skip, max_frames
        self.video_ended_early: VideoEndedEarly | None = None
        self.fps = fps
        if sequence is not None:  # a dataset reader's frames, in its order and times
            if timestamps is not None or fps is not None:
                raise InputError("--timestamps and --fps are for image folders and videos")
            self.kind = "folder"
            self.paths = list(sequence.image_paths)
            self.timestamps = np.asarray(sequence.timestamps, dtype=np.float64)
        elif self.source.is_dir():
            self.kind = "folder"
            self.paths = sorted(
                (p for p in self.source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                key=natural_key,
            )
            if not self.paths:
                raise InputError(f"{self.source}: no images found (png, jpg, …)")
            self.timestamps = self._folder_timestamps(timestamps)
        elif self.source.is_file():
            self.kind = "video"
            if timestamps is not None:
                raise InputError(
                    "--timestamps is for image folders; a video has its own timestamps"
                )
            capture = cv2.VideoCapture(str(self.source))
            ok = capture.isOpened() and capture.read()[0]
            capture.release()
            if not ok:
                raise InputError(f"{self.source}: cannot open as a video")
        else:
            raise InputError(f"{self.source}: no such folder or video file")
        self.preparer = FramePreparer(calibration, calibrated_size)

    def _folder_timestamps(self, timestamps) -> np.ndarray:
        if timestamps is not None:
            return read_timestamps_file(timestamps, len(self.paths))
        from_names = [_name_timestamp(p) for p in self.paths]
        if self.fps is None and all(t is not None for t in from_names):
            return np.asarray(from_names, dtype=np.float64)
        return np.arange(len(self.paths), dtype=np.float64) / (self.fps or DEFAULT_FPS)

    def _selected(self, total: int | None) -> Iterator[int]:
        count = 0
        index = self.skip
        while total is None or index < total:
            if self.max_frames is not None and count >= self.max_frames:
                return
            yield index
            count += 1
            index += self.stride

    def _prepare(self, rgb: np.ndarray, name: str) -> np.ndarray:
        return self.preparer(rgb, name)

    def __iter__(self) -> Iterator[Frame]:
        if self.kind == "folder":
            for i in self._selected(len(self.paths)):
                try:
                    rgb = read_rgb(self.paths[i])
                except ImageReadError as exc:
                    raise InputError(str(exc)) from None
                yield Frame(i, float(self.timestamps[i]), self._prepare(rgb, str(self.paths[i])))
            return
        capture = cv2.VideoCapture(str(self.source))
        try:
            wanted = self._selected(None)
            target = next(wanted, None)
            index = 0
            fps = self.fps or capture.get(cv2.CAP_PROP_FPS) or DEFAULT_FPS
            declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            while target is not None:
                ok, bgr = capture.read()
                if not ok:
                    if index < declared:
                        self.video_ended_early = VideoEndedEarly(index, declared)
                    return
                if index == target:
                    ms = capture.get(cv2.CAP_PROP_POS_MSEC)
                    timestamp = ms / 1000.0 if ms > 0 or index == 0 else index / fps
                    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                    yield Frame(
                        index, timestamp, self._prepare(rgb, f"{self.source} frame {index}")
                    )
                    target = next(wanted, None)
                index += 1
        finally:
            capture.release()

    def frame_name(self, frame: Frame) -> str:
        """A file-name stem for the frame: its image's, or ``frame_NNNNNN`` (video)."""
        if self.kind == "folder":
            return self.paths[frame.index].stem
        return f"frame_{frame.index:06d}"

    def check_first_frame(self) -> tuple[int, int]:
        """Read and prepare the first selected frame, raising :class:`InputError` for what
        would stop the run at its first frame (unreadable, too small), before any output is
        written; its (width, height) once prepared. The preparer then holds that frame's
        size for the others."""
        for frame in self:
            height, width = frame.image.shape[:2]
            return (width, height)
        raise InputError(f"{self.source}: no frames to track (check --skip / --max-frames)")

    def __len__(self) -> int:
        """Frames that will be produced (video: estimated from its frame count)."""
        if self.kind == "folder":
            total = len(self.paths)
        else:
            capture = cv2.VideoCapture(str(self.source))
            total = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            capture.release()
        n = max(0, -(-(total - self.skip) // self.stride))
        return min(n, self.max_frames) if self.max_frames is not None else n


#: a plain sequence folder for evaluation: ``images/`` (or the images beside the files),
#: ``calib.txt``, optional ``timestamps.txt`` and a TUM ``groundtruth.txt``
FOLDER_CALIBRATION = "calib.txt"
FOLDER_GROUND_TRUTH = "groundtruth.txt"
FOLDER_TIMESTAMPS = "timestamps.txt"


def read_image_folder(path: str | os.PathLike[str], fps: float | None = None) -> ImageSequence:
    """A plain sequence folder as an :class:`ImageSequence` (see the constants above)."""
    root = Path(path)
    images_dir = root / "images" if (root / "images").is_dir() else root
    try:
        calibration = read_calibration(root / FOLDER_CALIBRATION)
        timestamps = root / FOLDER_TIMESTAMPS
        camera = CameraInput(
            images_dir,
            calibration,
            timestamps=timestamps if timestamps.is_file() else None,
            fps=fps,
        )
    except InputError as exc:
        raise DatasetFormatError(str(exc)) from None
    ground_truth = None
    if (root / FOLDER_GROUND_TRUTH).is_file():
        try:
            ground_truth = Trajectory.load_tum(root / FOLDER_GROUND_TRUTH)
        except TrajectoryFormatError as exc:
            raise DatasetFormatError(str(exc)) from None
    return ImageSequence(
        root.name, tuple(camera.paths), camera.timestamps, calibration, ground_truth
    )
