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
   What the robot reports as its torques is what the Nucleo sets (`sent`): the torque
   before the clearance, which no sensor on the prototype sees.
4. the torque limits (control/limits.py's rule, compiled with the rest: sim/compiled.py
   `actuate`); a command that is not finite is refused and that run gets zero torque for
   the period (counted in `refused`).
"""
from __future__ import annotations

import math

import numpy as np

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
        self.queue = np.zeros((self.delay, runs, m))   # a ring: the oldest at queue_head
        self.queue_head = 0
        self.knee_held = np.zeros(runs)
        self.last_tick = -1
        # motor side minus link, within ±clearance/2 (rad); NaN until the first torque, which
        # finds the gear resting on its flank (the load held it there before the start)
        self.gap = np.full(runs, np.nan)
        self.refused = np.zeros(runs, dtype=np.int64)
        self.sent = np.zeros((runs, m))   # the last torques before the clearance (N·m)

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
        command = kernel_array(command)
        torque = np.empty_like(command)
        self.sent = np.empty_like(command)
        kernels().actuate(command, self.queue, self.queue_head, self.limits, self.tick(k),
                          self.knee_held, self.refused,
                          0.5 * self.hip_backlash, self.gap_step, self.gap, torque, self.sent)
        if self.delay:
            self.queue_head = (self.queue_head + 1) % self.delay
        return torque

    # --- state as one vector per run (for the linear analysis of the whole loop) ------
    def _waiting(self) -> list:
        """Return the commands waiting in the delay, oldest first."""
        return [self.queue[(self.queue_head + i) % self.delay] for i in range(self.delay)]

    @property
    def state(self) -> np.ndarray:
        return np.column_stack([self.knee_held, *self._waiting()])

    @state.setter
    def state(self, value) -> None:
        value = np.asarray(value, dtype=float)
        m = self.limits.size
        self.knee_held = value[:, 0].copy()
        self.queue = np.ascontiguousarray(np.reshape(
            value[:, 1:1 + self.delay * m], (value.shape[0], self.delay, m)).transpose(1, 0, 2))
        self.queue_head = 0
