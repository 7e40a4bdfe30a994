"""`identify`: the robot's model from its own excitation logs, and the parameter file of it."""
from __future__ import annotations

import datetime
import json
import math
from pathlib import Path

import numpy as np

from ...core import contract as ifc
from ...core.ident import identification as ident
from ...core.ident import study
from ...core.sim.scenario import build_scenario, load_scenario
from ..engine import add_engine_arguments, chunk_bounds, engine_from_args
from .common import (Progress, add_scenario_arguments, check_output, overrides,
                     scenario_from_args)

HELD_OUT = 0.25   # of a single log, the part kept for the validation


def _validation(args, fitted):
    """Return (fit logs, validation logs, how the validation was chosen)."""
    if args.validate:
        return (fitted, [ident.read_excitation(p) for p in args.validate],
                'the log(s) of --validate')
    if len(fitted) > 1:
        return fitted[:-1], fitted[-1:], 'the last log, held out'
    only = fitted[0]
    return ([only.head(HELD_OUT)], [only.tail(HELD_OUT)],
            f'the last {100 * HELD_OUT:g} % of the log, held out')


def _table(result: ident.Identification, nominal: np.ndarray) -> list:
    lines = [f"  {'parameter':9} {'estimate':>12} {'std error':>10} {'':>8} {'nominal':>11}"
             '  unit']
    for i, name in enumerate(result.names):
        value, error = result.estimate[i], result.std_error[i]
        relative = f'({100 * error / abs(value):.1f} %)' if value else ''
        lines.append(f'  {name:9} {value:12.4e} {error:10.1e} {relative:>8} '
                     f'{nominal[i]:11.4e}  {ident.parameter_units(name)}')
    return lines


def _clearance_text(result: ident.Identification, log: ident.ExcitationLog) -> str:
    stated = float(log.parameters.get('actuators.hip_backlash_deg') or 0.0)
    grid = ', '.join(f'{c:g}° {r:.3e}' for c, r in result.clearance_grid)
    if not result.clearance:
        return (f'  hip clearance: none seen (the profile says {stated:g}°); the hip equation\'s '
                f'residual (N·m) per clearance tried: {grid}')
    step = result.clearance_grid[1][0] if len(result.clearance_grid) > 1 else 0.0
    share = result.value('k3') / result.value('g3')
    return (f'  hip clearance: {result.clearance_deg - step:.2g}-{result.clearance_deg:.2g}° '
            f'(the profile says {stated:g}°; the torque of the samples its gear crosses it '
            f'in is lost, at the profile\'s speed; {100 * share:.0f} % of that loss confirmed '
            f'by k3 / g3); the hip equation\'s residual (N·m) per clearance tried: {grid}')


def cmd_identify(args) -> int:
    settings = ident.Settings(cutoff_hz=args.cutoff)
    logs = [ident.read_excitation(p) for p in args.logs]
    fit_logs, validation_logs, chosen = _validation(args, logs)
    nominal = ident.nominal_model(logs[0])
    n = nominal.n
    result = ident.fit(nominal, fit_logs, settings)
    nominal_values = ident.true_parameters(nominal, result.clearance)
    realized = ident.realize(result, nominal)
    chain = ident.chain_of(realized)
    mismatch = ident.rigid_mismatch(result, chain)
    names = ifc.actuated_joint_names(n)
    ident.check_logs(validation_logs, n, settings)
    error_identified, relative_identified = ident.prediction_error(
        result, nominal, validation_logs, settings)
    error_nominal, relative_nominal = ident.prediction_error(None, nominal, validation_logs,
                                                             settings)
    validation = {name: {'rms_error_Nm': float(e), 'relative': float(r),
                         'nominal_rms_error_Nm': float(en), 'nominal_relative': float(rn)}
                  for name, e, r, en, rn in zip(names, error_identified, relative_identified,
                                                error_nominal, relative_nominal)}
    if args.json:
        print(json.dumps({
            'logs': result.logs, 'validation_logs': [str(v.path) for v in validation_logs],
            'parameters': {name: {'estimate': float(v), 'std_error': float(e)}
                           for name, v, e in zip(result.names, result.estimate,
                                                 result.std_error)},
            'condition_number': result.condition, 'equations': result.rows,
            'hip_clearance_deg': result.clearance_deg,
            'hip_clearance_grid': [list(item) for item in result.clearance_grid],
            'duration_s': result.duration_s, 'validation': validation, 'model': realized,
            'rigid_mismatch': mismatch}, indent=2))
    else:
        print(f'identified from {len(fit_logs)} log(s), {result.duration_s:.1f} s of samples, '
              f'{result.rows} equations (filtered at {settings.cutoff_hz:g} Hz):')
        for path, digest in result.logs:
            print(f'  {path}  sha256 {digest[:16]}')
        print('  unit of torque: the knee\'s (g2 = 1); A, B, s, t: dynamics/model.py; b viscous '
              'and c Coulomb friction, g torque gain, per joint')
        print('\n'.join(_table(result, nominal_values)))
        print(f'  condition number of the regressor (weighted, columns scaled to unit norm): '
              f'{result.condition:.1f}')
        print('  residual std of each joint\'s equation (N·m): ' + ', '.join(
            f'{name} {r:.2e}' for name, r in zip(ifc.joint_names(n), result.residual_std)))
        print(_clearance_text(result, logs[0]))
        print(f'validation on {chosen} ({", ".join(str(v.path) for v in validation_logs)}): '
              'RMS error of the predicted torque')
        for name, v in validation.items():
            print(f"  {name}: {v['rms_error_Nm']:.2e} N·m = {100 * v['relative']:.1f} % of its "
                  f"RMS (the nominal model: {100 * v['nominal_relative']:.1f} %)")
        print('as a rigid chain (the masses one by one are not identifiable; l'
              f'{n} does not enter the dynamics and stays nominal): base parameters within '
              f'{100 * mismatch:.2g} % of the fit')
        for key in ('model.lengths', 'model.masses', 'model.com_along', 'model.com_across',
                    'model.inertia', 'plant.torque_gain', 'plant.viscous_friction',
                    'plant.coulomb_friction', 'controller.fl_torque_gain',
                    'controller.fl_viscous_friction', 'controller.fl_coulomb_friction'):
            print(f'  {key}: ' + ', '.join(f'{v:.5g}' for v in realized[key]))
        print(f"  actuators.hip_backlash_deg: {realized['actuators.hip_backlash_deg']:.5g}")
    if args.output:
        _write(Path(args.output), realized, result, validation_logs, validation, chosen,
               mismatch)
        print(f'written: {args.output} (lay it over a scenario: --profile prototype,'
              f'{args.output}; a node: profile:=prototype,{Path(args.output).resolve()})')
    return 0


