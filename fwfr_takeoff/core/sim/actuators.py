"""
What reaches the links from a torque command: delay, torque loop, clearance, limits.

The prototype's actuation (paper, Sec. 4.1; README, "The prototype profile").

Per sample k and run:
1. the command of sample k acts `delay` samples later (the serial link: a command computed
   from sample k cannot act before sample k+1 on the prototype); before the first command
   arrives the torque is zero, as on the Nucleo;
2. the knee's torque reference is taken by its torque loop at `knee_rate` Hz (ESCON 36/3
   at 200 Hz): the knee torque changes only at the first sample at or after each tick of
   that loop and is held in between (0 = every sample), so the torque stays constant over
   each sample period and the effort reported for it is exact;
3. the hip's gearbox has a clearance of `hip_backlash` (rad): when the hip torque changes
   sign, the motor side crosses the gap at `hip_backlash_speed` (rad/s, the servo's
   no-load speed) before it touches the other flank; while it crosses, no torque reaches
   the link. The potentiometer is on the output shaft, so it sees the link itself.
   (The link's own motion during the crossing is neglected: a documented simplification.)
4. the torque limits (`saturate`); a command that is not finite is refused and that run
   gets zero torque for the period (counted in `refused`).
"""
from __future__ import annotations

import math

import numpy as np

from ..control.limits import saturate
from ..kernels import kernel_array, kernels


class ActuatorModel:
    """limits (N·m, n-1), sample_period (s), delay (samples), knee_rate (Hz), backlash (rad)."""

    def __init__(self, limits, sample_period: float, delay: int = 0, knee_rate: float = 0.0,
                 hip_backlash: float = 0.0, hip_backlash_speed: float = math.radians(300.0)):
        self.limits = np.asarray(limits, dtype=float)
        self.sample_period = float(sample_period)
        self.delay = int(delay)
        self.knee_rate = float(knee_rate)
        self.hip_backlash = float(hip_backlash)
        self.gap_step = float(hip_backlash_speed) * self.sample_period
        self.reset(1)

    def reset(self, runs: int) -> None:
        m = self.limits.size
        self.queue = [np.zeros((runs, m)) for _ in range(self.delay)]
        self.knee_held = np.zeros(runs)
        self.last_tick = -1
        # motor side minus link, within ±clearance/2 (rad); NaN until the first torque, which
        # finds the gear resting on its flank (the load held it there before the start)
        self.gap = np.full(runs, np.nan)
        self.refused = np.zeros(runs, dtype=int)

    def tick(self, k: int) -> bool:
        """Tell whether the knee's torque loop takes a new reference at sample k."""
        if not self.knee_rate:
            return True
        tick = math.floor(k * self.sample_period * self.knee_rate + 1e-9)
        if tick == self.last_tick:
            return False
        self.last_tick = tick
        return True

    def apply(self, k: int, command) -> np.ndarray:
        """Return the torques (runs, n-1) acting over [t_k, t_k+1] for the command of sample k."""
        command = np.asarray(command, dtype=float)
        if not np.isfinite(command).all():
            finite = np.all(np.isfinite(command), axis=1)
            self.refused += ~finite
            command = np.where(finite[:, None], command, 0.0)
        if self.delay:
            self.queue.append(command)
            command = self.queue.pop(0)
        torque = saturate(command, self.limits)
        if self.tick(k):
            self.knee_held = torque[:, 0].copy()
        torque[:, 0] = self.knee_held
        if self.hip_backlash and torque.shape[1] > 1:
            torque[:, 1] = self._through_clearance(torque[:, 1])
        return torque

    def _through_clearance(self, hip):
        transmitted = np.empty_like(hip)
        kernels().hip_clearance(kernel_array(hip), self.gap, 0.5 * self.hip_backlash,
                                self.gap_step, transmitted)
        return transmitted

    # --- state as one vector per run (for the linear analysis of the whole loop) ------
    @property
    def state(self) -> np.ndarray:
        return np.column_stack([self.knee_held, *self.queue])

    @state.setter
    def state(self, value) -> None:
        value = np.asarray(value, dtype=float)
        m = self.limits.size
        self.knee_held = value[:, 0].copy()
        self.queue = [value[:, 1 + i * m:1 + (i + 1) * m].copy() for i in range(self.delay)]
