"""`tune`: a robust search of a balancer's gains over drawn robots (Optuna, study engine)."""
from __future__ import annotations

import datetime
import json
import sys
from pathlib import Path

import numpy as np

from ...core.control import gain_search as gs
from ...core.ident.identification import model_file_text
from ...core.sim import loop_analysis as la
from ...core.sim import montecarlo as mc
from ...core.sim.parameters import ConfigError
from ...core.sim.scenario import ScenarioError
from ..engine import add_engine_arguments, engine_from_args
from .common import add_scenario_arguments, check_output, scenario_from_args
from .simulation import study_chunk, study_chunks


def _corner_fraction(vary: dict) -> float:
    """Return the ± of the corner plants: the larger of the mass and length variations."""
    fraction = max(vary.get('masses', 0.0), vary.get('lengths', 0.0))
    if fraction <= 0:
        raise ConfigError('tune needs --vary masses=X% and/or --vary lengths=X%: the robots '
                          'it is robust to')
    return fraction


class Evaluation:
    """Score candidates of one search: the corners' stability, then a Monte-Carlo study."""

    def __init__(self, engine, scenario, mode: str, vary: dict, fraction: float,
                 max_excursion: float):
        self.engine, self.scenario, self.mode = engine, scenario, mode
        self.vary, self.fraction, self.max_excursion = vary, fraction, max_excursion
        self.space = gs.SEARCH_SPACES[mode]

    def __call__(self, values: dict, draws: int, seed: int) -> dict:
        """Evaluate gains {name: value} over `draws` robots of `seed`: a JSON-able dict."""
        out: dict = {'gains': dict(values), 'draws': draws, 'seed': seed}
        try:
            candidate = self.scenario.with_overrides(
                gs.overrides(self.space, values, self.scenario.params))
        except (ScenarioError, ConfigError, np.linalg.LinAlgError) as exc:
            return dict(out, refused=str(exc), constraint=1e6, score=-1.0)
        nominal = la.loop_poles(candidate, mode=self.mode)[0]
        corners = la.loop_poles(candidate, la.mismatch_plants(candidate, self.fraction, 0),
                                mode=self.mode)
        stable = int(sum(c.stable for c in corners))
        out.update(nominal_stable=bool(nominal.stable), corners=len(corners),
                   corners_stable=stable, slowest_pole=float(nominal.slowest.real),
                   constraint=float((0 if nominal.stable else 1000) + len(corners) - stable))
        if not nominal.stable:   # no study of a loop that is unstable as designed
            return dict(out, score=-1.0)
        parts = self.engine.map(study_chunk, study_chunks(candidate, draws, seed, self.vary,
                                                          self.mode))
        metrics = [m for part in parts for m in part]
        summary = mc.summarize(metrics, self.max_excursion)
        kept = [bool(m['upright'] and m['max_passive_excursion_deg'] <= self.max_excursion)
                for m in metrics]
        return dict(out, summary=summary, score=gs.score(summary), kept=kept)


def allowed(result: dict, today: dict) -> float:
    """
    Return a candidate's constraint for the optimizer (<= 0: allowed).

    Stable at the nominal robot and at every corner where that is reachable; where today's
    gains leave corners unstable (the prototype's ADRC at ±5 %: 11 of 64), at least as many
    stable corners as today's. Ranking by the fewest unstable corners instead chose gains
    that kept more corners and fewer drawn robots within 12° than today's.
    """
    return result['constraint'] - max(0.0, min(today['constraint'], 999.0))


def best_trial(results: list) -> tuple:
    """Return the best allowed candidate by score: (index, whether every corner is stable)."""
    allowed_ones = [i for i, r in enumerate(results) if allowed(r, results[0]) <= 0]
    if not allowed_ones:   # today's loop unstable as designed, and every candidate's too
        allowed_ones = [min(range(len(results)), key=lambda i: results[i]['constraint'])]
    best = max(allowed_ones, key=lambda i: results[i]['score'])
    return best, results[best]['constraint'] <= 0


def _row(label: str, result: dict) -> str:
    s = result.get('summary')
    if s is None:
        return f"  {label:<16} {'-':>9} {'-':>11} {'-':>11}   {result.get('corners_stable', 0)}" \
               f"/{result.get('corners', 0)}"
    tip = s['tip_error_rms_mm']['median']
    tip_text = '-' if tip is None else f'{tip:.2f} mm'
    return (f"  {label:<16} {100 * s['upright_rate']:8.1f}% {100 * s['success_rate']:10.1f}% "
            f"{tip_text:>11}   {result['corners_stable']}/{result['corners']}")


