"""
Small linear-systems helpers shared by the designs and the analyses, in numpy alone.

The matrix exponential and the discrete Riccati equation are written here rather than
taken from scipy.linalg: importing it costs 0.15-0.3 s, and the observer and the
controller nodes design their gains at start, where that was a tenth of the graph's
start-up on 2 cores. `test/test_observer_controllers.py` checks both against scipy.
"""
from __future__ import annotations

import numpy as np

TAYLOR_TERMS = 20       # after scaling to a norm <= 1/4, far below the rounding of a double
RICCATI_STEPS = 200     # doubling steps: each squares the contraction, 60 are plenty


def expm(a: np.ndarray) -> np.ndarray:
    """Return the matrix exponential of a (n, n): scaling, a Taylor series, squaring."""
    a = np.asarray(a, dtype=float)
    norm = np.linalg.norm(a, 1)
    squarings = int(np.ceil(np.log2(norm / 0.25))) if norm > 0.25 else 0
    scaled = a / 2.0 ** squarings
    term = np.eye(a.shape[0])
    result = term.copy()
    for k in range(1, TAYLOR_TERMS + 1):
        term = term @ scaled / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def zoh_discretize(a: np.ndarray, b: np.ndarray, sample_period: float):
    """Exact zero-order-hold discretization (Ad, Bd) of ẋ = a x + b u."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    exp_block = expm(block * sample_period)
    return exp_block[:n, :n], exp_block[:n, n:]


def solve_discrete_riccati(a: np.ndarray, b: np.ndarray, q: np.ndarray,
                           r: np.ndarray) -> np.ndarray:
    """
    Return the stabilizing X of X = Aᵀ X A - Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A + Q.

    The structure-preserving doubling algorithm: A_{k+1} = A_k (I + G_k H_k)⁻¹ A_k,
    G_{k+1} = G_k + A_k (I + G_k H_k)⁻¹ G_k A_kᵀ, H_{k+1} = H_k + A_kᵀ H_k (I + G_k H_k)⁻¹ A_k,
    from (A, B R⁻¹ Bᵀ, Q); H converges to X quadratically. ValueError if it does not.
    """
    n = a.shape[0]
    ak, g, h = np.array(a, dtype=float), b @ np.linalg.solve(r, b.T), np.array(q, dtype=float)
    for _ in range(RICCATI_STEPS):
        w = np.eye(n) + g @ h
        solved_a, solved_g = np.linalg.solve(w, ak), np.linalg.solve(w, g)
        h_next = h + ak.T @ h @ solved_a
        g, ak = g + ak @ solved_g @ ak.T, ak @ solved_a
        if np.max(np.abs(h_next - h)) <= 1e-14 * max(1.0, np.max(np.abs(h_next))):
            return 0.5 * (h_next + h_next.T)
        h = h_next
    raise ValueError('the discrete Riccati equation did not converge: is the design '
                     'stabilizable and detectable?')


def discrete_lqr(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Gain K of u = -K x minimizing Σ xᵀQx + uᵀRu for x⁺ = Ad x + Bd u."""
    p = solve_discrete_riccati(ad, bd, q, r)
    return np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)


def steady_kalman_gain(ad: np.ndarray, c: np.ndarray, w: np.ndarray, v: np.ndarray):
    """Steady-state gain L of the filter x̂ = x̂⁻ + L (y - C x̂⁻) (process W, measurement V)."""
    p = solve_discrete_riccati(ad.T, c.T, w, v)
    return p @ c.T @ np.linalg.inv(c @ p @ c.T + v)
