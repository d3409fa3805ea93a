"""The trajectory type shared by every part of salientvo, and its file formats.

A :class:`Trajectory` holds N timestamps (seconds, float64) and N camera-to-world poses
``T_world_cam`` (float64 :class:`~salientvo.geometry.lie.SE3`).

Formats:

* TUM (read and write): one pose per line, ``timestamp tx ty tz qx qy qz qw``; ``#``
  comments and blank lines are skipped; commas are accepted as separators.
* KITTI (read and write): one pose per line, the 12 values of the 3×4 matrix
  ``[R | t]`` row by row; no timestamps in the file.

Writes are atomic: the text goes to a temporary file in the same folder, which then
replaces the destination, so a crash never leaves half a file.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import torch

from salientvo.geometry.lie import SE3

TUM_VALUES_PER_LINE = 8
KITTI_VALUES_PER_LINE = 12
# A quaternion whose norm is this far from 1 is rejected rather than silently normalised.
QUATERNION_NORM_TOLERANCE = 1e-2
# Permissions of written files (mkstemp's default, 0o600, would hide results from others).
WRITTEN_FILE_MODE = 0o644


class TrajectoryFormatError(ValueError):
    """A trajectory file could not be parsed; the message names the file and line."""


@dataclass(frozen=True)
class Trajectory:
    timestamps: torch.Tensor
    T_world_cam: SE3

    def __post_init__(self) -> None:
        ts, poses = self.timestamps, self.T_world_cam
        if not isinstance(ts, torch.Tensor) or ts.ndim != 1:
            raise ValueError("timestamps must be a 1-D tensor")
        if len(poses.shape) != 1 or poses.shape[0] != ts.shape[0]:
            raise ValueError(
                f"T_world_cam must hold one pose per timestamp: {ts.shape[0]} timestamps, "
                f"poses of shape {tuple(poses.shape)}"
            )
        if not bool(torch.isfinite(ts).all()) or not bool(torch.isfinite(poses.data).all()):
            raise ValueError("trajectory contains non-finite timestamps or poses")

    @staticmethod
    def from_poses(timestamps: Sequence[float] | torch.Tensor, T_world_cam: SE3) -> Trajectory:
        ts = torch.as_tensor(timestamps, dtype=torch.float64).reshape(-1)
        return Trajectory(ts.cpu(), SE3(T_world_cam.data.detach().to("cpu", torch.float64)))

    def __len__(self) -> int:
        return self.timestamps.shape[0]

    @property
    def positions(self) -> torch.Tensor:
        """(N, 3) camera centres in the world frame."""
        return self.T_world_cam.translation

    def subset(self, indices: torch.Tensor | Sequence[int]) -> Trajectory:
        idx = torch.as_tensor(indices, dtype=torch.long)
        return Trajectory(self.timestamps[idx], self.T_world_cam[idx])

    def path_length(self) -> float:
        """Total distance travelled by the camera centre."""
        if len(self) < 2:
            return 0.0
        return float((self.positions[1:] - self.positions[:-1]).norm(dim=-1).sum())

    # ------------------------------------------------------------------ TUM
    @staticmethod
    def load_tum(path: str | os.PathLike[str]) -> Trajectory:
        rows = _read_rows(Path(path), TUM_VALUES_PER_LINE, "timestamp tx ty tz qx qy qz qw")
        if not rows:
            raise TrajectoryFormatError(f"{path}: no poses found")
        values = torch.tensor([r for _, r in rows], dtype=torch.float64)
        q = values[:, 4:8]
        norms = q.norm(dim=-1)
        bad = (norms - 1.0).abs() > QUATERNION_NORM_TOLERANCE
        if bool(bad.any()):
            line = rows[int(torch.nonzero(bad)[0])][0]
            raise TrajectoryFormatError(
                f"{path}:{line}: quaternion norm {float(norms[bad][0]):.4g} is not 1 "
                "(expected order qx qy qz qw)"
            )
        T = SE3(torch.cat([values[:, 1:4], q / norms[:, None]], dim=-1))
        return Trajectory(values[:, 0].contiguous(), T)

    def save_tum(self, path: str | os.PathLike[str], header: str | None = None) -> None:
        """Write ``timestamp x y z qx qy qz qw`` lines, atomically; ``header`` (one or
        more lines) goes first as ``#`` comments, which TUM readers skip."""
        data = torch.cat(
            [self.timestamps[:, None], self.T_world_cam.data.to(torch.float64)], dim=-1
        )
        lines = [f"# {h}" for h in header.splitlines()] if header else []
        lines += [" ".join(_format(v) for v in row) for row in data.tolist()]
        atomic_write_text(Path(path), "\n".join(lines) + ("\n" if lines else ""))

    # ---------------------------------------------------------------- KITTI
    @staticmethod
    def load_kitti(
        path: str | os.PathLike[str], timestamps: Sequence[float] | None = None
    ) -> Trajectory:
        """Read a KITTI pose file; timestamps default to the frame index."""
        rows = _read_rows(Path(path), KITTI_VALUES_PER_LINE, "12 values of a 3x4 matrix")
        if not rows:
            raise TrajectoryFormatError(f"{path}: no poses found")
        M = torch.tensor([r for _, r in rows], dtype=torch.float64).reshape(-1, 3, 4)
        R = M[:, :, :3]
        err = (R @ R.transpose(1, 2) - torch.eye(3, dtype=torch.float64)).abs().amax(dim=(1, 2))
        bad = err > QUATERNION_NORM_TOLERANCE
        if bool(bad.any()) or bool((torch.linalg.det(R) <= 0).any()):
            index = int(torch.nonzero(bad | (torch.linalg.det(R) <= 0))[0])
            raise TrajectoryFormatError(f"{path}:{rows[index][0]}: the 3x3 part is not a rotation")
        if timestamps is None:
            ts = torch.arange(len(rows), dtype=torch.float64)
        else:
            ts = torch.as_tensor(timestamps, dtype=torch.float64)
            if ts.shape != (len(rows),):
                raise TrajectoryFormatError(
                    f"{path}: {len(rows)} poses but {ts.numel()} timestamps were given"
                )
        return Trajectory(ts, SE3.from_matrix(M))

    def save_kitti(self, path: str | os.PathLike[str]) -> None:
        M = self.T_world_cam.matrix()[:, :3, :].reshape(-1, 12)
        lines = [" ".join(_format(v) for v in row) for row in M.tolist()]
        atomic_write_text(Path(path), "\n".join(lines) + ("\n" if lines else ""))


