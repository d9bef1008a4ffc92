"""The ST graph's path polyline (`planner.st_graph.PathGeom`): its arc length, and its stations
interpolated at path positions, each in one compiled pass instead of a dozen small numpy calls.

* ``arc_length``: 0 at the first vertex, then the running sum of the segment lengths
  (``hypot`` of the vertex steps), as ``concatenate([[0], cumsum(hypot(dx, dy))])``: numpy's
  cumulative sum adds in index order, so the compiled loop's sums are the same;
* ``path_at``: s, l, x, y, kappa and the unwrapped yaw (`unwrap_yaw`) interpolated at positions
  ``d`` (numpy's np.interp as `planner.kernels.interp_at` computes it, one knot search per
  position for all six), plus whether any position
  lies beyond the last vertex or before the first (where `PathGeom.interp` extrapolates). The
  compiled pass does the unwrap's common case (no step reaches pi); otherwise the dispatcher
  runs the reference (np.unwrap).

Bit-identical to the references (tests/test_kernels_st.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.interp1d import interp as _interp
from planner.kernels.interp_at import interp_knot, interp_on

__all__ = ["arc_length", "arc_length_reference", "path_at", "path_at_reference", "unwrap_yaw"]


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


def path_at_reference(d: np.ndarray, gd: np.ndarray, s: np.ndarray, l: np.ndarray, x: np.ndarray, y: np.ndarray,
                      kappa: np.ndarray, yaw: np.ndarray) -> tuple:
    """(s, l, x, y, kappa, unwrapped yaw) at positions ``d`` on the vertices ``gd``, then
    (any d beyond gd[-1], any d before gd[0]) (numpy)."""
    cols = tuple(_interp(d, gd, c) for c in (s, l, x, y, kappa, unwrap_yaw(yaw)))
    return cols + (bool((d - gd[-1] > 0).any()), bool(np.any(gd[0] - d > 0)))


@kernels.jit
def _path_at_compiled(d, gd, cols, yaw):  # pragma: no cover - compiled
    m = yaw.shape[0]
    table = np.empty((6, m))
    table[:5] = cols
    for i in range(m):
        if i > 0:
            if not np.abs(yaw[i] - yaw[i - 1]) < np.pi:
                return False, table, False, False  # the general unwrap: the reference
            table[5, i] = yaw[i] + 0.0
        else:
            table[5, i] = yaw[i]
    n = d.shape[0]
    out = np.empty((6, n))
    beyond = False
    before = False
    for i in range(n):
        x = d[i]
        if x != x:
            out[:, i] = x
            continue
        if x < gd[0]:
            out[:, i] = table[:, 0]
        elif x > gd[m - 1]:
            out[:, i] = table[:, m - 1]
        else:
            j = interp_knot(x, gd)
            for k in range(6):
                out[k, i] = interp_on(x, gd, table[k], j)
        if x - gd[m - 1] > 0:
            beyond = True
        if gd[0] - x > 0:
            before = True
    return True, out, beyond, before


def path_at(d: np.ndarray, gd: np.ndarray, s: np.ndarray, l: np.ndarray, x: np.ndarray, y: np.ndarray,
            kappa: np.ndarray, yaw: np.ndarray) -> tuple:
    """`path_at_reference`, compiled when `planner.kernels.enabled` (``d`` 1-D, at least two
    vertices: numpy treats a single knot apart)."""
    d = np.asarray(d, dtype=np.float64)
    cols = (gd, s, l, x, y, kappa, yaw)
    if kernels.enabled() and d.ndim == 1 and len(gd) > 1 and all(np.ndim(c) == 1 and len(c) == len(gd) for c in cols):
        ok, out, beyond, before = _path_at_compiled(np.ascontiguousarray(d), np.ascontiguousarray(gd, dtype=np.float64),
                                                    np.array([s, l, x, y, kappa], dtype=np.float64),
                                                    np.ascontiguousarray(yaw, dtype=np.float64))
        if ok:
            return tuple(out) + (beyond, before)
    return path_at_reference(d, *(np.asarray(c, dtype=np.float64) for c in cols))
