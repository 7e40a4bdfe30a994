"""
Small linear-systems helpers shared by the designs and the analyses.

scipy.linalg is imported by the functions that need it: it takes 0.15 s, and the nodes
that never design a controller (plant, observer, trajectory, recorder) start without it.
"""
from __future__ import annotations

import numpy as np


def zoh_discretize(a: np.ndarray, b: np.ndarray, sample_period: float):
    """Exact zero-order-hold discretization (Ad, Bd) of ẋ = a x + b u."""
    from scipy.linalg import expm
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    exp_block = expm(block * sample_period)
    return exp_block[:n, :n], exp_block[:n, n:]


def discrete_lqr(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Gain K of u = -K x minimizing Σ xᵀQx + uᵀRu for x⁺ = Ad x + Bd u."""
    from scipy.linalg import solve_discrete_are
    p = solve_discrete_are(ad, bd, q, r)
    return np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)


def steady_kalman_gain(ad: np.ndarray, c: np.ndarray, w: np.ndarray, v: np.ndarray):
    """Steady-state gain L of the filter x̂ = x̂⁻ + L (y - C x̂⁻) (process W, measurement V)."""
    from scipy.linalg import solve_discrete_are
    p = solve_discrete_are(ad.T, c.T, w, v)
    return p @ c.T @ np.linalg.inv(c @ p @ c.T + v)
