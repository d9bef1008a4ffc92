"""The residual check of a solved speed QP (`planner.fallback`'s ladder): finite, inside its s
bounds to a tolerance, no speed below a floor.

`solution_check` returns 0 (valid), 1 (non-finite x or x'), 2 (s outside [lo - s_tol, hi + s_tol]
somewhere) or 3 (x' < v_min somewhere), checked in that order as the reference does. The
reference is the numpy code the ladder ran (four reductions and four temporaries); the compiled
loop makes the same comparisons (``lo - s_tol`` / ``hi + s_tol`` the same float operations), so
both give the same code (tests/test_kernels_speedqp.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels

__all__ = ["NON_FINITE", "NEGATIVE_SPEED", "OUTSIDE_S_BOUNDS", "VALID", "solution_check",
           "solution_check_reference"]

VALID, NON_FINITE, OUTSIDE_S_BOUNDS, NEGATIVE_SPEED = 0, 1, 2, 3


def solution_check_reference(x: np.ndarray, dx: np.ndarray, lo: np.ndarray, hi: np.ndarray, s_tol: float,
                             v_min: float) -> int:
    """The numpy definition (module docstring); ``lo`` / ``hi`` the s bounds (n,)."""
    if not (np.isfinite(x).all() and np.isfinite(dx).all()):
        return NON_FINITE
    if (x < lo - s_tol).any() or (x > hi + s_tol).any():
        return OUTSIDE_S_BOUNDS
    if (dx < v_min).any():
        return NEGATIVE_SPEED
    return VALID


@kernels.jit
def _solution_check_compiled(x, dx, lo, hi, s_tol, v_min):  # pragma: no cover - compiled
    n = x.shape[0]
    for i in range(n):
        if not (np.isfinite(x[i]) and np.isfinite(dx[i])):
            return NON_FINITE
    for i in range(n):
        if x[i] < lo[i] - s_tol or x[i] > hi[i] + s_tol:
            return OUTSIDE_S_BOUNDS
    for i in range(n):
        if dx[i] < v_min:
            return NEGATIVE_SPEED
    return VALID


def _vec(a: object) -> bool:
    return type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == 1


def solution_check(x: np.ndarray, dx: np.ndarray, lo: np.ndarray, hi: np.ndarray, s_tol: float,
                   v_min: float) -> int:
    """`solution_check_reference` (compiled when `planner.kernels.enabled` and every array is
    float64 of one shape (n,); else numpy, which also broadcasts scalar bounds)."""
    if kernels.enabled() and _vec(x) and _vec(dx) and _vec(lo) and _vec(hi) and (
            x.shape == dx.shape == lo.shape == hi.shape):
        return int(_solution_check_compiled(x, dx, lo, hi, float(s_tol), float(v_min)))
    return solution_check_reference(np.asarray(x, float), np.asarray(dx, float), np.asarray(lo, float),
                                    np.asarray(hi, float), float(s_tol), float(v_min))
