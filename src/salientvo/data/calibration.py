"""Calibration files users have, read into one pinhole + radial-tangential ``Calibration``.

* a text line ``fx fy cx cy [k1 k2 p1 p2 [k3]]`` (pixels of the input images; ``#``
  comments allowed);
* OpenCV's ``cv::FileStorage`` files, YAML or XML (``calibrateCamera``'s output and the
  ``camera_calibration`` tools): ``camera_matrix`` (3×3) and ``distortion_coefficients``
  (4, 5, 8, 12 or 14 values: k1 k2 p1 p2 [k3 [k4 k5 k6 ...]]; the rational and
  thin-prism terms must be zero), optional ``image_width`` / ``image_height``;
* Kalibr's camchain YAML (``cam0`` of ``kalibr_calibrate_cameras``): ``camera_model:
  pinhole``, ``intrinsics: [fu, fv, pu, pv]``, ``distortion_model: radtan`` (or ``none``),
  ``distortion_coeffs: [k1, k2, r1, r2]``, ``resolution: [w, h]``; other camera and
  distortion models (equidistant, fov, omni, ds, eucm) are refused by name;
* ORB-SLAM3's settings YAML: ``Camera.type: "PinHole"`` with ``Camera.fx`` … ``Camera.k3``
  (the older form) or ``Camera1.fx`` … (``File.version: "1.0"``), ``Camera.width`` /
  ``Camera.height``; ``KannalaBrandt8`` is refused;
* EuRoC's ``sensor.yaml``: ``intrinsics: [fu, fv, cu, cv]``, ``distortion_model:
  radial-tangential``, ``distortion_coefficients: [k1, k2, p1, p2]``, ``resolution``.

YAML files are told apart by their keys; the image size, where a file states it, is
returned so that the frames can be checked against it.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from salientvo.data.sequence import Calibration
from salientvo.data.text_files import read_text_file

YAML_SUFFIXES = (".yaml", ".yml")
XML_SUFFIX = ".xml"
TEXT_VALUE_COUNTS = (4, 8, 9)
#: OpenCV's distortion vector lengths (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [τx τy]]]])
OPENCV_DISTORTION_COUNTS = (4, 5, 8, 12, 14)
#: the coefficients this project models: k1 k2 p1 p2 k3
MODELLED_DISTORTION = 5
KALIBR_CAMERA = "cam0"
KALIBR_PINHOLE = "pinhole"
KALIBR_RADTAN = ("radtan", "none")
ORBSLAM3_PINHOLE = "pinhole"
EUROC_RADTAN = "radial-tangential"


class CalibrationError(ValueError):
    """A calibration file that cannot be used: the message names the file and the field."""


class CalibrationFormat(StrEnum):
    TEXT = "text"
    OPENCV = "opencv"
    KALIBR = "kalibr"
    ORBSLAM3 = "orbslam3"
    EUROC = "euroc"


@dataclass(frozen=True)
class CalibrationFile:
    calibration: Calibration
    format: CalibrationFormat
    #: (width, height) in pixels where the file states it, else None
    image_size: tuple[int, int] | None = None


def _text(path: Path) -> str:
    return read_text_file(path, CalibrationError, missing="calibration file not found")


def _numbers(path: Path, name: str, values: Any, counts: tuple[int, ...]) -> list[float]:
    try:
        numbers = [float(v) for v in np.asarray(values, dtype=object).reshape(-1)]
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: cannot parse {name} as numbers: {values!r}") from None
    if len(numbers) not in counts:
        expected = " or ".join(str(c) for c in counts)
        raise CalibrationError(f"{path}: {name} has {len(numbers)} values, expected {expected}")
    if not all(math.isfinite(v) for v in numbers):
        raise CalibrationError(f"{path}: {name} has a non-finite value")
    return numbers


def _calibration(
    path: Path, intrinsics: list[float], distortion: list[float], name: str = "distortion"
) -> Calibration:
    fx, fy, cx, cy = intrinsics
    if fx <= 0 or fy <= 0:
        raise CalibrationError(f"{path}: focal lengths must be positive, got fx={fx:g}, fy={fy:g}")
    extra = distortion[MODELLED_DISTORTION:]
    if any(v != 0 for v in extra):
        raise CalibrationError(
            f"{path}: {name} has non-zero terms beyond k1 k2 p1 p2 k3 (OpenCV's rational or "
            "thin-prism model), which this project does not model"
        )
    padded = (distortion + [0.0] * MODELLED_DISTORTION)[:MODELLED_DISTORTION]
    return Calibration(fx, fy, cx, cy, tuple(padded))


def _size(path: Path, name: str, width: Any, height: Any) -> tuple[int, int] | None:
    if width is None and height is None:
        return None
    try:
        size = (int(width), int(height))
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: {name} must be two whole numbers") from None
    if min(size) <= 0:
        raise CalibrationError(f"{path}: {name} must be positive, got {size}")
    return size


# ----------------------------------------------------------------------------- text
def _read_text_line(path: Path, text: str) -> CalibrationFile:
    fields = " ".join(line.split("#")[0] for line in text.splitlines()).replace(",", " ").split()
    if len(fields) not in TEXT_VALUE_COUNTS:
        raise CalibrationError(
            f"{path}: expected 4, 8 or 9 values (fx fy cx cy [k1 k2 p1 p2 [k3]]), "
            f"got {len(fields)}; YAML and XML calibration files need a .yaml / .xml suffix"
        )
    values = _numbers(path, "the calibration", fields, TEXT_VALUE_COUNTS)
    return CalibrationFile(_calibration(path, values[:4], values[4:]), CalibrationFormat.TEXT)


# ----------------------------------------------------------------------------- YAML
def _yaml(path: Path, text: str) -> dict[str, Any]:
    import yaml

    class Loader(yaml.SafeLoader):
        """Safe YAML with OpenCV's matrix tag (``!!opencv-matrix``) read as its mapping."""

    def opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
        return loader.construct_mapping(node, deep=True)

    Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", opencv_matrix)
    # OpenCV writes a "%YAML:1.0" directive that standard YAML readers reject
    lines = [line for line in text.splitlines() if not line.startswith("%YAML")]
    try:
        data = yaml.load("\n".join(lines), Loader=Loader)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: expected a mapping of calibration settings")
    return data


