"""`analyze`: the operating point, the linearization, the gains and the closed-loop poles."""
from __future__ import annotations

import json

import numpy as np

from ...core.control.analysis import closed_loop_poles
from ...core.control.balancers import MODES
from ...core.control.momentum import MomentumObserver
from ...core.control.observer import controller_gains, observer_gains
from ...core.sim import loop_analysis as la
from ...core.sim.parameters import ConfigError
from ...core.sim.probe import PROBE_OFFSET_DEG, PROBE_S, PROBE_SEEDS, probe
from ...core.sim.scenario import operating_point_report
from ..summary import format_loop_poles, format_poles
from .common import add_scenario_arguments, scenario_from_args

LEG_ONLY_MODES = ('adrc', 'lqr', 'none')


def parse_fraction(text: str) -> float:
    """'5%' or '0.05' -> 0.05 (ConfigError for anything else)."""
    try:
        value = float(text[:-1]) / 100 if text.endswith('%') else float(text)
    except ValueError:
        raise ConfigError(f"--mismatch takes a percentage such as 5%, got '{text}'") from None
    if not (0 <= value < 1) or not np.isfinite(value):
        raise ConfigError(f'--mismatch must be in [0%, 100%), got {text}')
    return value


def _print_operating_point(scenario) -> None:
    lin = scenario.linearization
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


def _print_gains(scenario, h) -> None:
    p = scenario.params
    zeta_o, omega_o, t_o = scenario.observer_params
    print('gains')
    observer = scenario.make_observer()
    if isinstance(observer, MomentumObserver):
        flat = observer.flat
        print(f'  momentum observer (y = {np.round(flat.row, 7).tolist()} · qδ, ÿ = -G1(q) '
              f'measured; y⁽⁴⁾ = {flat.c_y:+.6g} y {flat.c_s:+.6g} ÿ + '
              f'{np.round(flat.c_r, 6).tolist()} · r + Γ2δ/K0 + w): steady Kalman gain on '
              f'(y, ÿ) of (y, y\', y\'\', y⁽³⁾, w, b) = {np.round(observer.gain, 4).tolist()}')
    else:
        print(f'  observer (ζo={zeta_o}, ωo={omega_o}, To={t_o}): l4..l0 = '
              f'{observer_gains(zeta_o, omega_o, t_o).tolist()}')
    print(f"  ADRC (ζc={p['controller.zeta']}, ωc={p['controller.omega']}, flat output "
          f"{p['flat_output.kind']}): γ3..γ0 = "
          f"{controller_gains(p['controller.zeta'], p['controller.omega']).tolist()}")
    lqr = scenario.make_controller('lqr').balancer
    design = 'controller.lqr_gain' if p['controller.lqr_gain'] else \
        f"Q={p['controller.lqr_q']}·I, Qι={p['controller.lqr_qi']}, R={p['controller.lqr_r']}"
    print(f"  LQR ({design}), state (θ1δ, θ2δ, θ̇1, θ̇2[, ι]): at h={h} s "
          f"K = {np.round(np.append(lqr.gain, lqr.integral_gain), 4).tolist()}, continuous "
          f"(paper's design of lqr_q, lqr_r, no ι) K = "
          f"{np.round(lqr.continuous_gain, 4).tolist()}")
    lqg = scenario.make_controller('lqg').balancer
    source = 'controller.lqg_gain' if p['controller.lqg_gain'] else \
        f"LQR of Q = diag{tuple(p['controller.lqg_weights'])}, R = {p['controller.lqg_r']}"
    print(f"  LQG ({source}, delay {p['controller.delay_samples']} samples): K = "
          f"{np.round(np.append(lqg.gain, lqg.integral_gain), 4).tolist()}, Kalman gain "
          f"(θ1, θ2 measured) = {np.round(lqg.kalman_gain, 4).tolist()}")


def _probe_dict(found, poles) -> dict:
    return dict(found.as_dict(), verdict=found.verdict(poles.stable))


