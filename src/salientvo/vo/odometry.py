"""The online odometry: a sliding patch graph, optimised after every update.

Per frame (after DPVO's proven structure):

1. The predictor picks the frame's patches; its pose is predicted by a damped
   constant-velocity model and its patches' inverse depths start at the median of the
   last frames' (random at the very start).
2. Before initialisation, a frame whose image motion since the last kept frame is tiny
   (Lucas-Kanade on corners, see ``_probe_motion``) is static: it gets the previous
   frame's pose and does not enter the graph (a static start waits for motion).
3. Edges: every patch of the last ``patch_lifetime`` frames to the new frame, and every
   patch of the new frame to those frames (itself included).
4. Once ``init_frames`` frames are in, ``init_iterations`` updates initialise the graph;
   afterwards each frame gets ``updates_per_frame`` updates (reprojection → predictor →
   weighted BA over the ``optimization_window`` newest poses).
5. Keyframe removal: the frame ``keyframe_index`` behind the newest is removed when the
   flow between its neighbours is small; its pose is kept relative to its predecessor.
6. Edges of patches older than ``removal_window`` are dropped; frames with no edges left
   leave the graph with their final pose.

Poses are camera-to-world and up to scale; the first frame is at the identity. Every
processed frame gets a pose in the final trajectory.
"""

from __future__ import annotations

import time
from collections import defaultdict, deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import StrEnum

import cv2
import numpy as np
import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges, reproject_patches
from salientvo.geometry.trajectory import Trajectory
from salientvo.nn.config import FEATURE_STRIDE
from salientvo.optim.ba import bundle_adjust
from salientvo.vo.config import VOConfig
from salientvo.vo.motion import predict_pose
from salientvo.vo.predictor import FlowPredictor, FlowRequest, feature_intrinsics, feature_to_image

#: DPVO's mix of full and translation-only flow in the keyframe test
KEYFRAME_FLOW_BETA = 0.5
#: inverse depths of the first patches are drawn uniformly from (0, this]
INITIAL_INV_DEPTH_MAX = 1.0
#: frames whose inverse depths seed a new frame's patches
DEPTH_SEED_FRAMES = 3
#: a skipped frame whose median flow (feature pixels) is below this has not moved at all
STILL_FLOW = 0.25
#: the static test uses the edges predicted with at least this confidence
#: the static-start probe (pyramidal Lucas-Kanade on Shi-Tomasi corners, OpenCV)
PROBE_CORNERS = 200
PROBE_CORNER_QUALITY = 0.01
PROBE_CORNER_DISTANCE_PX = 8
PROBE_MIN_TRACKS = 10
PROBE_WINDOW_PX = (21, 21)
PROBE_PYRAMID_LEVELS = 3