def _matrix(data: dict[str, Any], name: str) -> Any:
    node = data[name]
    return node["data"] if isinstance(node, dict) and "data" in node else node


def _opencv(path: Path, data: dict[str, Any]) -> CalibrationFile:
    K = _numbers(path, "camera_matrix", _matrix(data, "camera_matrix"), (9,))
    distortion_key = next(
        (k for k in ("distortion_coefficients", "dist_coeffs", "D") if k in data), None
    )
    distortion = (
        []
        if distortion_key is None
        else _numbers(path, distortion_key, _matrix(data, distortion_key), OPENCV_DISTORTION_COUNTS)
    )
    if K[1] != 0 or K[3] != 0 or K[6] != 0 or K[7] != 0 or K[8] != 1:
        raise CalibrationError(
            f"{path}: camera_matrix must be [fx 0 cx; 0 fy cy; 0 0 1] (no skew), got {K}"
        )
    calibration = _calibration(path, [K[0], K[4], K[2], K[5]], distortion, distortion_key or "")
    width, height = data.get("image_width"), data.get("image_height")
    size = _size(path, "image_width/image_height", width, height)
    return CalibrationFile(calibration, CalibrationFormat.OPENCV, size)


def _kalibr(path: Path, data: dict[str, Any]) -> CalibrationFile:
    cam = data[KALIBR_CAMERA]
    if not isinstance(cam, dict):
        raise CalibrationError(f"{path}: {KALIBR_CAMERA} must be a mapping")
    model = str(cam.get("camera_model", "")).lower()
    if model != KALIBR_PINHOLE:
        raise CalibrationError(
            f"{path}: {KALIBR_CAMERA} camera_model '{cam.get('camera_model')}' is not supported "
            f"(only '{KALIBR_PINHOLE}')"
        )
    distortion_model = str(cam.get("distortion_model", "none")).lower()
    if distortion_model not in KALIBR_RADTAN:
        raise CalibrationError(
            f"{path}: {KALIBR_CAMERA} distortion_model '{cam.get('distortion_model')}' is not "
            "supported (only 'radtan'; undistort equidistant or fov images first)"
        )
    intrinsics = _numbers(path, f"{KALIBR_CAMERA} intrinsics", cam.get("intrinsics"), (4,))
    distortion = (
        []
        if distortion_model == "none"
        else _numbers(
            path, f"{KALIBR_CAMERA} distortion_coeffs", cam.get("distortion_coeffs"), (4,)
        )
    )
    resolution = cam.get("resolution")
    size = None if resolution is None else _size(path, "resolution", *list(resolution)[:2])
    return CalibrationFile(
        _calibration(path, intrinsics, distortion), CalibrationFormat.KALIBR, size
    )


