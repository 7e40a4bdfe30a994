"""Offline commands: simulate, compare, montecarlo, and the listings of what exists."""
from __future__ import annotations

import hashlib
import json
import sys

from ...core import contract as ifc
from ...core.control.balancers import MODES
from ...core.logs.runlog import write_simulation
from ...core.sim import montecarlo as mc
from ...core.sim.parameters import REQUIRED, SPECS, ConfigError
from ...core.sim.scenario import (available_profiles, available_scenarios, build_scenario,
                                  load_scenario)
from ...core.sim.simulator import simulate
from ..engine import add_engine_arguments, chunk_bounds, engine_from_args, runs_per_chunk
from ..summary import format_comparison, format_metrics, format_study
from .common import (Progress, add_scenario_arguments, check_folder_of, check_output,
                     output_folder, scenario_from_args)

COMPARE_METRIC = 'tip_error_rms_mm'


def parse_modes(text: str) -> list:
    modes = [m.strip() for m in text.split(',') if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        raise ConfigError(f"--modes takes a comma-separated list of {', '.join(MODES)}, "
                          f"got '{text}'")
    return modes


def cmd_simulate(args) -> int:
    scenario = scenario_from_args(args, {'controller.mode': args.mode} if args.mode else None)
    output = check_output(args.output) if args.output else None
    result = simulate(scenario)
    metrics = result.metrics()
    if output:
        write_simulation(output, result)
    if args.json:
        print(json.dumps(metrics, indent=2))
    else:
        profile = scenario.params['scenario.profile']
        print(f'offline simulation of {scenario.name}'
              + (f' with profile {profile}' if profile else ''))
        print(format_metrics(metrics, ifc.joint_names(scenario.model.n)))
        if output:
            print(f'  log: {output}')
    return 0 if metrics['upright'] else 1


def cmd_compare(args) -> int:
    modes = parse_modes(args.modes)
    if args.seeds < 1:
        raise ConfigError(f'--seeds must be >= 1, got {args.seeds}')
    out_dir = output_folder(args.output) if args.output else None
    spreads, paths = {}, []
    for mode in modes:
        scenario = scenario_from_args(args, {'controller.mode': mode})
        results, spreads[mode] = mc.over_noise_seeds(scenario, args.seeds)
        first = results[0]
        print(f"--- {mode} (noise seed {scenario.params['sensors.seed']} of {args.seeds})")
        print(format_metrics(first.metrics(), ifc.joint_names(scenario.model.n)))
        if out_dir:
            paths.append(out_dir / f'{scenario.name}_{mode}.mcap')
            write_simulation(paths[-1], first)
            print(f'  log: {paths[-1]}')
    if out_dir:
        from ..plots import plot_comparison
        print(f"  plot: {plot_comparison(paths, out_dir / f'{scenario.name}_fig4.png')}")
    seed = scenario.params['sensors.seed']
    print(f'comparison over {args.seeds} noise seed{"s" if args.seeds > 1 else ""} '
          f'(sensors.seed {seed}..{seed + args.seeds - 1}): the median [min .. max] of the runs '
          'that stayed upright, and the falls as a count')
    for metric, unit in ((COMPARE_METRIC, 'mm'), ('tip_error_operating_point_rms_mm', 'mm'),
                         ('leg_error_rms_deg', 'deg'), ('max_passive_excursion_deg', 'deg')):
        print(format_comparison(spreads, metric, unit))
    print(f'  ({COMPARE_METRIC}: distance of the tip from where it would be at the desired '
          'posture, the hip at q* and the leg at rest under it (θ1 = θ10, θ2 balancing the '
          'plant for that hip posture, solved on the nonlinear chain); '
          'tip_error_operating_point_rms_mm: the same from (θ10, θ20, q*), where the leg is '
          'not at rest once the hip has moved; the paper\'s objective is the tip trajectory)')
    if args.json:
        print(json.dumps({'scenario': scenario.name, 'seeds': args.seeds, 'first_seed': seed,
                          'modes': spreads}, indent=2))
    return 0


def study_chunk(params: dict, runs: int, seed: int, vary: dict, first: int, last: int) -> list:
    """Run runs first..last-1 of a study on a worker (the study is rebuilt from its seed)."""
    study = mc.MonteCarloStudy(build_scenario(params), runs, seed, vary)
    return mc.run_study(study, None, range(first, last))


def study_chunks(scenario, runs: int, seed: int, vary: dict, mode: str) -> list:
    """Return a Monte-Carlo study of one mode as the engine's chunks: [(key, args)]."""
    params = dict(scenario.params, **{'controller.mode': mode})
    samples = int(round(params['timing.duration'] / scenario.sample_period)) + 1
    # the key names the whole study (a resumed search's candidates differ in their gains)
    study = hashlib.sha1(json.dumps([params, runs, seed, vary], sort_keys=True).encode())
    return [(f'{mode}-{study.hexdigest()[:12]}-{a}-{b}', (params, runs, seed, vary, a, b))
            for a, b in chunk_bounds(runs, runs_per_chunk(samples))]


def cmd_montecarlo(args) -> int:
    from ...core.sim.parameters import parse_override
    values = dict(parse_override(p) for p in args.set or [])
    vary = dict(mc.parse_variation(v) for v in args.vary or [])
    scenario = load_scenario(args.scenario, values, profile=args.profile)
    modes = parse_modes(args.modes) if args.modes else [scenario.params['controller.mode']]
    study = mc.MonteCarloStudy(scenario, args.runs, args.seed, vary)
    out_dir = output_folder(args.output) if args.output else None
    page = check_folder_of(args.html) if args.html else None   # before the work
    spec = {'command': 'montecarlo', 'parameters': scenario.params, 'runs': args.runs,
            'seed': args.seed, 'vary': vary}
    summaries, per_mode = {}, {}
    with engine_from_args(args, spec) as engine:
        for mode in modes:
            parts = engine.map(study_chunk, study_chunks(scenario, args.runs, args.seed, vary,
                                                         mode),
                               Progress(f'{mode:<5} chunks'))
            per_mode[mode] = [metrics for part in parts for metrics in part]
            summaries[mode] = mc.summarize(per_mode[mode], args.max_excursion)
    report = {'scenario': scenario.name, 'profile': scenario.params['scenario.profile'],
              'runs': args.runs, 'seed': args.seed,
              'vary': {k: (f'{100 * v:g}%' if k in mc.PERCENT else v) for k, v in vary.items()},
              'modes': summaries}
    if out_dir:
        (out_dir / 'montecarlo.json').write_text(json.dumps(
            {**report, 'per_run': per_mode, 'uncertainty': study.uncertainty().tolist()},
            indent=1))
        from ..plots import plot_study
        for path in plot_study(per_mode, study.uncertainty(), args.max_excursion, out_dir,
                               scenario.name):
            print(f'  plot: {path}', file=sys.stderr if args.json else sys.stdout, flush=True)
    if page is not None:
        from ..page import study_page
        page.write_text(study_page(report, per_mode, study, args.max_excursion),
                        encoding='utf-8')
        print(f'  page: {page}', file=sys.stderr if args.json else sys.stdout, flush=True)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_study(report))
        if out_dir:
            print(f'  runs: {out_dir / "montecarlo.json"} (run r alone: '
                  '`fwfr-takeoff simulate` with the overrides MonteCarloStudy.run_overrides(r))')
    return 0


