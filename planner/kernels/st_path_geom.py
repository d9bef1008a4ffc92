"""The arc length of the ST graph's path polyline (`planner.st_graph.PathGeom.from_arrays`) in
one compiled pass: 0 at the first vertex, then the running sum of the segment lengths (``hypot``
of the vertex steps), as the reference ``concatenate([[0], cumsum(hypot(dx, dy))])``; numpy's
cumulative sum adds in index order, so the compiled loop's sums are the same, bit for bit
(tests/test_kernels_st.py). Also `unwrap_yaw`, the path's heading unwrapped (numpy).

(The path's stations at the trajectory's positions, `PathGeom.interp`, stay six np.interp
calls: compiled with one knot search per position they took as long, ~17 us for 81 positions
on 300 vertices, as numpy's C loops plus their call overhead.)
"""

from __future__ import annotations

import numpy as np

from planner import kernels

__all__ = ["arc_length", "arc_length_reference", "unwrap_yaw"]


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
