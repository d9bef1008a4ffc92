"""Two loops of `planner.clearance.pass_speed_caps`, the clearance speed caps along the path:

* ``near_matrix``: which path points each static obstacle is near (hypot of the offsets below
  the obstacle's reach), an (obstacles, points) boolean matrix;
* ``reach_back``: every finite per-point cap reaching back a distance ``back`` along the path
  (out[j] = min(cap[j], cap[i] for every finite i with d[i] - back <= d[j] <= d[i])).

The references are the numpy versions (a matrix of hypots; one masked minimum over the whole
path per capped point, O(points^2) on a long pass); the compiled loops do the same comparisons
and exact minima element by element, bit-identical (tests/test_kernels.py; numba's hypot is
libm's, as numpy's).
"""

from __future__ import annotations

import numpy as np

from planner import kernels

__all__ = ["near_matrix", "near_matrix_reference", "reach_back", "reach_back_reference"]


def near_matrix_reference(x: np.ndarray, y: np.ndarray, ox: np.ndarray, oy: np.ndarray,
                          reach: np.ndarray) -> np.ndarray:
    """(n_obs, n_pts): hypot(x - ox, y - oy) < reach, per obstacle row."""
    return np.hypot(x[None, :] - ox[:, None], y[None, :] - oy[:, None]) < reach[:, None]


@kernels.jit
def _near_matrix_compiled(x, y, ox, oy, reach):  # pragma: no cover - compiled
    out = np.zeros((ox.shape[0], x.shape[0]), np.bool_)
    for k in range(ox.shape[0]):
        # hypot(dx, dy) >= max(|dx|, |dy|) (to within an ulp): a point farther than the reach
        # (plus a relative 1e-12) along either axis is not near, without its hypot
        box = reach[k] * (1.0 + 1e-12) + 1e-12
        for j in range(x.shape[0]):
            dx, dy = x[j] - ox[k], y[j] - oy[k]
            if abs(dx) > box or abs(dy) > box:
                continue
            out[k, j] = np.hypot(dx, dy) < reach[k]
    return out


def reach_back_reference(cap: np.ndarray, d: np.ndarray, back: float) -> np.ndarray:
    """Each finite cap[i] applied over the points with d[i] - back <= d <= d[i]."""
    out = cap.copy()
    for i in np.flatnonzero(np.isfinite(cap)):
        zone = (d >= d[i] - back) & (d <= d[i])
        out[zone] = np.minimum(out[zone], cap[i])
    return out


@kernels.jit
def _reach_back_compiled(cap, d, back):  # pragma: no cover - compiled
    out = cap.copy()
    for i in range(cap.shape[0]):
        c = cap[i]
        if not np.isfinite(c):
            continue
        lo = d[i] - back
        for j in range(d.shape[0]):
            if d[j] >= lo and d[j] <= d[i]:
                if c < out[j] or np.isnan(c):
                    out[j] = c
    return out


def near_matrix(x, y, ox, oy, reach) -> np.ndarray:
    """`near_matrix_reference`, compiled when `planner.kernels.enabled`."""
    args = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in (x, y, ox, oy, reach))
    if not kernels.enabled():
        return near_matrix_reference(*args)
    return _near_matrix_compiled(*args)


def reach_back(cap: np.ndarray, d: np.ndarray, back: float) -> np.ndarray:
    """`reach_back_reference`, compiled when `planner.kernels.enabled`."""
    cap = np.ascontiguousarray(cap, dtype=np.float64)
    d = np.ascontiguousarray(d, dtype=np.float64)
    if not kernels.enabled():
        return reach_back_reference(cap, d, float(back))
    return _reach_back_compiled(cap, d, float(back))
