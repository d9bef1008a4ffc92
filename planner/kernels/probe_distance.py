"""Smallest squared distance from each of a few probe points to a polyline's vertices, for the
ST graph's cheap obstacle reject (`planner.st_graph`: three probes per obstacle, start, middle
and end of its predicted motion, against every path point).

The reference builds the (probes, points) matrix of squared distances and reduces it; with 20
obstacles and 400 path points that is 24,000 elements and ~60 us of numpy per cycle, where the
compiled loop (`min_sq_distance_to`, one probe; `planner.kernels.st_maybe_near` calls it per
probe) needs no matrix. Both compute each element as (gx - px)^2 + (gy - py)^2 in the same order
and take the exact minimum, so the results are bit-identical (tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels

__all__ = ["min_sq_distance_reference", "min_sq_distance_to"]


def min_sq_distance_reference(px: np.ndarray, py: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """The numpy definition: (m,) min over j of (gx[j] - px[i])^2 + (gy[j] - py[i])^2."""
    d2 = (gx[None, :] - px[:, None]) ** 2 + (gy[None, :] - py[:, None]) ** 2
    return d2.min(axis=1)


@kernels.jit
def min_sq_distance_to(px, py, gx, gy):  # pragma: no cover - compiled
    """One probe's smallest squared distance to the points (gx, gy) (NaN if any is NaN, as
    numpy's min), for kernels to call."""
    best = np.inf
    nan = False
    for j in range(gx.shape[0]):
        dx = gx[j] - px
        dy = gy[j] - py
        d = dx * dx + dy * dy
        if d < best:
            best = d
        elif np.isnan(d):
            nan = True
    return np.nan if nan else best
