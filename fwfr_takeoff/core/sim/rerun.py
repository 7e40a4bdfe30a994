"""
Offline re-runs of a log: a fresh controller on its samples, and its run again as it acted.

- `rerun_controller`: the log's measured samples through a fresh observer and controller
  (open loop: what another tuning would have commanded in the same situations).
- `reenact`: a real-time run of the simulated plant again, closed loop, with each period
  driven by the answer the log says acted over it (`/fwfr/plant/acted`: late answers are
  held, missing ones give zero torque). The run's timing is the only thing the log
  supplies; the result equals the run bit for bit, whatever the machine's load was.
- `replay_robot`: a run through the Nucleo again: the robot behind it (`HeldRobot`, the
  emulator's) driven by the answers on the cycles the Nucleo applied them, through the
  calibration's counts and the firmware's clamp. Its true state is the emulator's; the
  log's readings differ from it by what the sensors add (noise, counts) and nothing else.
  On a real robot it is the model's open-loop prediction under the same torques.
"""
from __future__ import annotations

import numpy as np

from ..bridge.calibration import Calibration
from ..bridge.protocol import TORQUE_UNIT
from ..contract import NO_ANSWER, seconds
from .held_robot import HeldRobot
from .loop import ClosedLoop, ControllerStage, ObserverStage


class ReplayError(ValueError):
    """A log that cannot be re-run as it acted (not a real-time log, periods unknown)."""


def rerun_controller(scenario, series: dict, trajectory=None) -> dict:
    """
    Feed a log's samples through a fresh observer and controller (open loop).

    Each sample's measured state and the effort it reports (the torque applied over the
    previous period) go through the same stages as in the live loop, so a log with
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


def acted_periods(series: dict) -> np.ndarray:
    """
    Return, per sample of the series, the index of the sample whose answer acted (-1: none).

    ReplayError if the log has no /fwfr/plant/acted (a lockstep or offline log: there
    every answer acts over its own period), if a period before the last is not in it, or if
    an answer acted that the series does not hold.
    """
    if 'acted_ns' not in series:
        raise ReplayError('the log says nothing of which answer acted over each period '
                          '(/fwfr/plant/acted): only a real-time run has it; a lockstep run '
                          'is the offline simulation itself')
    unknown = np.flatnonzero(~series['acted_known'][:-1])
    if unknown.size:
        raise ReplayError(f'the log lacks /fwfr/plant/acted for {unknown.size} periods (first '
                          f't = {series["stamps_ns"][unknown[0]] / 1e9:.3f} s): those cannot '
                          'be re-run as they acted')
    index = {int(stamp): i for i, stamp in enumerate(series['stamps_ns'])}
    acted = np.full(len(index), -1)
    for i, answer in enumerate(series['acted_ns']):
        if answer == NO_ANSWER:
            continue
        if int(answer) not in index:
            raise ReplayError(f'at t = {series["stamps_ns"][i] / 1e9:.3f} s the answer to '
                              f't = {answer / 1e9:.3f} s acted, which the log does not hold')
        acted[i] = index[int(answer)]
    return acted


def reenact(scenario, series: dict) -> dict:
    """
    Run the simulated plant's real-time run again, each period driven as the log says.

    Closed loop, as the offline simulator: the scenario's sensors, observer, controller,
    actuators and chain, sample after sample, except that over [t_k, t_k+1] the actuators
    take the answer that acted in the run (held over when late, zero when there was none)
    instead of the answer to sample k. Returns the per-sample arrays of `simulate`'s record
    (q, dq, q_measured, dq_measured, effort_measured, commanded).
    """
    acted = acted_periods(series)
    stamps = series['stamps_ns']
    period_ns = scenario.sample_period_ns
    if not np.array_equal(stamps, np.arange(len(stamps)) * period_ns):
        raise ReplayError('the simulated plant publishes every sample; this log misses '
                          'some, or is not of a simulated run')
    loop = ClosedLoop(scenario)
    zero = np.zeros((1, scenario.model.n - 1))
    names = ('q', 'dq', 'q_measured', 'dq_measured', 'effort_measured', 'commanded')
    out: dict = {name: [] for name in names}
    for k in range(len(stamps)):
        s = loop.sample(k)
        for name in out:
            out[name].append(getattr(s, name)[0].copy())
        if k + 1 < len(stamps):
            loop.advance(k, zero if acted[k] < 0 else out['commanded'][acted[k]][None])
    return {name: np.array(values) for name, values in out.items()}


def nucleo_counts(command, calibration: Calibration, limits) -> tuple:
    """
    Return the torque counts a Nucleo applies for a controller's command, as the bridge sends it.

    The bridge limits the command and turns it into counts through the calibration's torque
    gains; the firmware clamps the counts at its limits (PROTOCOL.md).
    """
    counts = calibration.command_counts(command, limits)
    if counts is None:
        raise ReplayError(f'command {list(command)} is not finite: the bridge sends none')
    clamp = np.round(np.asarray(limits, dtype=float) / TORQUE_UNIT)
    return tuple(int(c) for c in np.clip(np.array(counts, dtype=float), -clamp, clamp))


def counts_as_torques(knee: int, hip: int) -> np.ndarray:
    """Return the torques (N·m) of the counts themselves, as the Nucleo emulator drives them."""
    return np.array([knee, hip], dtype=float) * TORQUE_UNIT


def replay_robot(scenario, series: dict, commands, calibration: Calibration,
                 drives=None) -> dict:
    """
    Drive the robot behind a Nucleo again with the answers on the cycles they acted on.

    commands: (samples, n-1) the answers of the series' samples (recorded or re-run). The
    robot is held until the first enabled cycle, as the emulator holds it. drives(knee,
    hip): the torques (N·m) the robot gets for the torque counts the Nucleo applies
    (default: the counts themselves, as the Nucleo emulator drives its robot; the
    firmware-in-the-loop plant reads them through the drives' PWM and frames). Returns its
    true state per sample, where the sensors read it (q, dq: (samples, n)).
    ReplayError where the log misses STATEs: the cycles in a gap applied commands the log
    cannot know.
    """
    acted = acted_periods(series)
    cycles = np.asarray(series['nucleo_cycle'])
    # sample 0 is read before the robot was held for the loop's first answer; from sample 1
    # on, one STATE per cycle
    gaps = np.flatnonzero(np.diff(cycles[1:]) % 65536 != 1)
    if gaps.size:
        raise ReplayError(f'the log misses STATEs after t = '
                          f'{series["stamps_ns"][gaps[0] + 1] / 1e9:.3f} s ({gaps.size} gaps): '
                          'the commands applied in them are not known')
    robot = HeldRobot(scenario)
    limits = scenario.torque_limits
    drives = drives or counts_as_torques
    q, dq = [], []
    for i in range(len(acted)):
        q.append(robot.q.copy())
        dq.append(robot.dq.copy())
        robot.cycle(None if acted[i] < 0 else drives(*nucleo_counts(commands[acted[i]],
                                                                    calibration, limits)))
    return {'q': np.array(q), 'dq': np.array(dq)}