def _write(path: Path, realized: dict, result: ident.Identification, validation_logs,
           validation: dict, chosen: str, mismatch: float) -> None:
    check_output(path)
    today = datetime.date.today().isoformat()
    sources = ', '.join(f'{Path(p).name} (sha256 {digest[:16]})' for p, digest in result.logs)
    comments = [
        f'fwfr_takeoff model identified from the robot\'s own logs on {today}',
        'fitted logs:'] + [f'  {p}  sha256 {digest}' for p, digest in result.logs] + [
        f'validated on {chosen}: ' + ', '.join(str(v.path) for v in validation_logs),
        '  ' + '; '.join(f"{name} torque predicted within {100 * v['relative']:.1f} % RMS "
                         f"(nominal model {100 * v['nominal_relative']:.1f} %)"
                         for name, v in validation.items()),
        f'condition number {result.condition:.1f}, {result.rows} equations, '
        f'{result.duration_s:.1f} s; the rigid chain below has the fit\'s base parameters '
        f'within {100 * mismatch:.2g} %',
        'estimates (unit of torque: the knee\'s) with standard errors:'] + [
        f'  {name} = {value:.5e} ± {error:.1e} {ident.parameter_units(name)}'
        for name, value, error in zip(result.names, result.estimate, result.std_error)] + [
        'model.* is what the controllers and the analysis use, controller.fl_* the hip\'s',
        'torque gain and friction the feedback linearization compensates; plant.* (friction,',
        'torque gains) and the hip\'s clearance are what a simulation of this robot gives its',
        'plant: laid over a scenario alone, this file makes the simulator the identified',
        'robot.']
    values = {'model.source': f'identified on {today} from {sources}', **realized}
    values = {k: (float(v) if isinstance(v, float) and math.isfinite(v) else v)
              for k, v in values.items()}
    path.write_text(ident.model_file_text(values, comments), encoding='utf-8')


def identify_chunk(target: dict, excitation: dict, draws: int, spread: float, seed: int,
                   max_excursion: float, first: int, last: int) -> list:
    """Run draws first..last-1 of an identification study on a worker."""
    return study.run_study(build_scenario(target), build_scenario(excitation), draws, spread,
                           seed, max_excursion, runs=range(first, last))


