"""Commands for the serial bridge: the protocol's link budget and the Nucleo emulator."""
from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

import numpy as np

from ...core.bridge import protocol as pr
from ...core.bridge.calibration import CalibrationError, calibration_from_parameters
from ...core.sim import parameters as P
from ...core.sim.parameters import ConfigError
from ...core.sim.scenario import hardware_config_path
from ...scheduling import set_fifo_priority
from .common import add_scenario_arguments, scenario_from_args


def cmd_protocol(args) -> int:
    budget = pr.link_budget(args.baud, args.rate)
    print(f'protocol version {pr.VERSION} (firmware/PROTOCOL.md) at {args.baud} bit/s 8N1 '
          f"({budget['bytes_per_s']:.0f} bytes/s each way) and {args.rate:g} Hz:")
    print(f'  STATE {pr.wire_length(pr.STATE)} bytes, STATUS {pr.wire_length(pr.STATUS)} '
          f'bytes every {pr.STATUS_EVERY} cycles, COMMAND {pr.wire_length(pr.COMMAND)} bytes '
          '(payload + CRC + COBS + delimiter)')
    for name, key in (('Nucleo -> PC', 'nucleo_to_pc'), ('PC -> Nucleo', 'pc_to_nucleo')):
        print(f'  {name}: {budget[key + "_bytes"]:.0f} bytes/s = {100 * budget[key]:.1f} % of '
              'the link')
    worst = max(budget['nucleo_to_pc'], budget['pc_to_nucleo'])
    print(f"  {'within' if worst <= 0.5 else 'OVER'} the budget of 50 % each way")
    print(f"  time on the wire: STATE {budget['state_ms']:.3f} ms, COMMAND "
          f"{budget['command_ms']:.3f} ms, of a {1e3 / args.rate:g} ms cycle")
    print('  left to the PC (USB, the graph) for an answer acting k cycles after its sample:')
    for k in range(1, pr.MAX_ANSWER_CYCLES + 1):
        left = pr.link_budget(args.baud, args.rate, k)['pc_ms']
        print(f"    k = {k}: {left:.3f} ms" + ('  (impossible)' if left <= 0 else ''))
    return 0 if worst <= 0.5 else 1


def cmd_emulator(args) -> int:
    from ...hardware.emulator import Faults, NucleoEmulator
    from ...hardware.firmware import FirmwareBuildError
    scenario = scenario_from_args(args)
    try:
        calibration = calibration_from_parameters(
            P.read_parameter_file(hardware_config_path(args.bridge_config)))
        faults = Faults(args.corrupt_rate, args.drop_rate, args.latency_ms, args.freeze_at,
                        args.freeze_ms, args.reopen_at, args.encoder_fault_rate,
                        args.late_share)
        emulator = NucleoEmulator(scenario, calibration, faults,
                                  Path(args.link) if args.link else None, args.seed,
                                  report=lambda text: print(text, flush=True),
                                  firmware=args.firmware, baud=args.baud,
                                  record_truth=bool(args.truth),
                                  record_trace=bool(args.trace))
    except (CalibrationError, ValueError) as exc:
        raise ConfigError(str(exc)) from None
    except FirmwareBuildError as exc:
        print(f'fwfr-takeoff: error: the firmware core does not build: {exc}', file=sys.stderr)
        return 2
    if args.rt_priority:
        refused = set_fifo_priority(args.rt_priority)
        if refused:
            print(f'nucleo-emulator: --rt-priority {args.rt_priority} refused by the OS '
                  f'({refused}): ordinary scheduler', flush=True)
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(True))
    which = ('the firmware core of firmware/src through ctypes'
             if type(emulator.core).__name__ == 'FirmwareCore' else 'the firmware\'s Python twin')
    print(f'nucleo-emulator: running {scenario.name} at {1 / scenario.sample_period:g} Hz '
          f'({which}); Ctrl-C stops', flush=True)
    summary = emulator.run(args.duration, stop=lambda: bool(stopping))
    if args.truth:
        np.savez(args.truth, **emulator.true_states())
        print(f'nucleo-emulator: the true state of every STATE cycle in {args.truth}',
              flush=True)
    if args.trace:
        emulator.trace.write(Path(args.trace))
        print(f'nucleo-emulator: the board\'s side of the trace in {args.trace} '
              '(`fwfr-takeoff trace DIR`)', flush=True)
    if args.json:
        print(json.dumps(summary))
    else:
        counters = ', '.join(f'{k} {v}' for k, v in summary.items() if k != 'events')
        print(f'nucleo-emulator: {counters}')
    return 0


