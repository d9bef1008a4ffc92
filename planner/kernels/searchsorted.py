"""numpy's ``np.searchsorted(xp, x, side="right")`` of one point, for compiled kernels to call.

The number of knots at or below ``x`` in the sorted ``xp`` (binary search); a NaN ``x`` sorts
after everything (numpy's order), so it gives ``len(xp)``. The reference is np.searchsorted
itself (tests/test_kernels_speeddp.py).
"""

from __future__ import annotations

from planner import kernels

__all__ = ["searchsorted_right"]


@kernels.jit
def searchsorted_right(xp, x):  # pragma: no cover - compiled
    """``np.searchsorted(xp, x, side="right")`` for a scalar ``x``."""
    if x != x:
        return xp.shape[0]
    lo, hi = 0, xp.shape[0]  # the first index with xp[index] > x
    while lo < hi:
        h = (lo + hi) // 2
        if xp[h] <= x:
            lo = h + 1
        else:
            hi = h
    return lo