def _orbslam3(path: Path, data: dict[str, Any]) -> CalibrationFile:
    prefix = "Camera1." if "Camera1.fx" in data else "Camera."
    camera_type = str(data.get("Camera.type", ORBSLAM3_PINHOLE)).lower()
    if camera_type != ORBSLAM3_PINHOLE:
        raise CalibrationError(
            f"{path}: Camera.type '{data.get('Camera.type')}' is not supported (only 'PinHole')"
        )
    missing = [k for k in ("fx", "fy", "cx", "cy") if f"{prefix}{k}" not in data]
    if missing:
        raise CalibrationError(f"{path}: {prefix}{missing[0]} is missing")
    intrinsics = _numbers(
        path, f"{prefix}fx/fy/cx/cy", [data[f"{prefix}{k}"] for k in ("fx", "fy", "cx", "cy")], (4,)
    )
    names = ("k1", "k2", "p1", "p2", "k3")
    distortion = _numbers(
        path,
        f"{prefix}k1..k3",
        [data.get(f"{prefix}{k}", 0.0) for k in names],
        (MODELLED_DISTORTION,),
    )
    width = data.get("Camera.width", data.get(f"{prefix}width"))
    height = data.get("Camera.height", data.get(f"{prefix}height"))
    size = _size(path, "Camera.width/Camera.height", width, height)
    return CalibrationFile(
        _calibration(path, intrinsics, distortion), CalibrationFormat.ORBSLAM3, size
    )


def _euroc(path: Path, data: dict[str, Any]) -> CalibrationFile:
    model = str(data.get("distortion_model", EUROC_RADTAN)).lower()
    if model != EUROC_RADTAN:
        raise CalibrationError(
            f"{path}: distortion_model '{data.get('distortion_model')}' is not supported "
            f"(only '{EUROC_RADTAN}')"
        )
    intrinsics = _numbers(path, "intrinsics", data["intrinsics"], (4,))
    distortion = _numbers(
        path, "distortion_coefficients", data.get("distortion_coefficients", []), (0, 4, 5)
    )
    resolution = data.get("resolution")
    size = None if resolution is None else _size(path, "resolution", *list(resolution)[:2])
    calibration = _calibration(path, intrinsics, distortion)
    return CalibrationFile(calibration, CalibrationFormat.EUROC, size)


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """A YAML file's top-level mapping (OpenCV's directive and matrix tag allowed)."""
    return _yaml(path, _text(path))


def calibration_from_yaml(path: Path, data: dict[str, Any]) -> CalibrationFile:
    """The calibration in a YAML file's mapping, by its keys (the module docstring)."""
    if "camera_matrix" in data:
        return _opencv(path, data)
    if KALIBR_CAMERA in data:
        return _kalibr(path, data)
    if any(str(k).startswith(("Camera.", "Camera1.")) for k in data):
        return _orbslam3(path, data)
    if "intrinsics" in data:
        return _euroc(path, data)
    raise CalibrationError(
        f"{path}: no calibration found (expected OpenCV's camera_matrix, Kalibr's cam0, "
        "ORB-SLAM3's Camera.fx or EuRoC's intrinsics)"
    )


# ------------------------------------------------------------------------------ XML
def _read_xml_calibration(path: Path, text: str) -> CalibrationFile:
    """OpenCV FileStorage XML: ``<opencv_storage>`` with ``<camera_matrix>`` (its ``<data>``)
    and ``<distortion_coefficients>``."""
    import xml.etree.ElementTree as ElementTree

    if "<!DOCTYPE" in text or "<!ENTITY" in text:
        raise CalibrationError(f"{path}: XML with a DOCTYPE or entities is not read")
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise CalibrationError(f"{path}: not valid XML ({exc})") from None
    data: dict[str, Any] = {}
    for child in root:
        values = child.find("data")
        content = (values.text if values is not None else child.text) or ""
        fields = re.split(r"[\s,]+", content.strip())
        data[child.tag] = fields if values is not None else content.strip()
    if "camera_matrix" not in data:
        raise CalibrationError(f"{path}: no camera_matrix in the XML file")
    return _opencv(path, data)


def read_calibration_file(path: str | os.PathLike[str]) -> CalibrationFile:
    """The calibration in ``path``, in any format of the module docstring."""
    path = Path(path)
    text = _text(path)
    suffix = path.suffix.lower()
    if suffix in YAML_SUFFIXES:
        return calibration_from_yaml(path, _yaml(path, text))
    if suffix == XML_SUFFIX:
        return _read_xml_calibration(path, text)
    return _read_text_line(path, text)
