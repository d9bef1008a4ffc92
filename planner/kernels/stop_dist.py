"""Stop distances from cached tables (`planner.speed_targets.stop_distances_fast`) for many
(speed, final speed) pairs: d1, d2 = max(D(v) - D(v_f), 0) with D the a_dec_opt / a_dec_max
distance-to-stop tables on one grade and speeds and final speeds floored at 0.

`stop_distances_reference` is the numpy definition (element-wise over broadcast ``v``,
``v_final``); `stop_distance_rows` gives it for every final speed of a list at every speed of a
grid, (2, m, V), which the speed DP asks for each cycle (`planner.phases.slow_distance_rows`):
one compiled call instead of a dozen numpy calls on broadcast (m, V) arrays. The compiled loop
interpolates with `interp_many` (np.interp's numbers) and subtracts and floors element by
element as numpy does, so both are bit-identical (tests/test_kernels_speeddp.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.interp1d import interp
from planner.kernels.interp_many import interp_many
from planner.kernels.np_minmax import np_maximum

__all__ = ["stop_distance_rows", "stop_distances_reference"]


def stop_distances_reference(v, v_final, d1t: np.ndarray, d2t: np.ndarray,
                             v_tab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d1, d2) to slow from ``v`` to ``v_final`` (broadcast) on the tables ``d1t``/``d2t`` over
    the speeds ``v_tab``."""
    v = np.maximum(np.asarray(v, float), 0.0)
    vf = np.maximum(np.asarray(v_final, float), 0.0)
    d1 = interp(v, v_tab, d1t) - interp(vf, v_tab, d1t)
    d2 = interp(v, v_tab, d2t) - interp(vf, v_tab, d2t)
    return np.maximum(d1, 0.0), np.maximum(d2, 0.0)


@kernels.jit
def _rows_compiled(v, v_final, d1t, d2t, v_tab):  # pragma: no cover - compiled
    V, m = v.shape[0], v_final.shape[0]
    vv = np.empty(V)
    for j in range(V):
        vv[j] = np_maximum(v[j], 0.0)
    ff = np.empty(m)
    for i in range(m):
        ff[i] = np_maximum(v_final[i], 0.0)
    D1v, D2v, D1f, D2f = np.empty(V), np.empty(V), np.empty(m), np.empty(m)
    interp_many(vv, v_tab, d1t, D1v)
    interp_many(vv, v_tab, d2t, D2v)
    interp_many(ff, v_tab, d1t, D1f)
    interp_many(ff, v_tab, d2t, D2f)
    out = np.empty((2, m, V))
    for i in range(m):
        for j in range(V):
            out[0, i, j] = np_maximum(D1v[j] - D1f[i], 0.0)
            out[1, i, j] = np_maximum(D2v[j] - D2f[i], 0.0)
    return out


def stop_distance_rows(v: np.ndarray, v_final: np.ndarray, d1t: np.ndarray, d2t: np.ndarray,
                       v_tab: np.ndarray) -> np.ndarray:
    """(2, m, V): `stop_distances_reference` of every final speed ``v_final`` (m,) at every
    speed ``v`` (V,) (compiled when `planner.kernels.enabled`)."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    vf = np.ascontiguousarray(v_final, dtype=np.float64)
    if not kernels.enabled():
        d1, d2 = stop_distances_reference(np.broadcast_to(v, (len(vf), len(v))), vf[:, None], d1t, d2t, v_tab)
        return np.stack([d1, d2])
    return _rows_compiled(v, vf, np.ascontiguousarray(d1t, dtype=np.float64),
                          np.ascontiguousarray(d2t, dtype=np.float64), np.ascontiguousarray(v_tab, dtype=np.float64))
