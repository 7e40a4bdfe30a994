"""
What reaches the links from a torque command: delay, torque loop, clearance, limits.

The prototype's actuation (paper, Sec. 4.1; docs, "The prototype profile").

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
   the period (counted in `refused`);
5. late answers, as a busy PC gives them through the Nucleo (`late_share`, 0 = none): a
   period that got its answer is followed by a stall of 1 to `late_cycles` periods
   (uniform) with the probability that makes `late_share` of all periods stalled (at most
   0.9); in a stalled period the torques of the
   period before act again and the command due leaves unapplied, so when the stall ends
   the newest due command acts (PROTOCOL.md, the Nucleo's rule). Each run draws its stalls
   from a generator of its own seed (`seeds`), apart from the sensors' noise.
"""
from __future__ import annotations

import math

import numpy as np

from ..kernels import kernel_array, kernels

STALL_STREAM = 0x51A11   # the stalls' generator: seed, then this (apart from the noise's)


class LateAnswers:
    """
    Which periods' answers are late, per run: stalls of a busy PC.

    A period that got its answer is followed, with probability p, by a stall of
    L ~ U{1..cycles} periods: the stalled share is s = p E[L] / (1 + p E[L]), so
    p = s / ((1 - s) E[L]). Each run draws from a generator of its own seed.
    """

    def __init__(self, share: float, cycles: int, seeds):
        self.cycles = int(cycles)
        self.start = float(share) / ((1.0 - float(share)) * (1 + self.cycles) / 2)
        self.rngs = [np.random.default_rng([int(seed), STALL_STREAM]) for seed in seeds]
        self.left = np.zeros(len(self.rngs), dtype=np.int64)   # periods left of each stall
        self.late_periods = np.zeros(len(self.rngs), dtype=np.int64)

    def next(self) -> np.ndarray:
        """Return which runs' answers are late this period (runs,) bool (and count them)."""
        held = self.left > 0
        if self.start:
            self.left[held] -= 1
            for r in np.flatnonzero(~held):   # this one gets its answer; a stall may follow
                if self.rngs[r].random() < self.start:
                    self.left[r] = int(self.rngs[r].integers(1, self.cycles + 1))
            self.late_periods += held
        return held


class ActuatorModel:
    """limits (N·m, n-1), sample_period (s), delay (samples), knee_rate (Hz), backlash (rad)."""

    def __init__(self, limits, sample_period: float, delay: int = 0, knee_rate: float = 0.0,
                 hip_backlash: float = 0.0, hip_backlash_speed: float = math.radians(300.0),
                 late_share: float = 0.0, late_cycles: int = 3, seeds=(0,)):
        self.limits = np.asarray(limits, dtype=float)
        self.sample_period = float(sample_period)
        self.delay = int(delay)
        self.knee_rate = float(knee_rate)
        self.hip_backlash = float(hip_backlash)
        self.gap_step = float(hip_backlash_speed) * self.sample_period
        self.late = (float(late_share), int(late_cycles), [int(s) for s in seeds])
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
        share, cycles, seeds = self.late
        self.late_answers = LateAnswers(share, cycles, seeds if len(seeds) == runs else
                                        [seeds[0] + r for r in range(runs)])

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
        self.sent = self.sent.copy()   # a new array: the plant keeps the last one it reported
        kernels().actuate(command, self.queue, self.queue_head, self.limits, self.tick(k),
                          self.knee_held, self.refused,
                          0.5 * self.hip_backlash, self.gap_step, self.gap,
                          self.late_answers.next(), self.sent, torque)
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
