"""Calibration files of every supported format, hand-written with known values."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from salientvo.data.calibration import (
    CalibrationError,
    CalibrationFormat,
    read_calibration_file,
)

K = np.array([[458.654, 0.0, 367.215], [0.0, 457.296, 248.375], [0.0, 0.0, 1.0]])
DISTORTION = (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0)

OPENCV_YAML = """%YAML:1.0
---
image_width: 752
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 458.654, 0., 367.215, 0., 457.296, 248.375, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0. ]
"""

KALIBR = """cam0:
  cam_overlaps: []
  camera_model: pinhole
  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
  distortion_model: radtan
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
"""

ORBSLAM3_OLD = """%YAML:1.0
Camera.type: "PinHole"
Camera.fx: 458.654
Camera.fy: 457.296
Camera.cx: 367.215
Camera.cy: 248.375
Camera.k1: -0.28340811
Camera.k2: 0.07395907
Camera.p1: 0.00019359
Camera.p2: 1.76187114e-05
Camera.width: 752
Camera.height: 480
Camera.fps: 20
ORBextractor.nFeatures: 1000
"""

ORBSLAM3_V1 = """%YAML:1.0
File.version: "1.0"
Camera.type: "PinHole"
Camera1.fx: 458.654
Camera1.fy: 457.296
Camera1.cx: 367.215
Camera1.cy: 248.375
Camera1.k1: -0.28340811
Camera1.k2: 0.07395907
Camera1.p1: 0.00019359
Camera1.p2: 1.76187114e-05
Camera.width: 752
Camera.height: 480
"""

EUROC = """%YAML:1.0
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375]
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""


def _check(path: Path, fmt: CalibrationFormat, size: tuple[int, int] | None = (752, 480)) -> None:
    result = read_calibration_file(path)
    assert result.format is fmt
    c = result.calibration
    assert (c.fx, c.fy, c.cx, c.cy) == pytest.approx((458.654, 457.296, 367.215, 248.375))
    assert c.distortion == pytest.approx(DISTORTION)
    assert result.image_size == size


@pytest.mark.parametrize(
    ("name", "text", "fmt"),
    [
        ("opencv.yaml", OPENCV_YAML, CalibrationFormat.OPENCV),
        ("camchain.yaml", KALIBR, CalibrationFormat.KALIBR),
        ("EuRoC.yaml", ORBSLAM3_OLD, CalibrationFormat.ORBSLAM3),
        ("EuRoC_v1.yml", ORBSLAM3_V1, CalibrationFormat.ORBSLAM3),
        ("sensor.yaml", EUROC, CalibrationFormat.EUROC),
    ],
)
def test_yaml_formats(tmp_path: Path, name: str, text: str, fmt: CalibrationFormat) -> None:
    (tmp_path / name).write_text(text)
    _check(tmp_path / name, fmt)


def test_opencv_files_written_by_opencv_itself(tmp_path: Path) -> None:
    for name in ("cv.yaml", "cv.xml"):
        storage = cv2.FileStorage(str(tmp_path / name), cv2.FILE_STORAGE_WRITE)
        storage.write("image_width", 752)
        storage.write("image_height", 480)
        storage.write("camera_matrix", K)
        storage.write("distortion_coefficients", np.array([DISTORTION]))
        storage.release()
        _check(tmp_path / name, CalibrationFormat.OPENCV)


def test_text_line_and_opencv_eight_coefficients_with_zero_rational_terms(tmp_path: Path) -> None:
    (tmp_path / "calib.txt").write_text("458.654 457.296 367.215 248.375 # fx fy cx cy\n")
    plain = read_calibration_file(tmp_path / "calib.txt")
    assert plain.format is CalibrationFormat.TEXT and plain.calibration.distortion == (0.0,) * 5
    assert plain.image_size is None
    eight = OPENCV_YAML.replace("cols: 5", "cols: 8").replace(", 0. ]", ", 0., 0., 0., 0. ]")
    (tmp_path / "eight.yaml").write_text(eight)
    _check(tmp_path / "eight.yaml", CalibrationFormat.OPENCV)
    rational = eight.replace(", 0., 0., 0., 0. ]", ", 0., 0.1, 0., 0. ]")
    (tmp_path / "rational.yaml").write_text(rational)
    with pytest.raises(CalibrationError, match="rational or thin-prism"):
        read_calibration_file(tmp_path / "rational.yaml")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (KALIBR.replace("camera_model: pinhole", "camera_model: omni"), "camera_model 'omni'"),
        (
            KALIBR.replace("distortion_model: radtan", "distortion_model: equidistant"),
            "distortion_model 'equidistant'",
        ),
        (ORBSLAM3_OLD.replace('"PinHole"', '"KannalaBrandt8"'), "Camera.type 'KannalaBrandt8'"),
        (ORBSLAM3_OLD.replace("Camera.fy: 457.296\n", ""), "Camera.fy is missing"),
        (EUROC.replace("radial-tangential", "equidistant"), "distortion_model 'equidistant'"),
        (OPENCV_YAML.replace("0., 457.296", "0.5, 457.296"), "no skew"),
        (OPENCV_YAML.replace("458.654, 0.", "-458.654, 0."), "focal lengths must be positive"),
        (
            KALIBR.replace("[458.654, 457.296, 367.215, 248.375]", "[458.654, 457.296]"),
            "cam0 intrinsics has 2 values, expected 4",
        ),
        ("foo: 1\n", "no calibration found"),
        ("a: [1, 2\n", "not valid YAML"),
        ("- 1\n- 2\n", "expected a mapping"),
    ],
)
def test_unusable_yaml_is_refused_by_name(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "calib.yaml").write_text(text)
    with pytest.raises(CalibrationError, match=message):
        read_calibration_file(tmp_path / "calib.yaml")


def test_unreadable_files_are_refused_by_name(tmp_path: Path) -> None:
    (tmp_path / "calib.bin").write_bytes(bytes(range(128, 256)))
    with pytest.raises(CalibrationError, match="not a text file"):
        read_calibration_file(tmp_path / "calib.bin")
    with pytest.raises(CalibrationError, match="is a folder"):
        read_calibration_file(tmp_path)
    (tmp_path / "bad.xml").write_text("<opencv_storage><camera_matrix>")
    with pytest.raises(CalibrationError, match="not valid XML"):
        read_calibration_file(tmp_path / "bad.xml")
    (tmp_path / "entity.xml").write_text(
        '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "aaaa">]><opencv_storage/>'
    )
    with pytest.raises(CalibrationError, match="DOCTYPE"):
        read_calibration_file(tmp_path / "entity.xml")
    (tmp_path / "calib.txt").write_text(KALIBR)
    with pytest.raises(CalibrationError, match=r"need a \.yaml / \.xml suffix"):
        read_calibration_file(tmp_path / "calib.txt")
