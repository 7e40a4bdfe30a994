"""
The stages of one control sample, shared by the offline simulator, the analysis and the nodes.

Order per sample k (DESIGN.md, "Time and the loop"):
  1. the plant's sensors measure the true state at t_k and report the torque applied over
     [t_{k-1}, t_k] (`SensorModel`: quantization, noise, rates, delay);
  2. the observer takes the measured flat output y_k and that applied knee torque;
  3. the controller computes Γ2 (balancer), limits it, then Γ3..Γn (feedback linearization);
  4. the actuators turn the command into the torques that act over [t_k, t_{k+1}] (delay,
     torque loop, clearance, limits) and the plant integrates the true chain with them held.
The offline simulator calls these stages in this order in one process; the ROS graph calls
the same stages in three nodes (plant: 1 and 4; gpi_observer: 2; controller: 3), so a
lockstep run reproduces the offline run exactly. Every stage works on a batch of runs
(arrays with a leading run axis); a node is a batch of one.
"""
from __future__ import annotations

from typing import Optional

from dataclasses import dataclass

import numpy as np

from ..contract import seconds
from ..control.momentum import MomentumObserver
from ..dynamics.model import ChainModel, rk4_step
from ..kernels import kernels
from .scenario import Scenario


class PlantStage:
    """
    The true chain, integrated over one sample period with the torques held (RK4 sub-steps).

    q, dq: (runs, n) rad, rad/s; effort: (runs, n) N·m, the torque that acted over the last
    period (0 on the passive joint); reported: the same as the robot reports it, the torques
    it set before the hip's clearance (`ActuatorModel.sent`): what /joint_states carries.
    """

    def __init__(self, model: ChainModel, sample_period: float, substeps: int, q, dq=None):
        self.model = model
        self.period = float(sample_period)
        self.substeps = int(substeps)
        self.q = np.array(q, dtype=float)
        self.dq = np.zeros_like(self.q) if dq is None else np.array(dq, dtype=float)
        self.effort = np.zeros_like(self.q)
        self.reported = self.effort
        kernels()   # loaded now rather than at the first sample

    def advance(self, torque, reported=None) -> None:
        """Integrate over one period with the actuated torques (runs, n-1) held."""
        self.q, self.dq = rk4_step(self.model, self.q, self.dq, torque, self.period,
                                   self.substeps)
        self.effort = self._joint_torques(torque)
        self.reported = self.effort if reported is None else self._joint_torques(reported)

    def _joint_torques(self, actuated) -> np.ndarray:
        effort = np.empty_like(self.q)
        effort[:, 0] = 0.0   # the passive joint
        effort[:, 1:] = actuated
        return effort

    @property
    def state(self) -> np.ndarray:
        return np.column_stack((self.q, self.dq, self.effort))

    @state.setter
    def state(self, value) -> None:
        n = self.q.shape[1]
        self.q, self.dq = value[:, :n].copy(), value[:, n:2 * n].copy()
        # the hip's reported torque reaches no stage of the loop (the observer and the
        # controller take the knee's, which the clearance leaves alone)
        self.effort = value[:, 2 * n:].copy()
        self.reported = self.effort


class ObserverStage:
    """The observer of the flat output (the paper's GPI, or the momentum one), batch."""

    def __init__(self, scenario: Scenario):
        self.linearization = scenario.linearization
        self.observer = scenario.make_observer()
        self.momentum = isinstance(self.observer, MomentumObserver)
        (a11, a12), self._q012 = scenario.linearization.mass[0], scenario.q0[:2]
        self._flat_row = np.array([a11, a12])

    def process(self, q_measured, applied_knee_torque, steps: int = 1) -> np.ndarray:
        """
        (ŷ, ŷ', ŷ'', ŷ⁽³⁾, ẑ) per run from the measured angles (runs, n) and the applied Γ2.

        The paper's flat output is y = a11 θ1δ + a12 θ2δ (kg·m²·rad), the momentum one is
        the whole chain's (control/momentum.py); the observer's input is the applied Γ2
        minus G2(q0). steps: the periods since the last sample (a node's link may lose
        samples); the momentum observer predicts over them, the paper's GPI observer takes
        every sample as one period after the last.
        """
        if self.momentum:
            return self.observer.estimate(
                q_measured, np.asarray(applied_knee_torque) - self.linearization.knee_torque0,
                steps)
        return self.observer.update_linear(q_measured[:, :2], self._q012, self._flat_row,
                                           applied_knee_torque,
                                           self.linearization.knee_torque0)

    @property
    def state(self) -> np.ndarray:
        return self.observer.state

    @state.setter
    def state(self, value) -> None:
        self.observer.state = np.array(value, dtype=float)
        self.observer.initialized = True