def register(sub) -> None:
    text = 'print the serial protocol\'s frame sizes and link budget'
    p = sub.add_parser('protocol', help=text, description=text)
    p.add_argument('--baud', type=int, default=230400, help='UART speed (bit/s, 8N1)')
    p.add_argument('--rate', type=float, default=500.0, help='control cycle (Hz)')
    p.set_defaults(func=cmd_protocol)
    text = ('emulate the Nucleo on a pseudo-terminal: the firmware core (C) on the simulated '
            'robot in real time, with fault injection; prints the port for '
            '`fwfr-takeoff run SCENARIO --hardware PORT`')
    p = sub.add_parser('nucleo-emulator', help=text, description=text)
    add_scenario_arguments(p)
    p.add_argument('--bridge-config', default='prototype', metavar='NAME|FILE',
                   help='calibration by which the sensors are mounted (config/hardware/)')
    p.add_argument('--link', metavar='PATH',
                   help='keep a symlink to the current port here (it changes on --reopen-at)')
    p.add_argument('--duration', type=float, metavar='S', help='stop after S s (default: never)')
    p.add_argument('--corrupt-rate', type=float, default=0.0, metavar='P',
                   help='probability that a byte is corrupted, either way')
    p.add_argument('--drop-rate', type=float, default=0.0, metavar='P',
                   help='probability that a frame from the Nucleo is dropped')
    p.add_argument('--baud', type=int, default=230400, metavar='BIT_PER_S',
                   help='the wire\'s speed: each frame takes its bytes\' time (8N1) to cross '
                        '(default 230400, as PROTOCOL.md; 0 = bytes cross at once)')
    p.add_argument('--latency-ms', type=float, default=0.0, help='added latency each way (ms)')
    p.add_argument('--freeze-at', type=float, default=-1.0, metavar='S',
                   help='freeze the link at S s after the first byte from the PC')
    p.add_argument('--freeze-ms', type=float, default=0.0, help='length of the freeze (ms)')
    p.add_argument('--reopen-at', type=float, default=-1.0, metavar='S',
                   help='close the port at S s and reopen it 0.3 s later')
    p.add_argument('--encoder-fault-rate', type=float, default=0.0, metavar='P',
                   help='probability per cycle that the encoders answer with their error '
                        'flag (the firmware reports it in STATE and turns the torques off)')
    p.add_argument('--late-share', type=float, default=0.0, metavar='P',
                   help='share of the cycles in which the PC\'s answers are held back (stalls '
                        'of 1-3 cycles of a busy PC: the answers act later than asked)')
    p.add_argument('--seed', type=int, default=0, help='seed of the sensor noise and faults')
    p.add_argument('--firmware', choices=('auto', 'c', 'python'), default='auto',
                   help='the firmware logic: the C core (auto: if a C compiler builds it) or '
                        'its Python twin')
    p.add_argument('--json', action='store_true', help='print the final counters as JSON')
    p.add_argument('--truth', metavar='FILE.npz',
                   help='on exit, write the robot\'s true state at every cycle that sent a '
                        'STATE (arrays cycle, q, dq), to compare a log with its re-run '
                        '(`fwfr-takeoff rerun LOG --as-acted`)')
    p.add_argument('--trace', metavar='FILE.csv',
                   help='on exit, write the board\'s side of `run --trace` (when each cycle was '
                        'due and ran, its STATE written, the answer read, and its deadline); '
                        'as RUN_DIR/nodes/nucleo.trace.csv, `fwfr-takeoff trace RUN_DIR` '
                        'joins it to the graph\'s')
    p.add_argument('--rt-priority', type=int, default=50, choices=range(0, 100), metavar='P',
                   help='SCHED_FIFO priority of the emulator, which stands for the Nucleo '
                   '(0 = the ordinary scheduler; refused by the OS: a warning; default 50, '
                   'above the graph\'s 40)')
    p.set_defaults(func=cmd_emulator)