def cmd_tune(args) -> int:
    import optuna
    if args.trials < 1 or args.draws < 1 or args.validation_draws < 1:
        raise ConfigError('--trials, --draws and --validation-draws must be >= 1')
    if args.validation_seed == args.seed:
        raise ConfigError('--validation-seed must differ from --seed: the validation is on '
                          'robots the search never saw')
    output = check_output(args.output) if args.output else None
    vary = dict(mc.parse_variation(v) for v in args.vary or [])
    fraction = _corner_fraction(vary)
    scenario = scenario_from_args(args, {'controller.mode': args.mode})
    space = gs.SEARCH_SPACES[args.mode]
    today = gs.current_values(space, scenario.params)
    spec = {'command': 'tune', 'parameters': scenario.params, 'vary': vary,
            'seed': args.seed, 'draws': args.draws}
    print(f'tune {scenario.name} ({scenario.params["scenario.profile"] or "no profile"}), '
          f'{args.mode}: {args.trials} trials of {args.draws} robots (seed {args.seed}, '
          f'{", ".join(args.vary)}), corners at ±{100 * fraction:g} %', flush=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # the constraint: `allowed` (unstable corners against today's, an unstable nominal loop)
    sampler = optuna.samplers.TPESampler(seed=args.seed)
    study = optuna.create_study(direction='maximize', sampler=sampler)
    study.enqueue_trial(today)   # trial 0: today's gains, so the search starts from them
    results: list = []
    with engine_from_args(args, spec) as engine:
        evaluate = Evaluation(engine, scenario, args.mode, vary, fraction, args.max_excursion)
        for k in range(args.trials):
            trial = study.ask()
            values = {g.name: trial.suggest_float(g.name, g.low, g.high, log=g.log)
                      for g in space}
            result = evaluate(values, args.draws, args.seed)
            results.append(result)
            trial.set_constraint('unstable_loops', allowed(result, results[0]))
            study.tell(trial, result['score'])
            best, _ = best_trial(results)
            print(f'  trial {k + 1}/{args.trials}: score {result["score"]:+.4f}, corners '
                  f'stable {result.get("corners_stable", 0)}/{result.get("corners", 0)}; best '
                  f'so far trial {best + 1} ({results[best]["score"]:+.4f})',
                  file=sys.stderr, flush=True)
        best, feasible = best_trial(results)
        tuned = results[best]['gains']
        check = {'today': evaluate(today, args.validation_draws, args.validation_seed),
                 'tuned': evaluate(tuned, args.validation_draws, args.validation_seed)}
    better, why = gs.verdict(check['today'], check['tuned'])
    within = f"within {args.max_excursion:g}°"
    lines = [f'validation on {args.validation_draws} robots of seed {args.validation_seed} '
             f'(never seen by the search), {", ".join(args.vary)}:',
             f"  {'gains':<16} {'upright':>9} {within:>11} {'median tip':>11}   corners stable",
             _row("today's", check['today']), _row(f'tuned (trial {best + 1})', check['tuned'])]
    if not feasible:
        lines.append(f'  no allowed trial kept the loop stable at every corner of '
                     f'±{100 * fraction:g} %: the best with at least as many stable corners '
                     'as today\'s gains is shown')
    lines.append('  the tuned gains are ' + ('better' if better else 'not better') +
                 f' on the validation seed: {why}' + ('' if better else "; keep today's"))
    print('\n'.join(lines))
    print('gains: ' + ', '.join(f'{name} {today[name]:.6g} -> {tuned[name]:.6g}'
                                for name in today))
    if output:
        _write_overlay(output, args, scenario, space, tuned, results, check, lines, best)
        print(f'  overlay: {output} (lay it over the profile: --profile '
              f'{args.profile + "," if args.profile else ""}{output})\n'
              f'  trials:  {output.with_suffix(".trials.json")}')
    return 0


def _write_overlay(output: Path, args, scenario, space, tuned: dict, results: list,
                   check: dict, lines: list, best: int) -> None:
    today = datetime.date.today().isoformat()
    values = gs.overrides(space, tuned, scenario.params)
    comments = ([f'gains of {args.mode} by `fwfr-takeoff tune {scenario.name}` on {today}: '
                 f'profile {args.profile or "none"}, {", ".join(args.vary)}, '
                 f'{args.trials} trials of {args.draws} robots, search seed {args.seed}; '
                 f'trial {best + 1} scored {results[best]["score"]:+.4f}']
                + [line.strip() for line in lines])
    output.write_text(model_file_text(values, comments), encoding='utf-8')
    output.with_suffix('.trials.json').write_text(json.dumps(
        {'scenario': scenario.name, 'profile': args.profile, 'mode': args.mode,
         'vary': args.vary, 'seed': args.seed, 'validation_seed': args.validation_seed,
         'trials': results, 'best': best, 'validation': check}, indent=1))


def register(sub) -> None:
    text = ('search a balancer\'s gains for the largest share of drawn robots kept within '
            'the excursion bound, the loop stable at the nominal robot and at the corners')
    p = sub.add_parser('tune', help=text, description=text + ' (Optuna\'s TPE; each trial '
                       'is a Monte-Carlo study on the study engine). Trial 1 is today\'s gains; '
                       'the best is validated on a seed the search never saw.')
    add_scenario_arguments(p)
    p.add_argument('--mode', choices=sorted(gs.SEARCH_SPACES), required=True,
                   help='the balancer whose gains are searched')
    p.add_argument('--vary', action='append', metavar='KEY=VALUE', required=True,
                   help='the drawn robots, as montecarlo\'s --vary (masses=10%%, '
                        'lengths=10%%, offset_deg=2; repeatable)')
    p.add_argument('--trials', type=int, default=40, help='candidates tried (default 40)')
    p.add_argument('--draws', type=int, default=200, help='robots per trial (default 200)')
    p.add_argument('--seed', type=int, default=0, help='seed of the search and its robots '
                   '(default 0)')
    p.add_argument('--validation-seed', type=int, default=1000,
                   help='seed of the validation\'s robots (default 1000)')
    p.add_argument('--validation-draws', type=int, default=500,
                   help='robots of the validation (default 500)')
    p.add_argument('--max-excursion', type=float, default=12.0, metavar='DEG',
                   help='a robot is kept if upright with |θ1 - θ10| <= this (default 12)')
    add_engine_arguments(p)
    p.add_argument('-o', '--output', metavar='GAINS.yaml',
                   help='write the tuned gains as a profile overlay (and GAINS.trials.json)')
    p.set_defaults(func=cmd_tune)
