"""Commands that start ROS nodes: run (the whole graph), replay, and the node listing."""
from __future__ import annotations

import importlib
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from ...core import contract as ifc
from ...core.control.balancers import MODES
from ...core.logs import cdr
from ...core.logs.mcap_log import read_log
from ...core.logs.runlog import completeness, segment_path, series_from_log
from ...core.sim.metrics import run_metrics
from ...core.sim import parameters as P
from ...core.sim.parameters import ConfigError
from ...core.sim.scenario import hardware_config_path, scenario_path
from ..launch import (NODES, DomainLock, Graph, exit_code, graph_environment, log_tail, nest,
                      plant_loop, write_parameter_file)
from ..summary import format_completeness, format_link, format_metrics
from ..trace import (answers_in_time_by_rate, format_budget, format_rates, hop_budget,
                     missed_cycles)
from .common import Progress, add_scenario_arguments, output_folder, scenario_from_args


def _raise_interrupt(*_):
    raise KeyboardInterrupt


# What `run` does when a node other than the plant exits during the run (docs, Faults;
# the launch file applies the same): (lockstep, real time) -> 'restart', 'stop' or 'go on'.
DEATH_POLICY = {
    'recorder': ('restart', 'restart'),      # into a new segment; the loop never waits for it
    'gpi_observer': ('stop', 'go on'),       # real time: the plant's command timeout zeroes
    'controller': ('stop', 'go on'),         # the torques and reports it on /diagnostics
    'trajectory': ('go on', 'go on'),        # the controller keeps the trajectory it holds
    'foxglove_live': ('go on', 'go on'),     # a viewer: the run does not need it
}
RECORDER_RESTARTS = 3
# what the live view logs once its server is up (nodes/foxglove_live.py), and how long the
# run waits for it (s)
VIEW_SERVING, VIEW_START_S = 'serving the graph to Foxglove on', 30.0


def control_path(scenario) -> tuple:
    """Return the nodes a sample crosses until its command is back at the plant."""
    if scenario.make_controller().balancer.needs_observer:
        return ('plant', 'gpi_observer', 'controller')
    return ('plant', 'controller')   # the observer's estimate only goes to the log


def _plant_lines(stream, lines: queue.Queue) -> None:
    """Forward the plant's stdout lines to `lines`; None once it is closed."""
    for line in stream:
        lines.put(line)
    lines.put(None)


class _RunWatch:
    """The nodes of a running graph against DEATH_POLICY: restarts and what to report."""

    def __init__(self, graph: Graph, log_path: Path, realtime: bool, started: float):
        self.graph, self.realtime, self.started = graph, realtime, started
        self.segments = [log_path]
        self.events: list = []
        self.viewer_events: list = []   # the live view's: the run does not need it
        self.handled: set = set()
        self.sample = 0

    def check(self):
        """Apply the policy to every node that exited since the last call; a failure or None."""
        for name, proc in list(self.graph.processes.items()):
            code = proc.process.poll()
            if code is not None:   # the node's own code, even if its teardown hung
                code = exit_code(proc)
            # exit 0: the node saw the end of the run (or the recorder closed its log)
            if name == 'plant' or code in (None, 0) or id(proc) in self.handled:
                continue
            self.handled.add(id(proc))
            action = DEATH_POLICY[name][1 if self.realtime else 0]
            what = f'node {name} exited (code {code}) near sample {self.sample}'
            if action == 'stop':
                return f'{what}: lockstep cannot advance without it'
            if action == 'restart' and len(self.segments) <= RECORDER_RESTARTS:
                # the same command: its segment_after makes it write the next segment
                path = segment_path(self.segments[0], self.started)
                self.segments.append(path)
                self.graph.start(name)
                what += f'; restarted, recording into {path}'
            elif action == 'restart':
                what += f'; not restarted again (after {RECORDER_RESTARTS} restarts)'
            elif name in ('gpi_observer', 'controller'):
                what += '; the plant\'s command timeout zeroes the torques'
            elif name == 'foxglove_live':
                what += '; the run goes on without the live view'
            else:
                what += '; the controller keeps the trajectory it holds'
            (self.viewer_events if name == 'foxglove_live' else self.events).append(what)
            print(f'fwfr-takeoff: warning: {what}', file=sys.stderr)
        return None


def _priority(text: str) -> int:
    value = int(text)
    if not 0 <= value <= 99:
        raise ValueError(text)
    return value


