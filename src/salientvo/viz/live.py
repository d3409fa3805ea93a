"""A live view of the odometry with Rerun (``pip install salientvo[viz]``): the current
frame with its patches coloured by confidence, the camera and its trajectory, and the
patch point cloud, in 3D.

Rerun was chosen for a headless server and a laptop alike: ``--viz`` opens its native
viewer on a machine with a screen (or streams to one started elsewhere with ``rerun``),
``--viz-save FILE.rrd`` writes a recording to open later with ``rerun FILE.rrd`` (no
screen needed). Entities, on the ``frame`` timeline (the tracked frame's index) and the
``time`` one (its timestamp, seconds):

* ``image``: the frame as tracked; ``image/patches``: its patch centres, coloured from
  red (low) to green (high) over the frame's own confidence range (as the demo's
  ``patches.png``), the value as label;
* ``world/camera``: the frame's current pose (camera to world) with its pinhole;
* ``world/trajectory``: the current estimate of every tracked frame's position;
* ``world/points``: the patch point cloud, every ``CLOUD_EVERY`` frames and at the end.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from salientvo.geometry.trajectory import Trajectory
from salientvo.viz.plots import confidence_range
from salientvo.vo.odometry import FrameResult, PatchConfidence, PointCloud

APPLICATION_ID = "salientvo"
#: frames between two logs of the trajectory and the point cloud (each log holds them all)
CLOUD_EVERY = 10
PATCH_RADIUS_PX = 3.0
#: the confidence colour map's ends (RGB): low, high
LOW_COLOUR = np.array([220, 40, 40])
HIGH_COLOUR = np.array([40, 200, 60])
NO_EDGE_COLOUR = np.array([128, 128, 128])


class ViewerUnavailableError(RuntimeError):
    """The optional viewer dependency is not installed."""


def _rerun():
    try:
        import rerun
    except ImportError:
        raise ViewerUnavailableError(
            "the viewer needs Rerun: pip install 'salientvo[viz]' (or rerun-sdk)"
        ) from None
    return rerun


def confidence_colours(confidence: np.ndarray) -> np.ndarray:
    """RGB (M, 3) uint8 from red to green over the frame's confidence range
    (:func:`salientvo.viz.plots.confidence_range`), grey where a patch has no edge (NaN)."""
    finite = np.isfinite(confidence)
    colours = np.tile(NO_EDGE_COLOUR, (len(confidence), 1)).astype(np.float64)
    low, high = confidence_range(confidence)
    t = np.clip((confidence[finite] - low) / (high - low), 0.0, 1.0)
    colours[finite] = LOW_COLOUR + t[:, None] * (HIGH_COLOUR - LOW_COLOUR)
    return colours.round().astype(np.uint8)


class LiveViewer:
    """Logs each tracked frame to Rerun: spawned viewer (``save`` None) or a recording
    file (``save``)."""

    def __init__(self, save: str | os.PathLike[str] | None = None) -> None:
        rr = _rerun()
        self._rr = rr
        self.recording = rr.RecordingStream(APPLICATION_ID)
        if save is None:
            self.recording.spawn()
        else:
            Path(save).parent.mkdir(parents=True, exist_ok=True)
            self.recording.save(str(save))
        self.recording.log("world", rr.ViewCoordinates.RDF, static=True)  # x right, y down
        self.frames = 0

    def frame(
        self,
        rgb: np.ndarray,
        intrinsics: torch.Tensor,
        result: FrameResult,
        patches: PatchConfidence | None,
        trajectory: Trajectory | None = None,
        cloud: PointCloud | None = None,
    ) -> None:
        """One tracked frame (``rgb``: (H, W, 3) as tracked); ``trajectory`` and ``cloud``
        when they are to be drawn anew."""
        rr, rec = self._rr, self.recording
        rec.set_time("frame", sequence=result.frame)
        rec.set_time("time", duration=float(result.timestamp))
        rec.log("image", rr.Image(rgb))
        if patches is not None:
            confidence = patches.confidence.detach().cpu().numpy()
            rec.log(
                "image/patches",
                rr.Points2D(
                    patches.centres.detach().cpu().numpy(),
                    colors=confidence_colours(confidence),
                    radii=PATCH_RADIUS_PX,
                    labels=[f"{c:.2f}" for c in confidence],
                ),
            )
        pose = result.T_world_cam.data.detach().cpu().to(torch.float64).numpy().reshape(-1)
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        h, w = rgb.shape[:2]
        rec.log(
            "world/camera",
            rr.Transform3D(translation=pose[:3], quaternion=rr.Quaternion(xyzw=pose[3:7])),
            rr.Pinhole(focal_length=[fx, fy], principal_point=[cx, cy], resolution=[w, h]),
        )
        if trajectory is not None:
            self.trajectory(trajectory)
        if cloud is not None:
            self.cloud(cloud)
        self.frames += 1

    def trajectory(self, trajectory: Trajectory) -> None:
        positions = trajectory.positions.detach().cpu().to(torch.float64).numpy()
        if len(positions) >= 2:
            self.recording.log("world/trajectory", self._rr.LineStrips3D([positions]))

    def cloud(self, cloud: PointCloud) -> None:
        self.recording.log(
            "world/points",
            self._rr.Points3D(cloud.points.detach().cpu().numpy(), colors=cloud.colours.numpy()),
        )

    def close(self) -> None:
        self.recording.flush()
        self.recording.disconnect()
