"""Obstacle cost and collision flags of ego footprints beside SL boxes (`planner.path_dp.obstacle_cost`).

The definition is `planner.kernels.path_dp_levels.obstacle_cost_arrays` (numpy, the reference):
per sample (s, l) and box, the longitudinal gap decides whether the ego is alongside (lateral
cost, collision) or the box is ahead and in line (longitudinal stop-distance cost); the costs of
all boxes are summed per sample. `cost` runs the same operations element by element, compiled:
numpy's maximum / minimum (NaN-propagating, `planner.kernels.np_minmax`), the sum over boxes in numpy's order
(pairwise summation, which for fewer than 8 terms adds them in order from 0; more boxes take the
reference). Bit-identical results (tests/test_kernels_path.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.np_minmax import np_maximum, np_minimum
from planner.kernels.path_dp_levels import obstacle_cost_arrays

__all__ = ["cost"]

_MAX_COMPILED_BOXES = 8  # numpy's pairwise sum adds fewer than 8 terms in order


@kernels.jit
def _cost_compiled(s, l, s_min, s_max, l_min, l_max, d1, d2, half_width, length, lon_buffer, lat_d1, lat_d2, cap,
                   w_obs_lon):  # pragma: no cover - compiled
    n_rows, n_u = l.shape
    n_obs = s_min.shape[0]
    out = np.zeros((n_rows, n_u))
    collide = np.zeros((n_rows, n_u, n_obs), np.bool_)
    half_len = 0.5 * length
    lon_on = w_obs_lon > 0 and d1 > 0
    span = d1 - d2 if d1 - d2 > 1e-6 else d1
    along = np.zeros((n_u, n_obs), np.bool_)
    ahead = np.zeros((n_u, n_obs))
    for t in range(n_u):
        st = s[t]
        for o in range(n_obs):
            a = s_min[o] - (st + half_len)
            gs = np_maximum(np_maximum(a, (st - half_len) - s_max[o]), 0.0)
            along[t, o] = gs <= lon_buffer
            ahead[t, o] = a
    for r in range(n_rows):
        for t in range(n_u):
            lv = l[r, t]
            lat_sum = 0.0
            lon_sum = 0.0
            for o in range(n_obs):
                gl = np_maximum(np_maximum(l_min[o] - (lv + half_width), (lv - half_width) - l_max[o]), 0.0)
                close = gl < lat_d2
                al = along[t, o]
                if al and close:
                    collide[r, t, o] = True
                c_lat = 0.0
                if al and not close and gl < lat_d1:
                    c_lat = np_minimum((lat_d1 - gl) / np_maximum(gl - lat_d2, 1e-9), cap)
                lat_sum += c_lat
                if lon_on:
                    g = ahead[t, o]
                    c_lon = 0.0
                    if close and g > lon_buffer and g < d1:
                        x = (d1 - g) / span
                        c_lon = np_minimum(x * x, cap)
                    lon_sum += c_lon
            out[r, t] = lat_sum + w_obs_lon * lon_sum if lon_on else lat_sum
    return out, collide


def cost(s: np.ndarray, l: np.ndarray, s_min: np.ndarray, s_max: np.ndarray, l_min: np.ndarray, l_max: np.ndarray,
         d1: float, d2: float, half_width: float, length: float, lon_buffer: float, lat_d1: float, lat_d2: float,
         cap: float, w_obs_lon: float) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle cost per metre (..., U) and collision flags (..., U, O) at (s (U,), l (..., U));
    `obstacle_cost_arrays` with the same arguments (compiled when kernels are enabled and there
    are 1 to 7 boxes)."""
    n_obs = len(s_min)
    s = np.asarray(s, dtype=float)
    l = np.asarray(l, dtype=float)
    if (not kernels.enabled() or n_obs == 0 or n_obs >= _MAX_COMPILED_BOXES or s.size == 0
            or l.shape[-1:] != s.shape):
        return obstacle_cost_arrays(s, l, s_min, s_max, l_min, l_max, d1, d2, half_width, length, lon_buffer,
                                    lat_d1, lat_d2, cap, w_obs_lon)
    f = np.ascontiguousarray
    out, coll = _cost_compiled(f(s), f(l).reshape(-1, s.shape[0]), f(s_min, dtype=float), f(s_max, dtype=float),
                               f(l_min, dtype=float), f(l_max, dtype=float), float(d1), float(d2), float(half_width),
                               float(length), float(lon_buffer), float(lat_d1), float(lat_d2), float(cap),
                               float(w_obs_lon))
    return out.reshape(l.shape), coll.reshape(l.shape + (n_obs,))
