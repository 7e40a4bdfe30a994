"""
The loop that runs, probed nonlinearly: whether the linear verdict survives the hardware.

`loop_analysis` linearizes the loop with its non-smooth parts left out (quantization,
noise, the hip's clearance, Coulomb friction). Where the hip's torque stays near zero (the
hanging point) the clearance is a dead zone that the torque crosses all the time, and a
loop that is stable when linearized can oscillate for good: the paper's LQR on the
prototype is -0.63 ± 6.48j rad/s linearized and swings by degrees in the simulator.

The probe runs the scenario's closed loop at its operating point with the hip's reference
held there, released from PROBE_OFFSET_DEG on θ1, with everything the profile has (the
sensors' noise, which is what takes the robot off a quantized reading, the quantizers, the
delays, the clearance, the limits), for PROBE_S, over PROBE_SEEDS noise seeds; and again
with the same noise but without the clearance and the joints' Coulomb friction (the
smooth loop the linear analysis describes, noise and quantization kept). The swing of θ1
over the last second, the median over the seeds, with and without, says whether the
nonlinearity sustains an oscillation; its frequency is the peak of θ1's spectrum over the
last PROBE_SPECTRUM_S.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .scenario import Scenario
from .simulator import simulate_batch

PROBE_OFFSET_DEG = 0.001
PROBE_S = 6.0
PROBE_SEEDS = 3
PROBE_SPECTRUM_S = 3.0
# a limit cycle: the probe's last-second swing is this many times the smooth loop's, and at
# least LIMIT_CYCLE_MIN_DEG (below it both are the noise's own response)
LIMIT_CYCLE_RATIO = 3.0
LIMIT_CYCLE_MIN_DEG = 0.5
SMOOTH = {'actuators.hip_backlash_deg': 0.0, 'plant.coulomb_friction': []}


@dataclass(frozen=True)
class Probe:
    """What the probe found (angles in deg, the median over its seeds)."""

    swing_deg: float          # max |θ1 - θ10| over the last second, the hardware's loop
    smooth_swing_deg: float   # the same without the clearance and Coulomb friction
    frequency_hz: float       # θ1's strongest spectral line over the last seconds
    line_deg: float           # its amplitude on θ1
    hip_line_deg: float       # and on θ3 at the same frequency
    line_ratio: float         # how far it stands above the spectrum around it
    falls: int                # seeds of PROBE_SEEDS in which the robot fell
    saturated_s: float        # the longest time the knee's demand was beyond its limit

    @property
    def limit_cycle(self) -> bool:
        """Tell whether the nonlinearities sustain an oscillation the smooth loop has not."""
        return not self.falls and self.swing_deg >= LIMIT_CYCLE_MIN_DEG and \
            self.swing_deg > LIMIT_CYCLE_RATIO * self.smooth_swing_deg

    @property
    def holds(self) -> bool:
        """Tell whether the linear verdict stable survives the probe."""
        return not self.falls and not self.limit_cycle

    def verdict(self, linear_stable: bool = True) -> str:
        """
        One phrase: falls, limit cycle of A° at f Hz, or no limit cycle.

        linear_stable: the linear analysis's verdict; a loop unstable when linearized that
        does not fall is held by the nonlinearities (limits, quantizers) at its swing.
        """
        if self.falls:
            return f'falls in {self.falls} of {PROBE_SEEDS} seeds'
        smooth = f'without the clearance {self.smooth_swing_deg:.2f}°'
        if not linear_stable:
            return (f'does not fall in {PROBE_SEEDS} seeds: bounded by the nonlinearities at '
                    f'{self.swing_deg:.3f}° in the last second ({smooth})')
        if not self.limit_cycle:
            return f'no limit cycle: {self.swing_deg:.3f}° in the last second ({smooth})'
        if self.line_ratio < LINE_RATIO:
            return (f'limit cycle of {self.swing_deg:.2f}° without one frequency (the strongest '
                    f'line {self.frequency_hz:.1f} Hz stands {self.line_ratio:.0f}x above the '
                    f'spectrum; {smooth})')
        return (f'limit cycle of {self.swing_deg:.2f}° at {self.frequency_hz:.1f} Hz (θ1 '
                f'{self.line_deg:.2f}° and the hip {self.hip_line_deg:.2f}° at that frequency, '
                f'on a slower swing; {smooth})')

    def as_dict(self) -> dict:
        return {'swing_deg': self.swing_deg, 'smooth_swing_deg': self.smooth_swing_deg,
                'frequency_hz': self.frequency_hz, 'line_deg': self.line_deg,
                'hip_line_deg': self.hip_line_deg, 'line_ratio': self.line_ratio,
                'falls': self.falls, 'seeds': PROBE_SEEDS, 'saturated_s': self.saturated_s,
                'limit_cycle': self.limit_cycle}


LINE_RATIO = 10.0     # a line: this many times the median of the spectrum within LINE_BAND_HZ
LINE_BAND_HZ = 2.0


def probe_scenario(scenario: Scenario, smooth: bool = False) -> Scenario:
    """Return the probe's scenario: the operating point, the hip held, θ1 offset, PROBE_S."""
    n = scenario.model.n
    return scenario.with_overrides({
        'timing.duration': PROBE_S, 'initial.offset_deg': [PROBE_OFFSET_DEG],
        'trajectory.kind': 'sinusoid', 'trajectory.amplitude_deg': [0.0] * (n - 2),
        **(SMOOTH if smooth else {})})


