"""
What a robust gain search varies and how it scores a candidate (ROS-free, optimizer-free).

`fwfr-takeoff tune` asks an optimizer (Optuna) for candidates in SEARCH_SPACES[mode] and
scores each by a Monte-Carlo study of drawn robots (core/sim/montecarlo.py): the share of
draws kept upright within the excursion bound, ties broken by the median tip error. A
candidate counts only where the whole loop is stable at the nominal robot and at the
corners of the drawn variation (`loop_analysis.loop_poles` on `mismatch_plants`), the
linear model of what runs (sampling, delays, sensors, estimator, feedback linearization).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class Gain:
    """One searched parameter: its key, range and scale; element `index` of a list key."""

    key: str
    low: float
    high: float
    log: bool = False
    index: Optional[int] = None

    @property
    def name(self) -> str:
        return self.key if self.index is None else f'{self.key}[{self.index}]'


SEARCH_SPACES = {
    # ωc, ζc of the ADRC's poles; the momentum observer's random-walk settings (the
    # disturbance's and the knee bias's, N·m per √s); the hip's feedback-linearization pole
    'adrc': (Gain('controller.omega', 3.0, 12.0), Gain('controller.zeta', 0.6, 2.0),
             Gain('observer.disturbance_std', 0.3, 30.0, log=True),
             Gain('observer.bias_std', 1e-4, 1e-2, log=True),
             Gain('controller.fl_pole', 15.0, 60.0)),
    # the LQG's LQR weights on (θ1δ, θ2δ, θ̇1, θ̇2, ι) and on the knee torque
    'lqg': (Gain('controller.lqg_weights', 0.1, 100.0, log=True, index=0),
            Gain('controller.lqg_weights', 0.1, 100.0, log=True, index=1),
            Gain('controller.lqg_weights', 1e-3, 1.0, log=True, index=2),
            Gain('controller.lqg_weights', 1e-3, 1.0, log=True, index=3),
            Gain('controller.lqg_weights', 0.1, 1000.0, log=True, index=4),
            Gain('controller.lqg_r', 1.0, 1e4, log=True)),
}


def current_values(space, params: dict) -> dict:
    """Return the values a scenario's parameters give the searched gains: {name: value}."""
    return {g.name: float(params[g.key] if g.index is None else params[g.key][g.index])
            for g in space}


def overrides(space, values: dict, params: dict) -> dict:
    """Turn {gain name: value} into parameter overrides of a scenario with `params`."""
    out: dict = {}
    for gain in space:
        value = float(values[gain.name])
        if gain.index is None:
            out[gain.key] = value
        else:
            held = out.setdefault(gain.key, [float(v) for v in params[gain.key]])
            held[gain.index] = value
    return out


def score(summary: dict) -> float:
    """
    Score a Monte-Carlo summary: the share within the bound, less a tie-breaker.

    The share moves in steps of 1/runs (at least 1/10 000 for the studies here); the median
    tip error (mm) enters at 1e-7 per mm, so below 1000 mm it decides only between equal
    shares. A study where every draw fell scores its share, 0.
    """
    tip = summary['tip_error_rms_mm']['median']
    penalty = 0.0 if tip is None or not math.isfinite(tip) else min(tip, 999.0) * 1e-7
    return float(summary['success_rate']) - penalty


def verdict(today: dict, tuned: dict) -> tuple:
    """
    Say whether tuned gains beat today's on the same drawn robots: (better, why).

    today / tuned: evaluations of the same draws ('kept': per robot, kept within the bound;
    'summary': the study's; 'constraint': the unstable loops). Better: more robots kept, by
    more than the paired noise (those one keeps and the other does not, b against c: b - c
    > 1.96 √(b + c), a sign test at about 95 %), none fewer upright, and no more unstable
    loops.
    """
    if 'kept' not in tuned or 'kept' not in today:
        return False, 'the tuned loop is unstable as designed'
    gained = sum(t and not o for o, t in zip(today['kept'], tuned['kept']))
    lost = sum(o and not t for o, t in zip(today['kept'], tuned['kept']))
    upright = (tuned['summary']['upright_rate'], today['summary']['upright_rate'])
    said = f'{gained} robots kept that were not, {lost} lost'
    if upright[0] < upright[1]:
        return False, f'{said}, but fewer upright ({100 * upright[0]:.1f} % against ' \
                      f'{100 * upright[1]:.1f} %)'
    if tuned['constraint'] > today['constraint']:
        return False, f'{said}, but more unstable loops'
    if gained - lost <= 1.96 * math.sqrt(gained + lost):
        return False, f'{said}: within the paired noise (sign test, 95 %)'
    return True, f'{said}, beyond the paired noise (sign test, 95 %)'
