"""
Products over a batch of runs whose result for a run does not depend on the batch.

A 2-D matrix product (runs, k) @ (k, m) goes to BLAS as one gemm, whose summation order for
a row depends on how many rows there are: run r of a batch and the same run alone then
differ in the last bit, and a quantized, chaotic loop turns that into another trajectory.
These helpers multiply row by row (a stacked product), so a Monte-Carlo run and `simulate`
of the same run are identical, bit for bit.
"""
from __future__ import annotations


def rows(x, matrix):
    """Multiply x (..., k) by matrix (k, m) row by row: shape (..., m)."""
    return (x[..., None, :] @ matrix)[..., 0, :]


def rowdot(x, vector):
    """Multiply x (..., k) by vector (k,) row by row: shape (...)."""
    return (x[..., None, :] @ vector[:, None])[..., 0, 0]
