"""
What identification buys, measured on robots drawn around the nominal model.

Each is identified from its own simulated excitation and then balanced with the nominal and
the identified model. Per draw: every mass, link length and centre of mass (its place
along the link) of the true plant uniform within ±spread of the nominal model's, the hip's
torque gain within ±spread of 1, and joint friction uniform within 0.5-1.5 times
`FRICTION` (the 100:1 harmonic drive of the knee and the hip servo's gearbox: no datasheet
gives them at this scale, the values are a class assumption, stated in the docs). Two
excitation runs of that plant with the profile's sensors and actuators (two noise seeds):
the first is fitted, the second validates. Then the target scenario with the same plant,
once with the nominal model in the controllers and once with the identified one (and the
hip's identified gain and friction compensated by the feedback linearization). The
excitation runs are kept in memory as the /joint_states a log of them would hold (the
identify command reads the same from MCAP). The draws of a seed depend on their count.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
import numpy as np

from .. import contract as ifc
from ..sim.metrics import run_metrics
from ..sim.scenario import Scenario
from ..sim.simulator import simulate_batch
from . import identification as ident

# per actuated joint (knee, hip): viscous (N·m·s/rad) and Coulomb (N·m) friction
FRICTION = {'viscous': (1e-3, 2e-4), 'coulomb': (2e-3, 5e-4)}


def draw_plants(model, draws: int, spread: float, seed: int):
    """Return the true plants of the draws as one batched ChainModel (a chain per draw)."""
    rng = np.random.default_rng(seed)
    n = model.n

    def factor(count):
        return 1.0 + rng.uniform(-spread, spread, (draws, count))
    masses, lengths = model.masses * factor(n), model.lengths * factor(n)
    along = model.com_along / model.lengths * lengths * factor(n)
    friction_factor = rng.uniform(0.5, 1.5, (draws, 2 * (n - 1)))
    viscous = np.resize(FRICTION['viscous'], n - 1) * friction_factor[:, :n - 1]
    coulomb = np.resize(FRICTION['coulomb'], n - 1) * friction_factor[:, n - 1:]
    gain = np.column_stack((np.ones(draws), factor(n - 2)))
    return replace(model, masses=masses, lengths=lengths, com_along=along,
                   com_across=np.tile(model.com_across, (draws, 1)),
                   inertia=np.tile(model.inertia, (draws, 1)), torque_gain=gain,
                   viscous_friction=viscous, coulomb_friction=coulomb)


_PER_CHAIN = ('masses', 'lengths', 'com_along', 'com_across', 'inertia', 'torque_gain',
              'viscous_friction', 'coulomb_friction')


def one_plant(plants, r: int):
    """Return chain r of a batch of chains (`draw_plants`) as a chain of its own."""
    return replace(plants, **{key: getattr(plants, key)[r] for key in _PER_CHAIN})


def some_plants(plants, runs: list):
    """Return the chains `runs` of a batch of chains as a batch of their own."""
    return replace(plants, **{key: getattr(plants, key)[runs] for key in _PER_CHAIN})


def _excitation_logs(excitation: Scenario, plants, runs: list, seed: int) -> list:
    results = simulate_batch(excitation, len(runs), plant_model=plants,
                             seeds=[seed + r for r in runs])
    return [ident.ExcitationLog(
        Path(f'draw {r} (seed {seed + r})'), '', excitation.params,
        ifc.joint_names(excitation.model.n), result.record.stamps_ns,
        result.record.q_measured, result.record.effort_measured, excitation.sample_period)
        for r, result in zip(runs, results)]


def run_study(target: Scenario, excitation: Scenario, draws: int, spread: float,
              seed: int = 0, max_excursion_deg: float = 12.0, progress=None,
              runs=None) -> list:
    """
    Return one dict per draw: the identification's errors and both balances' outcomes.

    runs: the draws to run (default all): a draw's entry does not depend on which others
    run with it (the plants are drawn for all `draws` and each simulation of a batch is
    its own), so a study split into chunks gives the same entries. progress(done, total),
    if given, is called after each stage.
    """
    nominal = excitation.model
    runs = list(range(draws)) if runs is None else list(runs)
    plants = some_plants(draw_plants(nominal, draws, spread, seed), runs)
    total = 4 + len(runs)
    fitted = _excitation_logs(excitation, plants, runs, 1000 + seed)
    validating = _excitation_logs(excitation, plants, runs, 2000 + seed)
    if progress:
        progress(2, total)
    balanced_nominal = simulate_batch(target, len(runs), plant_model=plants,
                                      seeds=[seed + r for r in runs])
    if progress:
        progress(3, total)
    out = []
    for i, r in enumerate(runs):
        plant = one_plant(plants, i)
        entry: dict = {'draw': r}
        entry['nominal'] = _outcome(target, balanced_nominal[i], max_excursion_deg)
        try:
            result = ident.fit(nominal, [fitted[i]])
            realized = ident.realize(result, nominal)
        except ident.IdentificationError as exc:
            entry['error'] = str(exc)
            out.append(entry)
            continue
        truth = ident.true_parameters(plant, result.clearance)
        n = nominal.n
        base = n * n + 2 * n
        relevant = np.abs(truth[:base]) > 1e-3 * np.max(np.abs(truth[:base]))
        relative = np.abs(result.estimate - truth) / np.where(truth != 0, np.abs(truth), 1.0)
        entry['base_worst_error'] = float(np.max(relative[:base][relevant]))
        entry['friction_worst_error'] = float(np.max(relative[base:base + 2 * (n - 1)]))
        entry['gain_worst_error'] = float(np.max(relative[base + 2 * (n - 1):base + 3 * n - 4]))
        entry['condition'] = result.condition
        entry['clearance_deg'] = result.clearance_deg
        entry['validation_relative'] = ident.prediction_error(
            result, nominal, [validating[i]])[1].tolist()
        entry['validation_nominal_relative'] = ident.prediction_error(
            None, nominal, [validating[i]])[1].tolist()
        # what the controllers take from the file: the model and the hip's compensation
        model_values = {k: v for k, v in realized.items()
                        if k.startswith(('model.', 'controller.fl_'))}
        identified = target.with_overrides(model_values)
        balanced = simulate_batch(identified, 1, plant_model=plant, seeds=[seed + r])[0]
        entry['identified'] = _outcome(identified, balanced, max_excursion_deg)
        out.append(entry)
        if progress:
            progress(4 + i, total)
    if progress:
        progress(total, total)
    return out


def _outcome(scenario: Scenario, result, max_excursion_deg: float) -> dict:
    metrics = run_metrics(scenario, result.record.arrays(), result.mode)
    return {'upright': metrics['upright'],
            'max_excursion_deg': metrics['max_passive_excursion_deg'],
            'within': bool(metrics['upright']
                           and metrics['max_passive_excursion_deg'] <= max_excursion_deg),
            'tip_error_rms_mm': metrics['tip_error_rms_mm'],
            'tracking_rms_deg': metrics['tracking_rms_deg']}


def summary(entries: list) -> dict:
    """Return how many draws each model kept within the bound, and the identification's worst."""
    done = [e for e in entries if 'identified' in e]
    return {'draws': len(entries), 'identified_runs': len(done),
            'nominal_within': sum(e['nominal']['within'] for e in entries),
            'identified_within': sum(e['identified']['within'] for e in done),
            'base_worst_error': max((e['base_worst_error'] for e in done), default=None),
            'friction_worst_error': max((e['friction_worst_error'] for e in done),
                                        default=None),
            'gain_worst_error': max((e['gain_worst_error'] for e in done), default=None)}
