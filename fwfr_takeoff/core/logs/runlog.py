"""
Run logs: the graph's topics written from an offline run, and series read back from any log.

One format for every run (offline `simulate`, the ROS graph's recorder): the topics and
message types of `contract`, CDR as DDS delivers it, and the metadata record
`fwfr_takeoff` with `scenario`, `mode`, `source` and every parameter, so that a log can be
understood and re-run on its own.

/joint_states carries what the sensors reported (quantized, noisy, delayed angles and the
estimated rates, and the torque applied over the previous period); a simulated plant also
writes its true state on /fwfr/plant/true_state, which metrics and the physical check use.
/fwfr/joint_commands carries the controller's demand Γ2..Γn before the limits.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import contract as ifc
from ..bridge.calibration import Calibration, CalibrationError, calibration_from_parameters
from . import cdr
from .mcap_log import LogError, LogWriter
from .robot_frames import write_robot


def segment_name(path, k: int) -> Path:
    """Return the file of segment k of the log `path` (1: `path` itself, k: <stem>.<k>.mcap)."""
    path = Path(path)
    return path if k == 1 else path.with_name(f'{path.stem}.{k}{path.suffix}')


def segment_path(path, run_started: float) -> Path:
    """
    Return the file a recorder (re)started during a run writes to.

    `path` itself unless it already holds a segment of this run (a file modified at or
    after `run_started`, epoch seconds): then the first free `<stem>.<k>.mcap`, k = 2, 3...
    A file older than the run is a previous run's and is replaced. run_started <= 0: `path`.
    """
    path = Path(path)
    if run_started <= 0 or not path.exists() or path.stat().st_mtime < run_started:
        return path
    k = 2
    while True:
        candidate = segment_name(path, k)
        if not candidate.exists() or candidate.stat().st_mtime < run_started:
            return candidate
        k += 1


def open_run_log(path, scenario, mode: str, source: str, chunk_size: int = 64 * 1024,
                 flush_chunks: bool = False):
    """Open a LogWriter with every graph topic registered and the run's metadata."""
    writer = LogWriter(path, {'scenario': scenario.name, 'mode': mode, 'source': source,
                              'parameters': scenario.params}, chunk_size=chunk_size,
                       flush_chunks=flush_chunks)
    for topic, msgtype in ifc.TYPES.items():
        writer.add_topic(topic, msgtype, ifc.qos_yaml(topic))
    return writer


# one message per sample on each of these (the trajectory, diagnostics and run end are not
# per sample; /clock keeps a shallow history and may miss samples by design)
PER_SAMPLE_TOPICS = (ifc.JOINT_STATES, ifc.TRUE_STATE, ifc.OBSERVER, ifc.JOINT_COMMANDS,
                     ifc.REFERENCE)


def completeness(log) -> list:
    """
    [(topic, held, published)] for the per-sample topics of a log.

    published: the samples of the run (the plant's end-of-run count, which the recorder
    writes into the metadata as `run_samples`) for a graph log; the /joint_states it holds
    for an offline log, or when the run did not end (killed, truncated). A topic the run
    has no writer for (no true state from the hardware) is left out.
    """
    run_samples = log.metadata.get('run_samples')
    expected = run_samples if run_samples is not None else \
        len(log.messages.get(ifc.JOINT_STATES, []))
    rows = []
    for topic in PER_SAMPLE_TOPICS:
        held = len(log.messages.get(topic, []))
        if held or topic != ifc.TRUE_STATE:
            rows.append((topic, held, expected))
    return rows


def trajectory_message(scenario, trajectory=None) -> bytes:
    label, flat = ifc.pack_trajectory(trajectory or scenario.trajectory, scenario.model.n)
    return cdr.encode_float64_array(flat, [(label, len(flat), 1)])


def observer_message(stamp_ns: int, state) -> bytes:
    label, data = ifc.pack_observer(stamp_ns, state)
    return cdr.encode_float64_array(data, [(label, len(data), 1)])


