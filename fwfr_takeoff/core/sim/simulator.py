"""Offline closed-loop simulator with exactly the timing of the ROS loop, and run metrics."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..contract import seconds
from .loop import ControllerStage, ObserverStage, PlantStage, SensorModel
from .scenario import Scenario


@dataclass
class RunRecord:
    """
    Time series of a run, one row per sample k (SI units).

    q, dq: plant state at t_k; q_measured, dq_measured: what the sensors reported;
    effort: torque applied over [t_{k-1}, t_k] (what /joint_states carries, zero at k=0);
    commanded / limited: the controller's Γ2..Γn at t_k; observer: (ŷ, ŷ', ŷ'', ŷ''', ẑ);
    reference: q*, q̇* of joints 3..n.
    """

    stamps_ns: list = field(default_factory=list)
    q: list = field(default_factory=list)
    dq: list = field(default_factory=list)
    q_measured: list = field(default_factory=list)
    dq_measured: list = field(default_factory=list)
    effort: list = field(default_factory=list)
    commanded: list = field(default_factory=list)
    limited: list = field(default_factory=list)
    observer: list = field(default_factory=list)
    reference: list = field(default_factory=list)
    reference_velocity: list = field(default_factory=list)

    def arrays(self) -> dict:
        return {name: np.array(value) for name, value in self.__dict__.items()}


@dataclass
class SimulationResult:
    scenario: Scenario
    mode: str
    record: RunRecord
    fell: bool
    refused_commands: int = 0

    @property
    def t(self) -> np.ndarray:
        return np.array(self.record.stamps_ns) / 1e9

    def metrics(self) -> dict:
        return run_metrics(self.scenario, self.record.arrays(), self.mode)


def simulate(scenario: Scenario, mode: str = None, progress=None) -> SimulationResult:
    """
    Run the scenario's closed loop; stops early once the robot has fallen.

    progress, if given, is called as progress(k, steps) every 250 samples. A mode other
    than the scenario's is written into the result's scenario, so its log says what ran.
    """
    if mode is not None and mode != scenario.params['controller.mode']:
        scenario = scenario.with_overrides({'controller.mode': mode})
    plant = PlantStage(scenario)
    sensor = SensorModel(scenario)
    observer = ObserverStage(scenario)
    controller = ControllerStage(scenario, mode)
    record = RunRecord()
    threshold = math.radians(scenario.params['metrics.fall_threshold_deg'])
    theta10 = scenario.q0[0]
    period_ns = scenario.sample_period_ns
    steps = scenario.steps
    effort = np.zeros(scenario.model.n)
    fell = False
    for k in range(steps + 1):
        stamp_ns = k * period_ns
        q_m, dq_m = sensor.measure(plant.q, plant.dq)
        obs = observer.process(q_m, effort[1])
        commanded, limited, (q_ref, dq_ref, _) = controller.process(seconds(stamp_ns), q_m, dq_m,
                                                                    obs)
        record.stamps_ns.append(stamp_ns)
        record.q.append(plant.q)
        record.dq.append(plant.dq)
        record.q_measured.append(q_m)
        record.dq_measured.append(dq_m)
        record.effort.append(effort)
        record.commanded.append(commanded)
        record.limited.append(limited)
        record.observer.append(obs)
        record.reference.append(q_ref)
        record.reference_velocity.append(dq_ref)
        if not (abs(plant.q[0] - theta10) <= threshold):
            fell = True
            break
        if progress is not None and k % 250 == 0:
            progress(k, steps)
        if k == steps:
            break
        effort = np.concatenate(([0.0], plant.advance(limited)))
    return SimulationResult(scenario, controller.controller.mode, record, fell,
                            plant.refused_commands)


def run_metrics(scenario: Scenario, series: dict, mode: str) -> dict:
    """
    Summary figures of a run from its time series (as in RunRecord.arrays()).

    tip_error_rms_mm is the tracking error this project compares controllers by: the
    distance between the tip and where the tip would be at the desired posture
    (θ10, θ20, q*3..n), because the paper's objective is the tip's trajectory and the
    feedback-linearized joints alone track almost identically under every leg controller.
    """
    q = series['q']
    q0 = scenario.q0
    limits = scenario.torque_limits
    model = scenario.model
    desired = np.column_stack((np.tile(q0[:2], (len(q), 1)), series['reference']))
    tip_error = np.linalg.norm(model.tip_position(q) - model.tip_position(desired), axis=-1)
    tracking = np.degrees(np.sqrt(np.mean((q[:, 2:] - series['reference']) ** 2, axis=0)))
    commanded = series['commanded']
    threshold = scenario.params['metrics.fall_threshold_deg']
    excursion = float(np.degrees(np.max(np.abs(q[:, 0] - q0[0]))))
    leg_error = np.degrees(np.sqrt(np.mean(np.sum((q[:, :2] - q0[:2]) ** 2, axis=1))))
    complete = len(q) == scenario.steps + 1
    return {
        'scenario': scenario.name,
        'mode': mode,
        'duration_s': float(series['stamps_ns'][-1] / 1e9),
        'samples': int(len(q)),
        'upright': bool(complete and excursion <= threshold and np.all(np.isfinite(q))),
        'max_passive_excursion_deg': excursion,
        'max_knee_excursion_deg': float(np.degrees(np.max(np.abs(q[:, 1] - q0[1])))),
        'leg_error_rms_deg': float(leg_error),
        'tracking_rms_deg': tracking.tolist(),
        'tip_error_rms_mm': float(1e3 * np.sqrt(np.mean(tip_error ** 2))),
        'peak_torque_Nm': np.max(np.abs(series['limited']), axis=0).tolist(),
        'saturation_time_s': (np.sum(np.abs(commanded) > limits, axis=0)
                              * scenario.sample_period).tolist(),
    }
