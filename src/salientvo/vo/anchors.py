"""Poses of the frames outside the graph: static frames, removed keyframes, retired frames.

A frame that never entered the graph (static) or left it (a removed keyframe) keeps its pose
*relative* to a graph frame, or *between* two frames (interpolated by time), until every
frame it depends on is final. A graph frame whose pose the optimisation will not change
again, or one that left the graph for good, has a *final* pose. A pose becomes final once
and is reported then (``on_final``), in the order it happens.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from salientvo.geometry.lie import SE3
from salientvo.vo.graph import PatchGraph


@dataclass
class Anchor:
    """A frame's pose relative to frame ``reference``, or interpolated from it towards
    frame ``towards`` at ``fraction`` of the way; final (in the world) without a reference."""

    reference: int | None  # frame id, or None when ``pose`` is final (world)
    pose: SE3
    towards: int | None = None
    fraction: float = 0.0

    @property
    def final(self) -> bool:
        return self.reference is None

    def dependencies(self) -> tuple[int, ...]:
        return tuple(f for f in (self.reference, self.towards) if f is not None)


class AnchoredPoses:
    """The anchors of every frame outside the graph (see the module docstring)."""

    def __init__(self, on_final: Callable[[int, SE3], None] | None = None) -> None:
        self.anchors: dict[int, Anchor] = {}
        self.on_final = on_final

    def __getitem__(self, frame: int) -> Anchor:
        return self.anchors[frame]

    def __setitem__(self, frame: int, anchor: Anchor) -> None:
        self.anchors[frame] = anchor

    def pose_of(self, frame: int, graph: PatchGraph) -> SE3:
        """The current pose of any frame, in the graph or anchored."""
        if frame in graph.frame_ids:
            return SE3(graph.poses[graph.position(frame)])
        anchor = self.anchors[frame]
        if anchor.final:
            return anchor.pose
        start = self.pose_of(anchor.reference, graph)
        if anchor.towards is None:
            return start.compose(anchor.pose)
        end = self.pose_of(anchor.towards, graph)
        return start.retract(anchor.fraction * start.inv().compose(end).log())

    def is_final(self, frame: int) -> bool:
        anchor = self.anchors.get(frame)
        return anchor is not None and anchor.final

    def finalise(self, frame: int, pose: SE3, graph: PatchGraph) -> None:
        """Frame ``frame`` has its final pose (a graph frame whose pose is fixed for good, or
        one leaving the graph); so has, at once, every frame anchored to final frames only.
        A frame already final is left as it is."""
        if self.is_final(frame):
            return
        self.anchors[frame] = Anchor(reference=None, pose=pose)
        if self.on_final is not None:
            self.on_final(frame, pose)
        for other, anchor in list(self.anchors.items()):
            if not anchor.final and frame in anchor.dependencies():
                self.settle(other, graph)

    def settle(self, frame: int, graph: PatchGraph) -> None:
        """Finalise anchored frame ``frame`` if every frame it depends on is final."""
        anchor = self.anchors[frame]
        if not anchor.final and all(self.is_final(d) for d in anchor.dependencies()):
            self.finalise(frame, self.pose_of(frame, graph), graph)
