"""Stage 5: speed DP on the ST graph along the chosen path.

Grid: columns every ``st_grid.dt_s`` (1 s) over the horizon, uniform rows every ds (>= 1 m,
enlarged so at most ``max_rows`` rows cover the reachable range). A DP state is (row, incoming
speed): the incoming edge speed of a node is (s_k - s_{k-1}) / dt = v_idx * ds / dt, so carrying it
in the state makes every speed and acceleration term EXACT (not Apollo's greedy "velocity of the
best predecessor"): the DP's minimum equals the brute-force minimum over all row sequences
(tests/test_speed_dp.py). Only the jerk term uses the stored acceleration of the best
predecessor (a third index would multiply the state count); with ``w_jerk = 0`` the DP is exact.

Transitions are vectorised: for each next state (n, v_out) and each acceleration step da (a =
da ds / dt^2 in [a_min, a_max]) the predecessor is (n - v_out, v_out - da): one gather of shape
(A, R, V) per column, a min over A, no Python loop over cells.

Costs (per column, times dt so they integrate; paper eq. 18-23):
  speed     w_ref (v - v_target(s))^2 + w_over (v - limit)_+^2, "infinite" beyond limit + ds/dt
  accel     w_acc * mask(v) * (a - a_target(v))^2   (phase targets from `planner.phases`)
  jerk      w_jerk ((a - a_prev) / dt)^2
  obstacle  eq. 18 on the gap d beyond the hard gap: w_obs (1/(d - d2 + 1) - 1/(d1 - d2 + 1)) in
            [d2, d1) while closing on it; "infinite" below d2 and below the hard gap.
"Infinite" is a large finite penalty growing with the violation (BIG), so when every profile
violates something (a car cutting in) the DP still returns the least-bad one and says so
(``feasible = False``) instead of nothing. Eq. 18 as printed jumps from A/(d1 - d2) to 0 at d1
and is singular at d2; the +1 m and the subtracted constant make it continuous and finite at
d2 (the hard side below d2 stays "infinite").
End point: minimum over the last column and the states that leave the top of the grid (they are
charged the speed cost of continuing at constant speed for the remaining columns); backtrack.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from planner.config import PlannerConfig, SpeedWeights
from planner.phases import PhaseDecision, accel_targets, reference_cap, slow_distances, trigger_distance
from planner.speed_targets import v_target
from planner.st_graph import StGraph, StRegion
from planner.types import Phase
from planner.vehicle import Vehicle

BIG = 1e6  # "infinite": hard violations (inside an ST region / beyond a stop / over the limit)
BIG_D2 = 1e5  # "infinite" below d2 (cannot slow enough even at a_dec_max)


@dataclass
class SpeedDpProblem:
    """A DP instance: grid, initial state and cost tables. Tables are in next-state indexing.

    ``node_cost[k]`` (R, V) is added on arriving at column k (k = 1..K; index 0 unused).
    ``zone[k]`` (R, V) marks nodes inside a decelerate zone (phase rule applied per node): the
    acceleration term of the transition into such a node uses the decelerate phase's weights
    and target. ``acc_base``/``acc_dec`` (A, V): acceleration-term cost of step da[i] into
    incoming speed index v (target taken at the predecessor speed v - da[i]); ``acc1_base`` /
    ``acc1_dec`` (R,): the same for the first step from (0, v0) to row n. ``top_cost`` (V,): cost
    per remaining column of continuing at constant speed after leaving the grid top."""

    dt: float
    ds: float
    K: int
    R: int
    V: int
    da: np.ndarray  # integer acceleration steps (a = da * ds / dt^2)
    v0: float
    a0: float
    a_min: float
    a_max: float
    node_cost: np.ndarray  # (K + 1, R, V)
    zone: np.ndarray  # (K + 1, R, V) bool
    acc_base: np.ndarray  # (A, V)
    acc_dec: np.ndarray  # (A, V)
    acc1_base: np.ndarray  # (R,)
    acc1_dec: np.ndarray  # (R,)
    w_jerk: float
    top_cost: np.ndarray

    @property
    def speeds(self) -> np.ndarray:
        """Grid speeds v_idx * ds / dt."""
        return np.arange(self.V) * self.ds / self.dt


@dataclass
class SpeedDpResult:
    """DP profile at the column times (t[0] = 0). ``rows`` are the row indices n_1..n_k of the
    chosen sequence (shorter than K when it left the top of the grid; the profile is then
    continued at constant speed)."""

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    cost: float
    rows: list[int]
    feasible: bool
    grid: dict[str, float] = field(default_factory=dict)


@lru_cache(maxsize=32)
def _gather_index(R: int, V: int, da: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Flat predecessor index (A, R, V) into an (R*V + 1) cost vector (sentinel R*V = invalid),
    and the predecessor speed index (A, V) clipped for table look-ups."""
    n = np.arange(R)[None, :, None]
    vo = np.arange(V)[None, None, :]
    d = np.asarray(da)[:, None, None]
    r = n - vo
    vi = vo - d
    ok = (r >= 0) & (vi >= 0) & (vi < V)
    idx = np.where(ok, r * V + vi, R * V)
    vi2 = np.clip(np.arange(V)[None, :] - np.asarray(da)[:, None], 0, V - 1)
    idx.setflags(write=False)
    vi2.setflags(write=False)
    return idx, vi2