class ControllerStage:
    """The cascade controller for one sample (batch); trajectory may be replaced at run time."""

    def __init__(self, scenario: Scenario, mode: Optional[str] = None, trajectory=None,
                 load_kernels: bool = True):
        self.controller = scenario.make_controller(mode, trajectory)
        if load_kernels:
            self.load_kernels()

    def load_kernels(self) -> None:
        """
        Load the compiled kernels of the samples (core/kernels.py) now, not at the first one.

        A scenario's own check of its controller does not need them; the controller node
        calls this once its endpoints exist (through numba's JIT it takes about a second).
        """
        kernels()

    @property
    def needs_observer(self) -> bool:
        return self.controller.balancer.needs_observer

    @property
    def trajectory(self):
        return self.controller.trajectory

    @trajectory.setter
    def trajectory(self, value) -> None:
        self.controller.trajectory = value

    def reset(self, runs: int) -> None:
        self.controller.reset(runs)

    def process(self, t: float, q, dq, effort_knee, estimate):
        """-> (commanded, limited, derivatives of the reference) at sample time t (s)."""
        return self.controller.torques(t, q, dq, effort_knee, estimate)

    @property
    def state(self) -> np.ndarray:
        return self.controller.state

    @state.setter
    def state(self, value) -> None:
        self.controller.state = value


@dataclass(slots=True)
class Sample:
    """What one sample produced, per run (SI units; see `ClosedLoop.sample`)."""

    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    q_measured: np.ndarray
    dq_measured: np.ndarray
    effort_measured: np.ndarray
    estimate: np.ndarray
    commanded: np.ndarray
    limited: np.ndarray
    derivatives: np.ndarray


class ClosedLoop:
    """
    Every stage of the loop for a batch of runs.

    plant_model: the true chain (default the scenario's plant; may be batched, one chain per
    run); initial_q: (runs, n) start angles (default the scenario's); seeds: sensor noise
    seed per run (default sensors.seed for a single run).
    """

    def __init__(self, scenario: Scenario, runs: int = 1, mode: Optional[str] = None,
                 plant_model=None, initial_q=None, seeds=None, sensors=None, actuators=None):
        self.scenario = scenario
        self.runs = runs
        start = np.tile(scenario.initial_q, (runs, 1)) if initial_q is None \
            else np.array(initial_q, dtype=float)
        self.plant = PlantStage(scenario.plant_model if plant_model is None else plant_model,
                                scenario.sample_period, scenario.params['timing.substeps'],
                                start)
        self.sensors = scenario.make_sensors(seeds) if sensors is None else sensors
        self.sensors.reset(runs)
        self.actuators = scenario.make_actuators(seeds) if actuators is None else actuators
        self.actuators.reset(runs)
        self.observer = ObserverStage(scenario)
        self.controller = ControllerStage(scenario, mode)
        self.controller.reset(runs)
        self.period_ns = scenario.sample_period_ns

    def sample(self, k: int) -> Sample:
        """Stages 1-3 at t_k: measure, estimate, control (t_k from integer ns, as in the graph)."""
        plant = self.plant
        q_m, dq_m, effort_m = self.sensors.measure(plant.q, plant.dq, plant.reported)
        estimate = self.observer.process(q_m, effort_m[:, 1])
        commanded, limited, derivatives = self.controller.process(
            seconds(k * self.period_ns), q_m, dq_m, effort_m[:, 1],
            estimate if self.controller.needs_observer else None)
        return Sample(plant.q, plant.dq, plant.effort, q_m, dq_m, effort_m, estimate,
                      commanded, limited, derivatives)

    def advance(self, k: int, command) -> None:
        """Stage 4: actuate the command of sample k and integrate to t_{k+1}."""
        acting = self.actuators.apply(k, command)
        self.plant.advance(acting, self.actuators.sent)

    # --- the whole loop's state (for the linear analysis) -----------------------------
    def _stages(self):
        return (self.plant, self.sensors, self.observer, self.controller, self.actuators)

    @property
    def state(self) -> np.ndarray:
        return np.column_stack([stage.state for stage in self._stages()])

    @state.setter
    def state(self, value) -> None:
        start = 0
        for stage, width in zip(self._stages(), self.state_widths):
            stage.state = value[:, start:start + width]
            start += width

    @property
    def state_widths(self) -> list:
        return [stage.state.shape[1] for stage in self._stages()]
