"""The speed DP's end choice and backtrack (`planner.speed_dp.solve_speed_dp`), after the forward
pass (`speed_dp_forward`): the cheapest of the per-column "leave the grid top" candidates and
the last column's cheapest state, then the row sequence back to column 1.

Candidates in order (column k = 1..K-1 top candidates when the grid has top states, then the
last column's first minimum, np.argmin semantics); the first one with the least cost wins
(Python's min: a later candidate replaces only when strictly cheaper). The reference is those
Python lines (a list of tuples, ``min`` with a key, a loop over columns); the compiled version
makes the same comparisons, so the chosen profile is the same (tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels

__all__ = ["end_and_rows", "end_and_rows_reference"]


def end_and_rows_reference(C: np.ndarray, top_c: np.ndarray, top_s: np.ndarray, has_top: bool,
                           best_da: np.ndarray, da: np.ndarray, K: int) -> tuple[float, int, np.ndarray]:
    """(cost, k_end, rows n_1..n_k_end) of the cheapest end; ``C`` (R, V) the last column."""
    V = C.shape[1]
    cand_cost = [(float(top_c[k]), k, int(top_s[k])) for k in range(1, K)] if has_top else []
    j = int(np.argmin(C))
    cand_cost.append((float(C.flat[j]), K, j))
    cost, k_end, j_end = min(cand_cost, key=lambda c: c[0])
    n, vo = divmod(j_end, V)
    rows = [n]
    for k in range(k_end, 1, -1):
        d = int(da[best_da[k, n, vo]])
        n, vo = n - vo, vo - d
        rows.append(n)
    rows.reverse()
    return cost, k_end, np.asarray(rows, dtype=np.int64)


@kernels.jit
def end_and_rows_compiled(C, top_c, top_s, has_top, best_da, da, K):  # pragma: no cover - compiled
    R, V = C.shape
    # np.argmin over the flat last column: the first NaN, else the first minimum
    j = 0
    cj = C[0, 0]
    if not np.isnan(cj):
        for f in range(1, R * V):
            c = C[f // V, f % V]
            if np.isnan(c):
                j, cj = f, c
                break
            if c < cj:
                j, cj = f, c
    started = False
    cost, k_end, j_end = 0.0, K, j
    if has_top:
        for k in range(1, K):
            c = top_c[k]
            if not started:
                cost, k_end, j_end = c, k, top_s[k]
                started = True
            elif c < cost:
                cost, k_end, j_end = c, k, top_s[k]
    if not started or cj < cost:
        cost, k_end, j_end = cj, K, j
    rows = np.empty(max(k_end, 1), np.int64)
    n, vo = j_end // V, j_end % V
    m = k_end - 1
    rows[m] = n
    for k in range(k_end, 1, -1):
        d = da[best_da[k, n, vo]]
        n, vo = n - vo, vo - d
        m -= 1
        rows[m] = n
    return cost, k_end, rows


def end_and_rows(C: np.ndarray, top_c: np.ndarray, top_s: np.ndarray, has_top: bool, best_da: np.ndarray,
                 da: np.ndarray, K: int) -> tuple[float, int, np.ndarray]:
    """`end_and_rows_reference` (compiled when `planner.kernels.enabled`)."""
    if not kernels.enabled():
        return end_and_rows_reference(C, top_c, top_s, has_top, best_da, da, K)
    cost, k_end, rows = end_and_rows_compiled(np.ascontiguousarray(C, dtype=np.float64), np.ascontiguousarray(top_c),
                                               np.ascontiguousarray(top_s, dtype=np.int64), bool(has_top),
                                               np.ascontiguousarray(best_da), np.ascontiguousarray(da, dtype=np.int64),
                                               int(K))
    return float(cost), int(k_end), rows
