"""
`bringup PORT`: the bench steps before the first run, against the Nucleo (or its emulator).

1. link: handshake (protocol version, cycle, the fixed delay), then the frames and error
   counters over `--link-s`;
2. encoders: 2 s at rest: the counts live, their noise, the encoders' error flags;
3. pose: the joints held at a known pose (`--pose-deg`, default 0°), read for 1 s;
4. directions: by hand (each joint turned by a stated angle, the sign read), or from the
   torque step (`--directions torque`: the model's M⁻¹ says which way each joint starts);
5. a torque step on the hanging robot within `--step-torque` (0.2 s), recorded to MCAP.

Torques are zero in every step but the last, and the last asks for the hanging robot:
each step prints what it found and what to do. The result is the file `--bridge-config`
takes (offsets, directions; scales and torque gains from the file it started from).
"""
from __future__ import annotations

import datetime
import os
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from ...core import contract as ifc
from ...core.bridge import bringup as bu
from ...core.bridge.calibration import Calibration, CalibrationError, calibration_from_parameters
from ...core.bridge.protocol import TORQUE_UNIT
from ...core.logs import cdr
from ...core.logs.mcap_log import LogWriter
from ...core.sim import parameters as P
from ...core.sim.parameters import ConfigError
from ...core.sim.scenario import hardware_config_path
from .common import scenario_from_args

STEP_S = 0.2          # the torque step's length (s)
REST_S = 1.0          # read at rest before it (s)
AFTER_S = 1.0         # recorded after it (s)


class _Bench:
    """The link and the STATEs it delivers, and the COMMANDs the step sends."""

    def __init__(self, port, baud, period_s, answer_cycles):
        from ...hardware.link import LinkError, NucleoLink
        self.states: deque = deque()
        self.lock = threading.Lock()
        self.torque = None   # (knee, hip) counts while a step runs, else None
        self.timing = False  # answer every STATE with enable 0 (the round trip), sent here
        self.sent: list = []   # (COMMAND seq, the sample it answered)
        self.pc_ms: list = []  # per answer, its STATE's arrival to its COMMAND's write (ms)
        self.link = NucleoLink(port, baud, self._on_state, period_us=round(period_s * 1e6),
                               answer_cycles=answer_cycles, handshake_s=2.0)
        try:
            self.link.start()
        except LinkError as exc:
            raise bu.BringupError(f'link: {exc}') from None
        self.last_sample = 0

    def _on_state(self, state, now):
        with self.lock:
            self.states.append(state)
            self.last_sample = state.sample
            torque, timing = self.torque, self.timing
        if torque is not None:   # answer every STATE while the step runs
            self.link.send_command(state.sample, True, *torque)
        elif timing:             # the torques off: only when each answer acts is measured
            seq = self.link.send_command(state.sample, False, 0, 0)
            written = time.monotonic()
            if seq is not None:
                with self.lock:
                    self.sent.append((seq, state.sample))
                    self.pc_ms.append(1e3 * (written - now))

    def collect(self, seconds: float) -> list:
        with self.lock:
            self.states.clear()
        time.sleep(seconds)
        with self.lock:
            return list(self.states)

    def close(self):
        with self.lock:
            self.torque = None
        self.link.end_session(self.last_sample)
        self.link.close()


def _writable(path: Path) -> Path:
    """Return path if its folder exists and may be written (ConfigError if not); no file yet."""
    folder = path.parent if str(path.parent) else Path('.')
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise ConfigError(f'cannot write {path}: its folder does not exist or is read-only')
    return path


def _ask(args, text: str) -> None:
    print(f'  -> {text}', flush=True)
    if not args.yes:
        input('     press Enter when done ')