def cmd_run(args) -> int:
    extra = {'controller.mode': args.mode} if args.mode else None
    scenario = scenario_from_args(args, extra)
    out_dir = output_folder(args.output or f'runs/{scenario.name}')
    (out_dir / 'nodes').mkdir(exist_ok=True)
    log_path = out_dir / f'{scenario.name}.mcap'
    for old in out_dir.glob(f'{scenario.name}.[0-9]*.mcap'):   # a previous run's segments
        old.unlink()
    parameter_file = out_dir / 'parameters.yaml'
    graph_parameters = {
        'plant': {'use_sim_time': False, 'realtime': bool(args.realtime), 'progress': True,
                  'wait_for_subscribers': 3, 'wait_for_recorder': True,
                  'lockstep_timeout': 5.0},
        'recorder': {'output': str(log_path.resolve()), 'segment_after': time.time()},
        # the control path answers by the stamps it carries: no /clock to wake it
        'gpi_observer': {'use_sim_time': False, 'wait_for_recorder': True},
        'controller': {'use_sim_time': False, 'wait_for_recorder': True}}
    # lockstep too: the chain is serial, so under SCHED_FIFO a woken node gets a core at
    # once instead of waiting behind the recorder (0.61-0.66 vs 0.96-1.04 ms a sample on 2
    # cores); the recorder keeps the ordinary scheduler (FIFO below the chain was slower)
    # and the plant holds the loop back while the recorder lags (plant.py RECORDER_LAG),
    # so two graphs under FIFO on 2 cores still log every sample
    for name in control_path(scenario):
        graph_parameters[name]['realtime_priority'] = args.rt_priority
    if args.trace:
        for name in ('plant', 'gpi_observer', 'controller'):
            graph_parameters[name]['trace_file'] = str(
                (out_dir / 'nodes' / f'{name}.trace.csv').resolve())
    if args.foxglove is not None:   # the view reads the graph only while a viewer watches
        # (nothing to wait for), and from the recorder's log: no writer delivers to it
        graph_parameters['foxglove_live'] = {
            'port': args.foxglove, 'log': str(log_path.resolve()),
            'pace': 'real_time' if args.realtime or args.hardware else 'lockstep'}
    if args.hardware:   # the same graph with the Nucleo (or its emulator) as the plant
        bridge = P.read_parameter_file(hardware_config_path(args.bridge_config))
        graph_parameters['plant'].update(nest(bridge), backend='serial', realtime=True)
        graph_parameters['plant']['serial']['port'] = args.hardware
        args.realtime = True
    write_parameter_file(parameter_file, str(scenario_path(args.scenario).resolve()),
                         scenario.params, graph_parameters)
    domain = DomainLock()
    env = graph_environment(domain.domain)
    graph = Graph(env, parameter_file, out_dir / 'nodes')
    print(f'running {scenario.name} over the ROS graph '
          f"({'real time' if args.realtime else 'lockstep'}, ROS_DOMAIN_ID={domain.domain}, "
          f"DDS {env['ROS_AUTOMATIC_DISCOVERY_RANGE'].lower()})")
    started = time.monotonic()
    progress = Progress('samples')
    watch = _RunWatch(graph, log_path, bool(args.realtime),
                      graph_parameters['recorder']['segment_after'])
    failure = None
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        for name in ('recorder', 'gpi_observer', 'controller', 'trajectory'):
            graph.start(name)
        if args.foxglove is not None:
            graph.start('foxglove_live')
            # the plant starts once the view serves: its start-up (0.5 s of CPU, the SDK
            # and rclpy) had slowed a lockstep run's first second on 2 cores
            if graph.wait_for_log('foxglove_live', VIEW_SERVING, timeout=VIEW_START_S):
                print(f'  Foxglove: ws://127.0.0.1:{args.foxglove} (the layout: '
                      'config/foxglove_layout.json)')
            else:
                print(f"  Foxglove: the live view is not serving (its log: "
                      f"{graph.processes['foxglove_live'].log_path}); the run goes on")
        plant = graph.start('plant', capture_stdout=True)
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=_plant_lines, args=(plant.process.stdout, lines),
                         daemon=True).start()
        while failure is None:
            try:
                line = lines.get(timeout=0.05)
            except queue.Empty:
                line = ''
            if line is None:   # the plant closed its output: it has ended
                break
            parts = line.split()
            if len(parts) == 3 and parts[0] == 'progress':
                watch.sample = int(parts[1])
                progress(int(parts[1]), int(parts[2]))
            failure = watch.check()
            if failure is None and time.monotonic() - started > args.timeout:
                failure = f'run exceeded --timeout {args.timeout} s'
        if failure is None and exit_code(plant) == 2:
            failure = 'the plant could not start (its reason is below)'
        if failure is None:   # the recorder closes itself once the graph is quiet
            try:
                graph.processes['recorder'].process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                failure = 'the recorder did not finish within 30 s of the plant'
        watch.check()
    except KeyboardInterrupt:
        failure = 'interrupted by the user'
    finally:
        codes = graph.stop()
        domain.close()
        signal.signal(signal.SIGTERM, previous)
    plant_code = codes.get('plant')
    for name, code in codes.items():
        if name in ('plant', 'recorder', 'foxglove_live') or code in (0, -2, 130):
            continue
        if code == -signal.SIGKILL:   # stateless; only its exit hung after the run
            print(f'fwfr-takeoff: warning: node {name} did not stop on SIGINT/SIGTERM and was '
                  'killed', file=sys.stderr)
        elif failure is None and not watch.events:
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
    if plant_code == 2:   # it never ran: nothing to judge (its reason is printed above)
        return 2
    if not log_path.is_file():
        print('fwfr-takeoff: no log was written', file=sys.stderr)
        return 1
    log = read_log(log_path)
    series = series_from_log(log, scenario.model.n)
    metrics = run_metrics(scenario, series, scenario.params['controller.mode'])
    wall = time.monotonic() - started
    duration = scenario.params['timing.duration']
    loop = plant_loop(graph.log('plant'))   # the speed of the run itself, start-up aside
    print(f'run of {scenario.name} over the graph: {len(series["q"])} samples in {wall:.1f} s '
          f'wall ({duration / wall:.2f}x real time incl. start-up'
          + (f'; the loop {loop[1] - loop[0]:.2f} s, {duration / (loop[1] - loop[0]):.2f}x)'
             if loop and loop[1] > loop[0] else ')'))
    print(format_metrics(metrics, ifc.joint_names(scenario.model.n)))
    print(format_completeness(completeness(log)))
    if args.hardware and log.messages.get(ifc.DIAGNOSTICS):
        final = cdr.decode_diagnostic_array(log.messages[ifc.DIAGNOSTICS][-1][1])
        print(format_link(dict(final[2][0][4])))
    print(f'  log: {log_path}' + (' (truncated: `fwfr-takeoff repair` makes it whole)'
                                  if log.truncated else ''))
    for segment in watch.segments[1:]:
        if segment.is_file():
            held = [cdr.decode_joint_state(data)[0] / 1e9 for _, data in
                    read_log(segment).messages.get(ifc.JOINT_STATES, [])]
            span = (f'{len(held)} samples, t = {min(held):.3f} .. {max(held):.3f} s' if held
                    else 'no samples')
            print(f'  log segment after a recorder restart: {segment} ({span})')
    verdict = {0: 'completed upright', 1: 'fell or stalled'}.get(plant_code, 'did not finish')
    print(f'  the plant: {verdict} (exit {plant_code})')
    if args.trace:
        print('time along the path of a sample (CLOCK_MONOTONIC stamps of each node):')
        print(format_budget(hop_budget(out_dir / 'nodes'), missed_cycles(out_dir / 'nodes')))
        if args.hardware:
            print(format_rates(answers_in_time_by_rate(out_dir / 'nodes')))
            print(f'  (the board\'s side: `nucleo-emulator --trace {out_dir / "nodes"}'
                  f'/nucleo.trace.csv`, then `fwfr-takeoff trace {out_dir}`)')
    for event in watch.events:
        print(f'  fault: {event}')
    for event in watch.viewer_events:   # not a fault of the run: its result stands
        print(f'  live view: {event}')
    if not args.no_plots:
        from ..plots import plot_run
        for path in plot_run(log_path, out_dir):
            print(f'  plot: {path}')
    upright = metrics['upright'] or (not metrics['complete'] and not metrics['fell'])
    return 1 if failure or watch.events or plant_code != 0 or not upright else 0


