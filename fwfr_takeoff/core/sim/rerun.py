"""Offline re-run: a log's measured samples through a fresh observer and controller."""
from __future__ import annotations

import numpy as np

from ..contract import seconds
from .loop import ControllerStage, ObserverStage


def rerun_controller(scenario, series: dict, trajectory=None) -> dict:
    """
    Feed a log's samples through a fresh observer and controller (open loop).

    Each sample's measured state and the effort it reports (the torque applied over the
    previous period) go through the same stages as in the live loop, so a SIL log with
    unchanged parameters gives back its recorded commands exactly. With other parameters
    the answers show what the new tuning would have commanded in the same situations;
    nothing is fed back, so the states are still the recorded ones.
    """
    observer = ObserverStage(scenario)
    controller = ControllerStage(scenario, trajectory=trajectory)
    controller.reset(1)
    estimates, commands = [], []
    for stamp, q, dq, effort in zip(series['stamps_ns'], series['q_measured'],
                                    series['dq_measured'], series['effort_measured']):
        estimate = observer.process(np.array([q]), np.array([effort[1]]))
        commanded, _, _ = controller.process(
            seconds(int(stamp)), np.array([q]), np.array([dq]), np.array([effort[1]]),
            estimate if controller.needs_observer else None)
        estimates.append(estimate[0])
        commands.append(commanded[0])
    return {'observer': np.array(estimates), 'commanded': np.array(commands)}