def write_simulation(path, result) -> None:
    """Write an offline SimulationResult as the graph would have recorded it."""
    scenario = result.scenario
    n = scenario.model.n
    names, actuated, referenced = ifc.joint_names(n), ifc.actuated_joint_names(n), \
        ifc.reference_joint_names(n)
    rec = result.record
    with open_run_log(path, scenario, result.mode, 'offline') as log:
        log.write(ifc.TRAJECTORY, 0, trajectory_message(scenario))
        for k, stamp in enumerate(rec.stamps_ns):
            stamp = int(stamp)
            log.write(ifc.CLOCK, stamp, cdr.encode_clock(stamp))
            log.write(ifc.JOINT_STATES, stamp, cdr.encode_joint_state(
                stamp, names, rec.q_measured[k], rec.dq_measured[k], rec.effort_measured[k]))
            log.write(ifc.TRUE_STATE, stamp, cdr.encode_joint_state(
                stamp, names, rec.q[k], rec.dq[k], rec.effort[k]))
            log.write(ifc.OBSERVER, stamp, observer_message(stamp, rec.observer[k]))
            log.write(ifc.JOINT_COMMANDS, stamp, cdr.encode_joint_state(
                stamp, actuated, effort=rec.commanded[k]))
            log.write(ifc.REFERENCE, stamp, cdr.encode_joint_state(
                stamp, referenced, rec.reference[k], rec.reference_velocity[k]))
        stamps = np.asarray(rec.stamps_ns, dtype=np.int64)
        write_robot(log, scenario.urdf(), scenario.model.lengths,
                    {'measured/': (stamps, stamps, rec.q_measured),
                     'true/': (stamps, stamps, rec.q)}, int(stamps[0]))
        last = int(rec.stamps_ns[-1])
        log.write(ifc.DIAGNOSTICS, last, cdr.encode_diagnostic_array(last, [(
            0, 'fwfr_takeoff/plant', 'offline run finished', 'sim',
            [('refused_commands', str(result.refused_commands)),
             ('fell', str(result.fell).lower())])]))


def _states(log, topic: str, n: int) -> dict:
    states = {}
    for _, data in log.messages.get(topic, []):
        stamp, _, names, pos, vel, eff = cdr.decode_joint_state(data)
        if len(names) != n or len(pos) != n:
            raise LogError(f'{log.path}: {topic} has {len(names)} joints, the scenario {n}')
        states[stamp] = (pos, vel, eff)
    return states


def _acted(log) -> dict:
    """{sample stamp: (stamp of the answer that acted over its period or NO_ANSWER, cycle)}."""
    acted = {}
    for _, data in log.messages.get(ifc.ACTED, []):
        dims, _, values = cdr.decode_float64_array(data)
        try:
            stamp, answer, cycle = ifc.unpack_acted(dims[0][0] if dims else '', values)
        except ifc.ContractError as exc:
            raise LogError(f'{log.path}: {exc}') from None
        acted[stamp] = (answer, cycle)
    return acted


def series_from_log(log, n: int) -> dict:
    """
    Per-sample arrays keyed like RunRecord.arrays(), from a log's messages.

    Samples are the /joint_states stamps that also have a command and a reference (a
    truncated log ends at its last complete sample). q, dq, effort are the plant's true
    state where the log has it (series['state_source'] = 'true'), else the measured one
    ('measured': a hardware run).
    """
    log.require(ifc.JOINT_STATES, ifc.JOINT_COMMANDS, ifc.REFERENCE)
    measured = _states(log, ifc.JOINT_STATES, n)
    true = _states(log, ifc.TRUE_STATE, n)
    commands = {}
    for _, data in log.messages[ifc.JOINT_COMMANDS]:
        decoded = cdr.decode_joint_state(data)
        commands[decoded[0]] = decoded[5]
    references = {}
    for _, data in log.messages[ifc.REFERENCE]:
        stamp, _, _, pos, vel, _ = cdr.decode_joint_state(data)
        references[stamp] = (pos, vel)
    observers = {}
    for _, data in log.messages.get(ifc.OBSERVER, []):
        dims, _, values = cdr.decode_float64_array(data)
        try:
            stamp, estimate = ifc.unpack_observer(dims[0][0] if dims else '', values)
        except ifc.ContractError as exc:
            raise LogError(f'{log.path}: {exc}') from None
        observers[stamp] = estimate
    stamps = sorted(s for s in measured if s in commands and s in references
                    and (not true or s in true))
    if not stamps:
        raise LogError(f'{log.path}: no complete control sample (state, command, reference)')
    nan5 = [float('nan')] * 5
    out: dict = {
        'stamps_ns': np.array(stamps),
        'q_measured': np.array([measured[s][0] for s in stamps]),
        'dq_measured': np.array([measured[s][1] for s in stamps]),
        'effort_measured': np.array([measured[s][2] for s in stamps]),
        'commanded': np.array([commands[s] for s in stamps]),
        'reference': np.array([references[s][0] for s in stamps]),
        'reference_velocity': np.array([references[s][1] for s in stamps]),
        'observer': np.array([observers.get(s, nan5) for s in stamps]),
    }
    acted = _acted(log)
    if acted:   # a real-time run: which answer acted over each period, where it says
        out['acted_ns'] = np.array([acted.get(s, (ifc.NO_ANSWER, -1))[0] for s in stamps])
        out['nucleo_cycle'] = np.array([acted.get(s, (ifc.NO_ANSWER, -1))[1] for s in stamps])
        out['acted_known'] = np.array([s in acted for s in stamps])
    source = true if true else measured
    out['q'] = np.array([source[s][0] for s in stamps])
    out['dq'] = np.array([source[s][1] for s in stamps])
    out['effort'] = np.array([source[s][2] for s in stamps])
    out['state_source'] = 'true' if true else 'measured'
    return out