def cmd_nodes(args) -> int:
    print('executables: `ros2 run fwfr_takeoff <name>` on a ROS install, console script '
          '<name> in .venv/bin here. Every node but replay also takes the scenario '
          'parameters (fwfr-takeoff parameters).')
    for name in NODES:
        print(f'  {name}')
        module = importlib.import_module(NODES[name])
        for key, default, text, *_ in getattr(module, 'PARAMETERS', []):
            print(f'      {key:<22} default {default!r:<8} {text}')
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
    from ...nodes.common import localhost_by_default
    localhost_by_default()
    from ...nodes import replay
    try:
        replay.main(['fwfr-takeoff-replay'] + ros_args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def cmd_trace(args) -> int:
    folder = Path(args.folder)
    folder = folder / 'nodes' if (folder / 'nodes').is_dir() else folder
    if not any(folder.glob('*.trace.csv')):
        raise ConfigError(f'no *.trace.csv in {folder} (run with --trace)')
    print(f'time along the path of a sample ({folder}):')
    print(format_budget(hop_budget(folder), missed_cycles(folder)))
    rates = format_rates(answers_in_time_by_rate(folder))
    if rates:
        print(rates)
    return 0


def register(sub) -> None:
    text = ('run a scenario over the real ROS graph (nodes as separate processes, isolated DDS '
            'domain), record it to MCAP, print the summary, write plots')
    p = sub.add_parser('run', help=text, description=text)
    add_scenario_arguments(p)
    p.add_argument('--mode', choices=MODES, help='leg controller (default: the scenario\'s)')
    p.add_argument('--realtime', action='store_true',
                   help='plant at the sample rate on a steady clock instead of lockstep')
    p.add_argument('-o', '--output', metavar='DIR',
                   help='output folder (default runs/SCENARIO): log, plots, node logs')
    p.add_argument('--timeout', type=float, default=600.0, help='give up after this many s')
    p.add_argument('--rt-priority', type=_priority, default=40, metavar='P',
                   help='SCHED_FIFO priority of the control path: plant, controller and, '
                   'where the leg controller uses it, gpi_observer (1-99; '
                   '0 = the ordinary scheduler; where the OS refuses it each node warns '
                   'and runs on the ordinary scheduler; default 40)')
    p.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    p.add_argument('--trace', action='store_true',
                   help='time each sample along its path (take and publish in each node) '
                   'and print the budget per hop; traces in DIR/nodes/*.trace.csv')
    p.add_argument('--foxglove', type=int, nargs='?', const=8765, metavar='PORT',
                   help='serve the running graph to Foxglove on ws://127.0.0.1:PORT (default '
                        '8765): its topics, the robot\'s URDF and frames, the signals to '
                        'watch (node foxglove_live, its own process, reading the log as the '
                        'recorder writes it; at most 500 samples a second of each topic, 100 '
                        'while the run goes faster than real time)')
    p.add_argument('--hardware', metavar='PORT',
                   help='the plant is the Nucleo on this serial port (or the port '
                        '`fwfr-takeoff nucleo-emulator` printed): real time, backend serial')
    p.add_argument('--bridge-config', default='prototype', metavar='NAME|FILE',
                   help='serial and calibration parameters (config/hardware/NAME.yaml)')
    p.set_defaults(func=cmd_run)
    text = ('print the time budget per hop of a run made with --trace (and the board\'s '
            'side, where `nucleo-emulator --trace DIR/nodes/nucleo.trace.csv` wrote it)')
    p = sub.add_parser('trace', help=text, description=text)
    p.add_argument('folder', metavar='DIR', help='the run\'s output folder (or its nodes/)')
    p.set_defaults(func=cmd_trace)
    text = 'republish a log\'s topics with the recorded timing'
    p = sub.add_parser('replay', help=text, description=text + ' and QoS (DDS on loopback '
                       'unless ROS_AUTOMATIC_DISCOVERY_RANGE is set)')
    p.add_argument('log', metavar='LOG')
    p.add_argument('--rate', type=float, default=1.0, help='time scale (2 = twice as fast)')
    p.add_argument('--start', type=float, default=0.0, metavar='S', help='skip the first S s')
    p.add_argument('--loop', action='store_true', help='start over at the end')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='replay only these topics')
    p.add_argument('--clock', action='store_true', help='publish /clock from the log time')
    p.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                   help='wait (up to 30 s) until a replayed topic has N subscribers')
    p.set_defaults(func=cmd_replay)
    text = 'list the node executables and their parameters'
    p = sub.add_parser('nodes', help=text, description=text)
    p.set_defaults(func=cmd_nodes)