def _grey(image: torch.Tensor) -> np.ndarray:
    """(3, H, W) uint8 RGB → (H, W) uint8 grey."""
    rgb = image.detach().cpu().permute(1, 2, 0).contiguous().numpy().astype(np.uint8)
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def _colours_at(image: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """RGB (M, 3) uint8 of an image (3, H, W) at feature-grid centres (M, 2)."""
    uv = feature_to_image(centres.cpu()).round().long()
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


@dataclass
class _Anchor:
    """A frame outside the graph: its pose relative to another frame, or interpolated
    between two frames (``towards``, at ``fraction`` of the way), or final."""

    reference: int | None  # frame id, or None when ``pose`` is final (world)
    pose: SE3
    towards: int | None = None
    fraction: float = 0.0

    @property
    def final(self) -> bool:
        return self.reference is None

    def dependencies(self) -> tuple[int, ...]:
        return tuple(f for f in (self.reference, self.towards) if f is not None)


@dataclass
class _Graph:
    frame_ids: list[int] = field(default_factory=list)
    timestamps: list[float] = field(default_factory=list)
    poses: list[torch.Tensor] = field(default_factory=list)  # (7,) T_world_cam each
    intrinsics: list[torch.Tensor] = field(default_factory=list)  # (4,) feature-grid
    centres: list[torch.Tensor] = field(default_factory=list)  # (M, 2) per frame
    inv_depth: list[torch.Tensor] = field(default_factory=list)  # (M,) per frame
    colours: list[torch.Tensor] = field(default_factory=list)  # (M, 3) uint8 per frame
    source: torch.Tensor | None = None  # (E,) positions
    target: torch.Tensor | None = None
    local: torch.Tensor | None = None  # (E,) patch index within its frame
    hidden: torch.Tensor | None = None  # (E, D)
    weight: torch.Tensor | None = None  # (E, 2) confidences of the last update

    def __len__(self) -> int:
        return len(self.frame_ids)


class VisualOdometry:
    """Frame-by-frame monocular odometry; see the module docstring."""

    def __init__(
        self,
        predictor: FlowPredictor,
        config: VOConfig | None = None,
        on_final_pose: Callable[[int, float, SE3], None] | None = None,
    ) -> None:
        self.predictor = predictor
        self.config = config or VOConfig()
        self.on_final_pose = on_final_pose
        self.generator = torch.Generator().manual_seed(self.config.seed)
        self.graph = _Graph()
        self.anchors: dict[int, _Anchor] = {}
        self.timestamps: dict[int, float] = {}
        self.initialised = False
        self.count = 0
        self.image_size: tuple[int, int] | None = None
        #: the last frame kept in the graph (for the static-start probe)
        self.last_kept_image: torch.Tensor | None = None
        self.dtype = torch.float32
        self.pending_static: list[tuple[int, float]] = []
        #: wall-clock seconds spent per stage (CPU timings; on CUDA without synchronisation)
        self.stage_seconds: dict[str, float] = defaultdict(float)
        self.edge_counts: list[int] = []
        self.lost_count = 0
        self.restarted = False
        #: the pose a new graph starts from (the identity at first, the last pose after a restart)
        self.resume_pose = SE3.identity(dtype=self.dtype).data
        self.last_confidence = 1.0
        #: the newest frame's confidence at the last tracked frames (for the lost rule)
        self.tracked_confidences: deque[float] = deque(maxlen=self.config.lost_history_frames)
        self.retired_points: list[torch.Tensor] = []
        self.retired_colours: list[torch.Tensor] = []

    @contextmanager
    def _timed(self, stage: str) -> Iterator[None]:
        tic = time.perf_counter()
        try:
            yield
        finally:
            self.stage_seconds[stage] += time.perf_counter() - tic

    # ------------------------------------------------------------------ public API
    def track(self, image: torch.Tensor, timestamp: float, intrinsics: torch.Tensor) -> FrameResult:
        """Process one image (3, H, W) uint8 with its intrinsics ``[fx, fy, cx, cy]``."""
        frame = self.count
        self.count += 1
        self.timestamps[frame] = float(timestamp)
        if self.image_size is None:
            self.image_size = (int(image.shape[-2]), int(image.shape[-1]))
        with self._timed("features and patches"):
            centres = self.predictor.add_frame(frame, image, self.generator)
        K = feature_intrinsics(torch.as_tensor(intrinsics, dtype=self.dtype))
        pose = self._predicted_pose(timestamp)
        inv_depth = self._initial_inv_depth(centres.shape[0])
        probe = self._probe_motion(image) if len(self.graph) and not self.initialised else None
        if probe is not None and probe < self.config.static_flow:
            # Not enough motion yet: the frame stays out of the graph; its pose is set when
            # the next frame is kept (see _anchor_static_frames).
            previous = self.graph.frame_ids[-1]
            self.anchors[frame] = _Anchor(reference=previous, pose=SE3.identity(dtype=self.dtype))
            self.pending_static.append((frame, probe))
            self.predictor.drop_frame(frame)
            return FrameResult(frame, timestamp, self._pose_of(frame), TrackingStatus.STATIC)
        self._append_frame(
            frame, timestamp, pose, K, centres, inv_depth, _colours_at(image, centres)
        )
        self.last_kept_image = image.clone()  # a caller may reuse its buffer
        self._anchor_static_frames(frame)
        self._add_edges()
        if not self.initialised and len(self.graph) >= self.config.init_frames:
            for _ in range(self.config.init_iterations):
                self._update()
            self.initialised = True
            # the level the lost rule compares with (this network's, on this scene)
            self.tracked_confidences.append(self.last_confidence)
            if self.restarted:
                self.restarted = False
                return FrameResult(
                    frame, timestamp, self._pose_of(frame), TrackingStatus.REINITIALISED
                )
        elif self.initialised:
            for _ in range(self.config.updates_per_frame):
                self._update()
            return self._after_update(frame, timestamp)
        return FrameResult(frame, timestamp, self._pose_of(frame), TrackingStatus.INITIALISING)

    def _after_update(self, frame: int, timestamp: float) -> FrameResult:
        """Lost-frame bookkeeping, then keyframe removal and retirement."""
        pose = self._pose_of(frame)
        if self._newest_lost():
            self.lost_count += 1
            if self.lost_count >= self.config.lost_frames_to_reset:
                self._restart()
            else:
                self._remove_keyframe()
                self._retire_frames()
            return FrameResult(frame, timestamp, pose, TrackingStatus.LOST)
        self.lost_count = 0
        self.tracked_confidences.append(self.last_confidence)
        self._remove_keyframe()
        self._retire_frames()
        return FrameResult(frame, timestamp, pose, TrackingStatus.TRACKING)

    def _newest_lost(self) -> bool:
        """The mean confidence into the newest frame is below the absolute bound and below
        ``lost_relative`` of its recent median while tracking."""
        c = self.config
        if self.last_confidence >= c.lost_confidence:
            return False
        if not self.tracked_confidences:  # (initialisation records one: not reached)
            return True
        typical = float(np.median(np.asarray(self.tracked_confidences)))
        return self.last_confidence < c.lost_relative * typical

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

    def finish(self) -> Trajectory:
        """The poses of every processed frame (final), in frame order."""
        if self.count == 0:
            raise ValueError("no frames were tracked")
        if not self.initialised and len(self.graph) >= 2:
            for _ in range(self.config.init_iterations):
                self._update()
        poses = [self._pose_of(f).data for f in range(self.count)]
        ts = [self.timestamps[f] for f in range(self.count)]
        return Trajectory.from_poses(ts, SE3(torch.stack(poses)))

    # --------------------------------------------------------------- frame handling
    def _predicted_pose(self, timestamp: float) -> torch.Tensor:
        g = self.graph
        if len(g) == 0:
            return self.resume_pose.clone()
        if len(g) == 1:
            return g.poses[-1].clone()
        # Damped constant velocity (in the camera frame), scaled for uneven frame rates.
        dt_prev = g.timestamps[-1] - g.timestamps[-2]
        factor = (timestamp - g.timestamps[-1]) / dt_prev if dt_prev > 0 else 1.0
        c = self.config
        predicted = predict_pose(
            SE3(g.poses[-2]), SE3(g.poses[-1]), c.translation_damping, c.rotation_damping, factor
        )
        return predicted.data

    def _initial_inv_depth(self, count: int) -> torch.Tensor:
        g = self.graph
        if len(g) == 0 or not self.initialised:
            return (
                torch.rand(count, generator=self.generator, dtype=self.dtype)
                * INITIAL_INV_DEPTH_MAX
            )
        recent = torch.cat(g.inv_depth[-DEPTH_SEED_FRAMES:])
        return torch.full((count,), float(recent.median()), dtype=self.dtype)

    def _append_frame(self, frame, timestamp, pose, K, centres, inv_depth, colours) -> None:
        g = self.graph
        g.colours.append(colours)
        g.frame_ids.append(frame)
        g.timestamps.append(float(timestamp))
        g.poses.append(pose.to(self.dtype))
        g.intrinsics.append(K)
        g.centres.append(centres.to(self.dtype).cpu())
        g.inv_depth.append(inv_depth)

    def _anchor_static_frames(self, kept: int) -> None:
        """Frames skipped since the last kept frame: a still frame (flow below
        ``STILL_FLOW``) keeps the previous pose exactly; a slowly moving one is placed
        between its kept neighbours by time."""
        for frame, flow in self.pending_static:
            anchor = self.anchors[frame]
            t0, t1 = self.timestamps[anchor.reference], self.timestamps[kept]
            moving = flow >= STILL_FLOW and t1 > t0
            fraction = (self.timestamps[frame] - t0) / (t1 - t0) if moving else 0.0
            self.anchors[frame] = _Anchor(
                anchor.reference, anchor.pose, towards=kept, fraction=fraction
            )
        self.pending_static.clear()

    def _add_edges(self) -> None:
        """Forward edges (recent patches → the new frame) and backward edges (the new
        frame's patches → the recent frames, itself included)."""
        g = self.graph
        n = len(g) - 1  # position of the new frame
        M = g.centres[-1].shape[0]
        first = max(n - self.config.patch_lifetime + 1, 0)
        old = torch.arange(first, n)
        fwd_src = old.repeat_interleave(M)
        fwd_local = torch.arange(M).repeat(len(old))
        fwd_tgt = torch.full_like(fwd_src, n)
        frames = torch.arange(first, n + 1)
        bwd_src = torch.full((M * len(frames),), n, dtype=torch.long)
        bwd_local = torch.arange(M).repeat_interleave(len(frames))
        bwd_tgt = frames.repeat(M)
        self._append_edges(
            torch.cat([fwd_src, bwd_src]),
            torch.cat([fwd_tgt, bwd_tgt]),
            torch.cat([fwd_local, bwd_local]),
        )

    def _append_edges(
        self, source: torch.Tensor, target: torch.Tensor, local: torch.Tensor
    ) -> None:
        g = self.graph
        hidden = torch.zeros(source.shape[0], self.predictor.hidden_dim, dtype=self.dtype)
        weight = torch.zeros(source.shape[0], 2, dtype=self.dtype)
        if g.source is None:
            g.source, g.target, g.local, g.hidden, g.weight = source, target, local, hidden, weight
        else:
            g.source = torch.cat([g.source, source])
            g.target = torch.cat([g.target, target])
            g.local = torch.cat([g.local, local])
            g.hidden = torch.cat([g.hidden, hidden])
            g.weight = torch.cat([g.weight, weight])

    def _keep_edges(self, keep: torch.Tensor) -> None:
        g = self.graph
        g.source, g.target, g.local, g.hidden, g.weight = (
            g.source[keep],
            g.target[keep],
            g.local[keep],
            g.hidden[keep],
            g.weight[keep],
        )

    # ------------------------------------------------------------------ the update
    def _state(self):
        g = self.graph
        M = g.centres[0].shape[0]
        T = SE3(torch.stack(g.poses))
        centres = torch.cat(g.centres)
        inv_depth = torch.cat(g.inv_depth)
        K = torch.stack(g.intrinsics)
        edges = Edges(g.source, g.target, g.source * M + g.local)
        return T, centres, inv_depth, K, edges, M

    def _update(self) -> None:
        g = self.graph
        if g.source is None or g.source.numel() == 0:
            return
        self.edge_counts.append(int(g.source.numel()))
        T, centres, inv_depth, K, edges, M = self._state()
        P = 2 * self.predictor.patch_radius + 1
        with self._timed("reprojection"):
            reprojection = reproject_patches(
                T, K, centres, inv_depth, edges, radius=self.predictor.patch_radius
            )
        coords = reprojection.coords.reshape(-1, P, P, 2)
        request = FlowRequest(
            tuple(g.frame_ids), M, edges.source, edges.target, edges.patch, coords, g.hidden
        )
        with self._timed("flow prediction"):
            prediction = self.predictor.predict(request)
        g.hidden = prediction.hidden
        g.weight = prediction.weight.to(self.dtype)
        into_newest = (edges.target == len(g) - 1) & (edges.source != len(g) - 1)
        if bool(into_newest.any()):
            self.last_confidence = float(prediction.weight[into_newest].mean())
        targets = (coords[:, P // 2, P // 2] + prediction.delta).to(self.dtype)
        n = len(g)
        first_free = max(n - self.config.optimization_window, 1) if self.initialised else 1
        height, width = self.image_size
        with self._timed("bundle adjustment"):
            result = bundle_adjust(
                T,
                inv_depth,
                centres,
                K,
                edges,
                targets,
                prediction.weight.to(self.dtype),
                free_poses=torch.arange(n) >= first_free,
                image_size=(height // 4, width // 4),
                config=self.config.ba,
            )
        for i in range(n):
            g.poses[i] = result.T_world_cam.data[i]
            g.inv_depth[i] = result.inv_depth[i * M : (i + 1) * M]

    def _probe_motion(self, image: torch.Tensor) -> float | None:
        """Median image motion (feature pixels) from the last kept frame to the new one,
        tracked with pyramidal Lucas-Kanade on corners of the kept frame (None when it has
        too few corners to tell).

        DPVO probes with the network's first δ; a network trained on poses alone has no
        reason to calibrate that δ (ours shrank to a tenth of the true motion within a few
        hundred steps), so the static start reads the images instead."""
        if self.last_kept_image is None or self.last_kept_image.shape != image.shape:
            return None
        prev, grey = _grey(self.last_kept_image), _grey(image)
        corners = cv2.goodFeaturesToTrack(
            prev, PROBE_CORNERS, PROBE_CORNER_QUALITY, PROBE_CORNER_DISTANCE_PX
        )
        if corners is None or len(corners) < PROBE_MIN_TRACKS:
            return None
        moved, status, _ = cv2.calcOpticalFlowPyrLK(
            prev, grey, corners, None, winSize=PROBE_WINDOW_PX, maxLevel=PROBE_PYRAMID_LEVELS
        )
        ok = status.reshape(-1) == 1
        if int(ok.sum()) < PROBE_MIN_TRACKS:
            return None
        shift = np.linalg.norm((moved - corners).reshape(-1, 2)[ok], axis=1)
        return float(np.median(shift)) / FEATURE_STRIDE

    def _keyframe_motion(self, k: int) -> float:
        """DPVO's keyframe test: the mean flow (feature pixels) of frame k-1's patches into
        frame k+1 and of k+1's into k-1, a mix of the full flow and the flow with the
        rotation removed. One reprojection: the rotation-free flows go into two extra
        frames, the target's position with the source's orientation."""
        T, centres, inv_depth, K, _, M = self._state()
        a, b, n = k - 1, k + 1, len(T)
        data = T.data
        extra = torch.stack(
            [torch.cat([data[b, :3], data[a, 3:]]), torch.cat([data[a, :3], data[b, 3:]])]
        )
        src = torch.tensor([a, b, a, b]).repeat_interleave(M)
        tgt = torch.tensor([b, a, n, n + 1]).repeat_interleave(M)
        patch = src * M + torch.arange(M).repeat(4)
        moved = reproject_patches(
            SE3(torch.cat([data, extra])),
            torch.cat([K, K[[b, a]]]),
            centres,
            inv_depth,
            Edges(src, tgt, patch),
            radius=0,
        )
        flow = (moved.coords[:, 0] - centres[patch]).norm(dim=-1).reshape(4, M).mean(dim=1)
        full, rotation_free = 0.5 * (flow[0] + flow[1]), 0.5 * (flow[2] + flow[3])
        return float(KEYFRAME_FLOW_BETA * full + (1 - KEYFRAME_FLOW_BETA) * rotation_free)

    def _remove_keyframe(self) -> None:
        g = self.graph
        k = len(g) - self.config.keyframe_index - 1
        if k < 1 or k + 1 >= len(g):
            return
        motion = self._keyframe_motion(k)
        if motion >= self.config.keyframe_threshold:
            return
        relative = SE3(g.poses[k - 1]).inv().compose(SE3(g.poses[k]))
        self.anchors[g.frame_ids[k]] = _Anchor(reference=g.frame_ids[k - 1], pose=relative)
        self._delete_position(k)

    def _delete_position(self, k: int) -> None:
        g = self.graph
        keep = (g.source != k) & (g.target != k)
        self._keep_edges(keep)
        g.source = g.source - (g.source > k).long()
        g.target = g.target - (g.target > k).long()
        self.predictor.drop_frame(g.frame_ids[k])
        for items in (
            g.frame_ids,
            g.timestamps,
            g.poses,
            g.intrinsics,
            g.centres,
            g.inv_depth,
            g.colours,
        ):
            del items[k]

    def _retire_frames(self) -> None:
        """Drop old patches' edges; frames with no edges left get their final pose."""
        g = self.graph
        n = len(g)
        self._keep_edges(g.source >= n - self.config.removal_window)
        first_free = n - self.config.optimization_window
        while len(g) > 1 and first_free > 0 and not bool(((g.source == 0) | (g.target == 0)).any()):
            self._retire_oldest()
            first_free -= 1

    def _retire_oldest(self) -> None:
        """The oldest graph frame leaves with its final pose; its patches join the cloud."""
        g = self.graph
        self._finalise(g.frame_ids[0], SE3(g.poses[0]))
        self.retired_points.append(self._frame_points(0))
        self.retired_colours.append(g.colours[0])
        self._delete_position(0)

    def _finalise(self, frame: int, pose: SE3) -> None:
        self.anchors[frame] = _Anchor(reference=None, pose=pose)
        if self.on_final_pose is not None:
            self.on_final_pose(frame, self.timestamps[frame], pose)
        # Frames anchored to final frames only are final now too.
        for other, anchor in list(self.anchors.items()):
            if anchor.final or frame not in anchor.dependencies():
                continue
            if all(
                d not in self.graph.frame_ids and self.anchors[d].final
                for d in anchor.dependencies()
            ):
                self._finalise(other, self._pose_of(other))

    def _frame_points(self, position: int) -> torch.Tensor:
        """World points (M, 3) of a graph frame's patch centres."""
        g = self.graph
        fx, fy, cx, cy = g.intrinsics[position].unbind(-1)
        c, d = g.centres[position], g.inv_depth[position]
        rays = torch.stack([(c[:, 0] - cx) / fx, (c[:, 1] - cy) / fy, torch.ones_like(d)], -1)
        return SE3(g.poses[position]).act(rays / d[:, None])

    def patch_confidence(self, position: int) -> PatchConfidence:
        """The patches of the graph frame at ``position`` (e.g. -5) and the mean confidence
        of their edges to other frames at the last update (NaN for a patch without any)."""
        g = self.graph
        if not -len(g) <= position < len(g):
            raise IndexError(f"the graph holds {len(g)} frames, no position {position}")
        position %= len(g)
        M = g.centres[position].shape[0]
        confidence = torch.full((M,), float("nan"), dtype=self.dtype)
        if g.source is not None and g.weight is not None:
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
            centres=feature_to_image(g.centres[position]),
            confidence=confidence,
        )

    def points(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The patch point cloud: world points (N, 3) and their colours (N, 3) uint8."""
        current = [self._frame_points(i) for i in range(len(self.graph))]
        pts = self.retired_points + current
        cols = self.retired_colours + list(self.graph.colours)
        if not pts:
            return torch.zeros(0, 3), torch.zeros(0, 3, dtype=torch.uint8)
        return torch.cat(pts), torch.cat(cols)

    def _pose_of(self, frame: int) -> SE3:
        if frame in self.graph.frame_ids:
            return SE3(self.graph.poses[self.graph.frame_ids.index(frame)])
        anchor = self.anchors[frame]
        if anchor.final:
            return anchor.pose
        start = self._pose_of(anchor.reference)
        if anchor.towards is None:
            return start.compose(anchor.pose)
        end = self._pose_of(anchor.towards)
        return start.retract(anchor.fraction * start.inv().compose(end).log())
