"""
What the prototype's sensors report: quantized, noisy, delayed angles and estimated rates.

The model of a sample k, per run (paper, Sec. 4.1; docs, "The prototype profile"):
1. every angle gets white noise (std `noise_std`), then θ1, θ2 are quantized to the
   AS5047 encoders' `encoder_bits` per turn and θ3..θn to the hip potentiometer's ADC
   (`hip_bits` per turn): an encoder quantizes what it senses, noise included;
2. the rates are either the plant's (`velocity='true'`, what a simulator knows) or the
   filtered backward difference of the measured angles (`'difference'`): first-order
   low-pass at `velocity_cutoff_hz`, as a bridge must do when the Nucleo sends angles only;
3. the whole frame (angles, rates and the torque applied over the previous period) is
   delayed by `delay` samples, as one message on a link would be.

The noise of run r comes from its own generator seeded with seeds[r], drawn in blocks of
fixed size, so a run of a batch and the same run alone see the same numbers.
"""
from __future__ import annotations

import math

import numpy as np

from ..kernels import kernel_array, kernels

VELOCITY_SOURCES = ('true', 'difference')
NOISE_BLOCK = 512


def quantization_step(bits: int) -> float:
    """Angle step (rad) of a `bits`-bit per turn sensor; 0 for an ideal one (bits = 0)."""
    return 2.0 * math.pi / 2 ** bits if bits else 0.0


class NoiseSource:
    """Standard normal draws per run from independent generators, identical in any batch."""

    def __init__(self, seeds, width: int):
        self.generators = [np.random.default_rng(int(seed)) for seed in seeds]
        self.width = width
        self.block = np.zeros((0, len(self.generators), width))   # (draws, runs, width)
        self.used = 0

    def draw(self) -> np.ndarray:
        """One (runs, width) sample of N(0, 1) (C-contiguous)."""
        if self.used == self.block.shape[0]:
            self.block = np.stack([g.standard_normal((NOISE_BLOCK, self.width))
                                   for g in self.generators], axis=1)
            self.used = 0
        self.used += 1
        return self.block[self.used - 1]


class SensorModel:
    """
    Quantization, noise, rate estimation and delay of the measured frame (batch of runs).

    n: joints; sample_period: h (s); encoder_bits / hip_bits: bits per turn of θ1, θ2 /
    θ3..θn (0 = ideal); noise_std: white noise on every angle (rad); delay: whole samples;
    velocity: 'true' or 'difference'; velocity_cutoff_hz: low-pass of the difference (Hz).
    """

    def __init__(self, n: int, sample_period: float, encoder_bits: int = 0, hip_bits: int = 0,
                 noise_std: float = 0.0, delay: int = 0, velocity: str = 'true',
                 velocity_cutoff_hz: float = 50.0, seeds=(0,)):
        if velocity not in VELOCITY_SOURCES:
            raise ValueError(f"sensors.velocity must be one of {', '.join(VELOCITY_SOURCES)}, "
                             f'got {velocity!r}')
        self.n = n
        self.sample_period = float(sample_period)
        self.step = np.array([quantization_step(encoder_bits)] * 2
                             + [quantization_step(hip_bits)] * (n - 2))
        self.noise_std = float(noise_std)
        self.delay = int(delay)
        self.velocity = velocity
        self.smoothing = math.exp(-2.0 * math.pi * velocity_cutoff_hz * sample_period)
        self.seeds = list(seeds)
        # the frame is the true state, undelayed
        self.ideal = (not np.any(self.step) and self.noise_std == 0.0 and self.delay == 0
                      and self.velocity == 'true')
        self.reset(len(self.seeds))

    def reset(self, runs: int) -> None:
        """Forget the history (the next frame starts the rate estimate and the delay line)."""
        if len(self.seeds) != runs:
            raise ValueError(f'{len(self.seeds)} noise seeds for {runs} runs')
        self.noise = NoiseSource(self.seeds, self.n)
        self.previous = None               # last measured angles (runs, n)
        self.rates = np.zeros((runs, self.n))
        self.frames: list = []             # the last `delay` frames, oldest first

    def measure(self, q, dq, effort, periods: int = 1):
        """
        (angles, rates, effort) reported for the true state of this sample (runs, ...).

        periods: sample periods since the previous call (a bridge that lost frames: the
        difference spans them, and the low-pass decays over them).
        """
        if self.ideal:
            return q.copy(), dq.copy(), effort.copy()
        angles = np.empty_like(q)
        kernels().measured_angles(kernel_array(q), self.noise.draw() if self.noise_std
                                  else angles, self.noise_std, self.step, angles)
        if self.velocity == 'difference':
            kernels().filtered_rates(angles, angles if self.previous is None else self.previous,
                                     self.rates, self.smoothing ** periods,
                                     periods * self.sample_period)
            rates = self.rates.copy()
        else:
            rates = dq.copy()
        self.previous = angles
        frame = (angles, rates, effort.copy())
        if not self.delay:
            return frame
        self.frames.append(frame)
        if len(self.frames) <= self.delay:   # nothing older yet: report the oldest we have
            return self.frames[0]
        return self.frames.pop(0)

    # --- state as one vector per run (for the linear analysis of the whole loop) ------
    @property
    def state(self) -> np.ndarray:
        runs = self.rates.shape[0]
        parts = [self.rates, self.previous if self.previous is not None
                 else np.zeros((runs, self.n))]
        for frame in self.frames:
            parts.extend(frame)
        return np.column_stack(parts)

    @state.setter
    def state(self, value) -> None:
        value = np.asarray(value, dtype=float)
        n, width = self.n, 3 * self.n
        self.rates, self.previous = value[:, :n].copy(), value[:, n:2 * n].copy()
        self.frames = []
        for start in range(2 * n, value.shape[1], width):
            chunk = value[:, start:start + width]
            self.frames.append((chunk[:, :n].copy(), chunk[:, n:2 * n].copy(),
                                chunk[:, 2 * n:].copy()))
