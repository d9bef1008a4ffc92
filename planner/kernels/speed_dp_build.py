"""The speed DP's cost tables in one pass (`planner.speed_dp.build_dp_problem`).

From the grid, the reference speeds, the phase targets and the stacked region / zone inputs it
forms every table of the `planner.speed_dp.SpeedDpProblem`:

- ``vref`` (K + 1, R): min(v_target(s), reference cap), column 0 a copy of column 1;
- the over-limit terms (`planner.kernels.speed_dp_tables.speed_terms_reference`);
- ``node``/``zone`` (K + 1, R, V) (`planner.kernels.speed_dp_tables.tables_reference`);
- ``acc_base``/``acc_dec`` (A, V): ``w_acc m[vi] (a_step - t[vi])^2 dt`` with the phase
  target ``t`` and mask ``m`` at the predecessor speed index ``vi``; ``acc1_base``/``acc1_dec``
  (R,): the same for the first step from v0 to row n (targets at v0, the last entry);
- ``top`` (V,): ``w_ref (v - v_target(s_end))^2 dt``.

Inputs: the phase targets and masks ``tb, mb`` (base phase) and ``td, md`` (decelerate), each
(V + 1,) at the grid speeds then v0; packed (a numba call costs per argument): ``sc`` [v0, ds, dt, w_over,
w_over_dec, w_ref, w_ref_dec, w_obs, w_acc, w_acc_dec]; per region ``rc_k`` (m, 2, K) [bound,
hi], ``rc_v`` (m, 4, V) [d1, d2, closing (1/0), need], ``rc_i`` (m, 2) [mode, terminal]; per zone
``zn_k`` (z, K) the gap bound and ``zn_v`` (z, 2, V) [d1, closing (1/0)].

The reference is the numpy code (the tables modules' references and the array expressions of
`build_dp_problem`); the compiled loop does the same float operations in the same order, so
both give the same numbers bit for bit (tests/test_kernels_dp_build.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.np_minmax import np_maximum, np_minimum
from planner.kernels.speed_dp_tables import BIG, BIG_D2, speed_terms_reference, tables_reference

__all__ = ["problem_tables", "problem_tables_reference"]


def problem_tables_reference(vg, sg, vt, cap, lim, pred, vi, da, row_v, tb, mb, td, md, sc, zone_all, rc_k, rc_v, rc_i,
                             zn_k, zn_v):
    """The numpy definition (arguments in the module docstring; ``da`` (A,) the integer
    acceleration steps, ``row_v`` (R,) the speed index of the first step to each row). Returns
    (node, zone, acc_base, acc_dec, acc1_base, acc1_dec, top)."""
    v0, ds, dt, w_over, w_over_dec, w_ref, w_ref_dec, w_obs, w_acc, w_acc_dec = (float(x) for x in sc)
    vref = np.minimum(vt[None, :], cap)
    vref = np.concatenate([vref[:1], vref])  # (K + 1, R)
    over_c, over_cd, hard = speed_terms_reference(lim, pred, vg, v0, ds, dt, w_over, w_over_dec)
    node, zone = tables_reference(vg, sg, vref, over_c, over_cd, hard, w_ref, w_ref_dec, dt, w_obs, rc_k[:, 0],
                                  rc_k[:, 1], rc_v[:, 0], rc_v[:, 1], rc_v[:, 2] != 0.0, rc_v[:, 3], rc_i[:, 0],
                                  rc_i[:, 1] != 0, bool(zone_all), zn_k, zn_v[:, 0], zn_v[:, 1] != 0.0)
    V = len(vg)
    a = (da * ds / (dt * dt))[:, None]
    acc_base = w_acc * mb[vi] * (a - tb[vi]) ** 2 * dt
    acc_dec = w_acc_dec * md[vi] * (a - td[vi]) ** 2 * dt
    a1 = (vg[row_v] - v0) / dt
    acc1_base = w_acc * mb[V] * (a1 - tb[V]) ** 2 * dt
    acc1_dec = w_acc_dec * md[V] * (a1 - td[V]) ** 2 * dt
    top = w_ref * (vg - vt[-1]) ** 2 * dt
    return node, zone, acc_base, acc_dec, acc1_base, acc1_dec, top


@kernels.jit
def _problem_tables_compiled(vg, sg, vt, cap, lim, pred, vi, da, row_v, tb, mb, td, md, sc, zone_all, rc_k, rc_v, rc_i,
                             zn_k, zn_v):  # pragma: no cover - compiled; checked against the reference
    v0, ds, dt, w_over, w_over_dec, w_ref, w_ref_dec, w_obs, w_acc, w_acc_dec = (
        sc[0], sc[1], sc[2], sc[3], sc[4], sc[5], sc[6], sc[7], sc[8], sc[9])
    K, R = cap.shape
    V = vg.shape[0]
    K1 = K + 1 if K > 0 else 0
    # vref: np.minimum (NaN wins), column 0 = column 1
    vref = np.empty((K1, R))
    for k in range(K):
        for r in range(R):
            a, b = vt[r], cap[k, r]
            vref[k + 1, r] = np_minimum(a, b)
    if K > 0:
        vref[0, :] = vref[1, :]
    # over-limit terms (speed_terms_reference)
    base = np.empty((R, V))
    base_d = np.empty((R, V))
    step = ds / dt
    for n in range(R):
        for v in range(V):
            a, b = lim[n], lim[pred[n, v]]
            le = np_minimum(a, b)
            x = vg[v] - le
            over = np_maximum(x, 0.0)
            y = v0 - le
            tol = step + np_maximum(y, 0.0)
            o2 = over * over
            h = BIG * (1.0 + over) if over > tol else 0.0
            base[n, v] = w_over * o2 * dt + h  # over_c + hard
            base_d[n, v] = w_over_dec * o2 * dt + h  # over_cd + hard
    # node and zone tables (tables_reference)
    node = np.empty((K1, R, V))
    zone = np.zeros((K1, R, V), np.bool_)
    for k in range(K1):
        for r in range(R):
            vr = vref[k, r]
            for v in range(V):
                dv = vg[v] - vr
                node[k, r, v] = w_ref * (dv * dv) * dt + base[r, v]
    for i in range(rc_i.shape[0]):
        mode = rc_i[i, 0]
        terminal = rc_i[i, 1] != 0
        for k in range(K):
            b = rc_k[i, 0, k]
            hi = rc_k[i, 1, k]
            for r in range(R):
                s = sg[r]
                d = b - s
                dd = d if np.isfinite(d) else np.inf
                inside = s >= b and s <= hi
                depth = min(s - b, hi - s) if inside else 0.0
                for v in range(V):
                    d1 = rc_v[i, 0, v]
                    d2 = rc_v[i, 1, v]
                    closing = rc_v[i, 2, v] != 0.0
                    c = 0.0
                    if dd >= d2 and dd < d1 and closing:
                        x = dd - d2 + 1.0
                        c = w_obs * (1.0 / (x if not x < 1.0 else 1.0) - 1.0 / (d1 - d2 + 1.0))
                    c = c + (BIG_D2 * (1.0 + d2 - dd) if (dd < d2 and dd >= 0 and closing) else 0.0)
                    if mode == 2:
                        c = 0.0
                    if mode != 0:
                        c = c + (BIG * (1.0 + depth) if inside else 0.0)
                        if s > hi:
                            c = 0.0
                    else:
                        c = c + (BIG * (1.0 - dd) if dd < 0 else 0.0)
                    if k == K - 1 and terminal:
                        need = rc_v[i, 3, v]
                        c = c + (BIG_D2 * (1.0 + need - dd) if (dd >= 0 and need > dd) else 0.0)
                    node[k + 1, r, v] += c
    any_zone = False
    if zone_all:
        zone[:] = True
        any_zone = K1 > 0
    for j in range(zn_k.shape[0]):
        for k in range(K):
            for r in range(R):
                g = zn_k[j, k] - sg[r]
                if not np.isfinite(g):
                    continue
                for v in range(V):
                    if g <= zn_v[j, 0, v] and zn_v[j, 1, v] != 0.0:
                        zone[k + 1, r, v] = True
                        any_zone = True
    if any_zone:
        for k in range(K1):
            for r in range(R):
                vr = vref[k, r]
                for v in range(V):
                    if zone[k, r, v]:
                        dv = vg[v] - vr
                        dv2 = dv * dv
                        sp = w_ref * dv2 * dt + base[r, v]
                        sd = w_ref_dec * dv2 * dt + base_d[r, v]
                        node[k, r, v] = node[k, r, v] - sp + sd
    # acceleration terms
    A = da.shape[0]
    dt2 = dt * dt
    acc_base = np.empty((A, V))
    acc_dec = np.empty((A, V))
    for i in range(A):
        for v in range(V):
            j = vi[i, v]
            a_i = da[i] * ds / dt2
            x = a_i - tb[j]
            acc_base[i, v] = w_acc * mb[j] * (x * x) * dt
            y = a_i - td[j]
            acc_dec[i, v] = w_acc_dec * md[j] * (y * y) * dt
    acc1_base = np.empty(R)
    acc1_dec = np.empty(R)
    wb, wd = w_acc * mb[V], w_acc_dec * md[V]
    for n in range(R):
        a1 = (vg[row_v[n]] - v0) / dt
        x = a1 - tb[V]
        acc1_base[n] = wb * (x * x) * dt
        y = a1 - td[V]
        acc1_dec[n] = wd * (y * y) * dt
    top = np.empty(V)
    for v in range(V):
        x = vg[v] - vt[R - 1]
        top[v] = w_ref * (x * x) * dt
    return node, zone, acc_base, acc_dec, acc1_base, acc1_dec, top


def problem_tables(vg, sg, vt, cap, lim, pred, vi, da, row_v, tb, mb, td, md, sc, zone_all, rc_k, rc_v, rc_i,
                   zn_k, zn_v):
    """`problem_tables_reference` (compiled when `planner.kernels.enabled`). The arrays must be
    C-contiguous, float64 (``pred``, ``vi``, ``da``, ``row_v``, ``rc_i`` int64) as
    `build_dp_problem` makes them."""
    args = (vg, sg, vt, cap, lim, pred, vi, da, row_v, tb, mb, td, md, sc, bool(zone_all), rc_k, rc_v, rc_i, zn_k, zn_v)
    if not kernels.enabled():
        return problem_tables_reference(*args)
    return _problem_tables_compiled(*args)
