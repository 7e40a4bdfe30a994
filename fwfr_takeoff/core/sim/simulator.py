"""
Offline closed-loop simulation with exactly the timing of the ROS loop, for one run or a batch.

A batch integrates many runs at once (numpy arrays over the run axis): other plants,
start offsets or noise seeds per run, one controller design. `simulate` is a batch of one,
so a run of a Monte-Carlo batch and the same run simulated alone share every line of code.
A run stops being recorded at the sample where it falls (the fall rule of `metrics`,
checked every FALL_CHECK_EVERY samples); the batch stops when every run has fallen or the
scenario's duration is reached.
"""
from __future__ import annotations

from typing import Optional

from dataclasses import dataclass

import numpy as np

from .loop import ClosedLoop
from .metrics import fallen, run_metrics
from .scenario import Scenario

# samples between two checks of the fall rule (one check of a block costs what one of a
# sample did); a run's record still ends at the sample where it fell, and a fallen run goes
# on for at most this many samples before it is held where it was found
FALL_CHECK_EVERY = 10
FIELDS = ('q', 'dq', 'effort', 'q_measured', 'dq_measured', 'effort_measured', 'commanded',
          'limited', 'observer', 'reference', 'reference_velocity')


@dataclass
class RunRecord:
    """
    Time series of one run, one row per sample k (SI units).

    stamps_ns: t_k; q, dq: the true state at t_k; effort: torque that acted over
    [t_{k-1}, t_k] (zero at k=0); q_measured, dq_measured, effort_measured: the frame the
    sensors reported (what /joint_states carries); commanded / limited: the controller's
    Γ2..Γn at t_k; observer: (ŷ, ŷ', ŷ'', ŷ''', ẑ); reference, reference_velocity: q*, q̇*
    of joints 3..n.
    """

    stamps_ns: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    q_measured: np.ndarray
    dq_measured: np.ndarray
    effort_measured: np.ndarray
    commanded: np.ndarray
    limited: np.ndarray
    observer: np.ndarray
    reference: np.ndarray
    reference_velocity: np.ndarray

    def arrays(self) -> dict:
        return dict(self.__dict__)


@dataclass
class SimulationResult:
    scenario: Scenario
    mode: str
    record: RunRecord
    fell: bool
    refused_commands: int = 0

    def metrics(self) -> dict:
        return run_metrics(self.scenario, self.record.arrays(), self.mode)


def simulate_batch(scenario: Scenario, runs: int = 1, mode: Optional[str] = None, plant_model=None,
                   initial_q=None, seeds=None, progress=None) -> list:
    """
    Run the scenario's closed loop for a batch of runs; one SimulationResult per run.

    plant_model: the true chains (a ChainModel with a leading run axis on its parameters,
    default the scenario's plant); initial_q: (runs, n) start angles; seeds: noise seed per
    run. progress, if given, is called as progress(k, steps) every 250 samples. A mode other
    than the scenario's is written into the results' scenario, so their logs say what ran.
    """
    if mode is not None and mode != scenario.params['controller.mode']:
        scenario = scenario.with_overrides({'controller.mode': mode})
    loop = ClosedLoop(scenario, runs, plant_model=plant_model, initial_q=initial_q,
                      seeds=seeds)
    steps = scenario.steps
    period_ns = scenario.sample_period_ns
    n = scenario.model.n
    widths = {'q': n, 'dq': n, 'effort': n, 'q_measured': n, 'dq_measured': n,
              'effort_measured': n, 'commanded': n - 1, 'limited': n - 1, 'observer': 5,
              'reference': n - 2, 'reference_velocity': n - 2}
    store = {name: np.empty((steps + 1, runs, width)) for name, width in widths.items()}
    length = np.full(runs, steps + 1)
    alive = np.ones(runs, dtype=bool)
    frozen = None   # the state at which each fallen run stopped (it is held there)
    threshold, q0 = scenario.fall_threshold, scenario.q0
    columns = [store[name] for name in FIELDS]
    checked = 0   # the samples before this one were checked against the fall rule
    for k in range(steps + 1):
        s = loop.sample(k)
        for column, value in zip(columns, (s.q, s.dq, s.effort, s.q_measured, s.dq_measured,
                                           s.effort_measured, s.commanded, s.limited,
                                           s.estimate, s.derivatives[0], s.derivatives[1])):
            column[k] = value
        if k + 1 - checked >= FALL_CHECK_EVERY or k == steps:
            block = alive & fallen(store['q'][checked:k + 1], q0, threshold)   # (samples, runs)
            down = block.any(axis=0)
            if down.any():
                length[down] = checked + block.argmax(axis=0)[down] + 1
                alive &= ~down
                if not alive.any():
                    break
                frozen = (s.q.copy(), s.dq.copy()) if frozen is None else frozen
                frozen[0][down], frozen[1][down] = s.q[down], s.dq[down]
            checked = k + 1
        if progress is not None and k % 250 == 0:
            progress(k, steps)
        if k == steps:
            break
        loop.advance(k, s.commanded)
        if frozen is not None:   # a fallen run would only diverge: keep it where it was found
            loop.plant.q[~alive], loop.plant.dq[~alive] = frozen[0][~alive], frozen[1][~alive]
    stamps = np.arange(steps + 1, dtype=np.int64) * period_ns
    mode = loop.controller.controller.mode
    refused = loop.actuators.refused
    return [SimulationResult(scenario, mode, RunRecord(
        stamps[:length[r]], **{name: store[name][:length[r], r].copy() for name in FIELDS}),
        bool(np.any(fallen(store['q'][:length[r], r], q0, threshold))), int(refused[r]))
        for r in range(runs)]


def simulate(scenario: Scenario, mode: Optional[str] = None, progress=None) -> SimulationResult:
    """Run the scenario's closed loop once (a batch of one); stops once the robot has fallen."""
    return simulate_batch(scenario, 1, mode, progress=progress)[0]
