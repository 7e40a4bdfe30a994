"""
The three stages of one control sample, shared by the offline simulator and the nodes.

Order per sample k (DESIGN.md, "Time and the loop"):
  1. the plant measures (q, q̇) at t_k and reports the torque applied over [t_{k-1}, t_k];
  2. the observer takes y_k and that applied torque;
  3. the controller computes Γ2 (balancer), limits it, then Γ3..Γn (feedback linearization);
  4. the plant applies the limited command over [t_k, t_{k+1}] with torques held.
The offline simulator calls these stages in this order in one process; the ROS graph calls
the same stages in three nodes, so a lockstep run reproduces the offline run exactly.
"""
from __future__ import annotations

import math

import numpy as np

from ..dynamics.model import rk4_step
from .scenario import Scenario


class SensorModel:
    """
    Encoder quantization of θ1, θ2, white noise on every angle, whole-sample delay.

    Velocities are reported as the plant's velocities (with the same delay): in SIL the
    simulator knows them; on hardware the bridge estimates them.
    """

    def __init__(self, scenario: Scenario):
        p = scenario.params
        bits = p['sensors.encoder_bits']
        self.resolution = 2.0 * math.pi / 2 ** bits if bits else 0.0
        self.noise = math.radians(p['sensors.noise_std_deg'])
        self.delay = p['sensors.delay_samples']
        self.rng = np.random.default_rng(p['sensors.seed'])
        self._history = []

    @property
    def ideal(self) -> bool:
        return self.resolution == 0.0 and self.noise == 0.0 and self.delay == 0

    def measure(self, q, dq):
        if self.ideal:
            return q.copy(), dq.copy()
        self._history.append((q.copy(), dq.copy()))
        q_m, dq_m = self._history[max(0, len(self._history) - 1 - self.delay)]
        self._history = self._history[-(self.delay + 1):]
        q_m = q_m.copy()
        if self.noise:
            q_m = q_m + self.rng.normal(0.0, self.noise, q_m.shape)
        if self.resolution:
            q_m[:2] = np.round(q_m[:2] / self.resolution) * self.resolution
        return q_m, dq_m.copy()


class PlantStage:
    """
    Integrates the chain over one sample period with the command held (RK4 sub-steps).

    Commands are limited to the torque limits; a non-finite command is refused: that
    period gets zero torque and `refused_commands` counts it.
    """

    def __init__(self, scenario: Scenario, q=None, dq=None):
        self.model = scenario.model
        self.limits = scenario.torque_limits
        self.period = scenario.sample_period
        self.substeps = scenario.params['timing.substeps']
        self.q = np.array(scenario.initial_q if q is None else q, dtype=float)
        self.dq = np.zeros(self.model.n) if dq is None else np.array(dq, dtype=float)
        self.applied = np.zeros(self.model.n - 1)
        self.refused_commands = 0

    def limit(self, command) -> np.ndarray:
        command = np.asarray(command, dtype=float)
        if command.shape != self.limits.shape or not math.isfinite(command.sum()):
            self.refused_commands += 1
            return np.zeros_like(self.limits)
        return np.minimum(np.maximum(command, -self.limits), self.limits)

    def advance(self, command) -> np.ndarray:
        """Apply the command over one period; returns the applied torque."""
        self.applied = self.limit(command)
        self.q, self.dq = rk4_step(self.model, self.q, self.dq, self.applied, self.period,
                                   self.substeps)
        return self.applied


class ObserverStage:
    """Flat output of the measurement and the GPI observer update."""

    def __init__(self, scenario: Scenario):
        self.linearization = scenario.linearization
        self.observer = scenario.make_observer()

    def process(self, q_measured, applied_knee_torque: float) -> np.ndarray:
        """(ŷ, ŷ', ŷ'', ŷ''', ẑ) for this sample; the input is the applied Γ2 minus G2(q0)."""
        y = self.linearization.flat_output(q_measured)
        return self.observer.update(y, applied_knee_torque - self.linearization.knee_torque0)


class ControllerStage:
    """Reference evaluation and the cascade controller for one sample."""

    def __init__(self, scenario: Scenario, mode: str = None, trajectory=None):
        self.controller = scenario.make_controller(mode)
        self.trajectory = scenario.trajectory if trajectory is None else trajectory

    @property
    def needs_observer(self) -> bool:
        return self.controller.balancer.needs_observer

    def process(self, t: float, q, dq, observer_state):
        """-> (commanded, limited, (q*, q̇*, q̈*)) at sample time t (s)."""
        reference = self.trajectory.reference(t)
        commanded, limited = self.controller.torques(q, dq, observer_state, reference)
        return commanded, limited, reference
