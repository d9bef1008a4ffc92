"""One compiled call from a piecewise-jerk problem's arrays to the structured IPM's answer.

`planner.piecewise_jerk.solve_piecewise_jerk` with the ``"pj_ipm"`` backend did, per QP, a bound
check (`bound_conflicts`' fast path), the cost fold (`planner.kernels.pj_cost`), the (3, n)
bound stacking of `planner.piecewise_jerk.backend_data`, a `PjData`, the wrapper of
`planner.kernels.pj_ipm.solve` (contiguity copies, work arrays, a dict of views) and a
finiteness check: about twenty numpy calls and three kernel calls around the solver loop.
`solve_direct` does the same steps in one call, with the same float operations:

1. the check of `planner.piecewise_jerk`'s ``_consistent_fast`` (every lo <= hi, the initial
   state inside its knot-0 box to ``init_tol``, jlo <= jhi; a NaN fails), when ``check``;
2. the cost fold of `planner.kernels.pj_cost` (the same compiled loop, called), then the
   end-state terms as `planner.piecewise_jerk._cost_terms` adds them
   (diag += w, lin -= (2 w) r, const += (w r) r);
3. the solver loop `planner.kernels.pj_ipm.ipm_loop` with `pj_ipm.solve`'s default tolerances;
4. whether the answer is finite.

It returns (code, iterations, buf, const): code -1 when the check failed (nothing solved), else
the IPM status (`pj_ipm.STATUS_NAMES`), or 4 when it says solved but z is not finite;
``buf`` (3, 3n) holds z, diag and lin (the objective is evaluated by the caller in numpy, whose
dot products use BLAS' summation order).

The reference is the unfused path itself (`planner.piecewise_jerk` with kernels off, or any
backend through `planner.pj_backends`): tests/test_kernels_speedqp.py checks that both give the
same solutions, objectives and statuses bit for bit.
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.pj_cost import cost_terms_kernel
from planner.kernels.pj_ipm import ipm_loop

__all__ = ["CHECK_FAILED", "NOT_FINITE", "solve_direct"]

CHECK_FAILED = -1
NOT_FINITE = 4

# `planner.kernels.pj_ipm.solve`'s defaults (the backend calls it with them).
_EPS, _EPS_D, _EPS_MU, _EPS_STALL, _MAX_ITER = 1e-9, 1e-9, 1e-11, 1e-7, 80


@kernels.jit
def _solve_direct(h, x0, dx0, ddx0, xlo, xhi, dlo, dhi, alo, ahi, jlo, jhi, w_x, w_dx, w_ddx, r0, w0, r1, w1, r2,
                  w2, has0, has1, has2, e0, e1, e2, we0, we1, we2, has_end, wj, check, init_tol, eps, eps_d,
                  eps_mu, eps_stall, max_iter):  # pragma: no cover - compiled
    # (the small vectors come as scalars: a float argument costs less than a 3-array's boxing)
    n = xlo.shape[0]
    x_init = np.array([x0, dx0, ddx0])
    base = np.array([w_x, w_dx, w_ddx])
    has = np.array([has0, has1, has2])
    end_ref = np.array([e0, e1, e2])
    w_end = np.array([we0, we1, we2])
    buf = np.zeros((3, 3 * n))
    if check:
        for r in range(3):
            if r == 0:
                lo, hi = xlo, xhi
            elif r == 1:
                lo, hi = dlo, dhi
            else:
                lo, hi = alo, ahi
            for i in range(n):
                if not lo[i] <= hi[i]:  # NaN fails too
                    return CHECK_FAILED, 0, buf, 0.0
            x0 = x_init[r]
            if not (lo[0] - init_tol <= x0 and x0 <= hi[0] + init_tol):
                return CHECK_FAILED, 0, buf, 0.0
        if not jlo <= jhi:
            return CHECK_FAILED, 0, buf, 0.0
    diag, lin, const = cost_terms_kernel(base, r0, w0, r1, w1, r2, w2, has)
    if has_end:
        for k in range(3):
            w = w_end[k]
            if w != 0.0:
                r = end_ref[k]
                diag[k * n + n - 1] += w
                lin[k * n + n - 1] -= 2.0 * w * r
                const += w * r * r
    lo3 = np.empty((3, n))
    hi3 = np.empty((3, n))
    for i in range(n):
        lo3[0, i], lo3[1, i], lo3[2, i] = xlo[i], dlo[i], alo[i]
        hi3[0, i], hi3[1, i], hi3[2, i] = xhi[i], dhi[i], ahi[i]
    qd = diag.reshape((3, n))
    ql = lin.reshape((3, n))
    y = np.empty((4, n))
    lam = np.zeros((2, 4, n))
    p = np.zeros((3, n))
    status, it = ipm_loop(h, x_init, qd, ql, wj, const, lo3, hi3, jlo, jhi, eps, eps_d, eps_mu, eps_stall,
                          max_iter, y, lam, p)
    for i in range(3 * n):
        buf[1, i] = diag[i]
        buf[2, i] = lin[i]
    finite = True
    for r in range(3):
        for i in range(n):
            v = y[r, i]
            buf[0, r * n + i] = v
            if not np.isfinite(v):
                finite = False
    if status == 0 and not finite:
        status = NOT_FINITE
    return status, it, buf, const


def solve_direct(step: float, x_init: tuple[float, float, float], bounds: tuple[np.ndarray, ...],
                 jerk: tuple[float, float], base: tuple[float, float, float], refs: tuple[np.ndarray, ...],
                 has: tuple[bool, bool, bool], end_ref: tuple[float, float, float] | None,
                 w_end: tuple[float, float, float], wj: float, check: bool, init_tol: float
                 ) -> tuple[int, int, np.ndarray, float]:
    """(code, iterations, buf (3, 3n): z / diag / lin, const) of the module docstring.

    ``bounds``: (x lo, x hi, x' lo, x' hi, x'' lo, x'' hi), each float64 (n,) contiguous;
    ``refs``: (x ref, x weights, x' ref, x' weights, x'' ref, x'' weights), the same; ``base``
    the plain weights w_x, w_dx, w_ddx; ``has`` which references are given; ``end_ref`` /
    ``w_end`` the end-state terms (None: none); ``wj`` the jerk weight as the IPM takes it
    (``w_j step^2``). Always compiled (the IPM has no numpy version)."""
    e = (0.0, 0.0, 0.0) if end_ref is None else end_ref
    return _solve_direct(step, x_init[0], x_init[1], x_init[2], *bounds, jerk[0], jerk[1], base[0], base[1], base[2],
                         *refs, has[0], has[1], has[2], e[0], e[1], e[2], w_end[0], w_end[1], w_end[2],
                         end_ref is not None, wj, check, init_tol, _EPS, _EPS_D, _EPS_MU, _EPS_STALL, _MAX_ITER)