def calibration_of_log(log) -> Calibration:
    """Return the calibration a run through the Nucleo read angles and sent torques with."""
    statuses = log.messages.get(ifc.DIAGNOSTICS) or []
    values = dict(cdr.decode_diagnostic_array(statuses[-1][1])[2][0][4]) if statuses else {}
    recorded = {key: value for key, value in values.items() if key.startswith('calibration.')}
    if not recorded:
        raise LogError(f'{log.path}: no calibration in its /diagnostics (not a run through '
                       'the Nucleo, or one recorded before the bridge logged it)')
    try:   # each value is the str() of a list of numbers, which JSON reads
        return calibration_from_parameters({key: json.loads(value)
                                            for key, value in recorded.items()})
    except (ValueError, CalibrationError) as exc:
        raise LogError(f'{log.path}: its calibration cannot be read: {exc}') from None


def recorded_trajectory(log, scenario):
    """Return the trajectory the run used: the last /fwfr/trajectory, else the scenario's."""
    messages = log.messages.get(ifc.TRAJECTORY) or []
    if not messages:
        return scenario.trajectory
    dims, _, values = cdr.decode_float64_array(messages[-1][1])
    try:
        return ifc.unpack_trajectory(dims[0][0] if dims else '', values, scenario.model.n)
    except ifc.ContractError as exc:
        raise LogError(f'{log.path}: {exc}') from None


def write_rerun_log(path, log, scenario, series: dict, result: dict, source: str) -> None:
    """
    Write a log's messages plus a re-run's estimates and commands (`sim.rerun`).

    The new messages go on /fwfr/rerun/observer and /fwfr/rerun/joint_commands at the log
    time of the /joint_states sample they answer; the metadata names the re-run's
    parameters.
    """
    names = ifc.actuated_joint_names(scenario.model.n)
    metadata = dict(log.metadata, source=source, parameters=scenario.params,
                    mode=scenario.params['controller.mode'])
    with LogWriter(path, metadata) as out:
        merged = []
        for topic, messages in log.messages.items():
            out.add_topic(topic, log.types[topic], log.qos.get(topic) or None)
            merged += [(t, topic, data) for t, data in messages]
        out.add_topic(ifc.RERUN_COMMANDS, ifc.TYPES[ifc.JOINT_COMMANDS],
                      ifc.qos_yaml(ifc.JOINT_COMMANDS))
        out.add_topic(ifc.RERUN_OBSERVER, ifc.TYPES[ifc.OBSERVER], ifc.qos_yaml(ifc.OBSERVER))
        log_times = {cdr.decode_joint_state(data)[0]: t
                     for t, data in log.messages[ifc.JOINT_STATES]}
        for stamp, estimate, command in zip(series['stamps_ns'], result['observer'],
                                            result['commanded']):
            stamp = int(stamp)
            t = log_times.get(stamp, stamp)
            merged.append((t, ifc.RERUN_OBSERVER, observer_message(stamp, estimate)))
            merged.append((t, ifc.RERUN_COMMANDS,
                           cdr.encode_joint_state(stamp, names, effort=command)))
        for t, topic, data in sorted(merged, key=lambda item: item[0]):
            out.write(topic, t, data)