def solve_speed_dp(p: SpeedDpProblem) -> SpeedDpResult:
    """Run the DP of the module docstring; returns the best profile (always, see BIG)."""
    R, V, K, dt, ds = p.R, p.V, p.K, p.dt, p.ds
    da = np.asarray(p.da)
    a_steps = da * ds / (dt * dt)
    idx, _ = _gather_index(R, V, tuple(int(x) for x in da))
    vg = p.speeds
    # Column 1 from (s = 0, v0): next row n has incoming speed index n.
    C = np.full((R, V), np.inf)
    Aacc = np.zeros((R, V))
    n1 = np.arange(min(R, V))
    a1 = (vg[n1] - p.v0) / dt
    ok1 = (a1 >= p.a_min - 1e-9) & (a1 <= p.a_max + 1e-9)
    if not np.any(ok1):  # initial speed off the grid's reach: take the nearest reachable speed
        err = np.abs(vg[n1] - np.clip(p.v0, 0, vg[n1[-1]]))
        ok1 = err == np.min(err)
    z1 = p.zone[1][n1, n1]
    c1 = np.where(z1, p.acc1_dec[n1], p.acc1_base[n1]) + p.w_jerk * ((a1 - p.a0) / dt) ** 2 * dt
    C[n1[ok1], n1[ok1]] = c1[ok1] + p.node_cost[1][n1[ok1], n1[ok1]]
    Aacc[n1, n1] = a1
    a_ok = ((a_steps >= p.a_min - 1e-9) & (a_steps <= p.a_max + 1e-9))[:, None]
    acc_base = np.where(a_ok, p.acc_base, np.inf)[:, None, :]
    acc_dec = np.where(a_ok, p.acc_dec, np.inf)[:, None, :]
    best_da = np.zeros((K + 1, R, V), dtype=np.int8)
    cand_cost = []  # (cost, column, flat state)
    rows_idx = np.arange(R)[:, None]
    vo_idx = np.arange(V)[None, :]
    top_mask = rows_idx + vo_idx >= R  # constant-speed continuation leaves the grid
    # Flat states leaving the top (C order, so the first minimum is the same state as over the
    # full masked array) and their speed index.
    top_flat = np.flatnonzero(top_mask)
    top_v = top_flat % V
    wj = p.w_jerk / dt
    RV = R * V
    Cext = np.empty(RV + 1)  # cost vector + the invalid-predecessor sentinel, reused per column
    Cext[RV] = np.inf
    Aext = np.empty(RV + 1)
    Aext[RV] = 0.0
    a_steps3 = a_steps[:, None, None]
    flat_rv = np.arange(RV)
    n_a = len(da)
    for k in range(1, K):
        if top_flat.size:
            tc = C.ravel()[top_flat] + (K - k) * p.top_cost[top_v]
            jt = int(np.argmin(tc))
            cand_cost.append((float(tc[jt]), k, int(top_flat[jt])))
        Cext[:RV] = C.ravel()
        Aext[:RV] = Aacc.ravel()
        g = Cext[idx]
        z = p.zone[k + 1]
        g += np.where(z[None], acc_dec, acc_base) if z.any() else acc_base
        if wj > 0:
            g += wj * (a_steps3 - Aext[idx]) ** 2
        b = np.argmin(g, axis=0)
        C = g.reshape(n_a, RV)[b.ravel(), flat_rv].reshape(R, V) + p.node_cost[k + 1]
        Aacc = a_steps[b]
        best_da[k + 1] = b
    j = int(np.argmin(C))
    cand_cost.append((float(C.flat[j]), K, j))
    cost, k_end, j_end = min(cand_cost, key=lambda c: c[0])
    if not np.isfinite(cost):
        raise RuntimeError("speed DP: no reachable state")  # cannot happen: column 1 always has one
    # Backtrack.
    n, vo = divmod(j_end, V)
    rows = [n]
    for k in range(k_end, 1, -1):
        d = int(da[best_da[k, n, vo]])
        n, vo = n - vo, vo - d
        rows.append(n)
    rows.reverse()
    s_nodes = np.concatenate([[0.0], np.asarray(rows, float) * ds])
    v_nodes = np.concatenate([[p.v0], np.diff(s_nodes) / dt])
    if k_end < K:  # continue at constant speed
        extra = np.arange(1, K - k_end + 1)
        s_nodes = np.concatenate([s_nodes, s_nodes[-1] + v_nodes[-1] * dt * extra])
        v_nodes = np.concatenate([v_nodes, np.full(len(extra), v_nodes[-1])])
    a_nodes = np.concatenate([[p.a0], np.diff(v_nodes) / dt])
    t = np.arange(K + 1) * dt
    return SpeedDpResult(t, s_nodes, v_nodes, a_nodes, cost, rows, cost < BIG_D2,
                         {"ds": ds, "rows": R, "speeds": V, "cols": K})


