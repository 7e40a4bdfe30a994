"""`fwfr-takeoff`: the command-line front end for whole jobs.

Exit codes: 0 success; 1 the job ran but its outcome failed (the robot fell, a node
failed); 2 a user mistake (unknown scenario, bad parameter, unreadable log), reported in
one line without a traceback.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from .. import interfaces as I
from ..core.analysis import closed_loop_poles
from ..core.controllers import MODES, LqrBalancer
from ..core.mcap_log import LogError
from ..core.observer import controller_gains, observer_gains
from ..core.parameters import SPECS, ConfigError, parse_override
from ..core.runlog import write_simulation
from ..core.scenario import available_scenarios, load_scenario, operating_point_report
from ..core.simulator import simulate
from .summary import format_comparison, format_metrics, format_poles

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
        default = 'required' if spec.default is not None and spec.default.__class__ is object \
            else json.dumps(spec.default, ensure_ascii=False)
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
        print(format_metrics(metrics, I.joint_names(scenario.model.n)))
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
    print(f'gains')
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
        print(format_metrics(results[mode], I.joint_names(scenario.model.n)))
        if out_dir:
            path = out_dir / f'{scenario.name}_{mode}.mcap'
            write_simulation(path, result)
            print(f'  log: {path}')
    print('comparison')
    print(format_comparison(results, COMPARE_METRIC, 'mm'))
    print(format_comparison(results, 'leg_error_rms_deg', 'deg'))
    print(f'  ({COMPARE_METRIC}: distance of the tip from where it would be at the desired '
          'posture (θ10, θ20, q*); the paper\'s objective is the tip trajectory)')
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


if __name__ == '__main__':
    sys.exit(main())
