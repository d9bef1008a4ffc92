"""The chosen path's stations at the trajectory's positions (`planner.st_graph.PathGeom.interp`,
every cycle) in one compiled call: the heading unwrapped, the six linear interpolations on the
path's vertices, the extrapolation along the end headings past either end, and the yaw wrapped
back to [-pi, pi).

Before, that step was five numpy calls and two kernel calls (`unwrap_yaw`, ``np.stack`` of the
vertex table, the end headings' cos / sin, `st_path_geom.stations`, the yaw wrap); here the
vertex arrays go in as they are and one (6, n) array comes out.

Bit-identical to the numpy reference `path_stations_reference` (tests/test_plan_fast_paths.py):

- the unwrap is `st_path_geom.unwrap_yaw`'s fast case (every step below pi: the first heading
  as it is, the others plus 0.0); a step of pi or more (or a NaN) is left to ``np.unwrap``: the
  kernel reports it and the dispatcher unwraps in numpy and calls again;
- the interpolations are `interp_many` (numpy's interpolation routine, see there) and the
  extrapolation the same operations as `st_path_geom.stations`;
- the end headings' cos / sin stay numpy's (numba's libm differs from numpy's SIMD cos / sin in
  the last bit for some angles): they are only needed when a position lies beyond either end of
  the path (rare: the path reaches past the horizon), and then the kernel reports it and the
  dispatcher computes them in numpy and calls again;
- the wrap ``(yaw + pi) % (2 pi) - pi`` is numpy's remainder (fmod, then the divisor added when
  the signs differ, a zero taking the divisor's sign), which is what Python's and numba's float
  ``%`` compute.
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.interp_many import interp_many
from planner.kernels.st_path_geom import beyond_ends, extrapolate_ends, stations_reference, unwrap_yaw

__all__ = ["path_stations", "path_stations_reference"]

# Status codes of the compiled kernel (anything but _DONE: the dispatcher redoes a part in numpy).
_DONE, _NEED_ENDS, _NEED_UNWRAP, _NO_VERTICES = 0, 1, 2, 3


def _end_headings(yaw_u: np.ndarray) -> np.ndarray:
    """[cos, sin] of the first and the last unwrapped heading, numpy's (as `stations` takes them)."""
    ends = yaw_u[[0, 0, -1, -1]]
    ends[0::2] = np.cos(ends[0::2])
    ends[1::2] = np.sin(ends[1::2])
    return ends


def path_stations_reference(d: np.ndarray, gd: np.ndarray, s: np.ndarray, l: np.ndarray, x: np.ndarray,
                            y: np.ndarray, kappa: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """The numpy definition: (6, n) [s, l, x, y, kappa, yaw] at path positions ``d`` of the path
    with vertices at ``gd`` (its arc length from the ego) and the vertex values ``s``, ``l``,
    ``x``, ``y``, ``kappa``, ``yaw``: linear inside, extrapolated along the end headings past
    either end, yaw wrapped to [-pi, pi)."""
    yaw_u = unwrap_yaw(yaw)
    out = stations_reference(d, gd, np.stack([s, l, x, y, kappa, yaw_u]), _end_headings(yaw_u))
    out[5] = (out[5] + np.pi) % (2 * np.pi) - np.pi
    return out


@kernels.jit
def _path_stations_compiled(d, gd, s, l, x, y, kappa, yaw, unwrapped, ends):  # pragma: no cover - compiled
    """(out, status): status _DONE with the stations in ``out``; else what numpy must do first
    (``unwrapped``: ``yaw`` is already unwrapped; ``ends``: the end headings' cos / sin, or an
    empty array when not computed)."""
    m = gd.shape[0]
    n = d.shape[0]
    if m == 0:
        return np.empty((6, 0)), _NO_VERTICES
    yaw_u = np.empty(m)
    yaw_u[0] = yaw[0]
    for i in range(1, m):
        if not unwrapped and not abs(yaw[i] - yaw[i - 1]) < np.pi:
            return np.empty((6, 0)), _NEED_UNWRAP
        yaw_u[i] = yaw[i] if unwrapped else yaw[i] + 0.0  # unwrap_yaw's fast case adds 0.0 (-0.0 -> 0.0)
    past, ahead = beyond_ends(d, gd)
    if (past or ahead) and ends.shape[0] < 4:
        return np.empty((6, 0)), _NEED_ENDS
    out = np.empty((6, n))
    interp_many(d, gd, s, out[0])
    interp_many(d, gd, l, out[1])
    interp_many(d, gd, x, out[2])
    interp_many(d, gd, y, out[3])
    interp_many(d, gd, kappa, out[4])
    interp_many(d, gd, yaw_u, out[5])
    extrapolate_ends(out, d, gd, ends, past, ahead)  # `stations`' extrapolation
    two_pi = 2 * np.pi
    for i in range(n):
        out[5, i] = (out[5, i] + np.pi) % two_pi - np.pi
    return out, _DONE


_NO_ENDS = np.empty(0)


def path_stations(d: np.ndarray, gd: np.ndarray, s: np.ndarray, l: np.ndarray, x: np.ndarray, y: np.ndarray,
                  kappa: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """`path_stations_reference`, compiled when `planner.kernels.enabled`."""
    f8, c = np.float64, np.ascontiguousarray
    d, gd, s, l, x, y = c(d, dtype=f8), c(gd, dtype=f8), c(s, dtype=f8), c(l, dtype=f8), c(x, dtype=f8), c(y, dtype=f8)
    kappa, yaw = c(kappa, dtype=f8), c(yaw, dtype=f8)
    if not kernels.enabled():
        return path_stations_reference(d, gd, s, l, x, y, kappa, yaw)
    out, status = _path_stations_compiled(d, gd, s, l, x, y, kappa, yaw, False, _NO_ENDS)
    if status == _DONE:
        return out
    if status == _NO_VERTICES:
        return path_stations_reference(d, gd, s, l, x, y, kappa, yaw)  # numpy's error for an empty path
    yaw_u = unwrap_yaw(yaw)
    out, status = _path_stations_compiled(d, gd, s, l, x, y, kappa, yaw_u, True, _end_headings(yaw_u))
    return out
