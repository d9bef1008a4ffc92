"""Projection of points on a polyline by brute force over its segments (`planner.st_graph`:
the ego and predicted obstacle centres onto the chosen path).

For each query point q and segment j (start p_j, edge e_j): u = ((q - p_j) . e_j) / max(|e_j|^2,
1e-12), clipped to [0, 1] (the first segment open backwards, the last forwards); the nearest
foot point (first minimum of the squared distance) gives

    along = d[j] + u |e_j|        cross = (e_j x (q - p_j)) / |e_j|   (left of the path +)

Both versions do the same float operations in the same order (bit-identical results,
tests/test_kernels.py). At least one segment (two vertices) is required.
"""

from __future__ import annotations

import numpy as np

from planner import kernels


def project_reference(x: np.ndarray, y: np.ndarray, d: np.ndarray, qx: np.ndarray, qy: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The projection in numpy (the definition): (along, cross) per query point."""
    px, py = x[:-1], y[:-1]
    ex, ey = np.diff(x), np.diff(y)
    seg_len2 = np.maximum(ex * ex + ey * ey, 1e-12)
    qx = qx[:, None]
    qy = qy[:, None]
    u = ((qx - px) * ex + (qy - py) * ey) / seg_len2  # (Q, M)
    last = len(px) - 1
    lo = np.zeros_like(u)
    hi = np.ones_like(u)
    lo[:, 0] = -np.inf
    hi[:, last] = np.inf
    uc = np.clip(u, lo, hi)
    fx = px + uc * ex
    fy = py + uc * ey
    dist2 = (qx - fx) ** 2 + (qy - fy) ** 2
    j = np.argmin(dist2, axis=1)
    rows = np.arange(len(j))
    seg_len = np.sqrt(seg_len2[j])
    along = d[j] + uc[rows, j] * seg_len
    cross = (ex[j] * (qy[:, 0] - py[j]) - ey[j] * (qx[:, 0] - px[j])) / seg_len
    return along, cross


@kernels.jit
def _project_compiled(x, y, d, qx, qy):  # pragma: no cover - compiled; checked against the reference
    m = x.shape[0] - 1
    nq = qx.shape[0]
    ex = np.empty(m)
    ey = np.empty(m)
    len2 = np.empty(m)
    for j in range(m):
        ex[j] = x[j + 1] - x[j]
        ey[j] = y[j + 1] - y[j]
        l2 = ex[j] * ex[j] + ey[j] * ey[j]
        len2[j] = l2 if not l2 < 1e-12 else 1e-12  # np.maximum (NaN propagates)
    along = np.empty(nq)
    cross = np.empty(nq)
    for q in range(nq):
        qxq, qyq = qx[q], qy[q]
        best = np.inf
        jb = -1
        ub = 0.0
        for j in range(m):
            u = ((qxq - x[j]) * ex[j] + (qyq - y[j]) * ey[j]) / len2[j]
            lo = -np.inf if j == 0 else 0.0
            hi = np.inf if j == m - 1 else 1.0
            uc = u if not u < lo else lo  # np.clip = minimum(maximum(u, lo), hi)
            uc = uc if not uc > hi else hi
            fx = x[j] + uc * ex[j]
            fy = y[j] + uc * ey[j]
            dx = qxq - fx
            dy = qyq - fy
            d2 = dx * dx + dy * dy
            if jb < 0 or d2 < best or (np.isnan(d2) and not np.isnan(best)):
                best, jb, ub = d2, j, uc
                if np.isnan(d2):  # np.argmin: the first NaN wins
                    break
        seg_len = np.sqrt(len2[jb])
        along[q] = d[jb] + ub * seg_len
        cross[q] = (ex[jb] * (qyq - y[jb]) - ey[jb] * (qxq - x[jb])) / seg_len
    return along, cross


project_kernel = _project_compiled  # for other kernels to call (float64 contiguous arrays, two vertices at least)


def project(x: np.ndarray, y: np.ndarray, d: np.ndarray, qx: np.ndarray, qy: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """(along, cross) of each query point (compiled when `planner.kernels.enabled`, else the
    reference). ``x``, ``y``, ``d``: the polyline's vertices and their arc lengths."""
    qx = np.ascontiguousarray(qx, dtype=np.float64).ravel()
    qy = np.ascontiguousarray(qy, dtype=np.float64).ravel()
    if not kernels.enabled():
        return project_reference(x, y, d, qx, qy)
    return _project_compiled(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64),
                             np.ascontiguousarray(d, dtype=np.float64), qx, qy)
