"""The online odometry: a sliding patch graph, optimised after every update.

Per frame (after DPVO's proven structure):

1. The predictor picks the frame's patches; its pose comes from the pose prior (a damped
   constant-velocity model, :mod:`salientvo.vo.motion`) and its patches' inverse depths
   start at the median of the last frames' (random at the very start,
   :mod:`salientvo.vo.graph`).
2. Before initialisation, a frame whose image motion since the last kept frame is tiny
   (:mod:`salientvo.vo.static`) is static: it gets the previous frame's pose and does not
   enter the graph (a static start waits for motion).
3. Edges: every patch of the last ``patch_lifetime`` frames to the new frame, and every
   patch of the new frame to those frames (itself included).
4. Once ``init_frames`` frames are in, ``init_iterations`` updates initialise the graph;
   afterwards each frame gets ``updates_per_frame`` updates (:func:`~salientvo.vo.step.
   update_step`: reprojection → predictor → weighted BA over the ``optimization_window``
   newest poses).
5. Keyframe removal (:mod:`salientvo.vo.keyframes`): the frame ``keyframe_index`` behind
   the newest is removed when the flow between its neighbours is small; its pose is kept
   relative to its predecessor (:mod:`salientvo.vo.anchors`).
6. Retirement (:mod:`salientvo.vo.retirement`): edges of patches older than
   ``removal_window`` are dropped; frames with no edges left leave the graph with their
   final pose.
7. A frame with too little confident flow into it is lost (:mod:`salientvo.vo.lost`);
   after several in a row the graph starts again from the last pose.

Poses are camera-to-world and up to scale; the first frame is at the identity. Every
processed frame gets a pose in the final trajectory.

Extension points: ``pose_prior`` (where a new frame starts) and ``before_initialisation``
(called with the graph right before the initialising updates).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.trajectory import Trajectory
from salientvo.nn.grid import FeatureGrid, feature_size
from salientvo.vo.anchors import Anchor, AnchoredPoses
from salientvo.vo.config import VOConfig
from salientvo.vo.graph import PatchGraph, new_frame_edges, random_inv_depth, seeded_inv_depth
from salientvo.vo.keyframes import redundant_keyframe
from salientvo.vo.lost import LostRule
from salientvo.vo.motion import DampedVelocityPrior, PosePrior
from salientvo.vo.predictor import FlowPredictor, feature_grid_of
from salientvo.vo.retirement import drop_old_edges, frames_to_retire
from salientvo.vo.static import StaticProbe
from salientvo.vo.step import timed, update_step

#: a skipped frame whose median flow (feature pixels) is below this has not moved at all
STILL_FLOW = 0.25


def _colours_at(image: torch.Tensor, centres: torch.Tensor, grid: FeatureGrid) -> torch.Tensor:
    """RGB (M, 3) uint8 of an image (3, H, W) at feature-grid centres (M, 2)."""
    uv = grid.feature_to_image(centres.cpu()).round().long()
    h, w = image.shape[-2:]
    u, v = uv[:, 0].clamp(0, w - 1), uv[:, 1].clamp(0, h - 1)
    return image[:, v, u].T.to(torch.uint8).cpu()


class TrackingStatus(StrEnum):
    INITIALISING = "initialising"
    STATIC = "static"
    TRACKING = "tracking"
    #: too little confident flow into the frame: its pose is the motion model's guess
    LOST = "lost"
    #: the first frame tracked again by a graph restarted after being lost
    REINITIALISED = "re-initialised"


@dataclass(frozen=True)
class FrameResult:
    frame: int
    timestamp: float
    T_world_cam: SE3  # current estimate of this frame's pose
    status: TrackingStatus


@dataclass(frozen=True)
class PatchConfidence:
    frame: int
    centres: torch.Tensor  # (M, 2) image pixels
    confidence: torch.Tensor  # (M,) in [0, 1], NaN without edges


@dataclass(frozen=True)
class PointCloud:
    points: torch.Tensor  # (N, 3) world
    colours: torch.Tensor  # (N, 3) uint8
    #: (N,) the frame (index in the input order of tracked frames) each point's patch is from
    frames: torch.Tensor
    #: (N, 2) the patch centre in that frame, image pixels
    pixels: torch.Tensor


class VisualOdometry:
    """Frame-by-frame monocular odometry; see the module docstring."""

    def __init__(
        self,
        predictor: FlowPredictor,
        config: VOConfig | None = None,
        on_final_pose: Callable[[int, float, SE3], None] | None = None,
        pose_prior: PosePrior | None = None,
        before_initialisation: Callable[[PatchGraph], None] | None = None,
    ) -> None:
        self.predictor = predictor
        #: where the predictor's feature pixels sit on the image (the network's convention)
        self.grid = feature_grid_of(predictor)
        self.config = config or VOConfig()
        c = self.config
        self.on_final_pose = on_final_pose
        self.pose_prior = pose_prior or DampedVelocityPrior(
            c.translation_damping, c.rotation_damping
        )
        self.before_initialisation = before_initialisation
        self.generator = torch.Generator().manual_seed(c.seed)
        self.dtype = torch.float32
        self.graph = PatchGraph(predictor.hidden_dim if predictor else 0, self.dtype)
        self.anchors = AnchoredPoses(on_final=self._report_final)
        self.timestamps: dict[int, float] = {}
        self.initialised = False
        self.count = 0
        self.image_size: tuple[int, int] | None = None
        self.probe = StaticProbe()
        self.pending_static: list[tuple[int, float]] = []
        #: wall-clock seconds spent per stage (CPU timings; on CUDA without synchronisation)
        self.stage_seconds: dict[str, float] = defaultdict(float)
        self.edge_counts: list[int] = []
        self.lost_count = 0
        self.restarted = False
        #: the pose a new graph starts from (the identity at first, the last pose after a restart)
        self.resume_pose = SE3.identity(dtype=self.dtype).data
        self.last_confidence = 1.0
        self.lost_rule = LostRule(c.lost_confidence, c.lost_relative, c.lost_history_frames)
        self.retired_points: list[torch.Tensor] = []
        self.retired_colours: list[torch.Tensor] = []
        self.retired_frames: list[torch.Tensor] = []
        self.retired_pixels: list[torch.Tensor] = []

    # ------------------------------------------------------------------ public API
    def track(self, image: torch.Tensor, timestamp: float, intrinsics: torch.Tensor) -> FrameResult:
        """Process one image (3, H, W) uint8 with its intrinsics ``[fx, fy, cx, cy]``."""
        frame = self.count
        self.count += 1
        self.timestamps[frame] = float(timestamp)
        if self.image_size is None:
            self.image_size = (int(image.shape[-2]), int(image.shape[-1]))
        with timed(self.stage_seconds, "features and patches"):
            centres = self.predictor.add_frame(frame, image, self.generator)
        K = self.grid.intrinsics(torch.as_tensor(intrinsics, dtype=self.dtype))
        pose = self.predicted_pose(frame, timestamp)
        inv_depth = self._initial_inv_depth(centres.shape[0])
        g = self.graph
        probe = self.probe.motion(image) if len(g) and not self.initialised else None
        if probe is not None and probe < self.config.static_flow:
            # Not enough motion yet: the frame stays out of the graph; its pose is set when
            # the next frame is kept (see _anchor_static_frames).
            previous = g.frame_ids[-1]
            self.anchors[frame] = Anchor(reference=previous, pose=SE3.identity(dtype=self.dtype))
            self.pending_static.append((frame, probe))
            self.predictor.drop_frame(frame)
            return FrameResult(frame, timestamp, self.pose_of(frame), TrackingStatus.STATIC)
        colours = _colours_at(image, centres, self.grid)
        g.add_frame(frame, timestamp, pose, K, centres, inv_depth, colours)
        self.probe.keep(image)
        self._anchor_static_frames(frame)
        g.add_edges(new_frame_edges(len(g), g.patches_per_frame, self.config.patch_lifetime))
        if not self.initialised and len(g) >= self.config.init_frames:
            self._initialise()
            # the level the lost rule compares with (this network's, on this scene)
            self.lost_rule.record(self.last_confidence)
            if self.restarted:
                self.restarted = False
                return FrameResult(
                    frame, timestamp, self.pose_of(frame), TrackingStatus.REINITIALISED
                )
        elif self.initialised:
            for _ in range(self.config.updates_per_frame):
                self._update()
            return self._after_update(frame, timestamp)
        return FrameResult(frame, timestamp, self.pose_of(frame), TrackingStatus.INITIALISING)

    def finish(self) -> Trajectory:
        """The poses of every processed frame (final), in frame order."""
        if self.count == 0:
            raise ValueError("no frames were tracked")
        if not self.initialised and len(self.graph) >= 2:
            self._initialise()
        poses = [self.pose_of(f).data for f in range(self.count)]
        ts = [self.timestamps[f] for f in range(self.count)]
        return Trajectory.from_poses(ts, SE3(torch.stack(poses)))

    def current_trajectory(self) -> Trajectory:
        """The current pose estimates (final or not) of every processed frame that has one,
        without finishing: what an interrupted run can still write. A frame whose
        :meth:`track` was cut short before it entered the graph is left out."""
        frames = [
            f for f in range(self.count) if f in self.graph.frame_ids or f in self.anchors.anchors
        ]
        if not frames:
            return Trajectory.from_poses([], SE3(torch.zeros(0, 7, dtype=torch.float64)))
        poses = [self.pose_of(f).data for f in frames]
        return Trajectory.from_poses([self.timestamps[f] for f in frames], SE3(torch.stack(poses)))

    def predicted_pose(self, frame_id: int, timestamp: float) -> torch.Tensor:
        """Where a new frame would start: the pose prior's guess from the graph (the resume
        pose for an empty graph)."""
        if len(self.graph) == 0:
            return self.resume_pose.clone()
        return self.pose_prior(self.graph, frame_id, timestamp)

    def pose_of(self, frame: int) -> SE3:
        """The current pose estimate of any processed frame."""
        return self.anchors.pose_of(frame, self.graph)

    def patch_confidence(self, position: int) -> PatchConfidence:
        """The patches of the graph frame at ``position`` (e.g. -5) and the mean confidence
        of their edges to other frames at the last update (NaN for a patch without any)."""
        g = self.graph
        if not -len(g) <= position < len(g):
            raise IndexError(f"the graph holds {len(g)} frames, no position {position}")
        position %= len(g)
        M = g.centres[position].shape[0]
        confidence = torch.full((M,), float("nan"), dtype=self.dtype)
        mine = (g.source == position) & (g.target != position)
        total = torch.zeros(M, dtype=self.dtype).index_add_(
            0, g.local[mine], g.weight[mine].mean(-1)
        )
        count = torch.zeros(M, dtype=self.dtype).index_add_(
            0, g.local[mine], torch.ones(int(mine.sum()), dtype=self.dtype)
        )
        confidence = torch.where(count > 0, total / count.clamp_min(1), confidence)
        return PatchConfidence(
            frame=g.frame_ids[position],
            centres=self.grid.feature_to_image(g.centres[position]),
            confidence=confidence,
        )

    def points(self) -> PointCloud:
        """The patch point cloud: world points, their colours, and where each was seen."""
        g = self.graph
        pts = self.retired_points + [g.frame_points(i) for i in range(len(g))]
        cols = self.retired_colours + list(g.colours)  # every frame was added with its colours
        frames = self.retired_frames + [self._patch_frames(i) for i in range(len(g))]
        pixels = self.retired_pixels + [self.grid.feature_to_image(c) for c in g.centres]
        if not pts:
            return PointCloud(
                torch.zeros(0, 3),
                torch.zeros(0, 3, dtype=torch.uint8),
                torch.zeros(0, dtype=torch.long),
                torch.zeros(0, 2),
            )
        return PointCloud(torch.cat(pts), torch.cat(cols), torch.cat(frames), torch.cat(pixels))

    def _patch_frames(self, position: int) -> torch.Tensor:
        count = self.graph.centres[position].shape[0]
        return torch.full((count,), self.graph.frame_ids[position], dtype=torch.long)

    # ------------------------------------------------------------------ the updates
    def _initialise(self) -> None:
        if self.before_initialisation is not None:
            self.before_initialisation(self.graph)
        for _ in range(self.config.init_iterations):
            self._update()
        self.initialised = True

    def _update(self) -> None:
        g = self.graph
        if g.edge_count == 0:
            return
        self.edge_counts.append(g.edge_count)
        n = len(g)
        first_free = max(n - self.config.optimization_window, 1) if self.initialised else 1
        height, width = self.image_size
        step = update_step(
            g,
            self.predictor,
            self.config.ba,
            image_size=feature_size(height, width),
            free_poses=torch.arange(n) >= first_free,
            stage_seconds=self.stage_seconds,
        )
        into_newest = (g.target == n - 1) & (g.source != n - 1)
        if bool(into_newest.any()):
            self.last_confidence = float(step.prediction.weight[into_newest].mean())
        if self.initialised:
            self._finalise_fixed(first_free)

    def _finalise_fixed(self, first_free: int) -> None:
        """Graph frames before the optimisation window have their final poses: the number of
        graph frames after one never falls between two updates (a new frame comes before
        each update, a removed keyframe after it), so a frame once outside the window
        stays outside."""
        g = self.graph
        for position in range(first_free):
            self.anchors.finalise(g.frame_ids[position], SE3(g.poses[position]), g)

    def _after_update(self, frame: int, timestamp: float) -> FrameResult:
        """Lost-frame bookkeeping, then keyframe removal and retirement."""
        pose = self.pose_of(frame)
        if self.lost_rule.is_lost(self.last_confidence):
            self.lost_count += 1
            if self.lost_count >= self.config.lost_frames_to_reset:
                self._restart()
            else:
                self._remove_keyframe()
                self._retire_frames()
            return FrameResult(frame, timestamp, pose, TrackingStatus.LOST)
        self.lost_count = 0
        self.lost_rule.record(self.last_confidence)
        self._remove_keyframe()
        self._retire_frames()
        return FrameResult(frame, timestamp, pose, TrackingStatus.TRACKING)

    def _restart(self) -> None:
        """Give every graph frame its final pose and start a new graph from the last one
        (a new initialisation: the monocular scale of the new part is its own)."""
        g = self.graph
        self.resume_pose = g.poses[-1].clone()
        while len(g) > 0:
            self._retire_oldest()
        self.initialised = False
        self.restarted = True
        self.lost_count = 0

    # --------------------------------------------------------------- frame handling
    def _initial_inv_depth(self, count: int) -> torch.Tensor:
        if len(self.graph) == 0 or not self.initialised:
            return random_inv_depth(count, self.generator, self.dtype)
        return seeded_inv_depth(self.graph, count)

    def _anchor_static_frames(self, kept: int) -> None:
        """Frames skipped since the last kept frame: a still frame (flow below
        ``STILL_FLOW``) keeps the previous pose exactly; a slowly moving one is placed
        between its kept neighbours by time."""
        for frame, flow in self.pending_static:
            anchor = self.anchors[frame]
            t0, t1 = self.timestamps[anchor.reference], self.timestamps[kept]
            moving = flow >= STILL_FLOW and t1 > t0
            fraction = (self.timestamps[frame] - t0) / (t1 - t0) if moving else 0.0
            self.anchors[frame] = Anchor(
                anchor.reference, anchor.pose, towards=kept, fraction=fraction
            )
        self.pending_static.clear()

    def _remove_keyframe(self) -> None:
        g = self.graph
        k = redundant_keyframe(g, self.config.keyframe_index, self.config.keyframe_threshold)
        if k is None:
            return
        relative = SE3(g.poses[k - 1]).inv().compose(SE3(g.poses[k]))
        frame = g.frame_ids[k]
        self.anchors[frame] = Anchor(reference=g.frame_ids[k - 1], pose=relative)
        self._remove_position(k)
        self.anchors.settle(frame, g)

    def _remove_position(self, k: int) -> None:
        self.predictor.drop_frame(self.graph.frame_ids[k])
        self.graph.remove_frame(k)

    def _retire_frames(self) -> None:
        """Drop old patches' edges; frames with no edges left get their final pose."""
        drop_old_edges(self.graph, self.config.removal_window)
        for _ in range(frames_to_retire(self.graph, self.config.optimization_window)):
            self._retire_oldest()

    def _retire_oldest(self) -> None:
        """The oldest graph frame leaves with its final pose; its patches join the cloud."""
        g = self.graph
        self.anchors.finalise(g.frame_ids[0], SE3(g.poses[0]), g)
        self.retired_points.append(g.frame_points(0))
        self.retired_colours.append(g.colours[0])
        self.retired_frames.append(self._patch_frames(0))
        self.retired_pixels.append(self.grid.feature_to_image(g.centres[0]))
        self._remove_position(0)

    def _report_final(self, frame: int, pose: SE3) -> None:
        if self.on_final_pose is not None:
            self.on_final_pose(frame, self.timestamps[frame], pose)
