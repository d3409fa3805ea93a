"""Where the benchmark scripts find the shared real sequences (beside the repository, never
copied into it); the synthetic tuning set is ``salientvo.eval.tuning``.

Imported as ``from _common import ...``: a script run as ``python benchmarks/NAME.py`` has
its own folder on ``sys.path``, so no ``PYTHONPATH`` is needed.
"""

from __future__ import annotations

from pathlib import Path

#: the shared data beside the repository (see ../shared/data/README.md); never copied in
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
#: the shared real sequences (TartanAir hospital, KITTI 06, EuRoC V1_01, TUM fr3)
SEQUENCES = SHARED_DATA / "sequences"
