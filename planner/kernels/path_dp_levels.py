"""Path DP lattice levels 1..K-1 (`planner.path_dp.plan_path_dp`) and the obstacle cost they use.

Edges between the M lateral samples of consecutive stations have position-independent parts
(``l_b`` (M, M, U) at the samples, ``cost_b`` smoothness + reference, ``off_b`` off-road
samples, ``kin_b`` kinematic violations: the same for every level) and an obstacle part that
depends on the level's station ``stations[k - 1]``: `obstacle_cost_arrays` of the static boxes
near that stretch (``near`` (K-1, O)), integrated with the trapezoid weights ``w_u`` and scaled
by ``w_obs``; the violation count is the samples in collision or off the road. Per level, with
the lexicographic key (violations * tier + kinematic, then cost):

    tot_v[i, j] = acc_v[i] + viol[i, j] * tier + kin_b[i, j]     best_v[j] = min_i tot_v
    tot_c[i, j] = acc_c[i] + cost_b[i, j] + obs[i, j]            back[k, j] = first argmin_i of
                                                                 tot_c where tot_v == best_v

Returns (back (K, M), acc_c, acc_v, edges with a colliding sample). The compiled version does
the same float operations in the same order, sums included (numpy's pairwise summation over the
last axis, written out): bit-identical results (tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels


def obstacle_cost_arrays(s: np.ndarray, l: np.ndarray, s_min: np.ndarray, s_max: np.ndarray, l_min: np.ndarray,
                         l_max: np.ndarray, d1: float, d2: float, half_width: float, length: float,
                         lon_buffer: float, lat_d1: float, lat_d2: float, cap: float, w_obs_lon: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle cost per metre (..., U) and collision flags (..., U, O) of ego footprints at
    (s (U,), l (..., U)) beside boxes (O,): the terms of `planner.path_dp.obstacle_cost`."""
    n_obs = len(s_min)
    if n_obs == 0:
        return np.zeros(l.shape), np.zeros(l.shape + (0,), dtype=bool)
    half_len = 0.5 * length
    smin, smax = s_min[None, :], s_max[None, :]  # (1, O)
    gap_s = np.maximum(np.maximum(smin - (s[:, None] + half_len), (s[:, None] - half_len) - smax), 0.0)  # (U, O)
    alongside = gap_s <= lon_buffer
    ahead_gap = smin - (s[:, None] + half_len)  # (U, O), > 0: box ahead of the bumper
    lv = l[..., None]  # (..., U, 1)
    gap_l = np.maximum(np.maximum(l_min - (lv + half_width), (lv - half_width) - l_max), 0.0)
    lat_close = gap_l < lat_d2
    collide = alongside & lat_close
    band = alongside & ~lat_close & (gap_l < lat_d1)
    lat_cost = np.where(band, np.minimum((lat_d1 - gap_l) / np.maximum(gap_l - lat_d2, 1e-9), cap), 0.0)
    cost = lat_cost.sum(-1)
    if w_obs_lon > 0 and d1 > 0:
        span = d1 - d2 if d1 - d2 > 1e-6 else d1
        in_line = lat_close & (ahead_gap > lon_buffer)
        g = ahead_gap
        lon = np.where(in_line & (g < d1), np.minimum(((d1 - g) / span) ** 2, cap), 0.0)
        cost = cost + w_obs_lon * lon.sum(-1)
    return cost, collide


def levels_reference(l_b, off_b, cost_b, kin_b, acc_c, acc_v, stations, u, w_u, s_min, s_max, l_min, l_max, near,
                     d1, d2, half_width, length, lon_buffer, lat_d1, lat_d2, cap, w_obs_lon, w_obs, tier):
    """The levels in numpy (the definition); arguments as in the module docstring."""
    K = len(stations)
    M = len(acc_c)
    back = np.zeros((K, M), dtype=np.int64)
    cols = np.arange(M)
    n_coll = 0
    for k in range(1, K):
        sel = near[k - 1]
        s_from = stations[k - 1]
        obs, coll = obstacle_cost_arrays(s_from + u, l_b, s_min[sel], s_max[sel], l_min[sel], l_max[sel], d1, d2,
                                         half_width, length, lon_buffer, lat_d1, lat_d2, cap, w_obs_lon)
        coll_any = coll.any(-1) if coll.shape[-1] else np.zeros(l_b.shape, bool)
        obs_b = w_obs * (obs * w_u).sum(-1)
        viol_b = (coll_any | off_b).sum(-1)
        n_coll += int(coll_any.any(-1).sum())
        tot_c = acc_c[:, None] + cost_b + obs_b
        tot_v = acc_v[:, None] + viol_b.astype(np.int64) * tier + kin_b
        best_v = tot_v.min(axis=0)
        masked = np.where(tot_v == best_v[None, :], tot_c, np.inf)
        back[k] = np.argmin(masked, axis=0)
        acc_c = masked[back[k], cols]
        acc_v = best_v
    return back, acc_c, acc_v, n_coll


