"""
The start of a run on the robot: sample 0 held until the loop's first answer.

The Nucleo keeps the time and an answer acts a fixed number of cycles after its sample, but
the graph's first answer takes longer than that (its endpoints warm up). Until a command
enables them the torques are off and the robot is held (the claw, or the user's hand), so
the cycles that pass meanwhile change nothing: when the answer comes, sample 0 is made the
newest of those cycles and the answer acts from there, as every answer after it. A robot
that moved meanwhile was not held: then the clock keeps sample 0's time and the first
answers are late, as they are.
"""
from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np

START_STILL_DEG = 0.5   # deg: a joint that moved more before the first answer was not held


class StartHold:
    """Decide which STATEs wait for the first answer, and which one sample 0 becomes."""

    def __init__(self, still_deg: float = START_STILL_DEG):
        self.still_rad = math.radians(still_deg)
        self.angles: Optional[np.ndarray] = None   # sample 0's angles (rad) while waiting
        self.newest: Any = None   # the newest STATE held meanwhile
        self.moved_deg = 0.0      # how far the robot moved, once it did

    @property
    def waiting(self) -> bool:
        """Tell whether sample 0 is out and its answer has not come."""
        return self.angles is not None

    def begin(self, angles) -> None:
        """Sample 0 (its angles in rad) is out: hold what follows until its answer."""
        self.angles = np.asarray(angles, dtype=float)
        self.newest = None

    def holds(self, angles, state) -> bool:
        """
        Tell whether this STATE (its angles in rad) waits; False once the robot moved.

        A held STATE is not published (the robot is where sample 0 says); the newest is
        kept for `answered`. Once a joint moved more than the tolerance the hold ends for
        good and every STATE is published on sample 0's clock.
        """
        if self.angles is None:
            return False
        moved = float(np.max(np.abs(np.asarray(angles, dtype=float) - self.angles)))
        if moved <= self.still_rad:
            self.newest = state
            return True
        self.moved_deg = math.degrees(moved)
        self.angles, self.newest = None, None
        return False

    def answered(self) -> Any:
        """Return the STATE sample 0 becomes at its answer; None: the clock stays."""
        newest = self.newest
        self.angles, self.newest = None, None
        return newest
