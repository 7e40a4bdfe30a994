"""Commands on recorded logs: report, rerun, plot, repair."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...core import contract as ifc
from ...core.logs.mcap_log import repair_log
from ...core.logs.robot_frames import ROBOT_DESCRIPTION, TF, write_robot_of_messages
from ...core.logs.runlog import (calibration_of_log, completeness, recorded_trajectory,
                                 write_rerun_log)
from ...core.sim.metrics import run_metrics
from ...core.sim.rerun import ReplayError, reenact, replay_robot, rerun_controller
from ...core.sim.scenario import build_scenario
from ...core.sim.parameters import ConfigError
from ..summary import format_completeness, format_metrics
from .common import (check_folder_of, check_output, load_run, output_folder, overrides,
                     write_whole)


def log_metrics(path):
    """Return (log, scenario, series, metrics) of a log: what report and its page show."""
    log, scenario, series = load_run(path)
    metrics = run_metrics(scenario, series, log.metadata.get('mode', '?'))
    metrics['source'] = log.metadata.get('source', '?')
    metrics['truncated'] = log.truncated
    metrics['completeness'] = completeness(log)   # [(topic, held, published)]
    return log, scenario, series, metrics


def cmd_report(args) -> int:
    if args.html:
        return _write_page(args)
    reports = []
    for path in args.logs:
        log, scenario, _, metrics = log_metrics(path)
        reports.append((str(path), log.parameters, scenario, metrics))
    keys = sorted({k for _, params, _, _ in reports for k in params})
    differing = {k: [params.get(k) for _, params, _, _ in reports] for k in keys
                 if len({json.dumps(params.get(k)) for _, params, _, _ in reports}) > 1}
    if args.json:
        print(json.dumps({'logs': {path: metrics for path, _, _, metrics in reports},
                          'differing_parameters': differing}, indent=2, ensure_ascii=False))
        return 0
    for path, _, scenario, metrics in reports:
        note = (f" (log ends at t = {metrics['duration_s']:.3f} s (truncated): judged on what "
                'it holds)' if metrics['truncated'] or not metrics['complete'] else '')
        print(f"{path}  [{metrics['source']} run]{note}")
        print(format_metrics(metrics, ifc.joint_names(scenario.model.n)))
        print(format_completeness(metrics['completeness']))
    if len(reports) > 1:
        print('parameters that differ between the logs:' if differing else
              'all logs have the same parameters')
        for key, values in differing.items():
            print(f'  {key}: ' + ' | '.join(json.dumps(v, ensure_ascii=False) for v in values))
    return 0


def _write_page(args) -> int:
    if len(args.logs) != 1:
        raise ConfigError(f'--html writes the page of one log; {len(args.logs)} were given')
    from ..page import run_page
    page = check_folder_of(args.html)   # before the work; the page only once it is whole
    write_whole(page, run_page(*log_metrics(args.logs[0])))
    print(f'page: {page} (one file; the chain animated, the run\'s figure, the summary)')
    return 0


def cmd_rerun(args) -> int:
    log, _, series = load_run(args.log)
    scenario = build_scenario(log.parameters, overrides(args.set))
    trajectory = recorded_trajectory(log, scenario)
    result = rerun_controller(scenario, series, trajectory)
    difference = np.abs(result['commanded'] - series['commanded'])
    changed = {k: v for k, v in scenario.params.items() if log.parameters.get(k) != v}
    print(f"re-ran {len(difference)} samples of {args.log} through a fresh observer and "
          f"controller ({scenario.params['controller.mode']})")
    print('  changed parameters: ' + (', '.join(f'{k}={json.dumps(v)}' for k, v in
                                                changed.items()) or 'none'))
    names = ifc.actuated_joint_names(scenario.model.n)
    print('  max |recomputed - recorded| command (N·m): ' + ', '.join(
        f'{n} {d:.3e}' for n, d in zip(names, difference.max(axis=0))))
    if args.as_acted:
        _print_as_acted(log, scenario, series, result['commanded'], args.truth, args.pil)
    output = Path(args.output or Path(args.log).with_name(Path(args.log).stem + '_rerun.mcap'))
    check_output(output)
    write_rerun_log(output, log, scenario, series, result, f'rerun of {Path(args.log).name}')
    print(f'  log with recorded and recomputed commands: {output}')
    return 0


def _degrees(difference) -> str:
    return ', '.join(f'{np.degrees(d):.3e}' for d in np.abs(difference).max(axis=0))


def _print_as_acted(log, scenario, series, commands, truth_path, pil=False) -> None:
    """Print the run again with each answer on the period it acted over, against the log."""
    try:
        if series['state_source'] == 'true':   # the simulated plant, in real time
            again = reenact(scenario, series)
            print('  the run again, closed loop, each answer acting where the log says: max '
                  '|re-run - recorded|')
            print(f"    true angles (deg): {_degrees(again['q'] - series['q'])}")
            measured = again['q_measured'] - series['q_measured']
            print(f'    measured angles (deg): {_degrees(measured)}')
            print('    commands (N·m): ' + ', '.join(f'{d:.3e}' for d in np.abs(
                again['commanded'] - series['commanded']).max(axis=0)))
            return
        calibration = calibration_of_log(log)
        drives = None
        if pil:
            from ...hardware.pil import Drives
            drives = Drives().torques
        robot = replay_robot(scenario, series, commands, calibration, drives)
    except ReplayError as exc:
        raise ConfigError(f'{log.path}: {exc}') from None
    noise = scenario.params['sensors.noise_std_deg']
    print('  the robot behind the Nucleo again, each answer on the cycle it acted on: max '
          f"|replayed - measured| angle (deg) {_degrees(robot['q'] - series['q_measured'])} "
          f'(the sensors: noise {noise:g} deg, a count)')
    if truth_path:
        truth = np.load(truth_path)
        cycles = {int(c): i for i, c in enumerate(truth['cycle'])}
        rows = [cycles.get(int(c), -1) for c in series['nucleo_cycle'][1:]]
        if min(rows, default=-1) < 0:
            raise ConfigError(f'{truth_path}: not the truth of this run (cycles the log has are '
                              'not in it)')
        print(f'    against the true angles ({truth_path}): max |replayed - true| '
              f"(deg) {_degrees(robot['q'][1:] - truth['q'][rows])}")


def cmd_plot(args) -> int:
    from ..plots import plot_comparison, plot_run
    out_dir = output_folder(args.output or '.')
    written = []
    for path in args.logs:
        written += plot_run(path, out_dir)
    if len(args.logs) > 1:
        name = Path(args.logs[0]).stem.split('_')[0] if args.name is None else args.name
        written.append(plot_comparison(args.logs, out_dir / f'{name}_fig4.png'))
    for path in written:
        print(f'plot: {path}')
    return 0


def cmd_repair(args) -> int:
    source = Path(args.log)
    output = Path(args.output) if args.output else source.with_name(source.stem + '_repaired.mcap')
    if output.exists() and output.resolve() == source.resolve():
        raise ConfigError(f'{output}: the repaired log must go to another file than its source')
    check_output(output)
    added = []

    def add_robot(log, held, metadata):
        """Give a log from before the robot was recorded its URDF and frames."""
        if TF in held or ROBOT_DESCRIPTION in held or ifc.JOINT_STATES not in held or \
                'parameters' not in metadata:
            return
        scenario = build_scenario(metadata['parameters'])
        added.append(write_robot_of_messages(log, scenario.urdf(), scenario.model.lengths,
                                             held))

    report = repair_log(source, output, extend=add_robot)
    state = (f'truncated ({report.reason})' if report.was_truncated else 'complete already')
    print(f'{source}: {state}')
    print(f'  kept {report.messages} messages ({report.bytes_read} bytes read); '
          f'lost {report.bytes_lost} bytes after the last complete record')
    if added and added[0]:
        print(f'  added the robot: /robot_description, /tf_static and {added[0]} /tf '
              '(from the log\'s /joint_states and true states)')
    print(f'  repaired log: {output}')
    return 0


def register(sub) -> None:
    text = 'summary metrics of one or more logs, and the parameters that differ between them'
    p = sub.add_parser('report', help=text, description=text)
    p.add_argument('logs', nargs='+', metavar='LOG', help='MCAP logs of this package')
    p.add_argument('--json', action='store_true', help='print JSON instead of tables')
    p.add_argument('--html', metavar='PAGE.html',
                   help='write the page of the (one) log instead: one self-contained HTML '
                        'file with the chain animated over the run, measured and true, the '
                        'run\'s figure, the summary and the plant\'s diagnostics')
    p.set_defaults(func=cmd_report)
    text = ('feed a log\'s /joint_states through a fresh observer and controller (open loop) '
            'and write a log with the recorded and the recomputed commands (/fwfr/rerun/...)')
    p = sub.add_parser('rerun', help='feed a log\'s /joint_states through a fresh observer and '
                       'controller and compare the commands', description=text)
    p.add_argument('log', metavar='LOG')
    p.add_argument('--set', action='append', metavar='KEY=VALUE',
                   help='change a parameter for the re-run, e.g. controller.omega=15')
    p.add_argument('-o', '--output', metavar='FILE.mcap', help='default LOG_rerun.mcap')
    p.add_argument('--as-acted', action='store_true',
                   help='a real-time log: also run it again with each answer acting over the '
                        'period the log says it did (/fwfr/plant/acted), and print how far that '
                        'is from the log (a simulated run: 0; through the Nucleo: the '
                        'sensors\' noise)')
    p.add_argument('--truth', metavar='FILE.npz',
                   help='with --as-acted on a run through `nucleo-emulator --truth FILE.npz` '
                        '(or `pil --truth`): compare the replayed robot with its true state too')
    p.add_argument('--pil', action='store_true',
                   help='with --as-acted: the run was the firmware in the loop (`fwfr-takeoff '
                        'pil`): the robot got its torques through the drives\' PWM and frames')
    p.set_defaults(func=cmd_rerun)
    text = ('paper-style PNG figures from logs: Fig. 3 (angles with references, torques, '
            'disturbance estimate, errors) per log, and Fig. 4 (angles and tip tracking error '
            'of several runs) when given several')
    p = sub.add_parser('plot', help='paper-style PNG figures from logs (Fig. 3 per log; Fig. 4 '
                       'comparing several logs of one scenario)', description=text)
    p.add_argument('logs', nargs='+', metavar='LOG', help='MCAP logs of this package')
    p.add_argument('-o', '--output', metavar='DIR', help='folder for the PNGs (default .)')
    p.add_argument('--name', help='file name prefix of the comparison figure')
    p.set_defaults(func=cmd_plot)
    text = ('rewrite a log cut short (a killed recorder, a full disk) as a complete MCAP file '
            'with summary, indexes and footer, keeping every complete message, so that '
            'rosbags and the mcap tools read it; prints what was kept and lost. A log from '
            'before the robot was recorded gets its URDF (/robot_description) and the '
            'links\' frames (/tf) from its own states')
    p = sub.add_parser('repair', help='rewrite a truncated log as a complete MCAP file',
                       description=text)
    p.add_argument('log', metavar='LOG')
    p.add_argument('-o', '--output', metavar='FILE.mcap', help='default LOG_repaired.mcap')
    p.set_defaults(func=cmd_repair)