@kernels.jit
def _levels_compiled(l_b, off_b, cost_b, kin_b, acc_c, acc_v, stations, u, w_u, s_min, s_max, l_min, l_max, near,
                     d1, d2, half_width, length, lon_buffer, lat_d1, lat_d2, cap, w_obs_lon, w_obs, tier):
    K = stations.shape[0]
    M = acc_c.shape[0]
    U = u.shape[0]
    O = s_min.shape[0]
    back = np.zeros((K, M), dtype=np.int64)
    acc_c = acc_c.copy()
    acc_v = acc_v.copy()
    half_len = 0.5 * length
    lon_on = w_obs_lon > 0 and d1 > 0
    span = d1 - d2 if d1 - d2 > 1e-6 else d1
    sel = np.zeros(O, np.int64)
    t_along = np.zeros((U, max(O, 1)), np.bool_)  # per (sample, selected obstacle) of a level
    t_ahead = np.zeros((U, max(O, 1)))
    t_lon = np.zeros((U, max(O, 1)), np.bool_)
    buf = np.zeros((2, max(O, 1)))  # per obstacle: lateral, longitudinal cost of one sample
    ubuf = np.zeros(U)  # per sample: cost * trapezoid weight
    sums = np.zeros(2)
    tot_c = np.zeros((M, M))
    tot_v = np.zeros((M, M), np.int64)
    n_coll = 0
    for k in range(1, K):
        s_from = stations[k - 1]
        nsel = 0
        for o in range(O):
            if near[k - 1, o]:
                sel[nsel] = o
                nsel += 1
        # What depends on the station only (not on the edge's l), once per level: the same
        # values the edge loop used to recompute for every (i, jj).
        for t in range(U):
            s = s_from + u[t]
            for q in range(nsel):
                o = sel[q]
                gs = max(max(s_min[o] - (s + half_len), (s - half_len) - s_max[o]), 0.0)
                ahead = s_min[o] - (s + half_len)
                t_along[t, q] = gs <= lon_buffer
                t_ahead[t, q] = ahead
                t_lon[t, q] = lon_on and ahead > lon_buffer and ahead < d1
        for i in range(M):
            for jj in range(M):
                viol = 0
                edge_coll = False
                for t in range(U):
                    lv = l_b[i, jj, t]
                    coll_t = False
                    for q in range(nsel):
                        alongside = t_along[t, q]
                        lon_t = t_lon[t, q]
                        latc = 0.0
                        lonc = 0.0
                        if alongside or lon_t:  # else this obstacle adds 0 here, whatever l is
                            o = sel[q]
                            gl = max(max(l_min[o] - (lv + half_width), (lv - half_width) - l_max[o]), 0.0)
                            close = gl < lat_d2
                            if alongside and close:
                                coll_t = True
                            if alongside and not close and gl < lat_d1:
                                latc = min((lat_d1 - gl) / max(gl - lat_d2, 1e-9), cap)
                            if lon_t and close:
                                x = (d1 - t_ahead[t, q]) / span
                                lonc = min(x * x, cap)
                        buf[0, q] = latc
                        buf[1, q] = lonc
                    # numpy's pairwise summation of each buffer row (n < 8: in order from 0).
                    for row in range(2):
                        if nsel < 8:
                            acc = 0.0
                            for q in range(nsel):
                                acc += buf[row, q]
                        else:
                            r0, r1, r2, r3 = buf[row, 0], buf[row, 1], buf[row, 2], buf[row, 3]
                            r4, r5, r6, r7 = buf[row, 4], buf[row, 5], buf[row, 6], buf[row, 7]
                            q = 8
                            while q < nsel - (nsel % 8):
                                r0 += buf[row, q]
                                r1 += buf[row, q + 1]
                                r2 += buf[row, q + 2]
                                r3 += buf[row, q + 3]
                                r4 += buf[row, q + 4]
                                r5 += buf[row, q + 5]
                                r6 += buf[row, q + 6]
                                r7 += buf[row, q + 7]
                                q += 8
                            acc = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
                            while q < nsel:
                                acc += buf[row, q]
                                q += 1
                        sums[row] = acc
                    cost_t = sums[0]
                    if lon_on and nsel > 0:
                        cost_t = cost_t + w_obs_lon * sums[1]
                    ubuf[t] = cost_t * w_u[t]
                    if coll_t or off_b[i, jj, t]:
                        viol += 1
                    if coll_t:
                        edge_coll = True
                # Pairwise sum over the samples (U <= 128 here: one block).
                if U < 8:
                    acc = 0.0
                    for t in range(U):
                        acc += ubuf[t]
                else:
                    r0, r1, r2, r3 = ubuf[0], ubuf[1], ubuf[2], ubuf[3]
                    r4, r5, r6, r7 = ubuf[4], ubuf[5], ubuf[6], ubuf[7]
                    t = 8
                    while t < U - (U % 8):
                        r0 += ubuf[t]
                        r1 += ubuf[t + 1]
                        r2 += ubuf[t + 2]
                        r3 += ubuf[t + 3]
                        r4 += ubuf[t + 4]
                        r5 += ubuf[t + 5]
                        r6 += ubuf[t + 6]
                        r7 += ubuf[t + 7]
                        t += 8
                    acc = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
                    while t < U:
                        acc += ubuf[t]
                        t += 1
                if edge_coll:
                    n_coll += 1
                tot_c[i, jj] = acc_c[i] + cost_b[i, jj] + w_obs * acc
                tot_v[i, jj] = acc_v[i] + viol * tier + kin_b[i, jj]
        for jj in range(M):
            bv = tot_v[0, jj]
            for i in range(1, M):
                if tot_v[i, jj] < bv:
                    bv = tot_v[i, jj]
            bi = -1
            bc = np.inf
            for i in range(M):
                c = tot_c[i, jj] if tot_v[i, jj] == bv else np.inf
                if bi < 0 or c < bc:
                    bi, bc = i, c
            back[k, jj] = bi
            acc_c[jj] = bc
            acc_v[jj] = bv
    return back, acc_c, acc_v, n_coll


def levels(*args):
    """The compiled levels when kernels are enabled, else the numpy reference (same results).
    The compiled sums are numpy's pairwise summation for up to 128 terms (one block): larger
    sample or obstacle counts (never with the default configuration) take the reference."""
    u, s_min = args[7], args[9]
    if kernels.enabled() and len(u) <= 128 and len(s_min) <= 128:
        return _levels_compiled(*args)
    return levels_reference(*args)
