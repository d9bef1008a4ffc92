"""Speed DP node-cost and decelerate-zone tables (`planner.speed_dp.build_dp_problem`).

Tables are (K + 1, R, V): column k (index 0 unused), row s = sg[r], incoming speed v = vg[v].

speed      w_ref (v - vref[k, r])^2 dt + (over_c + hard)[r, v]
obstacles  per region i (mode 0: stop/follow, one-sided; 1: yield; 2: overtake), for k >= 1 with
           dd = bound[i, k-1] - s (inf where not finite), d1/d2/closing at speed v:
             soft eq. 18   w_obs (1 / max(dd - d2 + 1, 1) - 1 / (d1 - d2 + 1)) in [d2, d1) closing
             below d2      BIG_D2 (1 + d2 - dd) in [0, d2) closing      (both zeroed for mode 2)
             one-sided     + BIG (1 - dd) behind the bound (dd < 0)
             two-sided     + BIG (1 + depth) inside [bound, hi]; nothing ahead of hi
             terminal      last column, one-sided with a finite bound: + BIG_D2 (1 + need - dd)
                           where the stop/matching distance ``need`` exceeds dd >= 0
zone       True everywhere when ``zone_all``; else per zone j: gap[j, k-1] - s finite, <= d1[j, v]
           and vmask[j, v]
node       speed + obstacle costs (regions in order); inside the zone the speed term is swapped
           for the decelerate one: node - speed + (w_ref_dec (v - vref)^2 dt + (over_cd + hard)).

These are the numpy definitions; the planner runs them through `planner.kernels.speed_dp_build`,
whose compiled loop forms them (with the reference speeds and the acceleration tables) in one pass
and does the same float operations in the same order (bit-identical, tests/test_kernels_dp_build.py).
"""

from __future__ import annotations

import numpy as np

BIG = 1e6  # the same "infinite" costs as planner.speed_dp (which imports them from here)
BIG_D2 = 1e5


def tables_reference(vg, sg, vref, over_c, over_cd, hard, w_ref, w_ref_dec, dt, w_obs, rc_bound, rc_hi, rc_d1,
                     rc_d2, rc_closing, rc_need, rc_mode, rc_terminal, zone_all, zn_gap, zn_d1, zn_vmask):
    """The tables in numpy (the definition). Region arrays are stacked, one row per region:
    ``rc_bound``/``rc_hi`` (m, K), ``rc_d1``/``rc_d2``/``rc_closing``/``rc_need`` (m, V),
    ``rc_mode``/``rc_terminal`` (m,); zone arrays ``zn_gap`` (z, K), ``zn_d1``/``zn_vmask`` (z, V).
    Returns (node, zone)."""
    K1 = vref.shape[0]
    dv2 = (vg[None, None, :] - vref[:, :, None]) ** 2
    speed = w_ref * dv2 * dt + (over_c + hard)[None]
    node = speed.copy()
    for i in range(len(rc_mode)):
        bound, d1, d2, closing = rc_bound[i], rc_d1[i], rc_d2[i], rc_closing[i]
        two_sided = rc_mode[i] != 0
        d = bound[:, None] - sg[None, :]  # (K, R)
        dd = np.where(np.isfinite(d), d, np.inf)[:, :, None]
        soft = w_obs * (1.0 / np.maximum(dd - d2 + 1.0, 1.0) - 1.0 / (d1 - d2 + 1.0))
        cost = np.where((dd >= d2) & (dd < d1) & closing, soft, 0.0)
        cost += np.where((dd < d2) & (dd >= 0) & closing, BIG_D2 * (1.0 + d2 - dd), 0.0)
        if rc_mode[i] == 2:  # pre-decided pass ahead: only the region itself is blocked
            cost[:] = 0.0
        if two_sided:
            hi = rc_hi[i]
            inside = (sg[None, :] >= bound[:, None]) & (sg[None, :] <= hi[:, None])
            depth = np.minimum(sg[None, :] - bound[:, None], hi[:, None] - sg[None, :])
            cost += np.where(inside, BIG * (1.0 + depth), 0.0)[:, :, None]
            ahead = sg[None, :] > hi[:, None]
            cost = np.where(ahead[:, :, None], 0.0, cost)
        else:
            cost += np.where(dd < 0, BIG * (1.0 - dd), 0.0)
        if rc_terminal[i]:
            need, dend = rc_need[i], dd[-1]
            cost[-1] += np.where((dend >= 0) & (need[None, :] > dend), BIG_D2 * (1.0 + need[None, :] - dend), 0.0)
        node[1:] += cost
    zone = np.zeros(node.shape, bool)
    if zone_all:
        zone[:] = True
    for j in range(len(zn_gap)):
        gap = zn_gap[j][:, None] - sg[None, :]  # (K, R)
        zone[1:] |= np.isfinite(gap)[:, :, None] & (gap[:, :, None] <= zn_d1[j][None, None, :]) & zn_vmask[j][None, None, :]
    if zone.any():
        speed_d = w_ref_dec * dv2 * dt + (over_cd + hard)[None]
        node = np.where(zone, node - speed + speed_d, node)
    assert node.shape[0] == K1
    return node, zone


def speed_terms_reference(lim: np.ndarray, pred: np.ndarray, vg: np.ndarray, v0: float, ds: float, dt: float,
                          w_over: float, w_over_dec: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The over-limit terms of the tables (R, V), in numpy (the definition): an edge into row n at
    speed index v is limited by the lower of the limits at n and at its predecessor row
    ``pred[n, v]``; ``over`` is the speed above it; beyond the tolerance (one grid speed step plus
    the part of v0 already above the limit) it costs BIG (1 + over). Returns (w_over over^2 dt,
    w_over_dec over^2 dt, hard)."""
    lim_edge = np.minimum(lim[:, None], lim[pred])
    over = np.maximum(vg[None, :] - lim_edge, 0.0)
    tol = ds / dt + np.maximum(v0 - lim_edge, 0.0)
    over2 = over ** 2
    hard = np.where(over > tol, BIG * (1.0 + over), 0.0)
    return w_over * over2 * dt, w_over_dec * over2 * dt, hard
