"""The whole speed DP solve (`planner.speed_dp.solve_speed_dp`) in one compiled call: column 1
(`speed_dp_forward.column1`), the allowed-step masks of the acceleration tables, the forward pass
(`speed_dp_forward.forward`), the end choice and backtrack (`speed_dp_backtrack.end_and_rows`)
and the profile at the column times, continued at constant speed after a top exit.

One call instead of four dispatches (each converting a dozen arrays) and a dozen numpy calls on
short vectors. The reference is the same sequence of the three kernels' references and numpy
lines (`solve_reference`); the compiled version calls the three compiled kernels and writes the
profile element by element with the same float operations in the same order (products and
differences of scalars, no reductions), so both give the same numbers bit for bit
(tests/test_kernels_speeddp.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels import speed_dp_backtrack, speed_dp_forward
from planner.kernels.speed_dp_backtrack import end_and_rows_compiled
from planner.kernels.speed_dp_forward import column1_compiled, forward_compiled

__all__ = ["solve", "solve_reference"]


def solve_reference(v0: float, a0: float, dt: float, ds: float, a_min: float, a_max: float, w_jerk: float,
                    R: int, V: int, K: int, da: np.ndarray, zone: np.ndarray, node_cost: np.ndarray,
                    acc_base: np.ndarray, acc_dec: np.ndarray, acc1_base: np.ndarray, acc1_dec: np.ndarray,
                    top_cost: np.ndarray, idx: np.ndarray, top_flat: np.ndarray, top_v: np.ndarray
                    ) -> tuple[float, int, np.ndarray, np.ndarray]:
    """The DP in numpy (the definition). Returns (cost, k_end, rows n_1..n_k_end, profile) with
    ``profile`` (4, K + 1): the column times, positions, speeds and accelerations."""
    a_steps = da * ds / (dt * dt)
    vg = np.arange(V) * ds / dt
    C, Aacc = speed_dp_forward.column1_reference(vg, v0, a0, dt, a_min, a_max, zone[1], acc1_dec, acc1_base,
                                                 node_cost[1], w_jerk, R, V)
    a_ok = ((a_steps >= a_min - 1e-9) & (a_steps <= a_max + 1e-9))[:, None]
    acc_b = np.where(a_ok, acc_base, np.inf)
    acc_d = np.where(a_ok, acc_dec, np.inf)
    C, best_da, top_c, top_s = speed_dp_forward.forward_reference(C, Aacc, idx, acc_b, acc_d, zone, node_cost,
                                                                  a_steps, w_jerk / dt, top_flat, top_cost[top_v], K)
    cost, k_end, rows = speed_dp_backtrack.end_and_rows_reference(C, top_c, top_s, bool(top_flat.size), best_da,
                                                                  da, K)
    s_nodes = np.concatenate([[0.0], rows.astype(float) * ds])
    v_nodes = np.concatenate([[v0], (s_nodes[1:] - s_nodes[:-1]) / dt])
    if k_end < K:  # continue at constant speed
        extra = np.arange(1, K - k_end + 1)
        s_nodes = np.concatenate([s_nodes, s_nodes[-1] + v_nodes[-1] * dt * extra])
        v_nodes = np.concatenate([v_nodes, np.full(len(extra), v_nodes[-1])])
    a_nodes = np.concatenate([[a0], (v_nodes[1:] - v_nodes[:-1]) / dt])
    return cost, k_end, rows, np.stack([np.arange(K + 1) * dt, s_nodes, v_nodes, a_nodes])


@kernels.jit
def _solve_compiled(v0, a0, dt, ds, a_min, a_max, w_jerk, R, V, K, da, zone, node_cost, acc_base, acc_dec,
                    acc1_base, acc1_dec, top_cost, idx, top_flat, top_v):  # pragma: no cover - compiled
    n_a = da.shape[0]
    dt2 = dt * dt
    a_steps = np.empty(n_a)
    for i in range(n_a):
        a_steps[i] = da[i] * ds / dt2
    vg = np.empty(V)
    for i in range(V):
        vg[i] = i * ds / dt
    C, Aacc = column1_compiled(vg, v0, a0, dt, a_min, a_max, zone[1], acc1_dec, acc1_base, node_cost[1], w_jerk,
                               R, V)
    acc_b = np.empty((n_a, V))
    acc_d = np.empty((n_a, V))
    for i in range(n_a):
        ok = a_steps[i] >= a_min - 1e-9 and a_steps[i] <= a_max + 1e-9
        for v in range(V):
            acc_b[i, v] = acc_base[i, v] if ok else np.inf
            acc_d[i, v] = acc_dec[i, v] if ok else np.inf
    n_top = top_flat.shape[0]
    top_cv = np.empty(n_top)
    for j in range(n_top):
        top_cv[j] = top_cost[top_v[j]]
    C, best_da, top_c, top_s = forward_compiled(C, Aacc, idx, acc_b, acc_d, zone, node_cost, a_steps, w_jerk / dt,
                                                top_flat, top_cv, K)
    cost, k_end, rows = end_and_rows_compiled(C, top_c, top_s, n_top > 0, best_da, da, K)
    prof = np.empty((4, K + 1))
    for k in range(K + 1):
        prof[0, k] = k * dt
    prof[1, 0] = 0.0
    prof[2, 0] = v0
    for k in range(1, k_end + 1):
        prof[1, k] = rows[k - 1] * ds
        prof[2, k] = (prof[1, k] - prof[1, k - 1]) / dt
    s_end, v_end = prof[1, k_end], prof[2, k_end]
    step = v_end * dt
    for k in range(k_end + 1, K + 1):  # continued at constant speed after a top exit
        prof[1, k] = s_end + step * (k - k_end)
        prof[2, k] = v_end
    prof[3, 0] = a0
    for k in range(1, K + 1):
        prof[3, k] = (prof[2, k] - prof[2, k - 1]) / dt
    return cost, k_end, rows, prof


def solve(v0: float, a0: float, dt: float, ds: float, a_min: float, a_max: float, w_jerk: float, R: int, V: int,
          K: int, da: np.ndarray, zone: np.ndarray, node_cost: np.ndarray, acc_base: np.ndarray, acc_dec: np.ndarray,
          acc1_base: np.ndarray, acc1_dec: np.ndarray, top_cost: np.ndarray, idx: np.ndarray, top_flat: np.ndarray,
          top_v: np.ndarray) -> tuple[float, int, np.ndarray, np.ndarray]:
    """`solve_reference` (compiled when `planner.kernels.enabled`)."""
    if not kernels.enabled():
        return solve_reference(v0, a0, dt, ds, a_min, a_max, w_jerk, R, V, K, da, zone, node_cost, acc_base, acc_dec,
                               acc1_base, acc1_dec, top_cost, idx, top_flat, top_v)
    f8 = np.float64
    cost, k_end, rows, prof = _solve_compiled(
        float(v0), float(a0), float(dt), float(ds), float(a_min), float(a_max), float(w_jerk), int(R), int(V), int(K),
        np.ascontiguousarray(da, dtype=np.int64), np.ascontiguousarray(zone, dtype=np.bool_),
        np.ascontiguousarray(node_cost, dtype=f8), np.ascontiguousarray(acc_base, dtype=f8),
        np.ascontiguousarray(acc_dec, dtype=f8), np.ascontiguousarray(acc1_base, dtype=f8),
        np.ascontiguousarray(acc1_dec, dtype=f8), np.ascontiguousarray(top_cost, dtype=f8),
        np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(top_flat, dtype=np.int64),
        np.ascontiguousarray(top_v, dtype=np.int64))
    return float(cost), int(k_end), rows, prof