def profile_cost(p: SpeedDpProblem, rows: list[int]) -> float:
    """Cost of one row sequence n_1..n_k evaluated directly (reference for the DP; k < K only
    counts when the last state leaves the grid top). Uses the same tables, scalar arithmetic."""
    k_len = len(rows)
    if k_len == 0 or k_len > p.K:
        return float("inf")
    vg = p.speeds
    total = 0.0
    prev_s, v_in, a_prev = 0, None, p.a0
    for k, n in enumerate(rows, start=1):
        if not (0 <= n < p.R):
            return float("inf")
        step = n - prev_s
        if step < 0 or step >= p.V:
            return float("inf")
        v_out = vg[step]
        z = bool(p.zone[k][n, step])
        if v_in is None:
            a = (v_out - p.v0) / p.dt
            acc = p.acc1_dec[n] if z else p.acc1_base[n]
        else:
            a = (v_out - v_in) / p.dt
            vi = int(round(v_in * p.dt / p.ds))
            da = step - vi
            hits = np.flatnonzero(np.asarray(p.da) == da)
            if len(hits) == 0:
                return float("inf")
            acc = (p.acc_dec if z else p.acc_base)[int(hits[0]), step]
        if a < p.a_min - 1e-9 or a > p.a_max + 1e-9:
            return float("inf")
        total += acc + p.w_jerk * ((a - a_prev) / p.dt) ** 2 * p.dt
        total += p.node_cost[k][n, step]
        prev_s, v_in, a_prev = n, v_out, a
    if k_len < p.K:
        vo = prev_s - (rows[-2] if k_len >= 2 else 0)
        if prev_s + vo < p.R:
            return float("inf")
        total += (p.K - k_len) * p.top_cost[vo]
    return total


def _window_stats(arr: np.ndarray, centres: np.ndarray, half: int, fn) -> np.ndarray:
    """nan-aware min/max of ``arr`` (T,) over [c - half, c + half] for each centre index."""
    T = len(arr)
    pad = np.concatenate([np.full(half, np.nan), arr, np.full(half, np.nan)])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    sel = win[np.clip(centres, 0, T - 1)]
    with np.errstate(all="ignore"):
        allnan = np.all(np.isnan(sel), axis=1)
        out = fn(np.where(np.isnan(sel), np.inf if fn is np.min else -np.inf, sel), axis=1)
    return np.where(allnan, np.nan, out)


