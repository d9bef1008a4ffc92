"""Evaluation of the reference line's cubic spline on a window (`ReferenceLine._eval`: paths,
obstacle boxes, the reference path every cycle).

Knots ``gs`` (K,), coefficients ``coef`` (K-1, 4, 2) for p(t) = c0 t^3 + c1 t^2 + c2 t + c3 with
t = s - gs[i] (i the knot interval of s, clamped to the first/last one). Evaluation is clamped to
the window [s0, s1]; beyond it the line continues straight along the end tangent (p moved by the
overshoot along the unit tangent, derivatives: the unit tangent, 0, 0).

The numpy reference is `ReferenceLine._eval` (with `_Geometry.eval_spline`); the kernel does the
same float operations in the same order (bit-identical results, tests/test_kernels.py). The
curvature kernel (signed curvature and its arc-length derivative from those derivatives) has
`planner.reference_line._curvature` as its reference. `evaluate_with_curvature` is the two in
one call (`ReferenceLine.evaluate`, every cycle on the reference path): the same kernels, one
Python-to-kernel crossing instead of two, and no (M, 2) second and third derivatives handed back.
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.searchsorted import searchsorted_right


@kernels.jit
def _evaluate_compiled(gs, coef, s0, s1, s):  # pragma: no cover - compiled; checked against the reference
    m = s.shape[0]
    ng = gs.shape[0]
    p = np.empty((m, 2))
    d1 = np.empty((m, 2))
    d2 = np.empty((m, 2))
    d3 = np.empty((m, 2))
    for q in range(m):
        sq = s[q]
        sc = sq if not sq < s0 else s0  # np.minimum(np.maximum(s, s0), s1), NaN propagating
        sc = sc if not sc > s1 else s1
        i = searchsorted_right(gs, sc) - 1  # np.searchsorted(side="right"); NaN goes after everything
        i = i if i > 0 else 0
        i = i if i < ng - 2 else ng - 2
        t = sc - gs[i]
        for a in range(2):
            c0, c1, c2, c3 = coef[i, 0, a], coef[i, 1, a], coef[i, 2, a], coef[i, 3, a]
            p[q, a] = ((c0 * t + c1) * t + c2) * t + c3
            d1[q, a] = (3 * c0 * t + 2 * c1) * t + c2
            d2[q, a] = 6 * c0 * t + 2 * c1
            d3[q, a] = 6 * c0
        if sq < s0 or sq > s1:
            nrm = np.hypot(d1[q, 0], d1[q, 1])
            for a in range(2):
                u = d1[q, a] / nrm
                p[q, a] = p[q, a] + (sq - sc) * u
                d1[q, a] = u
                d2[q, a] = 0.0
                d3[q, a] = 0.0
    return p, d1, d2, d3


def evaluate(gs: np.ndarray, coef: np.ndarray, s0: float, s1: float, s: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Point and first three derivatives w.r.t. s, (M, 2) each, compiled (the caller,
    `ReferenceLine._eval`, holds the numpy reference and calls this only when
    `planner.kernels.enabled`)."""
    return _evaluate_compiled(gs, coef, float(s0), float(s1), np.ascontiguousarray(s, dtype=np.float64))


@kernels.jit
def _curvature_compiled(d1, d2, d3):  # pragma: no cover - compiled; checked against the reference
    m = d1.shape[0]
    kappa = np.empty(m)
    dkappa = np.empty(m)
    for q in range(m):
        ax, ay = d1[q, 0], d1[q, 1]
        cross = ax * d2[q, 1] - ay * d2[q, 0]
        sp2 = ax * ax + ay * ay  # numpy's x ** 2 is x * x
        sp = np.sqrt(sp2)
        kappa[q] = cross / (sp2 * sp)
        dcross = ax * d3[q, 1] - ay * d3[q, 0]
        dot = ax * d2[q, 0] + ay * d2[q, 1]
        dkappa_dt = (dcross * sp2 - 3.0 * cross * dot) / (sp2 * sp2 * sp)
        dkappa[q] = dkappa_dt / sp
    return kappa, dkappa


def curvature(d1: np.ndarray, d2: np.ndarray, d3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed curvature and its derivative w.r.t. arc length from the first three derivatives
    (M, 2) of a parametric curve, compiled (the caller, `planner.reference_line._curvature`,
    holds the numpy reference and calls this only when `planner.kernels.enabled`)."""
    return _curvature_compiled(np.ascontiguousarray(d1, dtype=np.float64), np.ascontiguousarray(d2, dtype=np.float64),
                               np.ascontiguousarray(d3, dtype=np.float64))


@kernels.jit
def _evaluate_with_curvature_compiled(gs, coef, s0, s1, s):  # pragma: no cover - compiled
    p, d1, d2, d3 = _evaluate_compiled(gs, coef, s0, s1, s)
    kappa, dkappa = _curvature_compiled(d1, d2, d3)
    return p, d1, kappa, dkappa


def evaluate_with_curvature(gs: np.ndarray, coef: np.ndarray, s0: float, s1: float, s: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Point and first derivative (M, 2) and the curvature and its arc-length derivative (M,):
    `evaluate` then `curvature` in one compiled call (the caller, `ReferenceLine.evaluate`,
    holds the numpy reference and calls this only when `planner.kernels.enabled`)."""
    return _evaluate_with_curvature_compiled(gs, coef, float(s0), float(s1), np.ascontiguousarray(s, dtype=np.float64))
