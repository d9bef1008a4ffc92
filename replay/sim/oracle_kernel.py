"""Numba kernel of the oracle's dynamic programme: one time stage of the forward DP.

Cells are (speed index j, position bucket b). Speeds are on the grid ``v = j dv``; every step
lasts ``dt`` at a constant acceleration, so the step covers ``dt (v0 + v1) / 2 = q (j0 + j1)``
with ``q = dt dv / 2``: positions live exactly on a lattice of ``q`` (``p`` below, an integer).
A bucket merges ``m`` consecutive lattice points; each cell keeps ONE label, the cheapest
arrival, with its exact lattice position ``p`` and last acceleration. With ``m = 1`` the DP is
exact on the lattice; with ``m > 1`` the kinematics stay exact (every label is a real
constant-acceleration trajectory, so constraints are checked on true positions) and only the
merging of nearby positions approximates optimality (`tests/test_oracle.py` checks the grid
convergence).

Arrays are laid out ``[j, b]`` so that one target speed ``j1`` is one contiguous row. The loops
are serial, in a fixed order (the first of equal costs wins), so the result is deterministic;
on a shared 2-core machine numba's thread pool cost more in synchronisation than it gained.
"""

from __future__ import annotations

import numpy as np
from numba import njit

INF = np.inf


@njit(cache=True)
def next_walls(cost: np.ndarray, pos: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Per cell: the first wall (lattice units) strictly ahead of the cell's position, inf if none.

    A step from ``p0`` to ``p1`` crosses a wall ``w`` when ``p0 < w <= p1``.
    """
    J, nb = cost.shape
    out = np.full((J, nb), INF)
    nw = walls.size
    for j in range(J):
        for b in range(nb):
            if cost[j, b] == INF:
                continue
            p0 = pos[j, b]
            for i in range(nw):
                if walls[i] > p0:
                    out[j, b] = walls[i]
                    break
    return out


@njit(cache=True)
def dp_stage(cost: np.ndarray, pos: np.ndarray, acc: np.ndarray, wnext: np.ndarray,
             cost_new: np.ndarray, pos_new: np.ndarray, acc_new: np.ndarray, back_new: np.ndarray,
             b_off_new: int, m: int, vstep: np.ndarray, grade: np.ndarray, g_lo: float,
             g_q: float, ctab: np.ndarray, dmax_tab: np.ndarray, d_min: int, jerk_lo: float,
             jerk_hi: float, ub_sub: np.ndarray, ub_min: float, t_latest: np.ndarray,
             t_next: float, p_lo: int, p_hi: int, dv: float, dt: float, q: float) -> None:
    """Relax every transition of one stage into the (pre-filled with inf) ``*_new`` arrays.

    ``vstep[p]``: highest speed index a step starting at ``p`` may reach (speed limits over
    the step's reach). ``ctab[g, j0, d - d_min]``: battery energy (J) of the step from ``j0`` to
    ``j0 + d`` at grade bin ``g``; ``dmax_tab[g, j1]``: largest ``d`` reaching ``j1`` within the
    acceleration and traction-power limits. ``jerk_lo/hi``: bounds on the change of acceleration
    from the label's last step (m/s^2), not applied when leaving a standstill. ``ub_sub``: upper bounds on the position (lattice units)
    at the stage's sub-sample times (lead vehicles), ``ub_min`` their minimum. ``t_latest[p]``:
    the latest time any profile can be at ``p`` and still arrive in time; cells reached at
    ``t_next`` after it are dropped, and so are cells outside ``[p_lo, p_hi]`` (the end, or a refinement corridor). ``back_new`` gets the acceleration ``d`` (in speed quanta) of each cell's step.
    """
    J, nb = cost.shape
    nbn = cost_new.shape[1]
    n_sub = ub_sub.size
    n_d = ctab.shape[2]
    for j1 in range(J):
        for di in range(n_d):
            d = d_min + di
            j0 = j1 - d
            if j0 < 0 or j0 >= J:
                continue
            v0 = j0 * dv
            a = d * dv / dt
            for b in range(nb):
                c0 = cost[j0, b]
                if c0 == INF:
                    continue
                p0 = pos[j0, b]
                vs = vstep[p0]
                if j0 > vs or j1 > vs:
                    continue
                p1 = p0 + j0 + j1
                if p1 > p_hi or p1 < p_lo or p1 >= wnext[j0, b]:
                    continue
                if t_next > t_latest[p1]:
                    continue
                if j0 > 0:  # at a standstill the brakes hold: no jerk bound on leaving it
                    da = a - acc[j0, b]
                    if da < jerk_lo or da > jerk_hi:
                        continue
                gi = int(np.rint((0.5 * (grade[p0] + grade[p1]) - g_lo) / g_q))
                if d > dmax_tab[gi, j1]:
                    continue
                if p1 > ub_min:
                    ok = True
                    for i in range(n_sub):
                        tau = (i + 1) * dt / n_sub
                        if p0 + (v0 * tau + 0.5 * a * tau * tau) / q > ub_sub[i]:
                            ok = False
                            break
                    if not ok:
                        continue
                c = c0 + ctab[gi, j0, di]
                b1 = p1 // m - b_off_new
                if b1 < 0 or b1 >= nbn:
                    continue
                if c < cost_new[j1, b1]:
                    cost_new[j1, b1] = c
                    pos_new[j1, b1] = p1
                    acc_new[j1, b1] = a
                    back_new[j1, b1] = d
