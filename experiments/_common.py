"""Where the experiment scripts find the shared real sequences (beside the repository, never
copied into it; the synthetic tuning set is ``salientvo.eval.tuning``), and the graph
their edge audits run on.

Imported as ``from _common import ...``: a script run as ``python experiments/NAME.py`` has
its own folder on ``sys.path``, so no ``PYTHONPATH`` is needed.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from salientvo.vo.config import CPU_PRESET, KEYFRAME_LINK_SPAN, VOConfig

#: the shared data beside the repository (see ../shared/data/README.md); never copied in
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
#: the shared real sequences (TartanAir hospital, KITTI 06, EuRoC V1_01, TUM fr3)
SEQUENCES = SHARED_DATA / "sequences"


def cpu_preset_graph(patch_lifetime: int, image_margin_px: float, **fields) -> VOConfig:
    """The CPU preset with this patch lifetime and BA image margin (and any other fields):
    the graph the edge audits run on. A lifetime too short for the preset's keyframe index
    gets the largest index it allows (docs/experiments/keyframe-connectivity.md; the audits
    recorded before that rule ran lifetime 3 with the preset's index 4)."""
    fields.setdefault(
        "keyframe_index", min(CPU_PRESET.keyframe_index, patch_lifetime - KEYFRAME_LINK_SPAN)
    )
    return replace(
        CPU_PRESET,
        patch_lifetime=patch_lifetime,
        ba=replace(CPU_PRESET.ba, image_margin_px=image_margin_px),
        **fields,
    )