def _runs(scenario: Scenario, mode: Optional[str]) -> list:
    seed = scenario.params['sensors.seed']
    return simulate_batch(scenario, PROBE_SEEDS, mode,
                          seeds=[seed + i for i in range(PROBE_SEEDS)])


def _swing(scenario: Scenario, result) -> float:
    """Return max |θ1 - θ10| (deg) over the run's last second."""
    last = round(1.0 / scenario.sample_period)
    return float(np.degrees(np.abs(result.record.q[-last:, 0] - scenario.q0[0]).max()))


def strongest_line(signal: np.ndarray, sample_period: float) -> tuple:
    """
    Return (f Hz, amplitude, ratio) of the signal's most line-like spectral component.

    The amplitude spectrum (Hann window, scaled so that a sine of amplitude A shows A); a
    line is the bin that stands highest above the median of the bins within LINE_BAND_HZ
    of it (`ratio`), which finds a periodic component on a broad, noise-driven swing.
    """
    window = np.hanning(signal.size)
    spectrum = np.abs(np.fft.rfft((signal - signal.mean()) * window)) * 2 / window.sum()
    frequencies = np.fft.rfftfreq(signal.size, sample_period)
    k = max(2, round(LINE_BAND_HZ / frequencies[1]))
    ratios = np.zeros(spectrum.size)
    for i in range(1, spectrum.size):
        around = np.concatenate((spectrum[max(1, i - k):i], spectrum[i + 1:i + k + 1]))
        ratios[i] = spectrum[i] / max(float(np.median(around)), 1e-300)
    best = 1 + int(np.argmax(ratios[1:]))
    return float(frequencies[best]), float(spectrum[best]), float(ratios[best])


def probe(scenario: Scenario, mode: Optional[str] = None) -> Probe:
    """Probe the scenario's loop (its configured mode, or `mode`) with its nonlinearities."""
    probed = probe_scenario(scenario)
    runs = _runs(probed, mode)
    swings = np.array([_swing(probed, r) for r in runs])
    smooth_scenario = probe_scenario(scenario, smooth=True)
    smooth = [_swing(smooth_scenario, r) for r in _runs(smooth_scenario, mode)]
    median = runs[int(np.argsort(swings)[len(swings) // 2])]
    tail = round(PROBE_SPECTRUM_S / scenario.sample_period)
    frequency = line = hip = ratio = 0.0
    if not median.fell and len(median.record.q) > tail:
        angles = np.degrees(median.record.q[-tail:])
        frequency, line, ratio = strongest_line(angles[:, 0], scenario.sample_period)
        spectrum = np.abs(np.fft.rfft((angles[:, 2] - angles[:, 2].mean())
                                      * np.hanning(tail))) * 2 / np.hanning(tail).sum()
        hip = float(spectrum[round(frequency * tail * scenario.sample_period)])
    saturated = max(r.metrics()['saturation_time_s'][0] for r in runs)
    return Probe(float(np.median(swings)), float(np.median(smooth)), frequency, line, hip,
                 ratio, sum(r.fell for r in runs), float(saturated))
