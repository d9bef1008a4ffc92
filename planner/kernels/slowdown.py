"""The jerk-limited slowdown profile the speed QP bounds with: acceleration ramping from a0 at
``jerk`` down to -decel (or -decel at once), the speed it gives (trapezoidal, floored at 0) and
the distance covered (trapezoidal), at knot times ``t`` spaced ``dt``.

Used twice a cycle (`planner.emergency.braking_floor`, the floor under follow/yield bounds, and
`planner.speed_qp.build_speed_qp`'s reachable-speed check); the reference is those numpy lines
(about ten calls each); the compiled loop does the same operations in the same order (numpy's
cumulative sums are sequential), so both are bit-identical (tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.np_minmax import np_maximum

__all__ = ["slowdown", "slowdown_kernel", "slowdown_reference"]


def slowdown_reference(v0: float, a0: float, t: np.ndarray, dt: float, decel: float, jerk: float,
                       at_once: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, v, s) at the knots: a = -decel (``at_once``) or max(a0 + jerk t, -decel)."""
    a = np.full(t.shape, -float(decel)) if at_once else np.maximum(a0 + jerk * t, -decel)
    v = np.maximum(v0 + np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)]), 0.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    return a, v, s


@kernels.jit
def _slowdown_compiled(v0, a0, t, dt, decel, jerk, at_once):  # pragma: no cover - compiled
    n = t.shape[0]
    a = np.empty(n)
    v = np.empty(n)
    s = np.empty(n)
    lo = -decel
    for i in range(n):
        x = a0 + jerk * t[i]
        a[i] = lo if at_once else np_maximum(x, lo)
    acc = 0.0
    for i in range(n):
        if i > 0:
            e = 0.5 * (a[i] + a[i - 1]) * dt
            acc = e if i == 1 else acc + e
        vi = v0 + (acc if i > 0 else 0.0)
        v[i] = np_maximum(vi, 0.0)
    acc = 0.0
    s[0] = 0.0
    for i in range(1, n):
        e = 0.5 * (v[i] + v[i - 1]) * dt
        acc = e if i == 1 else acc + e
        s[i] = acc
    return a, v, s


slowdown_kernel = _slowdown_compiled  # the compiled loop, for other kernels to call (`speed_qp_caps`)


def slowdown(v0: float, a0: float, t: np.ndarray, dt: float, decel: float, jerk: float = 0.0,
             at_once: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`slowdown_reference` (compiled when `planner.kernels.enabled`)."""
    t = np.ascontiguousarray(t, dtype=np.float64)
    args = (float(v0), float(a0), t, float(dt), float(decel), float(jerk), bool(at_once))
    if not kernels.enabled() or t.ndim != 1 or t.shape[0] < 1:
        return slowdown_reference(*args)
    return _slowdown_compiled(*args)