def cmd_bringup(args) -> int:
    scenario = scenario_from_args(args)
    if scenario.model.n != 3:
        raise bu.BringupError(f'the prototype has 3 joints; {scenario.name} has '
                              f'{scenario.model.n}')
    try:
        values = P.read_parameter_file(hardware_config_path(args.bridge_config))
        start = calibration_from_parameters(values)
    except CalibrationError as exc:
        raise ConfigError(str(exc)) from None
    pose = np.radians([float(v) for v in args.pose_deg.split(',')])
    if pose.size != 3:
        raise ConfigError(f'--pose-deg takes θ1,θ2,θ3 (3 angles), got {args.pose_deg}')
    step = abs(args.step_torque)
    limit = 0.1 * min(scenario.torque_limits)
    if not 0.0 < step <= limit:
        raise ConfigError(f'--step-torque must be > 0 and at most 10 % of the smallest torque '
                          f'limit ({limit:g} N·m), got {args.step_torque}')
    output = _writable(Path(args.output))
    record = _writable(Path(args.record) if args.record else output.with_suffix('.mcap'))
    period = scenario.sample_period
    baud = int(values.get('serial.baud', 230400))
    print(f'bring-up of the Nucleo on {args.port} ({baud} bit/s), torques off')
    answer_cycles = int(scenario.params['actuators.delay_samples'])
    # the session asks for answers one cycle after their sample: each then acts at the first
    # cycle after it arrived, so the STATEs say the link's round trip in cycles
    bench = _Bench(args.port, baud, period, 1)
    try:
        # 1. the link
        bench.timing = True
        states = bench.collect(args.link_s)
        bench.timing = False
        lags = bu.answer_lags(bench.sent, states)
        needed = bu.answer_cycles_for(lags)
        link = bu.link_report(states, args.link_s, period)
        counters = bench.link.counters()
        errors = {k: v for k, v in counters.items() if k.endswith('errors') or k in (
            'lost_frames', 'reconnects')}
        print(f"1 link: handshake accepted; {link['states']} STATEs in {args.link_s:g} s "
              f"({link['rate_hz']:.1f} Hz, {link['missing_samples']} samples missing); "
              + ', '.join(f'{k} {v}' for k, v in errors.items()))
        if link['states'] < 0.5 * link['expected']:
            raise bu.BringupError(f"link: only {link['states']} of {link['expected']} STATEs "
                                  f'arrived: the cable, the port or the baud rate')
        if link['missing_samples'] or any(errors.values()):
            print('  -> frames were lost or corrupt: check the USB cable and the ground')
        histogram = np.bincount(lags)
        round_trip = ', '.join(f'{k}: {100 * n / len(lags):.1f} %' for k, n in
                               enumerate(histogram) if n)
        print(f'1 round trip (answers with the torques off, {len(lags)} of them): acted after '
              f'{round_trip}; answer_cycles {needed} keeps 99.9 % on their cycle (the profile '
              f'asks for {answer_cycles})')
        if needed > answer_cycles:
            print(f'  -> run with --set actuators.delay_samples={needed} --set '
                  f'controller.delay_samples={needed}, or make the link faster (the USB, '
                  'the PC\'s load)')
        # what another baud rate would leave: the PC's part of each answer, timed here
        rates = bu.answers_in_time_by_rate(bench.pc_ms, 1.0 / period)
        rates_text = bu.format_rates(
            rates, 'a STATE\'s arrival to its COMMAND\'s write on this PC; the USB\'s way '
            'both ways is not in it, the cycles above are', whose='the round trip\'s')
        print(rates_text)
        # 2. the encoders at rest
        states = bench.collect(2.0)
        report = bu.encoder_report(states, start)
        bu.check_encoders(report, len(states))
        print('2 encoders at rest (2 s): ' + '; '.join(
            f"{c['channel']} {c['mean_counts']:.1f} counts, noise {c['noise_deg']:.3f}° rms"
            f"{'' if c['distinct_counts'] > 1 else ' (not one count of change: is it live?)'}"
            for c in report))
        # 3. the pose
        _ask(args, f'hold every joint at the pose θ = {args.pose_deg} deg')
        at_pose = bu.counts_of(bench.collect(REST_S)).mean(axis=0)
        noise = [c['std_counts'] for c in report]
        # 4 and 5. directions, and the torque step on the hanging robot
        if args.directions == 'hand':
            directions = []
            for i, name in enumerate(('θ1', 'θ2', 'θ3')):
                _ask(args, f'turn {name} by about +{args.turn_deg:g}° (counter-clockwise) '
                           'and hold it there')
                turned = bu.counts_of(bench.collect(0.5)).mean(axis=0)
                directions.append(bu.direction(turned[i] - at_pose[i], 1.0, noise[i],
                                               f'{name}, turned by hand,'))
                _ask(args, f'bring {name} back to the pose')
        # the model's, at the pose: which way each joint starts under the step
        model = scenario.model
        noise_rad = np.array(noise) * np.array(start.scales)
        torque, acceleration = bu.step_torque(model.mass_matrix(pose),
                                              model.gravity_vector(pose), step, noise_rad)
        _ask(args, f'the robot hangs free at the pose: a torque step of knee {torque[0]:+g}, '
                   f'hip {torque[1]:+g} N·m for {STEP_S:g} s follows')
        gains = start.torque_gains
        counts = tuple(int(round(g * t / TORQUE_UNIT)) for g, t in zip(gains, torque))
        rest = bu.counts_of(bench.collect(0.1)).mean(axis=0)
        with bench.lock:
            bench.states.clear()
            bench.torque = counts
        time.sleep(STEP_S)
        with bench.lock:
            bench.torque = None
        response = list(bench.states)
        response += bench.collect(AFTER_S)
        moved = bu.counts_of(response[:int(STEP_S / period)]).mean(axis=0)
        if args.directions == 'torque':
            directions = [bu.direction(moved[i] - rest[i], acceleration[i], noise[i],
                                       f'{name} in the torque step')
                          for i, name in enumerate(('θ1', 'θ2', 'θ3'))]
        offsets = bu.offsets_at_pose(at_pose, pose, start.scales, directions)
        calibration = Calibration(tuple(offsets), start.scales, tuple(directions),
                                  start.torque_gains)
        print(f'3 pose: counts {np.round(at_pose, 1).tolist()} at {args.pose_deg} deg: '
              f'offsets {[round(o, 1) for o in offsets]} counts')
        print(f'4 directions ({args.directions}): {directions}'
              + ('' if directions == list(start.directions) else
                 f' (the file said {list(start.directions)})'))
        print(f'5 torque step: knee {torque[0]:+g}, hip {torque[1]:+g} N·m for {STEP_S:g} s; '
              f'the joints moved {np.round(moved - rest, 1).tolist()} counts (the model: '
              f'{np.sign(acceleration).astype(int).tolist()} signs); recorded to {record}')
        _write_record(record, scenario, calibration, response, counts, int(STEP_S / period))
    finally:
        bench.close()
    today = datetime.date.today().isoformat()
    output.write_text(bu.calibration_text(calibration, baud, [
        f'fwfr_takeoff calibration by `fwfr-takeoff bringup {args.port}` on {today}',
        f'pose {args.pose_deg} deg, directions by {args.directions}; the torque step\'s '
        f'response: {record.name}; scales and torque gains from {args.bridge_config}',
        f'the round trip: answer_cycles {needed} keeps 99.9 % of the answers on their cycle '
        f'(--set actuators.delay_samples={needed} --set controller.delay_samples={needed})']
        + [line.strip() for line in rates_text.splitlines()]),
        encoding='utf-8')
    print(f'written: {output} (run with --bridge-config {output})')
    return 0