def cmd_scenarios(args) -> int:
    for name in available_scenarios():
        scenario = load_scenario(name)
        print(f"{name:<18} {scenario.params['scenario.description']}")
    return 0


def cmd_profiles(args) -> int:
    from ...core.sim.parameters import read_parameter_file
    from ...core.sim.scenario import profile_path
    for name in available_profiles():
        values = read_parameter_file(profile_path(name))
        print(f'{name:<18} ' + ', '.join(f'{k}={json.dumps(v)}' for k, v in values.items()))
    return 0


def cmd_parameters(args) -> int:
    for spec in SPECS:
        default = ('required' if spec.default is REQUIRED
                   else json.dumps(spec.default, ensure_ascii=False))
        print(f'{spec.name:<36} {spec.kind.__name__:<5} {default:<12} {spec.description}')
    return 0


def register(sub) -> None:
    def command(name, text, func):
        p = sub.add_parser(name, help=text, description=text)
        p.set_defaults(func=func)
        return p

    p = command('simulate', 'run a scenario offline and print its summary', cmd_simulate)
    add_scenario_arguments(p)
    p.add_argument('--mode', choices=MODES, help='leg controller (default: the scenario\'s)')
    p.add_argument('-o', '--output', metavar='FILE.mcap', help='write the run as an MCAP log')
    p.add_argument('--json', action='store_true', help='print the metrics as JSON')
    p = command('compare', 'run a scenario with several leg controllers and compare their '
                'tracking errors', cmd_compare)
    add_scenario_arguments(p)
    p.add_argument('--modes', default='none,lqr,adrc', help='comma-separated modes')
    p.add_argument('--seeds', type=int, default=6, metavar='N',
                   help='noise seeds per mode (sensors.seed and the next N-1; default 6): the '
                        'figures are the median and range over them, falls a count')
    p.add_argument('-o', '--output', metavar='DIR',
                   help='write one MCAP log per mode here (its first seed)')
    p.add_argument('--json', action='store_true', help='also print the spreads as JSON')
    p = command('montecarlo', 'many runs with varied plant, start and noise: success rates, '
                'errors and torques per controller, with plots', cmd_montecarlo)
    add_scenario_arguments(p)
    p.add_argument('--runs', type=int, default=100, help='number of runs (default 100)')
    p.add_argument('--seed', type=int, default=0, help='seed of every draw (default 0)')
    p.add_argument('--vary', action='append', metavar='KEY=VALUE',
                   help='vary: ' + '; '.join(f'{k} ({v})' for k, v in mc.VARIATIONS.items())
                   .replace('%', '%%')
                   + ', e.g. --vary masses=10%% --vary offset_deg=2 (repeatable)')
    p.add_argument('--modes', help='comma-separated leg controllers (default: the scenario\'s)')
    p.add_argument('--max-excursion', type=float, default=12.0, metavar='DEG',
                   help='a run succeeds if upright with |θ1 - θ10| <= this (default 12)')
    add_engine_arguments(p)
    p.add_argument('-o', '--output', metavar='DIR', help='write montecarlo.json and PNG plots')
    p.add_argument('--html', metavar='PAGE.html',
                   help='write the study\'s page: one self-contained HTML file with the '
                        'summary, the distributions and each failed draw with its overrides')
    p.add_argument('--json', action='store_true', help='print the summary as JSON')
    command('scenarios', 'list the scenarios', cmd_scenarios)
    command('profiles', 'list the robot profiles and what they set', cmd_profiles)
    command('parameters', 'list every parameter with its default', cmd_parameters)