def cmd_identify_study(args) -> int:
    if args.draws < 1:
        raise ident.IdentificationError(f'--draws must be >= 1, got {args.draws}')
    if not 0.0 <= args.spread < 100.0:
        raise ident.IdentificationError(f'--spread must be within 0-100 %, got {args.spread}')
    target = scenario_from_args(args)
    excitation = load_scenario(args.excitation, overrides(args.set), profile=args.profile)
    spec = {'command': 'identify-study', 'target': target.params,
            'excitation': excitation.params, 'draws': args.draws, 'spread': args.spread,
            'seed': args.seed, 'max_excursion': args.max_excursion}
    chunks = [(f'draws-{a}-{b}', (target.params, excitation.params, args.draws,
                                  args.spread / 100.0, args.seed, args.max_excursion, a, b))
              for a, b in chunk_bounds(args.draws, 1)]   # a draw is seconds of work
    with engine_from_args(args, spec) as engine:
        parts = engine.map(identify_chunk, chunks, Progress('identify-study draws'))
    entries = [entry for part in parts for entry in part]
    result = study.summary(entries)
    if args.json:
        print(json.dumps({'summary': result, 'draws': entries}, indent=2))
        return 0
    print(f'{args.draws} robots within ±{args.spread:g} % of the nominal model (masses, '
          f'lengths, centres of mass, hip torque gain; friction 0.5-1.5 x the class values), '
          f'each identified from its own {excitation.name} run under profile '
          f'{args.profile or "none"} and validated on a second, then {target.name}:')
    print(f"  {'draw':>4} {'base err':>9} {'friction':>9} {'gain':>7} {'valid.':>7}   "
          f"max |θ1 - θ10| nominal -> identified model")
    for e in entries:
        if 'error' in e:
            print(f"  {e['draw']:4d}  identification refused: {e['error']}")
            continue
        n_out, i_out = e['nominal'], e['identified']

        def show(outcome):
            return (f"{outcome['max_excursion_deg']:6.2f}°" if outcome['upright']
                    else '  fell ')
        print(f"  {e['draw']:4d} {100 * e['base_worst_error']:8.2f}% "
              f"{100 * e['friction_worst_error']:8.2f}% {100 * e['gain_worst_error']:6.2f}% "
              f"{100 * max(e['validation_relative']):6.1f}%   {show(n_out)} -> {show(i_out)}")
    print(f"kept within {args.max_excursion:g}°: nominal model {result['nominal_within']}"
          f"/{result['draws']}, identified model {result['identified_within']}/"
          f"{result['identified_runs']}")
    if result['identified_runs']:
        print(f"worst identification error: base parameters "
              f"{100 * result['base_worst_error']:.2f} %, friction "
              f"{100 * result['friction_worst_error']:.2f} %, torque gain "
              f"{100 * result['gain_worst_error']:.2f} % (base: each nonzero one against "
              f"the true plant's; validation: the worse joint's RMS torque prediction error)")
    return 0 if result['identified_within'] == result['draws'] else 1


def register(sub) -> None:
    text = ('identify the robot\'s base parameters, joint friction and torque gains from '
            'excitation logs, validate them on a log not fitted, write a model file')
    p = sub.add_parser('identify', help=text, description=text + '. The logs: runs of the '
                       'excitation scenario (offline, over the graph or on the robot); the '
                       'nominal model is the one their run used.')
    p.add_argument('logs', nargs='+', metavar='LOG', help='MCAP logs of excitation runs')
    p.add_argument('--validate', action='append', metavar='LOG',
                   help='a log not fitted, to validate on (repeatable; default: the last '
                        'LOG if several, else the last quarter of the one)')
    p.add_argument('-o', '--output', metavar='MODEL.yaml',
                   help='write the identified model as a ROS 2 parameter file')
    p.add_argument('--cutoff', type=float, default=ident.Settings.cutoff_hz, metavar='HZ',
                   help='the zero-phase filter of the regression (default %(default)s Hz)')
    p.add_argument('--json', action='store_true', help='print the result as JSON')
    p.set_defaults(func=cmd_identify)
    text = ('what identification buys: robots drawn around the nominal model, each '
            'identified from its own simulated excitation, then balanced with the nominal '
            'and with the identified model')
    p = sub.add_parser('identify-study', help=text, description=text + '. Exit 1 if a draw '
                       'with the identified model ends beyond --max-excursion.')
    add_scenario_arguments(p)
    p.add_argument('--excitation', default='excitation', metavar='SCENARIO',
                   help='the excitation scenario, run with the same profile and --set '
                        '(default %(default)s)')
    p.add_argument('--draws', type=int, default=20, help='robots drawn (default 20)')
    p.add_argument('--spread', type=float, default=10.0, metavar='PERCENT',
                   help='each mass, length, centre of mass and the hip gain within ± this '
                        '(default 10)')
    p.add_argument('--seed', type=int, default=0, help='seed of the draws (default 0)')
    p.add_argument('--max-excursion', type=float, default=12.0, metavar='DEG',
                   help='a balance succeeds if upright within this |θ1 - θ10| (default 12)')
    add_engine_arguments(p)
    p.add_argument('--json', action='store_true', help='print every draw as JSON')
    p.set_defaults(func=cmd_identify_study)
