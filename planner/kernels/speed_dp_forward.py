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
def forward_compiled(C, Aacc, idx, acc_base, acc_dec, zone, node_cost, a_steps, wj, top_flat,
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
    return forward_compiled(np.ascontiguousarray(C, dtype=np.float64), np.ascontiguousarray(Aacc, dtype=np.float64),
                             np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(acc_base, dtype=np.float64),
                             np.ascontiguousarray(acc_dec, dtype=np.float64), np.ascontiguousarray(zone, dtype=np.bool_),
                             np.ascontiguousarray(node_cost, dtype=np.float64), np.ascontiguousarray(a_steps, dtype=np.float64),
                             float(wj), np.ascontiguousarray(top_flat, dtype=np.int64),
                             np.ascontiguousarray(top_cost_v, dtype=np.float64), int(K))


def column1_reference(vg: np.ndarray, v0: float, a0: float, dt: float, a_min: float, a_max: float,
                      zone1: np.ndarray, acc1_dec: np.ndarray, acc1_base: np.ndarray, node1: np.ndarray,
                      w_jerk: float, R: int, V: int) -> tuple[np.ndarray, np.ndarray]:
    """Column 1 of the DP from (s = 0, v0), in numpy (the definition): row n is reached at speed
    index n with a = (vg[n] - v0) / dt, allowed inside [a_min, a_max] (or, when no row is, the
    rows nearest the reachable speed); cost = acceleration term (decelerate table inside the zone)
    + jerk from a0 + the node cost. Returns (C, A) (R, V): cost (inf = unreached), acceleration."""
    C = np.full((R, V), np.inf)
    Aacc = np.zeros((R, V))
    n1 = np.arange(min(R, V))
    a1 = (vg[n1] - v0) / dt
    ok1 = (a1 >= a_min - 1e-9) & (a1 <= a_max + 1e-9)
    if not np.any(ok1):  # initial speed off the grid's reach: take the nearest reachable speed
        err = np.abs(vg[n1] - np.clip(v0, 0, vg[n1[-1]]))
        ok1 = err == np.min(err)
    z1 = zone1[n1, n1]
    c1 = np.where(z1, acc1_dec[n1], acc1_base[n1]) + w_jerk * ((a1 - a0) / dt) ** 2 * dt
    C[n1[ok1], n1[ok1]] = c1[ok1] + node1[n1[ok1], n1[ok1]]
    Aacc[n1, n1] = a1
    return C, Aacc


@kernels.jit
def column1_compiled(vg, v0, a0, dt, a_min, a_max, zone1, acc1_dec, acc1_base, node1, w_jerk, R, V):  # pragma: no cover
    C = np.full((R, V), np.inf)
    Aacc = np.zeros((R, V))
    m = min(R, V)
    a1 = np.empty(m)
    ok = np.zeros(m, np.bool_)
    any_ok = False
    for n in range(m):
        a1[n] = (vg[n] - v0) / dt
        ok[n] = (a1[n] >= a_min - 1e-9) and (a1[n] <= a_max + 1e-9)
        any_ok = any_ok or ok[n]
    if not any_ok:
        hi = vg[m - 1]
        c = v0 if v0 >= 0 else 0.0  # np.clip(v0, 0, hi): min(max(v0, 0), hi)
        c = c if c <= hi else hi
        emin = np.inf
        err = np.empty(m)
        for n in range(m):
            err[n] = abs(vg[n] - c)
            if err[n] < emin:
                emin = err[n]
        for n in range(m):
            ok[n] = err[n] == emin
    for n in range(m):
        if ok[n]:
            x = (a1[n] - a0) / dt
            c1 = (acc1_dec[n] if zone1[n, n] else acc1_base[n]) + w_jerk * (x * x) * dt
            C[n, n] = c1 + node1[n, n]
        Aacc[n, n] = a1[n]
    return C, Aacc


def column1(vg, v0, a0, dt, a_min, a_max, zone1, acc1_dec, acc1_base, node1, w_jerk, R, V):
    """`column1_reference` (compiled when `planner.kernels.enabled`)."""
    args = (np.ascontiguousarray(vg, dtype=np.float64), float(v0), float(a0), float(dt), float(a_min), float(a_max),
            np.ascontiguousarray(zone1, dtype=np.bool_), np.ascontiguousarray(acc1_dec, dtype=np.float64),
            np.ascontiguousarray(acc1_base, dtype=np.float64), np.ascontiguousarray(node1, dtype=np.float64),
            float(w_jerk), int(R), int(V))
    if not kernels.enabled():
        return column1_reference(*args)
    return column1_compiled(*args)