def cmd_analyze(args) -> int:
    scenario = scenario_from_args(args)
    h = scenario.sample_period
    mode = scenario.params['controller.mode']
    mismatch = parse_fraction(args.mismatch) if args.mismatch else None
    whole = {m: la.loop_poles(scenario, mode=m)[0] for m in MODES}
    # does each linear verdict survive the hardware's nonlinearities (core/sim/probe.py)?
    probes = {} if args.no_probe else {m: probe(scenario, m) for m in MODES}
    path = la.along_path(scenario, mode)
    path_worst_posture, path_worst = max(path, key=lambda item: item[1].slowest.real)
    result = la.summary(whole[mode])
    result.update({'scenario': scenario.name, 'mode': mode,
                   'profile': scenario.params['scenario.profile'],
                   'modes': {m: dict(la.summary(r), **({'probe': _probe_dict(probes[m], r)}
                                                       if m in probes else {}))
                             for m, r in whole.items()},
                   'path_stable': all(poles.stable for _, poles in path),
                   'path_worst_slowest_pole_real': path_worst.slowest.real,
                   'path_worst_slowest_pole_imag': abs(path_worst.slowest.imag),
                   'path_worst_posture_deg': np.degrees(path_worst_posture).tolist()})
    worst = None
    if mismatch is not None:
        plants = la.mismatch_plants(scenario, mismatch, args.draws, args.seed)
        variations = la.loop_poles(scenario, plants, mode=mode)
        worst = variations[la.worst(variations)]
        index = la.worst(variations)
        result.update({f'worst_{k}': v for k, v in la.summary(worst).items() if k != 'poles'})
        result.update({'mismatch': mismatch, 'variations': len(variations),
                       'stable_variations': int(sum(v.stable for v in variations)),
                       'worst_plant': {'masses': np.atleast_2d(plants.masses)[index].tolist(),
                                       'lengths': np.atleast_2d(plants.lengths)[index].tolist()}})
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print_operating_point(scenario)
        _print_gains(scenario, h)
        print('the paper\'s view: the leg alone, links 3..n held still, no delays')
        for leg_mode in LEG_ONLY_MODES:
            balancer = scenario.make_controller(leg_mode).balancer
            if leg_mode == 'adrc' and balancer.flat is not None:
                print('  adrc on the momentum flat output: its observer takes the hip as an '
                      'input, so the leg-alone view does not apply (see the loop that runs)')
                continue
            for period in (0.0, h):
                print(format_poles(closed_loop_poles(scenario.linearization, balancer, period,
                                                     scenario.observer_params)))
        print('the loop that runs: whole chain, sensors, estimator, balancer, feedback '
              'linearization, actuation (delays, torque loop), sampled')
        for m, poles in whole.items():
            print(format_loop_poles(m, poles))
            if m in probes:
                print(f'        nonlinear probe: {probes[m].verdict(poles.stable)}')
        if probes:
            print(f'  (the probe: {PROBE_S:g} s from +{PROBE_OFFSET_DEG:g}° on θ1 at the '
                  f'operating point, the hip held, with the profile\'s noise, quantizers, delays, '
                  f'clearance and limits, {PROBE_SEEDS} noise seeds; the swing of θ1 over the '
                  'last second, the median; again without the clearance and Coulomb friction)')
        print(f"  along the reference ({len(path)} postures of links 3..n held): "
              f"{sum(p.stable for _, p in path)} stable; the worst, at "
              f"{np.round(np.degrees(path_worst_posture), 2).tolist()} deg:")
        print(format_loop_poles(mode, path_worst))
        if worst is not None:
            print(f"model error ±{100 * mismatch:g}% on every mass and length: "
                  f"{result['stable_variations']} of {result['variations']} plant variations "
                  f"stable; the worst:")
            print(format_loop_poles(mode, worst))
    linear_ok = result['stable'] and result['path_stable'] and (worst is None or worst.stable)
    nonlinear_ok = mode not in probes or probes[mode].holds
    if mode in probes:
        result['probe'] = _probe_dict(probes[mode], whole[mode])
    if not args.json:
        print(f"configured mode '{mode}': {'stable' if linear_ok else 'UNSTABLE'}"
              + (' along the reference' if linear_ok else '')
              + (f' and within ±{100 * mismatch:g}%' if worst is not None and linear_ok else '')
              + ('' if nonlinear_ok else
                 (' when linearized; NOT with the hardware' if linear_ok else '')
                 + f' (nonlinear probe: {probes[mode].verdict(whole[mode].stable)})'))
    return 0 if linear_ok and nonlinear_ok else 1


def register(sub) -> None:
    text = ('print the equilibrium, the linearization, the gains and the closed-loop poles of '
            'a scenario: of the leg alone (the paper\'s view) and of the whole loop that runs')
    p = sub.add_parser('analyze', help=text, description=text)
    add_scenario_arguments(p)
    p.add_argument('--mismatch', metavar='PCT',
                   help='also analyse plants with every mass and length within ±PCT of the '
                        'model (corners and random draws) and report the worst, e.g. 5%%')
    p.add_argument('--draws', type=int, default=50,
                   help='random plant draws with --mismatch, beside the corners (default 50)')
    p.add_argument('--seed', type=int, default=0, help='seed of the draws (default 0)')
    p.add_argument('--no-probe', action='store_true',
                   help='leave out the nonlinear probe of each loop (a few seconds: the '
                        'clearance, quantizers and limits the linear analysis cannot see)')
    p.add_argument('--json', action='store_true', help='print a JSON object')
    p.set_defaults(func=cmd_analyze)
