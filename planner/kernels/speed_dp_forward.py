"""Speed DP forward pass (`planner.speed_dp.solve_speed_dp`): columns 2..K of the ST-graph DP.

State (row n, incoming speed index v). For each next state and each acceleration step da[a], the
predecessor is the flat index ``idx[a, n, v]`` into the previous column's cost (``R * V`` is the
"no predecessor" sentinel: infinite cost, acceleration 0). Per column k = 1..K-1:

    top candidate   min over the states leaving the grid top of C + (K - k) * top_cost[v]
    g[a, n, v]      = C[idx] + acc[a, v] (decelerate table inside the zone of column k + 1)
                      + w_j (a_step[a] - A[idx])^2          (only when w_j > 0)
    best[n, v]      = first argmin over a of g;  C' = g[best] + node_cost[k + 1];  A' = a_step[best]

Returns the last column's cost, ``best_da`` (K + 1, R, V) int8 and the per-column top candidates
(cost, flat state; cost inf where the grid has no top states). Both versions do the same float
operations in the same order: their results are bit-identical (tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels


def forward_reference(C: np.ndarray, Aacc: np.ndarray, idx: np.ndarray, acc_base: np.ndarray,
                      acc_dec: np.ndarray, zone: np.ndarray, node_cost: np.ndarray, a_steps: np.ndarray,
                      wj: float, top_flat: np.ndarray, top_cost_v: np.ndarray, K: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The forward pass in numpy (the definition). ``C``/``Aacc`` (R, V): column 1; ``acc_*``
    (A, V) with inf for disallowed steps; ``top_cost_v`` the top cost at each top state's speed.
    Returns (C at column K, best_da, top_cost (K,), top_state (K,)); index 0 of the last two unused."""
    n_a, R, V = idx.shape
    RV = R * V
    best_da = np.zeros((K + 1, R, V), dtype=np.int8)
    top_c = np.full(K, np.inf)
    top_s = np.zeros(K, dtype=np.int64)
    Cext = np.empty(RV + 1)
    Cext[RV] = np.inf
    Aext = np.empty(RV + 1)
    Aext[RV] = 0.0
    a_steps3 = a_steps[:, None, None]
    acc_b = acc_base[:, None, :]
    acc_d = acc_dec[:, None, :]
    flat_rv = np.arange(RV)
    for k in range(1, K):
        if top_flat.size:
            tc = C.ravel()[top_flat] + (K - k) * top_cost_v
            jt = int(np.argmin(tc))
            top_c[k], top_s[k] = tc[jt], top_flat[jt]
        Cext[:RV] = C.ravel()
        Aext[:RV] = Aacc.ravel()
        g = Cext[idx]
        z = zone[k + 1]
        g += np.where(z[None], acc_d, acc_b) if z.any() else acc_b
        if wj > 0:
            g += wj * (a_steps3 - Aext[idx]) ** 2
        b = np.argmin(g, axis=0)
        C = g.reshape(n_a, RV)[b.ravel(), flat_rv].reshape(R, V) + node_cost[k + 1]
        Aacc = a_steps[b]
        best_da[k + 1] = b
    return C, best_da, top_c, top_s


@kernels.jit
def _forward_compiled(C, Aacc, idx, acc_base, acc_dec, zone, node_cost, a_steps, wj, top_flat,
                      top_cost_v, K):  # pragma: no cover - compiled; checked against the reference
    n_a, R, V = idx.shape
    RV = R * V
    best_da = np.zeros((K + 1, R, V), dtype=np.int8)
    top_c = np.full(K, np.inf)
    top_s = np.zeros(K, dtype=np.int64)
    Cf = C.copy().ravel()
    Af = Aacc.copy().ravel()
    Cn = np.empty(RV)
    An = np.empty(RV)
    n_top = top_flat.size
    for k in range(1, K):
        if n_top:  # np.argmin semantics: the first NaN, else the first minimum
            best = Cf[top_flat[0]] + (K - k) * top_cost_v[0]
            jbest = 0
            if not np.isnan(best):
                for j in range(1, n_top):
                    c = Cf[top_flat[j]] + (K - k) * top_cost_v[j]
                    if np.isnan(c):
                        best, jbest = c, j
                        break
                    if c < best:
                        best, jbest = c, j
            top_c[k], top_s[k] = best, top_flat[jbest]
        zk = zone[k + 1]
        nk = node_cost[k + 1]
        for n in range(R):
            for v in range(V):
                dec = zk[n, v]
                gbest = 0.0
                abest = 0
                for a in range(n_a):
                    i = idx[a, n, v]
                    if i < RV:
                        ci = Cf[i]
                        ai = Af[i]
                    else:
                        ci = np.inf
                        ai = 0.0
                    g = ci + (acc_dec[a, v] if dec else acc_base[a, v])
                    if wj > 0:
                        d = a_steps[a] - ai
                        g += wj * (d * d)
                    if a == 0:
                        gbest = g
                        if np.isnan(g):
                            break
                    elif np.isnan(g):  # np.argmin: the first NaN wins
                        gbest, abest = g, a
                        break
                    elif g < gbest:
                        gbest, abest = g, a
                f = n * V + v
                Cn[f] = gbest + nk[n, v]
                An[f] = a_steps[abest]
                best_da[k + 1, n, v] = abest
        Cf, Cn = Cn, Cf
        Af, An = An, Af
    return Cf.reshape(R, V), best_da, top_c, top_s


def forward(C: np.ndarray, Aacc: np.ndarray, idx: np.ndarray, acc_base: np.ndarray, acc_dec: np.ndarray,
            zone: np.ndarray, node_cost: np.ndarray, a_steps: np.ndarray, wj: float, top_flat: np.ndarray,
            top_cost_v: np.ndarray, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The forward pass (compiled when `planner.kernels.enabled`, else the reference)."""
    if not kernels.enabled():
        return forward_reference(C, Aacc, idx, acc_base, acc_dec, zone, node_cost, a_steps, wj, top_flat,
                                 top_cost_v, K)
    return _forward_compiled(np.ascontiguousarray(C, dtype=np.float64), np.ascontiguousarray(Aacc, dtype=np.float64),
                             np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(acc_base, dtype=np.float64),
                             np.ascontiguousarray(acc_dec, dtype=np.float64), np.ascontiguousarray(zone, dtype=np.bool_),
                             np.ascontiguousarray(node_cost, dtype=np.float64), np.ascontiguousarray(a_steps, dtype=np.float64),
                             float(wj), np.ascontiguousarray(top_flat, dtype=np.int64),
                             np.ascontiguousarray(top_cost_v, dtype=np.float64), int(K))
