"""The patch graph: the state an update step works on, in the odometry and in training.

Frames sit at graph *positions* 0 … n−1 (oldest first); each has a permanent frame id, a
timestamp, a pose ``T_world_cam`` (7,), feature-grid intrinsics (4,), the centres (M, 2) of
its M patches and their inverse depths (M,). An edge says that patch ``local`` of the frame
at ``source`` is seen in the frame at ``target``; it carries the update operator's hidden
state and the confidence of the last update. Patch p = source · M + local indexes the
concatenated patches of all frames.

The rules for growing the graph live here too, once, for both users: which edges a new
frame gets (:func:`new_frame_edges`) and where its patches' inverse depths start
(:func:`random_inv_depth` before the first optimisation, :func:`seeded_inv_depth` after).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from salientvo.geometry.lie import SE3
from salientvo.geometry.reprojection import Edges

#: inverse depths of the first patches are drawn uniformly from (0, this]
INITIAL_INV_DEPTH_MAX = 1.0
#: frames whose inverse depths seed a new frame's patches (their median)
DEPTH_SEED_FRAMES = 3


@dataclass(frozen=True)
class NewEdges:
    """Edges to add: patch ``local`` of the frame at ``source`` seen in ``target``."""

    source: torch.Tensor  # (E,) graph positions
    target: torch.Tensor  # (E,)
    local: torch.Tensor  # (E,) patch index within its frame

    def cat(self, other: NewEdges) -> NewEdges:
        return NewEdges(
            torch.cat([self.source, other.source]),
            torch.cat([self.target, other.target]),
            torch.cat([self.local, other.local]),
        )


@dataclass(frozen=True)
class GraphState:
    """The graph's frames and edges as the reprojection and the BA take them."""

    T_world_cam: SE3  # (n,)
    centres: torch.Tensor  # (n·M, 2)
    inv_depth: torch.Tensor  # (n·M,)
    intrinsics: torch.Tensor  # (n, 4)
    edges: Edges
    patches_per_frame: int


