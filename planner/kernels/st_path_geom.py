"""The arc length of the ST graph's path polyline (`planner.st_graph.PathGeom.from_arrays`) in
one compiled pass: 0 at the first vertex, then the running sum of the segment lengths (``hypot``
of the vertex steps), as the reference ``concatenate([[0], cumsum(hypot(dx, dy))])``; numpy's
cumulative sum adds in index order, so the compiled loop's sums are the same, bit for bit
(tests/test_kernels_st.py). Also `unwrap_yaw`, the path's heading unwrapped (numpy).

`anchored_arc_length` is what `PathGeom.from_arrays` needs of it every cycle: the arc length
less the arc length of the ego's foot point on the polyline (`polyline_projection`), both
kernels in one compiled call (the same numbers: the same kernels, then one subtraction).

Also `stations`: the path's stations at the trajectory's positions (`PathGeom.interp`): six
np.interp on the vertices (`interp_many`, whose knot search starts from the previous point's
knot, as numpy's C loop guesses) and the extrapolation along the end headings past either end,
in one call; its reference `stations_reference` is the numpy code. The end headings' cos / sin
are numpy's, computed by the caller (numba's libm differs in the last bit for some angles).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.interp1d import interp
from planner.kernels.interp_many import interp_many
from planner.kernels.np_minmax import np_maximum
from planner.kernels.polyline_projection import project_kernel, project_reference

__all__ = ["anchored_arc_length", "arc_length", "arc_length_reference", "stations", "stations_reference", "unwrap_yaw"]


def unwrap_yaw(yaw: np.ndarray) -> np.ndarray:
    """``np.unwrap(yaw)`` (bit for bit), without its general-case work when no step reaches pi
    (the usual path: then it only adds zeros)."""
    dd = yaw[1:] - yaw[:-1]
    if not (np.abs(dd) < np.pi).all():
        return np.unwrap(yaw)
    up = yaw.copy()
    up[1:] = yaw[1:] + 0.0  # what np.unwrap adds here (-0.0 becomes 0.0 as there)
    return up


def arc_length_reference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Arc length at each vertex of the polyline (x, y), 0 at the first (numpy)."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(x[1:] - x[:-1], y[1:] - y[:-1]))])


@kernels.jit
def _arc_length_compiled(x, y):  # pragma: no cover - compiled
    n = x.shape[0]
    arc = np.empty(max(n, 1))
    arc[0] = 0.0
    acc = 0.0
    for i in range(1, n):
        seg = np.hypot(x[i] - x[i - 1], y[i] - y[i - 1])
        acc = seg if i == 1 else acc + seg  # cumsum starts from the first element, not 0 + it
        arc[i] = acc
    return arc


def arc_length(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """`arc_length_reference`, compiled when `planner.kernels.enabled`."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    if not kernels.enabled():
        return arc_length_reference(x, y)
    return _arc_length_compiled(x, y)


def anchored_arc_length_reference(x: np.ndarray, y: np.ndarray, qx: float, qy: float) -> np.ndarray:
    """Arc length at each vertex of the polyline (x, y) less that of the point (qx, qy)'s
    projection on it (`polyline_projection.project_reference`; at least two vertices)."""
    arc = arc_length_reference(x, y)
    along, _ = project_reference(x, y, arc, np.array([qx]), np.array([qy]))
    return arc - float(along[0])


@kernels.jit
def _anchored_arc_length_compiled(x, y, qx, qy):  # pragma: no cover - compiled
    arc = _arc_length_compiled(x, y)
    q_x = np.empty(1)
    q_y = np.empty(1)
    q_x[0] = qx
    q_y[0] = qy
    along, _ = project_kernel(x, y, arc, q_x, q_y)
    return arc - along[0]


def anchored_arc_length(x: np.ndarray, y: np.ndarray, qx: float, qy: float) -> np.ndarray:
    """`anchored_arc_length_reference`, compiled when `planner.kernels.enabled` (fewer than two
    vertices: the reference, which raises as numpy does)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    if not kernels.enabled() or x.shape[0] < 2 or x.shape != y.shape:
        return anchored_arc_length_reference(x, y, float(qx), float(qy))
    return _anchored_arc_length_compiled(x, y, float(qx), float(qy))


def stations_reference(d: np.ndarray, gd: np.ndarray, tab: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(6, n) [s, l, x, y, kappa, yaw] at positions ``d`` on the path's vertices ``gd`` with the
    vertex values ``tab`` (6, m) (yaw unwrapped) and ``ends`` [cos, sin] of the first and the last
    unwrapped heading: linear inside, extrapolated along the end headings past either end (s
    grows by the distance), yaw not yet wrapped to [-pi, pi)."""
    out = np.stack([interp(d, gd, tab[r]) for r in range(6)])
    beyond = d - gd[-1]
    if (beyond > 0).any():
        b = np.maximum(beyond, 0.0)
        out[2] = out[2] + b * ends[2]
        out[3] = out[3] + b * ends[3]
        out[0] = out[0] + b
    before = gd[0] - d
    if np.any(before > 0):
        b = np.maximum(before, 0.0)
        out[2] = out[2] - b * ends[0]
        out[3] = out[3] - b * ends[1]
        out[0] = out[0] - b
    return out


@kernels.jit
def beyond_ends(d, gd):  # pragma: no cover - compiled
    """(past, ahead): whether any position ``d`` lies past the last vertex / before the first
    (the reference's ``(d - gd[-1] > 0).any()`` and ``(gd[0] - d > 0).any()``)."""
    d_end, d_start = gd[gd.shape[0] - 1], gd[0]
    past = False
    ahead = False
    for i in range(d.shape[0]):
        past = past or d[i] - d_end > 0
        ahead = ahead or d_start - d[i] > 0
    return past, ahead


@kernels.jit
def extrapolate_ends(out, d, gd, ends, past, ahead):  # pragma: no cover - compiled
    """In place on the interpolated ``out`` (6, n): s, x, y moved on along the end headings
    (``ends``) by how far each position lies past the last vertex, then before the first."""
    d_end, d_start = gd[gd.shape[0] - 1], gd[0]
    if past:
        for i in range(d.shape[0]):
            b = np_maximum(d[i] - d_end, 0.0)
            out[2, i] = out[2, i] + b * ends[2]
            out[3, i] = out[3, i] + b * ends[3]
            out[0, i] = out[0, i] + b
    if ahead:
        for i in range(d.shape[0]):
            b = np_maximum(d_start - d[i], 0.0)
            out[2, i] = out[2, i] - b * ends[0]
            out[3, i] = out[3, i] - b * ends[1]
            out[0, i] = out[0, i] - b


@kernels.jit
def _stations_compiled(d, gd, tab, ends):  # pragma: no cover - compiled
    n = d.shape[0]
    out = np.empty((6, n))
    for r in range(6):
        interp_many(d, gd, tab[r], out[r])
    past, ahead = beyond_ends(d, gd)
    extrapolate_ends(out, d, gd, ends, past, ahead)
    return out


def stations(d: np.ndarray, gd: np.ndarray, tab: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """`stations_reference`, compiled when `planner.kernels.enabled`."""
    d = np.ascontiguousarray(d, dtype=np.float64)
    if not kernels.enabled():
        return stations_reference(d, gd, tab, ends)
    return _stations_compiled(d, np.ascontiguousarray(gd, dtype=np.float64), np.ascontiguousarray(tab, dtype=np.float64),
                              np.ascontiguousarray(ends, dtype=np.float64))
