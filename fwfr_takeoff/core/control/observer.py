"""
GPI observer of the flat output: ŷ, ŷ', ŷ'', ŷ''' and the total disturbance ẑ.

Continuous design (paper, Section 3.1): the internal model is the chain of integrators
y⁽⁴⁾ = u / K0 + z with ż = 0, corrected by l4..l0 so that the error polynomial is
p_o(s) = (s² + 2ζω s + ω²)² (s + T).

Discretization (documented choice): a *current estimator* at the sample period h.
Between samples the internal model is propagated exactly under the zero-order-held,
applied (saturated) input; the measurement y_k then corrects the prediction:

    x⁻_k = Φ x_{k-1} + Γ u_{k-1} / K0,    x_k = x⁻_k + L (y_k - x⁻_k[0]).

L is placed by Ackermann's formula so that the error e_k = (I - L C) Φ e_{k-1} has the
poles exp(s_i h), s_i the roots of p_o: the discrete error decays at exactly the designed
continuous rate at the sample instants. (Ackermann handles the repeated poles that ζ = 1
and ω = T produce, where pole-placement algorithms refuse.) The design is done in the
time-scaled state x̃_i = x_i h^i, where it does not depend on h and is well conditioned.
"""
from __future__ import annotations

import math

import numpy as np

from ..kernels import kernel_array, kernels

ORDER = 5
FIELDS = ('y', 'dy', 'ddy', 'dddy', 'z')


class GainError(ValueError):
    """Raised for gains that do not give a Hurwitz design polynomial."""


def _check_positive(**values):
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0.0):
            raise GainError(f'{name} must be finite and > 0 for a Hurwitz polynomial, got {value}')


def observer_poles(zeta: float, omega: float, t_pole: float) -> np.ndarray:
    """Roots (rad/s) of p_o(s) = (s² + 2ζω s + ω²)² (s + T)."""
    _check_positive(**{'observer.zeta': zeta, 'observer.omega': omega,
                       'observer.t_pole': t_pole})
    pair = np.roots([1.0, 2.0 * zeta * omega, omega * omega])
    return np.concatenate((pair, pair, [-t_pole]))


def observer_gains(zeta: float, omega: float, t_pole: float) -> np.ndarray:
    """Continuous GPI gains (l4, l3, l2, l1, l0) of the paper's observer."""
    return np.real(np.poly(observer_poles(zeta, omega, t_pole)))[1:]


def controller_gains(zeta: float, omega: float) -> np.ndarray:
    """ADRC gains (γ3, γ2, γ1, γ0) from p_c(s) = (s² + 2ζω s + ω²)²."""
    _check_positive(**{'controller.zeta': zeta, 'controller.omega': omega})
    pair = np.array([1.0, 2.0 * zeta * omega, omega * omega])
    return np.convolve(pair, pair)[1:]


def integrator_chain(sample_period: float):
    """Exact ZOH model (Φ, Γ) of the observer's internal model over one sample (input u/K0)."""
    h = sample_period
    phi = np.zeros((ORDER, ORDER))
    for i in range(ORDER):
        for j in range(i, ORDER):
            phi[i, j] = h ** (j - i) / math.factorial(j - i)
    gamma = np.array([h ** (4 - i) / math.factorial(4 - i) for i in range(4)] + [0.0])
    return phi, gamma


class GpiObserver:
    """
    Discrete GPI observer. sample_period in s; input_gain = 1/K0 (flat-output units per N·m).

    It runs a batch of independent observers (one per run of a batch simulation; one in a
    node): `update` takes arrays of shape (runs,) and the state has shape (runs, 5).
    """

    def __init__(self, sample_period: float, input_gain: float, zeta: float, omega: float,
                 t_pole: float):
        _check_positive(**{'sample_period': sample_period})
        if not (math.isfinite(input_gain) and input_gain != 0.0):
            raise GainError(
                f'observer input gain 1/K0 must be finite and non-zero, got {input_gain}')
        self.sample_period = float(sample_period)
        self.input_gain = float(input_gain)
        self.continuous_poles = observer_poles(zeta, omega, t_pole)
        self.phi, self.gamma = integrator_chain(sample_period)
        self.gain = self._discrete_gain()
        self._input_row = self.gamma * self.input_gain
        self.state = np.zeros((0, ORDER))
        self.initialized = False

    def _discrete_gain(self) -> np.ndarray:
        h = self.sample_period
        scale = h ** np.arange(ORDER)
        phi_s = self.phi * scale[:, None] / scale[None, :]
        c_phi = phi_s[0]
        observability = np.array([c_phi @ np.linalg.matrix_power(phi_s, k) for k in range(ORDER)])
        coeffs = np.real(np.poly(np.exp(self.continuous_poles * h)))
        char = sum(c * np.linalg.matrix_power(phi_s, ORDER - i) for i, c in enumerate(coeffs))
        gain_scaled = char @ np.linalg.solve(observability, np.eye(ORDER)[:, -1])
        return gain_scaled / scale

    @property
    def error_matrix(self) -> np.ndarray:
        """(I - L C) Φ: the estimation error's transition matrix over one sample."""
        c = np.zeros(ORDER)
        c[0] = 1.0
        return (np.eye(ORDER) - np.outer(self.gain, c)) @ self.phi

    def reset(self, y) -> np.ndarray:
        """Start at the measured flat outputs y (runs,) with zero derivatives and disturbance."""
        y = kernel_array(y)
        return self._update(y[:, None], _NO_ORIGIN, _UNIT_ROW, y, 0.0, True)

    def update(self, y, applied_input) -> np.ndarray:
        """
        Process samples y_k (runs,) given the inputs Γ2δ (N·m, runs,) of the previous period.

        The first call initializes the observers at y (the inputs are then ignored).
        Returns the estimates (y, y', y'', y''', z) per run, shape (runs, 5).
        """
        return self.update_linear(kernel_array(y)[:, None], _NO_ORIGIN, _UNIT_ROW,
                                  applied_input, 0.0)

    def update_linear(self, samples, origin, row, inputs, input_offset: float) -> np.ndarray:
        """
        `update` with y = (samples - origin) · row and Γ2δ = inputs - input_offset per run.

        samples: (runs, k) (the measured angles, rad); origin, row: (k,) (the equilibrium
        and the flat output's coefficients, kg·m²); inputs: (runs,) N·m. One compiled call
        for the flat output and the observer's sample (control/compiled.py).
        """
        return self._update(kernel_array(samples), origin, row, kernel_array(inputs),
                            float(input_offset), not self.initialized)

    def _update(self, samples, origin, row, inputs, input_offset, start) -> np.ndarray:
        if start:
            self.state = np.empty((samples.shape[0], ORDER))
            self.initialized = True
        kernels().gpi_update(self.state, samples, origin, row, inputs, input_offset, start,
                             self.phi, self._input_row, self.gain)
        return self.state.copy()


_NO_ORIGIN, _UNIT_ROW = np.zeros(1), np.ones(1)   # y itself as the flat output
