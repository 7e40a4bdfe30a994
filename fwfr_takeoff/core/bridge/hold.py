"""
What the plant applies in real time: the newest command, held, and zero once it is too old.

One policy for both backends (the simulated plant's real-time tick and the serial bridge):
a command answers the sample whose stamp it carries; one older than the command already
held, or for a sample not yet published, is stale and dropped. Each sample applies the
command held; if it does not answer the sample just published it is late (held over); once
the held command is older than `timeout_s` on the caller's steady clock the torques are
zero (on the robot: actuators disabled) until a new command comes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Applied:
    """What one sample applies: torques (N·m), and why."""

    effort: np.ndarray
    late: bool        # the held command does not answer the newest sample
    timed_out: bool   # no command for timeout_s: zero torque
    missing: bool     # no command yet: zero torque
    answer_ns: int | None = None   # stamp of the sample whose command acts; None: zero torque


class CommandHold:
    """Hold the newest command for `actuated` joints; zero it after timeout_s (s)."""

    def __init__(self, actuated: int, timeout_s: float):
        self.actuated = actuated
        self.timeout_s = float(timeout_s)
        self.stamp: int | None = None        # stamp (ns) of the sample the command answers
        self.effort = np.zeros(actuated)
        self.received_s: float | None = None  # steady time it arrived (s)
        self.stale = 0

    def offer(self, stamp_ns: int, effort, now_s: float, newest_stamp_ns: int) -> bool:
        """Take a command answering stamp_ns; False (counted stale) if out of order."""
        if (self.stamp is not None and stamp_ns < self.stamp) or stamp_ns > newest_stamp_ns:
            self.stale += 1
            return False
        self.stamp, self.effort, self.received_s = stamp_ns, np.asarray(effort, float), now_s
        return True

    def apply(self, now_s: float, newest_stamp_ns: int) -> Applied:
        """Return the torques for the sample after newest_stamp_ns."""
        missing = self.received_s is None
        timed_out = self.received_s is not None and now_s - self.received_s > self.timeout_s
        late = self.stamp != newest_stamp_ns
        if missing or timed_out:
            return Applied(np.zeros(self.actuated), late, timed_out, missing)
        return Applied(self.effort.copy(), late, timed_out, missing, self.stamp)