class PatchGraph:
    """Frames, patches and edges; see the module docstring."""

    def __init__(
        self,
        hidden_dim: int,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> None:
        self.hidden_dim = hidden_dim
        self.dtype = dtype
        self.device = torch.device(device)
        self.frame_ids: list[int] = []
        self.timestamps: list[float] = []
        self.poses: list[torch.Tensor] = []  # (7,) T_world_cam each
        self.intrinsics: list[torch.Tensor] = []  # (4,) feature grid
        self.centres: list[torch.Tensor] = []  # (M, 2) per frame
        self.inv_depth: list[torch.Tensor] = []  # (M,) per frame
        self.colours: list[torch.Tensor | None] = []  # (M, 3) uint8 per frame, if known
        empty = torch.zeros(0, dtype=torch.long, device=self.device)
        self.source = empty  # (E,) positions
        self.target = empty
        self.local = empty  # (E,) patch index within its frame
        self.hidden = torch.zeros(0, hidden_dim, dtype=dtype, device=self.device)  # (E, D)
        #: (E, 2) confidences of the last update (0 before the edge's first)
        self.weight = torch.zeros(0, 2, dtype=dtype, device=self.device)

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def edge_count(self) -> int:
        return int(self.source.numel())

    @property
    def patches_per_frame(self) -> int:
        return int(self.centres[0].shape[0])

    def position(self, frame_id: int) -> int:
        return self.frame_ids.index(frame_id)

    # ------------------------------------------------------------------ frames
    def add_frame(
        self,
        frame_id: int,
        timestamp: float,
        pose: torch.Tensor,
        intrinsics: torch.Tensor,
        centres: torch.Tensor,
        inv_depth: torch.Tensor,
        colours: torch.Tensor | None = None,
    ) -> int:
        """Append a frame (its pose (7,), intrinsics (4,), centres (M, 2), inverse depths
        (M,)); return its position."""
        if self.centres and centres.shape[0] != self.patches_per_frame:
            raise ValueError(
                f"every frame has {self.patches_per_frame} patches, got {centres.shape[0]}"
            )
        self.frame_ids.append(frame_id)
        self.timestamps.append(float(timestamp))
        self.poses.append(pose.to(self.dtype))
        self.intrinsics.append(intrinsics)
        self.centres.append(centres.to(self.dtype).to(self.device))
        self.inv_depth.append(inv_depth)
        self.colours.append(colours)
        return len(self) - 1

    def remove_frame(self, position: int) -> None:
        """Drop the frame at ``position`` and its edges (later positions move down)."""
        k = position
        self.keep_edges((self.source != k) & (self.target != k))
        self.source = self.source - (self.source > k).long()
        self.target = self.target - (self.target > k).long()
        for items in (
            self.frame_ids,
            self.timestamps,
            self.poses,
            self.intrinsics,
            self.centres,
            self.inv_depth,
            self.colours,
        ):
            del items[k]

    # ------------------------------------------------------------------ edges
    def add_edges(self, edges: NewEdges) -> None:
        """Append edges with a zero hidden state and zero confidence."""
        count = edges.source.shape[0]
        hidden = torch.zeros(count, self.hidden_dim, dtype=self.dtype, device=self.device)
        weight = torch.zeros(count, 2, dtype=self.dtype, device=self.device)
        self.source = torch.cat([self.source, edges.source])
        self.target = torch.cat([self.target, edges.target])
        self.local = torch.cat([self.local, edges.local])
        self.hidden = torch.cat([self.hidden, hidden])
        self.weight = torch.cat([self.weight, weight])

    def keep_edges(self, keep: torch.Tensor) -> None:
        """Keep the edges where the (E,) mask is True."""
        self.source = self.source[keep]
        self.target = self.target[keep]
        self.local = self.local[keep]
        self.hidden = self.hidden[keep]
        self.weight = self.weight[keep]

    def edges_of(self, position: int) -> torch.Tensor:
        """(E,) mask of the edges from or to the frame at ``position``."""
        return (self.source == position) | (self.target == position)

    # ------------------------------------------------------------------ state
    def state(self) -> GraphState:
        M = self.patches_per_frame
        return GraphState(
            T_world_cam=SE3(torch.stack(self.poses)),
            centres=torch.cat(self.centres),
            inv_depth=torch.cat(self.inv_depth),
            intrinsics=torch.stack(self.intrinsics),
            edges=Edges(self.source, self.target, self.source * M + self.local),
            patches_per_frame=M,
        )

    def set_poses_and_depths(self, T_world_cam: SE3, inv_depth: torch.Tensor) -> None:
        """Write back the (n,) poses and (n·M,) inverse depths of an optimisation."""
        M = self.patches_per_frame
        for i in range(len(self)):
            self.poses[i] = T_world_cam.data[i]
            self.inv_depth[i] = inv_depth[i * M : (i + 1) * M]

    def frame_points(self, position: int) -> torch.Tensor:
        """World points (M, 3) of a frame's patch centres."""
        fx, fy, cx, cy = self.intrinsics[position].unbind(-1)
        c, d = self.centres[position], self.inv_depth[position]
        rays = torch.stack([(c[:, 0] - cx) / fx, (c[:, 1] - cy) / fy, torch.ones_like(d)], -1)
        return SE3(self.poses[position]).act(rays / d[:, None])


# ---------------------------------------------------------------- growing the graph


def new_frame_edges(count: int, patches_per_frame: int, patch_lifetime: int) -> NewEdges:
    """The edges of the newest of ``count`` frames: every patch of the frames within
    ``patch_lifetime`` before it to the new frame (forward), then every patch of the new
    frame to those frames and itself (backward, patch by patch)."""
    n = count - 1  # position of the new frame
    M = patches_per_frame
    first = max(n - patch_lifetime + 1, 0)
    old = torch.arange(first, n)
    forward = NewEdges(
        source=old.repeat_interleave(M),
        target=torch.full((M * len(old),), n, dtype=torch.long),
        local=torch.arange(M).repeat(len(old)),
    )
    frames = torch.arange(first, n + 1)
    backward = NewEdges(
        source=torch.full((M * len(frames),), n, dtype=torch.long),
        target=frames.repeat(M),
        local=torch.arange(M).repeat_interleave(len(frames)),
    )
    return forward.cat(backward)


def random_inv_depth(
    count: int, generator: torch.Generator, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """Inverse depths of patches before anything is known: uniform in (0, max]."""
    return torch.rand(count, generator=generator, dtype=dtype) * INITIAL_INV_DEPTH_MAX


def seeded_inv_depth(graph: PatchGraph, count: int) -> torch.Tensor:
    """Inverse depths of a new frame's patches in an optimised graph: the median of the
    last ``DEPTH_SEED_FRAMES`` frames' patches."""
    recent = torch.cat(graph.inv_depth[-DEPTH_SEED_FRAMES:])
    return torch.full((count,), float(recent.median()), dtype=graph.dtype, device=graph.device)
