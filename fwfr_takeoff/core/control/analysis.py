"""
Linear closed-loop analysis of the leg: plant linearization + GPI observer + ADRC (or LQR).

The paper's view: links 3..n are held still (perfect feedback linearization of a constant
reference), so the leg's linearization (A, B) is the plant. Two views:

* continuous (sample_period = 0): the paper's design, ẋ = A x + B u, the continuous GPI
  observer and the ADRC law: one 9-state matrix (PAPER-NOTES.md);
* sampled (sample_period > 0): what the software runs: ZOH plant, the discrete current
  estimator of `GpiObserver`, the law evaluated at each sample. Eigenvalues z are reported
  with their continuous equivalents s = ln(z) / h.

Saturation and the coupling with links 3..n are not in this model: a stable verdict is
necessary, not sufficient; the nonlinear simulation tells the rest.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .balancers import AdrcBalancer, LqrBalancer, NoBalancer, _with_integral
from .linear import zoh_discretize
from ..dynamics.linearization import LegLinearization
from .observer import ORDER, GpiObserver, observer_gains


@dataclass(frozen=True)
class ClosedLoopPoles:
    """Closed-loop eigenvalues. poles: continuous-equivalent s (rad/s)."""

    mode: str
    sample_period: float
    poles: np.ndarray

    @property
    def slowest(self) -> complex:
        """Return the pole with the largest real part (it decides stability)."""
        return complex(self.poles[np.argmax(self.poles.real)])

    @property
    def stable(self) -> bool:
        return bool(np.all(self.poles.real < -1e-9))


def _adrc_feedback(balancer: AdrcBalancer) -> np.ndarray:
    g3, g2, g1, g0 = balancer.gains
    return balancer.k0 * -np.array([g0, g1, g2, g3, 1.0])


def _continuous_adrc(lin: LegLinearization, balancer: AdrcBalancer, zeta, omega, t_pole):
    l_vec = observer_gains(zeta, omega, t_pole)   # (l4, l3, l2, l1, l0) correct states 0..4
    a_o = np.eye(ORDER, k=1)
    a_o[3, 4] = 1.0
    b_o = np.zeros(ORDER)
    b_o[3] = 1.0 / lin.k0
    feedback = _adrc_feedback(balancer)
    c_y = lin.c[0]
    top = np.hstack((lin.a, lin.b @ feedback[None, :]))
    obs = np.hstack((np.outer(l_vec, c_y),
                     a_o - np.outer(l_vec, np.eye(ORDER)[0]) + np.outer(b_o, feedback)))
    return np.vstack((top, obs))


def _sampled_adrc(lin: LegLinearization, balancer: AdrcBalancer, observer: GpiObserver, h):
    ad, bd = zoh_discretize(lin.a, lin.b, h)
    feedback = _adrc_feedback(balancer)
    c_y = lin.c[0]
    correction = np.eye(ORDER) - np.outer(observer.gain, np.eye(ORDER)[0])
    predicted = observer.phi + np.outer(observer.gamma * observer.input_gain, feedback)
    top = np.hstack((ad, bd @ feedback[None, :]))
    innovation = np.outer(observer.gain, c_y @ bd) @ feedback[None, :]
    bottom = np.hstack((np.outer(observer.gain, c_y @ ad), correction @ predicted + innovation))
    return np.vstack((top, bottom))


def closed_loop_poles(lin: LegLinearization, balancer, sample_period: float,
                      observer_params=None) -> ClosedLoopPoles:
    """Closed-loop poles for a balancer; observer_params = (zeta, omega, t_pole) for ADRC."""
    h = float(sample_period)
    if isinstance(balancer, AdrcBalancer):
        zeta, omega, t_pole = observer_params
        if h == 0.0:
            poles = np.linalg.eigvals(_continuous_adrc(lin, balancer, zeta, omega, t_pole))
        else:
            observer = GpiObserver(h, 1.0 / lin.k0, zeta, omega, t_pole)
            poles = np.log(np.linalg.eigvals(_sampled_adrc(lin, balancer, observer, h)) + 0j) / h
    elif isinstance(balancer, (LqrBalancer, NoBalancer)):
        gain = balancer.gain if isinstance(balancer, LqrBalancer) else np.zeros(4)
        if h == 0.0:
            if isinstance(balancer, LqrBalancer):
                gain = balancer.continuous_gain
            poles = np.linalg.eigvals(lin.a - lin.b @ gain[None, :])
        else:
            ad, bd = zoh_discretize(lin.a, lin.b, h)
            if isinstance(balancer, LqrBalancer) and balancer.integral:
                ad, bd = _with_integral(ad, bd, h)
                gain = np.append(gain, balancer.integral_gain)
            poles = np.log(np.linalg.eigvals(ad - bd @ gain[None, :]) + 0j) / h
    else:
        raise TypeError(f'no linear analysis for {type(balancer).__name__}')
    return ClosedLoopPoles(balancer.mode, h, np.sort_complex(poles))
