"""np.interp of many points in one kernel call, the knot search started from the previous point's
knot, for kernels that interpolate a few hundred slowly varying points (the ST graph's profiles
along the path).

A kernel calling `interp_at` once per point pays for its array arguments on every call (~50 ns
each, more than the interpolation) and searches the whole table every time; `interp_many`
walks a few knots from the previous point's knot first (np.interp's C routine guesses the same
way) and falls back to the binary search. The knot found is the same (the last j with
xp[j] <= x: unique for any search) and the value is `interp_at`'s (`interp_between` on the
knots around x; NaN, below / above the knots and on a knot as there), so the numbers are
np.interp's bit for bit (tests/test_kernels_speeddp.py).
"""

from __future__ import annotations

from planner import kernels
from planner.kernels.interp_at import interp_between
from planner.kernels.searchsorted import searchsorted_right

__all__ = ["interp_many"]

_NEAR = 4  # knots walked from the guess before the binary search


@kernels.jit
def interp_many(x, xp, fp, out):  # pragma: no cover - compiled
    """``out[:] = np.interp(x, xp, fp)`` (``x`` and ``out`` 1-D of one length)."""
    n = xp.shape[0]
    j = 0
    for i in range(x.shape[0]):
        xi = x[i]
        if xi != xi:
            out[i] = xi
            continue
        if xi < xp[0]:
            out[i] = fp[0]
            continue
        if xi > xp[n - 1]:
            out[i] = fp[n - 1]
            continue
        found = False
        for _ in range(_NEAR):  # walk to the last j with xp[j] <= xi
            if xp[j] > xi:
                j -= 1
            elif j + 1 < n and xp[j + 1] <= xi:
                j += 1
            else:
                found = True
                break
        if not found and not (xp[j] <= xi and (j + 1 == n or xp[j + 1] > xi)):
            j = searchsorted_right(xp, xi) - 1  # binary search (xp[0] <= xi <= xp[-1]: j in range)
        if j == n - 1 or xp[j] == xi:
            out[i] = fp[j]
        else:
            out[i] = interp_between(xi, xp[j], xp[j + 1], fp[j], fp[j + 1])
