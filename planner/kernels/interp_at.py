"""numpy's 1-D linear interpolation of one point, for compiled kernels to call.

`interp_at(x, xp, fp)` is ``np.interp(x, xp, fp)`` for a scalar x, written out from numpy's C
routine (compiled_base.c: arr_interp): NaN gives NaN, below / above the knots the first / last
value, on a knot (or at the last one) that knot's value, else ``slope (x - xp[j]) + fp[j]``
with j the last knot at or below x and, where that is NaN, the same from the right knot. So a
kernel that interpolates gives numpy's numbers bit for bit (tests/test_kernels.py). The
reference is np.interp itself.
"""

from __future__ import annotations

from planner import kernels

__all__ = ["interp_at", "interp_between"]


@kernels.jit
def interp_at(x, xp, fp):  # pragma: no cover - compiled
    n = xp.shape[0]
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    a, b = 0, n  # last j with xp[j] <= x
    while b - a > 1:
        h = (a + b) // 2
        if xp[h] <= x:
            a = h
        else:
            b = h
    j = a
    if j == n - 1 or xp[j] == x:
        return fp[j]
    return interp_between(x, xp[j], xp[j + 1], fp[j], fp[j + 1])


@kernels.jit
def interp_between(x, x0, x1, f0, f1):  # pragma: no cover - compiled
    """np.interp's value at ``x`` strictly between the knots (x0, f0) and (x1, f1), x0 < x < x1
    (scalars only: a kernel looping over points calls this with no array-argument overhead)."""
    slope = (f1 - f0) / (x1 - x0)
    y = slope * (x - x0) + f0
    if y != y:
        y = slope * (x - x1) + f1
        if y != y and f0 == f1:
            y = f0
    return y
