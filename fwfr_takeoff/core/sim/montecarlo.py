"""
Monte-Carlo study: many runs of a scenario with a varied plant, start and sensor noise.

Every run is a run of the batch simulator (`simulate_batch`), so run r of a study is the
same as `simulate` with that run's parameters (its plant, offset and noise seed; see
`MonteCarloStudy.run_overrides`). Draws come from one generator seeded with `seed`, in a
fixed order, so a study is reproducible and a run can be replayed alone.

Variations (`vary`, fractions for masses/lengths, degrees for offsets):
* masses, lengths: every mass / length of the true plant uniform within ±x of the model's;
* offset_deg: θ1 starts uniform within ±x deg of its equilibrium;
* the sensor noise seed of run r is seed + r.
"""
from __future__ import annotations

from typing import Optional

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..dynamics.model import ChainModel
from .metrics import run_metrics
from .scenario import Scenario, ScenarioError
from .simulator import simulate_batch

VARIATIONS = {
    'masses': 'every mass of the true plant uniform within ±x of the model (x in %)',
    'lengths': 'every link length of the true plant uniform within ±x of the model (x in %)',
    'offset_deg': 'θ1 starts uniform within ±x deg of the equilibrium',
}
PERCENT = ('masses', 'lengths')


def parse_variation(text: str):
    """'masses=10%' -> ('masses', 0.10); 'offset_deg=2' -> ('offset_deg', 2.0)."""
    key, sep, raw = text.partition('=')
    key = key.strip()
    if not sep:
        raise ScenarioError(f"--vary expects key=value, got '{text}'")
    if key not in VARIATIONS:
        import difflib
        close = difflib.get_close_matches(key, VARIATIONS, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ''
        raise ScenarioError(f"--vary: unknown key '{key}'{hint}; known: {', '.join(VARIATIONS)}")
    raw = raw.strip()
    percent = raw.endswith('%')
    try:
        value = float(raw.rstrip('%'))
    except ValueError:
        raise ScenarioError(f"--vary {key}: '{raw}' is not a number") from None
    if not math.isfinite(value) or value < 0:
        raise ScenarioError(f'--vary {key}: needs a finite value >= 0, got {raw}')
    if key in PERCENT:
        if value >= 100:
            raise ScenarioError(f'--vary {key}: {raw} would make a mass or length <= 0')
        return key, value / 100.0
    if percent:
        raise ScenarioError(f'--vary {key}: takes degrees, not a percentage')
    return key, value


@dataclass
class MonteCarloStudy:
    """The draws of a study: per run a plant, a start and a noise seed."""

    scenario: Scenario
    runs: int
    seed: int = 0
    vary: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.runs < 1:
            raise ScenarioError(f'--runs must be >= 1, got {self.runs}')
        model, n = self.scenario.model, self.scenario.model.n
        rng = np.random.default_rng(self.seed)
        self.mass_factor = 1.0 + rng.uniform(-1, 1, (self.runs, n)) * self.vary.get('masses', 0)
        self.length_factor = (1.0 + rng.uniform(-1, 1, (self.runs, n))
                              * self.vary.get('lengths', 0))
        self.offset = np.zeros((self.runs, n))
        self.offset[:, 0] = np.radians(rng.uniform(-1, 1, self.runs)
                                       * self.vary.get('offset_deg', 0))
        plant = self.scenario.plant_model
        self.masses = plant.masses * self.mass_factor
        self.lengths = plant.lengths * self.length_factor
        self.com_along = plant.com_along / plant.lengths * self.lengths
        self.seeds = [self.seed + r for r in range(self.runs)]
        self.model = model

    def plants(self, runs) -> ChainModel:
        p = self.scenario.plant_model   # its friction and torque gains stay as they are
        return replace(p, masses=self.masses[runs], lengths=self.lengths[runs],
                       com_along=self.com_along[runs],
                       com_across=np.tile(p.com_across, (len(runs), 1)),
                       inertia=np.tile(p.inertia, (len(runs), 1)))

    def uncertainty(self) -> np.ndarray:
        """Largest relative error of any mass or length, per run (fraction)."""
        return np.maximum(np.abs(self.mass_factor - 1).max(axis=1),
                          np.abs(self.length_factor - 1).max(axis=1))

    def run_overrides(self, r: int) -> dict:
        """Return the parameters that make `simulate` reproduce run r alone."""
        return {'plant.masses': self.masses[r].tolist(), 'plant.lengths': self.lengths[r].tolist(),
                'plant.com_along': self.com_along[r].tolist(),
                'initial.offset_deg': np.degrees(
                    self.scenario.initial_q - self.scenario.q0 + self.offset[r]).tolist(),
                'sensors.seed': self.seeds[r]}


def run_study(study: MonteCarloStudy, mode: Optional[str] = None, runs=None, chunk: int = 100,
              progress=None) -> list:
    """
    Metrics of the study's runs (dicts as `run_metrics`, plus 'run'), chunk runs at a time.

    runs: the run indices to simulate (default all); mode: the leg controller (default the
    scenario's). A run's result does not depend on which other runs share its batch.
    """
    scenario = study.scenario
    if mode is not None and mode != scenario.params['controller.mode']:
        scenario = scenario.with_overrides({'controller.mode': mode})
    indices = list(range(study.runs)) if runs is None else list(runs)
    out = []
    for start in range(0, len(indices), chunk):
        runs = indices[start:start + chunk]
        results = simulate_batch(scenario, len(runs), plant_model=study.plants(runs),
                                 initial_q=scenario.initial_q + study.offset[runs],
                                 seeds=[study.seeds[r] for r in runs])
        for r, result in zip(runs, results):
            metrics = run_metrics(scenario, result.record.arrays(), result.mode)
            metrics['run'] = r
            out.append(metrics)
        if progress is not None:
            progress(len(out), len(indices))
    return out


def summarize(metrics: list, max_excursion_deg: float) -> dict:
    """Rates and distributions of a study's runs."""
    def column(key, reduce=None):
        values = np.array([m[key] if reduce is None else reduce(m[key]) for m in metrics], float)
        return values
    upright = column('upright').astype(bool)
    excursion = column('max_passive_excursion_deg')
    within = upright & (excursion <= max_excursion_deg)
    saturated = column('saturation_time_s', lambda v: max(v)) > 0
    tracking = column('tracking_rms_deg', lambda v: max(v))
    tip = column('tip_error_rms_mm')
    peak_knee = column('peak_torque_Nm', lambda v: v[0])

    def stats(values, mask=None):
        values = values if mask is None else values[mask]
        if not values.size:
            return {'median': None, 'p95': None, 'max': None}
        return {'median': float(np.median(values)), 'p95': float(np.percentile(values, 95)),
                'max': float(values.max())}
    return {'runs': len(metrics), 'upright_rate': float(upright.mean()),
            'success_rate': float(within.mean()), 'saturated_rate': float(saturated.mean()),
            'max_excursion_deg': stats(excursion), 'tracking_rms_deg': stats(tracking, upright),
            'tip_error_rms_mm': stats(tip, upright), 'peak_knee_torque_Nm': stats(peak_knee),
            'success_threshold_deg': max_excursion_deg}


SPREAD_FIGURES = ('tip_error_rms_mm', 'tip_error_operating_point_rms_mm', 'leg_error_rms_deg',
                  'max_passive_excursion_deg')


def over_noise_seeds(scenario: Scenario, seeds: int, mode: Optional[str] = None) -> tuple:
    """
    Run the scenario once per sensor-noise seed: (results, spread of their figures).

    The seeds are sensors.seed, +1, ... (one batch: each run equals `simulate` with its
    seed). A noisy, quantized run is one draw: a comparison states the median and the range
    over several, and a fall as a count.
    """
    first = scenario.params['sensors.seed']
    results = simulate_batch(scenario, seeds, mode, seeds=[first + i for i in range(seeds)])
    return results, spread([result.metrics() for result in results])


def spread(metrics: list) -> dict:
    """
    Return the median, min and max of each SPREAD_FIGURES over the runs that stayed upright.

    {'runs': N, 'falls': k, figure: {'median', 'min', 'max'} or None if every run fell}.
    """
    upright = [m for m in metrics if m['upright']]
    out: dict = {'runs': len(metrics), 'falls': len(metrics) - len(upright)}
    for key in SPREAD_FIGURES:
        values = np.array([m[key] for m in upright], dtype=float)
        out[key] = None if not values.size else {
            'median': float(np.median(values)), 'min': float(values.min()),
            'max': float(values.max())}
    return out
