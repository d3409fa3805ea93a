"""salientvo: salient sparse visual odometry with pose-only supervision.

Layers, each importing only the ones before it:
``geometry`` (Lie groups, camera, reprojection, alignment, trajectories and metrics)
→ ``optim`` (weighted bundle adjustment) → ``nn`` → ``vo`` → ``data``/``train``/``eval``
→ ``cli``.
"""

__version__ = "0.1.0"
