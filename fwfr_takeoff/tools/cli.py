"""
`fwfr-takeoff`: the command-line front end for whole jobs.

Exit codes: 0 success; 1 the job ran but its outcome failed (the robot fell, a node
failed); 2 a user mistake (unknown scenario, bad parameter, unreadable log), reported in
one line without a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ..core import contract as ifc
from ..core.control.analysis import closed_loop_poles
from ..core.control.controllers import MODES, LqrBalancer
from ..core.logs.mcap_log import LogError, read_log
from ..core.control.observer import controller_gains, observer_gains
from ..core.sim.parameters import REQUIRED, SPECS, ConfigError, parse_override
from ..core.logs.runlog import (limited_commands, recorded_trajectory, rerun_controller,
                                series_from_log, write_rerun_log, write_simulation)
from ..core.sim.scenario import (available_scenarios, build_scenario, load_scenario,
                                 operating_point_report, scenario_path)
from ..core.sim.simulator import run_metrics, simulate
from .launch import (NODES, DomainLock, Graph, graph_environment, log_tail, write_parameter_file)
from .summary import format_comparison, format_metrics, format_poles

# Imported where used: rclpy (only `replay` needs it) and matplotlib (seconds to import).

COMPARE_METRIC = 'tip_error_rms_mm'


def _overrides(pairs) -> dict:
    return dict(parse_override(p) for p in pairs or [])


def _scenario(args, extra=None):
    overrides = _overrides(args.set)
    if extra:
        overrides.update(extra)
    return load_scenario(args.scenario, overrides)


def cmd_scenarios(args) -> int:
    for name in available_scenarios():
        scenario = load_scenario(name)
        print(f"{name:<18} {scenario.params['scenario.description']}")
    return 0


def cmd_parameters(args) -> int:
    for spec in SPECS:
        default = ('required' if spec.default is REQUIRED
                   else json.dumps(spec.default, ensure_ascii=False))
        print(f'{spec.name:<34} {spec.kind.__name__:<5} {default:<12} {spec.description}')
    return 0


def _check_output(path: Path) -> Path:
    path = Path(path)
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise ConfigError(f'output folder {parent} does not exist')
    try:
        with open(path, 'ab'):
            pass
    except OSError as exc:
        raise ConfigError(f'cannot write {path}: {exc.strerror}') from None
    return path


def cmd_simulate(args) -> int:
    scenario = _scenario(args, {'controller.mode': args.mode} if args.mode else None)
    output = _check_output(args.output) if args.output else None
    result = simulate(scenario)
    metrics = result.metrics()
    if output:
        write_simulation(output, result)
    if args.json:
        print(json.dumps(metrics, indent=2))
    else:
        print(f'offline simulation of {scenario.name}')
        print(format_metrics(metrics, ifc.joint_names(scenario.model.n)))
        if output:
            print(f'  log: {output}')
    return 0 if metrics['upright'] else 1


def cmd_analyze(args) -> int:
    scenario = _scenario(args)
    lin = scenario.linearization
    h = scenario.sample_period if args.sample_period is None else args.sample_period
    report = operating_point_report(scenario)
    print(f'scenario {scenario.name}: operating point')
    print(f"  given point (deg):        {np.round(report['given_deg'], 4).tolist()}, "
          f"passive-joint residual {report['given_residual_Nm']:+.6f} N·m")
    print(f"  equilibrium used (deg):   {np.round(report['equilibrium_deg'], 4).tolist()}, "
          f"residual {report['equilibrium_residual_Nm']:+.2e} N·m")
    print(f"  knee torque at equilibrium G2(q0): {lin.knee_torque0:+.6f} N·m")
    print('linearized leg subsystem (eqs. 3-4 with the typos corrected)')
    print(f'  M12 = {np.round(lin.mass, 7).tolist()} kg·m²')
    print(f'  ∂g12/∂q12 = {np.round(lin.stiffness, 6).tolist()} N·m/rad')
    markov = float((lin.c @ np.linalg.matrix_power(lin.a, 3) @ lin.b)[0, 0])
    print(f'  K0 = {lin.k0:+.7f}   1/K0 = {1 / lin.k0:+.6f}   C·A³·B = {markov:+.6f}')
    zeta_o, omega_o, t_o = scenario.observer_params
    p = scenario.params
    print('gains')
    print(f'  observer (ζo={zeta_o}, ωo={omega_o}, To={t_o}): l4..l0 = '
          f'{observer_gains(zeta_o, omega_o, t_o).tolist()}')
    print(f"  ADRC (ζc={p['controller.zeta']}, ωc={p['controller.omega']}): γ3..γ0 = "
          f"{controller_gains(p['controller.zeta'], p['controller.omega']).tolist()}")
    lqr = LqrBalancer(lin, p['controller.lqr_q'], p['controller.lqr_r'], h)
    print(f"  LQR (Q={p['controller.lqr_q']}·I, R={p['controller.lqr_r']}), state "
          f"(θ1δ, θ2δ, θ̇1, θ̇2): discrete at h={h} s K = {np.round(lqr.gain, 4).tolist()}, "
          f"continuous K = {np.round(lqr.continuous_gain, 4).tolist()}")
    print('closed-loop poles of the linearized leg (links 3..n held still)')
    stable = True
    for mode in MODES:
        balancer = scenario.make_controller(mode).balancer
        for period in (0.0, h):
            poles = closed_loop_poles(lin, balancer, period, scenario.observer_params)
            print(format_poles(poles))
            if mode == p['controller.mode'] and period == h:
                stable = poles.stable
    print(f"configured mode '{p['controller.mode']}' at h = {h} s: "
          f"{'stable' if stable else 'UNSTABLE'}")
    return 0 if stable else 1


def cmd_compare(args) -> int:
    modes = [m.strip() for m in args.modes.split(',') if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        raise ConfigError(f"--modes takes a comma-separated list of {', '.join(MODES)}, "
                          f"got '{args.modes}'")
    out_dir = Path(args.output) if args.output else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
        _check_output(out_dir / '.write-test').unlink()
    results = {}
    for mode in modes:
        scenario = _scenario(args, {'controller.mode': mode})
        result = simulate(scenario)
        results[mode] = result.metrics()
        print(f'--- {mode}')
        print(format_metrics(results[mode], ifc.joint_names(scenario.model.n)))
        if out_dir:
            path = out_dir / f'{scenario.name}_{mode}.mcap'
            write_simulation(path, result)
            print(f'  log: {path}')
    if out_dir:
        from .plots import plot_comparison
        figure = plot_comparison([out_dir / f'{scenario.name}_{mode}.mcap' for mode in modes],
                                 out_dir / f'{scenario.name}_fig4.png')
        print(f'  plot: {figure}')
    print('comparison')
    print(format_comparison(results, COMPARE_METRIC, 'mm'))
    print(format_comparison(results, 'leg_error_rms_deg', 'deg'))
    print(f'  ({COMPARE_METRIC}: distance of the tip from where it would be at the desired '
          'posture (θ10, θ20, q*); the paper\'s objective is the tip trajectory)')
    return 0


def _progress(done: int, total: int, started: float, stream=sys.stderr):
    fraction = done / total if total else 1.0
    bar = '#' * int(30 * fraction)
    text = (f'  [{bar:<30}] {100 * fraction:5.1f}%  sample {done}/{total}  '
            f'{time.monotonic() - started:6.1f} s')
    if stream.isatty():
        stream.write('\r' + text)
    elif done in (0, total) or int(10 * fraction) != int(10 * max(done - 100, 0) / total):
        stream.write(text + '\n')
    stream.flush()


def _raise_interrupt(*_):
    raise KeyboardInterrupt


def cmd_run(args) -> int:
    extra = {'controller.mode': args.mode} if args.mode else None
    scenario = _scenario(args, extra)
    out_dir = Path(args.output or f'runs/{scenario.name}')
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / 'nodes').mkdir(exist_ok=True)
        probe = out_dir / '.write-test'
        probe.write_text('')
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f'output folder {out_dir} cannot be written: {exc.strerror}') from None
    log_path = out_dir / f'{scenario.name}.mcap'
    parameter_file = out_dir / 'parameters.yaml'
    write_parameter_file(parameter_file, str(scenario_path(args.scenario).resolve()),
                         scenario.params, {
                             'plant': {'use_sim_time': False,
                                       'realtime': bool(args.realtime), 'progress': True,
                                       'wait_for_subscribers': 3,
                                       'wait_for_recorder': True,
                                       'lockstep_timeout': 5.0},
                             'recorder': {'output': str(log_path.resolve())}})
    domain = DomainLock()
    env = graph_environment(domain.domain)
    graph = Graph(env, parameter_file, out_dir / 'nodes')
    print(f'running {scenario.name} over the ROS graph '
          f"({'real time' if args.realtime else 'lockstep'}, ROS_DOMAIN_ID={domain.domain}, "
          f"DDS {env['ROS_AUTOMATIC_DISCOVERY_RANGE'].lower()})")
    started = time.monotonic()
    failure = None
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        for name in ('recorder', 'gpi_observer', 'controller', 'trajectory'):
            graph.start(name)
        plant = graph.start('plant', capture_stdout=True)
        for line in plant.process.stdout:
            parts = line.split()
            if len(parts) == 3 and parts[0] == 'progress':
                _progress(int(parts[1]), int(parts[2]), started)
            early = graph.failed_early()
            if early:
                failure = f'node {early[0].name} exited early'
                break
            if time.monotonic() - started > args.timeout:
                failure = f'run exceeded --timeout {args.timeout} s'
                break
        if sys.stderr.isatty():
            sys.stderr.write('\n')
        if failure is None:   # the recorder closes itself once the graph is quiet
            recorder = graph.processes['recorder'].process
            try:
                recorder.wait(timeout=30)
            except subprocess.TimeoutExpired:
                failure = 'the recorder did not finish within 30 s of the plant'
    except KeyboardInterrupt:
        failure = 'interrupted by the user'
    finally:
        codes = graph.stop()
        domain.close()
        signal.signal(signal.SIGTERM, previous)
    plant_code = codes.get('plant')
    for name, code in codes.items():
        if name in ('plant', 'recorder') or code in (0, -2, 130):
            continue
        if code == -signal.SIGKILL:   # stateless; only its exit hung after the run
            print(f'fwfr-takeoff: warning: node {name} did not stop on SIGINT/SIGTERM and was '
                  'killed', file=sys.stderr)
        elif failure is None:
            failure = f'node {name} failed (exit {code})'
    if plant_code not in (0, 1) and failure is None:
        failure = f'node plant failed (exit {plant_code})'
    if codes.get('recorder') not in (0, -2, 130) and failure is None:
        failure = (f"node recorder failed (exit {codes.get('recorder')}): "
                   'the log may be incomplete')
    if failure:
        print(f'fwfr-takeoff: {failure}', file=sys.stderr)
        for name, proc in graph.processes.items():
            tail = log_tail(proc.log_path)
            if tail:
                print(f'    {name} ({proc.log_path}):\n{tail}', file=sys.stderr)
    if not log_path.is_file():
        print('fwfr-takeoff: no log was written', file=sys.stderr)
        return 1
    log = read_log(log_path)
    series = series_from_log(log, scenario.model.n)
    series['limited'] = limited_commands(series, scenario.torque_limits)
    metrics = run_metrics(scenario, series, scenario.params['controller.mode'])
    wall = time.monotonic() - started
    print(f'run of {scenario.name} over the graph: {len(series["q"])} samples in {wall:.1f} s '
          f"wall ({scenario.params['timing.duration'] / wall:.2f}x real time incl. start-up)")
    print(format_metrics(metrics, ifc.joint_names(scenario.model.n)))
    print(f'  log: {log_path}' + (' (truncated)' if log.truncated else ''))
    if not args.no_plots:
        from .plots import plot_run
        for path in plot_run(log_path, out_dir):
            print(f'  plot: {path}')
    return 1 if failure or plant_code != 0 or not metrics['upright'] else 0


def cmd_nodes(args) -> int:
    print('executables: `ros2 run fwfr_takeoff <name>` on a ROS install, console script '
          '<name> in .venv/bin here. Every node but replay also takes the scenario '
          'parameters (fwfr-takeoff parameters).')
    for name in NODES:
        print(f'  {name}')
        for key, default, text, _ in getattr(importlib.import_module(NODES[name]),
                                             'PARAMETERS', []):
            print(f'      {key:<22} default {default!r:<8} {text}')
    return 0


def _log_metrics(path):
    from .plots import load_run
    log, scenario, series = load_run(path)
    series['limited'] = limited_commands(series, scenario.torque_limits)
    metrics = run_metrics(scenario, series, log.metadata.get('mode', '?'))
    metrics['source'] = log.metadata.get('source', '?')
    metrics['truncated'] = log.truncated
    return log, scenario, metrics


def cmd_report(args) -> int:
    reports = []
    for path in args.logs:
        log, scenario, metrics = _log_metrics(path)
        reports.append((str(path), log.parameters, scenario, metrics))
    keys = sorted({k for _, params, _, _ in reports for k in params})
    differing = {k: [params.get(k) for _, params, _, _ in reports] for k in keys
                 if len({json.dumps(params.get(k)) for _, params, _, _ in reports}) > 1}
    if args.json:
        print(json.dumps({'logs': {path: metrics for path, _, _, metrics in reports},
                          'differing_parameters': differing}, indent=2, ensure_ascii=False))
        return 0
    for path, _, scenario, metrics in reports:
        note = ' (truncated: partial results)' if metrics['truncated'] else ''
        print(f"{path}  [{metrics['source']} run]{note}")
        print(format_metrics(metrics, ifc.joint_names(scenario.model.n)))
    if len(reports) > 1:
        print('parameters that differ between the logs:' if differing else
              'all logs have the same parameters')
        for key, values in differing.items():
            print(f'  {key}: ' + ' | '.join(json.dumps(v, ensure_ascii=False) for v in values))
    return 0


def cmd_rerun(args) -> int:
    from .plots import load_run
    log, recorded_scenario, series = load_run(args.log)
    scenario = build_scenario(log.parameters, _overrides(args.set))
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
    output = Path(args.output or Path(args.log).with_name(Path(args.log).stem + '_rerun.mcap'))
    _check_output(output)
    write_rerun_log(output, log, scenario, series, result, f'rerun of {Path(args.log).name}')
    print(f'  log with recorded and recomputed commands: {output}')
    return 0


def cmd_replay(args) -> int:
    read_log(args.log)   # a bad file is a user mistake: report it before starting DDS
    ros_args = ['--ros-args', '-p', f'log:={Path(args.log).resolve()}', '-p',
                f'rate:={float(args.rate)}', '-p', f'start_offset:={float(args.start)}',
                '-p', f"loop:={'true' if args.loop else 'false'}", '-p',
                f"publish_clock:={'true' if args.clock else 'false'}", '-p',
                f'wait_for_subscribers:={args.wait_for_subscribers}']
    if args.topics:
        ros_args += ['-p', 'topics:=[' + ','.join(f"'{t}'" for t in args.topics) + ']']
    from ..nodes.common import localhost_by_default
    localhost_by_default()
    from ..nodes import replay
    try:
        replay.main(['fwfr-takeoff-replay'] + ros_args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def cmd_plot(args) -> int:
    from .plots import plot_comparison, plot_run
    out_dir = Path(args.output or '.')
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path in args.logs:
        written += plot_run(path, out_dir)
    if len(args.logs) > 1:
        name = Path(args.logs[0]).stem.split('_')[0] if args.name is None else args.name
        written.append(plot_comparison(args.logs, out_dir / f'{name}_fig4.png'))
    for path in written:
        print(f'plot: {path}')
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='fwfr-takeoff',
        description='Balance a flapping-wing robot on a branch before take-off: simulate, '
                    'analyse and compare the ADRC / LQR leg controllers.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    def scenario_command(name, help_text, func):
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument('scenario', metavar='SCENARIO',
                       help='scenario name (see `fwfr-takeoff scenarios`) or a YAML file')
        p.add_argument('--set', action='append', metavar='KEY=VALUE',
                       help='override a parameter, e.g. --set observer.omega=100 (repeatable)')
        p.set_defaults(func=func)
        return p

    p = scenario_command('simulate', 'run a scenario offline and print its summary', cmd_simulate)
    p.add_argument('--mode', choices=MODES, help='leg controller (default: the scenario\'s)')
    p.add_argument('-o', '--output', metavar='FILE.mcap', help='write the run as an MCAP log')
    p.add_argument('--json', action='store_true', help='print the metrics as JSON')
    p = scenario_command('analyze', 'print the equilibrium, linearization, gains and '
                         'closed-loop poles of a scenario', cmd_analyze)
    p.add_argument('--sample-period', type=float, metavar='H',
                   help='sample period for the sampled-data poles (default: the scenario\'s)')
    p = scenario_command('compare', 'run a scenario with several leg controllers and compare '
                         'their tracking errors', cmd_compare)
    p.add_argument('--modes', default='none,lqr,adrc', help='comma-separated modes')
    p.add_argument('-o', '--output', metavar='DIR', help='write one MCAP log per mode here')
    p = scenario_command('run', 'run a scenario over the real ROS graph (nodes as separate '
                         'processes, isolated DDS domain), record it to MCAP, print the '
                         'summary, write plots', cmd_run)
    p.add_argument('--mode', choices=MODES, help='leg controller (default: the scenario\'s)')
    p.add_argument('--realtime', action='store_true',
                   help='plant at the sample rate on a steady clock instead of lockstep')
    p.add_argument('-o', '--output', metavar='DIR',
                   help='output folder (default runs/SCENARIO): log, plots, node logs')
    p.add_argument('--timeout', type=float, default=600.0, help='give up after this many s')
    p.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    p = sub.add_parser('report', help='summary metrics of one or more logs, and the '
                       'parameters that differ between them',
                       description='summary metrics of one or more logs, and the parameters '
                       'that differ between them')
    p.add_argument('logs', nargs='+', metavar='LOG', help='MCAP logs of this package')
    p.add_argument('--json', action='store_true', help='print JSON instead of tables')
    p.set_defaults(func=cmd_report)
    p = sub.add_parser('rerun', help='feed a log\'s /joint_states through a fresh observer and '
                       'controller and compare the commands',
                       description='feed a log\'s /joint_states through a fresh observer and '
                       'controller (open loop) and write a log with the recorded and the '
                       'recomputed commands (/fwfr/rerun/...)')
    p.add_argument('log', metavar='LOG')
    p.add_argument('--set', action='append', metavar='KEY=VALUE',
                   help='change a parameter for the re-run, e.g. controller.omega=15')
    p.add_argument('-o', '--output', metavar='FILE.mcap', help='default LOG_rerun.mcap')
    p.set_defaults(func=cmd_rerun)
    p = sub.add_parser('replay', help='republish a log\'s topics with the recorded timing',
                       description='republish a log\'s topics with the recorded timing and '
                       'QoS (DDS on loopback unless ROS_AUTOMATIC_DISCOVERY_RANGE is set)')
    p.add_argument('log', metavar='LOG')
    p.add_argument('--rate', type=float, default=1.0, help='time scale (2 = twice as fast)')
    p.add_argument('--start', type=float, default=0.0, metavar='S', help='skip the first S s')
    p.add_argument('--loop', action='store_true', help='start over at the end')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='replay only these topics')
    p.add_argument('--clock', action='store_true', help='publish /clock from the log time')
    p.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                   help='wait (up to 30 s) until a replayed topic has N subscribers')
    p.set_defaults(func=cmd_replay)
    p = sub.add_parser('plot', help='paper-style PNG figures from logs (Fig. 3 per log; Fig. 4 '
                       'comparing several logs of one scenario)',
                       description='paper-style PNG figures from logs: Fig. 3 (angles with '
                       'references, torques, disturbance estimate, errors) per log, and Fig. 4 '
                       '(angles and tip tracking error of several runs) when given several')
    p.add_argument('logs', nargs='+', metavar='LOG', help='MCAP logs of this package')
    p.add_argument('-o', '--output', metavar='DIR', help='folder for the PNGs (default .)')
    p.add_argument('--name', help='file name prefix of the comparison figure')
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser('nodes', help='list the node executables and their parameters',
                       description='list the node executables and their parameters')
    p.set_defaults(func=cmd_nodes)
    p = sub.add_parser('scenarios', help='list the scenarios', description='list the scenarios')
    p.set_defaults(func=cmd_scenarios)
    p = sub.add_parser('parameters', help='list every parameter with its default',
                       description='list every parameter with its default')
    p.set_defaults(func=cmd_parameters)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, LogError) as exc:
        print(f'fwfr-takeoff: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('fwfr-takeoff: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:   # output piped into `head` and the like
        sys.stdout = open(os.devnull, 'w')
        return 0


if __name__ == '__main__':
    sys.exit(main())
