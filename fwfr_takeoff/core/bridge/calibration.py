"""
Counts of the prototype's sensors to joint angles, and torques to COMMAND counts.

θ1 and θ2 come from AS5047 encoders (2¹⁴ counts per turn), θ3 from the hip servo's
potentiometer on a 12-bit ADC. Each channel has an offset (counts at θ = 0), a scale
(rad per count) and a direction (+1 / -1):

    θ = direction · wrap(counts − offset) · scale

where `wrap` brings an encoder's difference into half a turn either side (the AS5047 is
absolute over one turn); the ADC does not wrap. The same numbers, inverted, are how the
Nucleo emulator mounts its sensors, so a calibration error shows up in both alike.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control.limits import saturate
from .protocol import ENCODER_COUNTS, HIP_COUNTS, TORQUE_FIELD_MAX, TORQUE_UNIT, State

DEFAULT_SCALES = (2 * math.pi / ENCODER_COUNTS, 2 * math.pi / ENCODER_COUNTS,
                  2 * math.pi / HIP_COUNTS)
FULL_SCALE = (ENCODER_COUNTS, ENCODER_COUNTS, HIP_COUNTS)


class CalibrationError(ValueError):
    """A calibration that cannot be right (wrong lengths, zero scale, bad direction)."""


@dataclass(frozen=True)
class Calibration:
    """offsets (counts), scales (rad/count), directions (±1) of θ1, θ2, θ3; torque gains."""

    offsets: tuple = (ENCODER_COUNTS // 2, ENCODER_COUNTS // 2, HIP_COUNTS // 2)
    scales: tuple = DEFAULT_SCALES
    directions: tuple = (1, 1, 1)
    torque_gains: tuple = (1.0, 1.0)   # N·m sent per N·m commanded, knee and hip

    def __post_init__(self):
        for name, size in (('offsets', 3), ('scales', 3), ('directions', 3),
                           ('torque_gains', 2)):
            value = getattr(self, name)
            if len(value) != size or not all(math.isfinite(v) for v in value):
                raise CalibrationError(f'calibration.{name} needs {size} finite numbers, '
                                       f'got {list(value)}')
        if any(s <= 0 for s in self.scales):
            raise CalibrationError(f'calibration.scales must be > 0, got {list(self.scales)}')
        if any(d not in (1, -1) for d in self.directions):
            raise CalibrationError('calibration.directions must each be 1 or -1, got '
                                   f'{list(self.directions)}')
        if any(not 0 <= o < f for o, f in zip(self.offsets, FULL_SCALE)):
            raise CalibrationError(f'calibration.offsets must lie within the counts of each '
                                   f'sensor {list(FULL_SCALE)}, got {list(self.offsets)}')

    def angles(self, state: State) -> np.ndarray:
        """θ1, θ2, θ3 (rad) of a STATE frame."""
        counts = (state.theta1, state.theta2, state.hip)
        out = np.empty(3)
        channels = zip(counts, self.offsets, self.scales, self.directions)
        for i, (c, o, s, d) in enumerate(channels):
            difference = c - o
            if i < 2:   # absolute over one turn: the nearer way round
                difference = (difference + ENCODER_COUNTS // 2) % ENCODER_COUNTS \
                    - ENCODER_COUNTS // 2
            out[i] = d * difference * s
        return out

    def in_range(self, state: State) -> bool:
        """Tell whether the hip ADC is off its rails (a rail means a broken wire or a stop)."""
        return 0 < state.hip < HIP_COUNTS - 1

    def counts(self, angles) -> tuple:
        """Return the sensor counts that read these angles (rad): the emulator's mounting."""
        out = []
        channels = zip(angles, self.offsets, self.scales, self.directions)
        for i, (a, o, s, d) in enumerate(channels):
            c = int(round(o + d * a / s))
            out.append(c % ENCODER_COUNTS if i < 2 else max(0, min(HIP_COUNTS - 1, c)))
        return tuple(out)

    def torques_to_counts(self, torques_nm) -> tuple | None:
        """
        (knee, hip) N·m -> COMMAND counts; None if any is not finite (nothing is sent).

        Within the field's documented range, ±32767 (±3.2767 N·m): -32768 is never sent.
        """
        if len(torques_nm) != 2 or not all(math.isfinite(t) for t in torques_nm):
            return None
        return tuple(max(-TORQUE_FIELD_MAX, min(TORQUE_FIELD_MAX, round(g * t / TORQUE_UNIT)))
                     for g, t in zip(self.torque_gains, torques_nm))

    def command_counts(self, torques_nm, limits) -> tuple | None:
        """
        Return the COMMAND counts the bridge sends for a controller's (knee, hip) N·m.

        The bridge applies the actuators' limits (N·m) itself, before the Nucleo does
        (defence in depth); None if a torque is not finite (nothing is sent).
        """
        return self.torques_to_counts(saturate(np.asarray(torques_nm, dtype=float), limits))

    def counts_to_torques(self, knee: int, hip: int) -> np.ndarray:
        """COMMAND counts -> the torques (N·m) they ask of the actuators."""
        return np.array([knee, hip], dtype=float) * TORQUE_UNIT


def calibration_from_parameters(values: dict) -> Calibration:
    """Build the Calibration of flat parameters calibration.* (a hardware config file's)."""
    defaults = Calibration()
    return Calibration(**{name: tuple(values.get(f'calibration.{name}', getattr(defaults, name)))
                          for name in ('offsets', 'scales', 'directions', 'torque_gains')})