def build_dp_problem(graph: StGraph, phase: PhaseDecision, v0: float, a0: float, vehicle: Vehicle,
                     cfg: PlannerConfig) -> SpeedDpProblem:
    """Cost tables for the DP from the ST graph, the phase and the configuration."""
    g = cfg.st_grid
    dt = g.dt_s
    K = int(round(cfg.horizon_s / dt))
    v0 = max(float(v0), 0.0)
    T = cfg.horizon_s
    v_cap = max(v0, float(np.max(graph.limit_v))) + 1.0
    s_reach = min(v0 * T + 0.5 * g.a_max_mps2 * T * T, v_cap * T)
    s_max = max(min(s_reach, max(graph.path_end_d, 1.0)), 5.0)
    ds = max(g.ds_m, s_max / (g.max_rows - 1))
    R = int(np.ceil(s_max / ds)) + 1
    V = int(np.floor(v_cap * dt / ds)) + 2
    da = np.arange(int(np.ceil(g.a_min_mps2 * dt * dt / ds - 1e-9)), int(np.floor(g.a_max_mps2 * dt * dt / ds + 1e-9)) + 1)
    if not np.any(da == 0):
        da = np.union1d(da, [0])
    sg = np.arange(R) * ds
    vg = np.arange(V) * ds / dt
    wdec: SpeedWeights = cfg.dp_weights["decelerate"]
    base_phase = phase.phase if phase.phase != Phase.DECELERATE else Phase.CRUISE
    over_speed = phase.phase == Phase.DECELERATE and phase.constraint_id is None
    w: SpeedWeights = wdec if over_speed else cfg.dp_weights[base_phase.value]
    lim = graph.speed_limit_at(sg)
    grade = graph.grade_at(sg)
    vt = graph.target_at(sg) if graph.target_v is not None else v_target(lim, grade, vehicle, cfg)
    # Speed terms (R, V): incoming edge from row n - v_idx to n.
    pred = np.clip(np.arange(R)[:, None] - np.arange(V)[None, :], 0, R - 1)
    lim_edge = np.minimum(lim[:, None], lim[pred])
    over = np.maximum(vg[None, :] - lim_edge, 0.0)
    tol = ds / dt + np.maximum(v0 - lim_edge, 0.0)
    kk = np.arange(1, K + 1)
    t_idx = np.round(kk * dt / cfg.dt_s).astype(int)
    # Reference speed per (column, row): v_target capped by EHMPP's regen envelope of every
    # stop/lead constraint (`planner.phases.reference_cap`; no cap for the baseline).
    vref = np.minimum(vt[None, :], reference_cap(graph, t_idx, np.broadcast_to(sg, (K, R)), vehicle, cfg))
    vref = np.concatenate([vref[:1], vref])[:, :, None]  # (K + 1, R, 1)
    over_c = w.w_over * over ** 2 * dt
    hard = np.where(over > tol, BIG * (1.0 + over), 0.0)
    dv2 = (vg[None, None, :] - vref) ** 2
    speed = w.w_ref * dv2 * dt + (over_c + hard)[None]
    node = speed.copy()
    # Obstacles.
    half = int(round(0.5 * dt / cfg.dt_s))
    half_ot = half + int(round(cfg.safety.overtake_time_s / cfg.dt_s))
    grade0 = float(grade[0])
    for reg in graph.regions:
        _add_region_cost(node, reg, sg, vg, t_idx, half, half_ot, grade0, w, vehicle, cfg)
    zone = np.zeros((K + 1, R, V), bool)
    if over_speed:
        zone[:] = True  # decelerating toward a lower target speed: everywhere
    for reg in graph.regions:
        _add_zone(zone, reg, sg, vg, t_idx, grade0, vehicle, cfg)
    wd = wdec
    vfin = phase.v_final if phase.phase == Phase.DECELERATE else 0.0
    vi_spd = vg[vi_tab_for(da, V)]  # (A, V) predecessor speeds
    a_step = (da * ds / (dt * dt))[:, None]
    gr = np.full(vi_spd.shape, grade0)
    tb, mb = accel_targets(base_phase, vi_spd, np.full(vi_spd.shape, vt[0]), gr, vehicle, cfg)
    td, md = accel_targets(Phase.DECELERATE, vi_spd, np.full(vi_spd.shape, vt[0]), gr, vehicle, cfg, v_final=vfin)
    acc_base = w.w_acc * mb * (a_step - tb) ** 2 * dt
    acc_dec = wd.w_acc * md * (a_step - td) ** 2 * dt
    # The speed term inside the zone uses the decelerate phase's (small) reference weight.
    if zone.any():
        speed_d = wdec.w_ref * dv2 * dt + (wdec.w_over * over ** 2 * dt + hard)[None]
        node = np.where(zone, node - speed + speed_d, node)
    a1 = (vg[np.minimum(np.arange(R), V - 1)] - v0) / dt
    t0b, m0b = accel_targets(base_phase, np.array([v0]), vt[:1], np.array([grade0]), vehicle, cfg)
    t0d, m0d = accel_targets(Phase.DECELERATE, np.array([v0]), vt[:1], np.array([grade0]), vehicle, cfg, v_final=vfin)
    acc1_base = w.w_acc * m0b[0] * (a1 - t0b[0]) ** 2 * dt
    acc1_dec = wd.w_acc * m0d[0] * (a1 - t0d[0]) ** 2 * dt
    top = w.w_ref * (vg - vt[-1]) ** 2 * dt
    return SpeedDpProblem(dt, ds, K, R, V, da, v0, float(a0), g.a_min_mps2, g.a_max_mps2, node, zone,
                          acc_base, acc_dec, acc1_base, acc1_dec, max(w.w_jerk, wd.w_jerk), top)