class TUMWriter:
    """Appends poses to a TUM file as they become final (each line flushed), then rewrites
    the whole file atomically, in timestamp order, at the end. The file is not touched
    before the first pose: a run that fails before it leaves an existing file as it was,
    and one that is killed leaves a valid file holding every final pose."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._handle: TextIO | None = None
        #: poses appended so far
        self.count = 0

    def append(self, timestamp: float, pose: SE3) -> None:
        values = [float(timestamp), *pose.data.detach().to("cpu", torch.float64).tolist()]
        line = " ".join(_format(v) for v in values) + "\n"
        if self._handle is None:
            # the first pose replaces the file at once, then the others are appended
            atomic_write_text(self.path, line)
            self._handle = open(self.path, "a")  # noqa: SIM115 - kept open while poses arrive
        else:
            self._handle.write(line)
            self._handle.flush()
        self.count += 1

    def finish(self, trajectory: Trajectory, header: str | None = None) -> None:
        """Rewrite the file with ``trajectory`` in timestamp order (``header``: comment
        lines first, see :meth:`Trajectory.save_tum`)."""
        self.close()
        order = torch.argsort(trajectory.timestamps, stable=True)
        trajectory.subset(order).save_tum(self.path, header=header)

    def close(self) -> None:
        if self._handle is not None and not self._handle.closed:
            self._handle.close()


def _format(value: float) -> str:
    # repr gives the shortest text that reads back to the same float64.
    return repr(float(value))


def _read_rows(path: Path, count: int, layout: str) -> list[tuple[int, list[float]]]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TrajectoryFormatError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryFormatError(f"{path}: cannot read: {exc}") from None
    rows: list[tuple[int, list[float]]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.replace(",", " ").split()
        if len(fields) != count:
            raise TrajectoryFormatError(
                f"{path}:{number}: expected {count} values ({layout}), got {len(fields)}"
            )
        try:
            values = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_float(f))
            raise TrajectoryFormatError(
                f"{path}:{number}: cannot parse {bad!r} as a number"
            ) from None
        if not all(map(_finite, values)):
            raise TrajectoryFormatError(f"{path}:{number}: non-finite value")
        rows.append((number, values))
    return rows


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _finite(value: float) -> bool:
    return value == value and value not in (float("inf"), float("-inf"))


def atomic_write_text(path: Path, text: str) -> None:
    """Write text to ``path`` atomically (a temporary file in the same folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, WRITTEN_FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
