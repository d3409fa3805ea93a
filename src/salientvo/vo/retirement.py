"""Retirement: old patches lose their edges, and frames without edges leave the graph.

Edges of patches from frames more than ``removal_window`` positions behind the newest are
dropped; then the oldest frames before the optimisation window that have no edges left
leave the graph (with their final poses), oldest first.
"""

from __future__ import annotations

from salientvo.vo.graph import PatchGraph


def drop_old_edges(graph: PatchGraph, removal_window: int) -> None:
    graph.keep_edges(graph.source >= len(graph) - removal_window)


def frames_to_retire(graph: PatchGraph, optimization_window: int) -> int:
    """How many of the oldest frames leave now (at least one frame stays)."""
    before_window = len(graph) - optimization_window
    count = 0
    while (
        count < before_window and count < len(graph) - 1 and not bool(graph.edges_of(count).any())
    ):
        count += 1
    return count