def vi_tab_for(da: np.ndarray, V: int) -> np.ndarray:
    """Predecessor speed index (A, V) of each (step, incoming speed), clipped to the grid."""
    return np.clip(np.arange(V)[None, :] - np.asarray(da)[:, None], 0, V - 1)


def _add_zone(zone: np.ndarray, reg: StRegion, sg: np.ndarray, vg: np.ndarray, t_idx: np.ndarray,
              grade0: float, vehicle: Vehicle, cfg: PlannerConfig) -> None:
    """Mark the nodes inside this constraint's decelerate zone (gap <= d1(v -> v_f))."""
    if not reg.slows_ego:
        return
    lo = reg.lo[t_idx]
    if not np.any(np.isfinite(lo)):
        return
    v_f = reg.final_speed()
    d1 = trigger_distance(vg, np.full(len(vg), v_f), grade0, vehicle, cfg)  # (V,)
    gap = (lo - reg.hard_gap(cfg))[:, None] - sg[None, :]  # (K, R)
    z = np.isfinite(gap)[:, :, None] & (gap[:, :, None] <= d1[None, None, :]) & (vg > v_f + 0.2)[None, None, :]
    zone[1:] |= z


def _add_region_cost(node: np.ndarray, reg: StRegion, sg: np.ndarray, vg: np.ndarray, t_idx: np.ndarray,
                     half: int, half_ot: int, grade0: float, w: SpeedWeights, vehicle: Vehicle,
                     cfg: PlannerConfig) -> None:
    """Add one region's obstacle cost to ``node`` (K + 1, R, V) in place."""
    if reg.decision not in ("stop", "follow", "yield", "overtake"):
        return
    gap = reg.hard_gap(cfg)
    two_sided = reg.decision in ("yield", "overtake")
    lo = _window_stats(reg.lo, t_idx, half_ot if two_sided else half, np.min)  # (K,)
    if not np.any(np.isfinite(lo)):
        return
    bound = lo - gap
    v_f = reg.final_speed()
    d1, d2 = slow_distances(vg, np.full(len(vg), v_f), grade0, vehicle, cfg)  # (V,)
    closing = vg > v_f + 0.1
    d = bound[:, None] - sg[None, :]  # (K, R)
    valid = np.isfinite(d)
    dd = np.where(valid, d, np.inf)[:, :, None]
    soft = w.w_obs * (1.0 / np.maximum(dd - d2 + 1.0, 1.0) - 1.0 / (d1 - d2 + 1.0))
    cost = np.where((dd >= d2) & (dd < d1) & closing, soft, 0.0)
    cost += np.where((dd < d2) & (dd >= 0) & closing, BIG_D2 * (1.0 + d2 - dd), 0.0)
    if reg.decision == "overtake":  # pre-decided pass ahead: only the region itself is blocked
        cost[:] = 0.0
    if two_sided:
        hi = _window_stats(reg.hi, t_idx, half_ot, np.max) + cfg.safety.overtake_margin_m
        inside = (sg[None, :] >= bound[:, None]) & (sg[None, :] <= hi[:, None])
        depth = np.minimum(sg[None, :] - bound[:, None], hi[:, None] - sg[None, :])
        cost += np.where(inside, BIG * (1.0 + depth), 0.0)[:, :, None]
        ahead = sg[None, :] > hi[:, None]
        cost = np.where(ahead[:, :, None], 0.0, cost)
    else:
        cost += np.where(dd < 0, BIG * (1.0 - dd), 0.0)
    # Terminal: at the end of the horizon the ego must still be able to stop (or match a lead's
    # speed) before the bound at the terminal braking deceleration.
    b = cfg.safety.terminal_brake_mps2
    need = np.maximum(vg * vg - v_f * v_f, 0.0) / (2 * b)
    dend = dd[-1]
    if np.isfinite(bound[-1]) and not two_sided:
        cost[-1] += np.where((dend >= 0) & (need[None, :] > dend), BIG_D2 * (1.0 + need[None, :] - dend), 0.0)
    node[1:] += cost
