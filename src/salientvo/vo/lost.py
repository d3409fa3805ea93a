"""When is the newest frame lost? Too little confident flow into it.

The newest frame is lost when the mean confidence of the edges into it is below an absolute
bound and below a fraction of its recent median while tracking, so that a network whose
confidence is low everywhere is not lost on every frame.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class LostRule:
    def __init__(self, lost_confidence: float, lost_relative: float, history_frames: int) -> None:
        self.lost_confidence = lost_confidence
        self.lost_relative = lost_relative
        #: the newest frame's confidence at the last tracked frames
        self.tracked: deque[float] = deque(maxlen=history_frames)

    def record(self, confidence: float) -> None:
        """A tracked frame's confidence (the level later frames are compared with)."""
        self.tracked.append(confidence)

    def is_lost(self, confidence: float) -> bool:
        if confidence >= self.lost_confidence:
            return False
        if not self.tracked:
            return True
        typical = float(np.median(np.asarray(self.tracked)))
        return confidence < self.lost_relative * typical
