"""Quintic coefficients of the path DP's lattice edges (`planner.path_dp`).

l(u), u in [0, t], from (l0, l0', l0'') to (l1, 0, 0): with h = l1 - l0,

    a0 = l0   a1 = l0'   a2 = l0'' / 2
    a3 = (20 h - 12 l0' t - 3 l0'' t^2) / (2 t^3)
    a4 = (-30 h + 16 l0' t + 3 l0'' t^2) / (2 t^4)
    a5 = (12 h - 6 l0' t - l0'' t^2) / (2 t^5)

`quintic_reference` is the definition (numpy, any broadcastable shapes). The planner needs two
shapes each cycle, compiled here: `first` (from the ego's state to each of M samples, (M, 6))
and `between` (from each of M samples to each of M samples with l' = l'' = 0, (M, M, 6)). They
do the same float operations in the same order as the reference (``t ** n`` is Python's pow,
computed once outside the loops), so the numbers are the same bit for bit
(tests/test_kernels_path.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels

__all__ = ["quintic_reference", "first", "between"]


def quintic_reference(l0, dl0, ddl0, l1, length: float) -> np.ndarray:
    """Coefficients a0..a5 (last axis) of l(u), u in [0, length], from (l0, l0', l0'') to (l1, 0, 0)."""
    l0, dl0, ddl0, l1 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (l0, dl0, ddl0, l1)))
    t = float(length)
    h = l1 - l0
    a3 = (20 * h - 12 * dl0 * t - 3 * ddl0 * t * t) / (2 * t ** 3)
    a4 = (-30 * h + 16 * dl0 * t + 3 * ddl0 * t * t) / (2 * t ** 4)
    a5 = (12 * h - 6 * dl0 * t - ddl0 * t * t) / (2 * t ** 5)
    return np.stack([l0, dl0, 0.5 * ddl0, a3, a4, a5], axis=-1)


@kernels.jit
def _row(out, r, l0, dl0, ddl0, l1, t, den3, den4, den5):  # pragma: no cover - compiled
    h = l1 - l0
    out[r, 0] = l0
    out[r, 1] = dl0
    out[r, 2] = 0.5 * ddl0
    out[r, 3] = (20.0 * h - 12.0 * dl0 * t - 3.0 * ddl0 * t * t) / den3
    out[r, 4] = (-30.0 * h + 16.0 * dl0 * t + 3.0 * ddl0 * t * t) / den4
    out[r, 5] = (12.0 * h - 6.0 * dl0 * t - ddl0 * t * t) / den5


@kernels.jit
def _first_compiled(l0, dl0, ddl0, l1, t, den3, den4, den5):  # pragma: no cover - compiled
    m = l1.shape[0]
    out = np.empty((m, 6))
    for j in range(m):
        _row(out, j, l0, dl0, ddl0, l1[j], t, den3, den4, den5)
    return out


@kernels.jit
def _between_compiled(lat, t, den3, den4, den5):  # pragma: no cover - compiled
    m = lat.shape[0]
    out = np.empty((m * m, 6))
    for i in range(m):
        for j in range(m):
            _row(out, i * m + j, lat[i], 0.0, 0.0, lat[j], t, den3, den4, den5)
    return out.reshape((m, m, 6))


def first(l0: float, dl0: float, ddl0: float, l1: np.ndarray, length: float) -> np.ndarray:
    """(M, 6): edges from the state (l0, dl0, ddl0) to each l1 (M,) over ``length``;
    ``quintic_reference(l0, dl0, ddl0, l1, length)``."""
    if not kernels.enabled():
        return quintic_reference(l0, dl0, ddl0, l1, length)
    t = float(length)
    return _first_compiled(float(l0), float(dl0), float(ddl0), np.asarray(l1, dtype=float), t,
                           2 * t ** 3, 2 * t ** 4, 2 * t ** 5)


def between(lat: np.ndarray, length: float) -> np.ndarray:
    """(M, M, 6): edges from each sample lat[i] (l' = l'' = 0) to each lat[j] over ``length``;
    ``quintic_reference(lat[:, None], 0.0, 0.0, lat[None, :], length)``."""
    if not kernels.enabled():
        return quintic_reference(lat[:, None], 0.0, 0.0, lat[None, :], length)
    t = float(length)
    return _between_compiled(np.asarray(lat, dtype=float), t, 2 * t ** 3, 2 * t ** 4, 2 * t ** 5)