def _write_record(path: Path, scenario, calibration, states, counts, step_samples) -> None:
    """Write the step's STATEs as /joint_states with the new calibration and the torques."""
    names = ifc.joint_names(3)
    with LogWriter(path, {'scenario': scenario.name, 'mode': 'bringup', 'source': 'bringup',
                          'parameters': scenario.params}) as log:
        log.add_topic(ifc.JOINT_STATES, ifc.TYPES[ifc.JOINT_STATES],
                      ifc.qos_yaml(ifc.JOINT_STATES))
        for k, state in enumerate(states):
            stamp = int(state.time_us) * 1000
            torque = ([0.0, counts[0] * TORQUE_UNIT, counts[1] * TORQUE_UNIT]
                      if k < step_samples else [0.0, 0.0, 0.0])
            log.write(ifc.JOINT_STATES, stamp, cdr.encode_joint_state(
                stamp, names, calibration.angles(state).tolist(), [0.0] * 3, torque))


def register(sub) -> None:
    text = ('bring the prototype up on the bench: link, encoders, zero offsets, directions, '
            'a torque step on the hanging robot; writes the calibration --bridge-config takes')
    p = sub.add_parser('bringup', help=text, description=text + '. Torques are zero in '
                       'every step but the last, which asks for the hanging robot.')
    p.add_argument('port', metavar='PORT', help='the Nucleo\'s serial port, or the port '
                   '`fwfr-takeoff nucleo-emulator` printed')
    p.add_argument('--scenario', default='paper_experiment', metavar='SCENARIO',
                   help='the robot: its model, cycle and torque limits (default %(default)s)')
    p.add_argument('--profile', default='prototype', metavar='NAME[,NAME...]',
                   help='the robot\'s profile (default %(default)s): the fixed delay')
    p.add_argument('--set', action='append', metavar='KEY=VALUE', help='override a parameter')
    p.add_argument('--bridge-config', default='prototype', metavar='NAME|FILE',
                   help='the calibration to start from: scales, torque gains, baud '
                        '(default %(default)s)')
    p.add_argument('-o', '--output', default='calibration.yaml', metavar='FILE.yaml',
                   help='the calibration written (default %(default)s)')
    p.add_argument('--record', metavar='FILE.mcap',
                   help='the torque step\'s log (default: the output\'s name, .mcap)')
    p.add_argument('--pose-deg', default='0,0,0', metavar='θ1,θ2,θ3',
                   help='the pose the joints are held at in step 3 (deg, default 0,0,0)')
    p.add_argument('--directions', choices=('hand', 'torque'), default='hand',
                   help='step 4: turn each joint by hand, or read the torque step\'s response')
    p.add_argument('--turn-deg', type=float, default=20.0,
                   help='how far to turn each joint by hand (deg, default 20)')
    p.add_argument('--step-torque', type=float, default=0.005, metavar='N·m',
                   help='the torque step (default 0.005 N·m; at most 10 %% of a limit)')
    p.add_argument('--link-s', type=float, default=10.0, metavar='S',
                   help='how long step 1 counts frames and errors (default 10 s)')
    p.add_argument('--yes', action='store_true',
                   help='do not wait for Enter at each step (the joints are where the steps '
                        'say: a fixture, or the emulator)')
    p.set_defaults(func=cmd_bringup)
