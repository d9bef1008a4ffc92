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
from planner.kernels import speed_dp_backtrack, speed_dp_forward, speed_dp_tables
from planner.kernels.window_stats import window_stats
from planner.kernels.speed_dp_tables import BIG, BIG_D2
from planner.phases import PhaseDecision, accel_targets, reference_cap, slow_distances, trigger_distance
from planner.speed_targets import v_target
from planner.spat import stop_need
from planner.st_graph import StGraph, StRegion
from planner.types import Phase
from planner.vehicle import Vehicle

# BIG: "infinite" for hard violations (inside an ST region / beyond a stop / over the limit);
# BIG_D2: "infinite" below d2 (cannot slow enough even at a_dec_max). Defined with the kernel.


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
def _grid_index(R: int, V: int, da: tuple[int, ...]) -> dict[str, np.ndarray]:
    """Index tables of an (R, V) grid with steps ``da`` (read-only, cached): ``idx`` the flat
    predecessor index (A, R, V) into an (R*V + 1) cost vector (sentinel R*V = invalid), ``vi``
    the predecessor speed index (A, V) clipped for table look-ups, ``top_flat``/``top_v`` the
    states whose constant-speed continuation leaves the grid top (C order, so the first minimum is
    the same state as over the full masked array) and their speed index, ``pred`` the
    predecessor row (R, V) of each incoming edge clipped to the grid."""
    n = np.arange(R)[None, :, None]
    vo = np.arange(V)[None, None, :]
    d = np.asarray(da)[:, None, None]
    r = n - vo
    vi = vo - d
    ok = (r >= 0) & (vi >= 0) & (vi < V)
    top_flat = np.flatnonzero(np.arange(R)[:, None] + np.arange(V)[None, :] >= R)
    out = {"idx": np.where(ok, r * V + vi, R * V), "vi": vi_tab_for(np.asarray(da), V), "top_flat": top_flat,
           "top_v": top_flat % V, "pred": np.clip(np.arange(R)[:, None] - np.arange(V)[None, :], 0, R - 1)}
    for a in out.values():
        a.setflags(write=False)
    return out


def solve_speed_dp(p: SpeedDpProblem) -> SpeedDpResult:
    """Run the DP of the module docstring; returns the best profile (always, see BIG)."""
    R, V, K, dt, ds = p.R, p.V, p.K, p.dt, p.ds
    da = np.asarray(p.da)
    a_steps = da * ds / (dt * dt)
    gi = _grid_index(R, V, tuple(np.asarray(da).tolist()))
    idx = gi["idx"]
    vg = p.speeds
    # Column 1 from (s = 0, v0): next row n has incoming speed index n.
    C, Aacc = speed_dp_forward.column1(vg, p.v0, p.a0, dt, p.a_min, p.a_max, p.zone[1], p.acc1_dec, p.acc1_base,
                                       p.node_cost[1], p.w_jerk, R, V)
    a_ok = ((a_steps >= p.a_min - 1e-9) & (a_steps <= p.a_max + 1e-9))[:, None]
    acc_base = np.where(a_ok, p.acc_base, np.inf)
    acc_dec = np.where(a_ok, p.acc_dec, np.inf)
    top_flat = gi["top_flat"]
    C, best_da, top_c, top_s = speed_dp_forward.forward(C, Aacc, idx, acc_base, acc_dec, p.zone, p.node_cost,
                                                        a_steps, p.w_jerk / dt, top_flat,
                                                        p.top_cost[gi["top_v"]], K)
    # The cheapest end (a top exit or the last column) and the rows back to column 1.
    cost, k_end, rows_arr = speed_dp_backtrack.end_and_rows(C, top_c, top_s, bool(top_flat.size), best_da, da, K)
    if not np.isfinite(cost):
        raise RuntimeError("speed DP: no reachable state")  # cannot happen: column 1 always has one
    rows = rows_arr.tolist()
    s_nodes = np.concatenate([[0.0], rows_arr.astype(float) * ds])
    v_nodes = np.concatenate([[p.v0], (s_nodes[1:] - s_nodes[:-1]) / dt])
    if k_end < K:  # continue at constant speed
        extra = np.arange(1, K - k_end + 1)
        s_nodes = np.concatenate([s_nodes, s_nodes[-1] + v_nodes[-1] * dt * extra])
        v_nodes = np.concatenate([v_nodes, np.full(len(extra), v_nodes[-1])])
    a_nodes = np.concatenate([[p.a0], (v_nodes[1:] - v_nodes[:-1]) / dt])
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
    gi = _grid_index(R, V, tuple(np.asarray(da).tolist()))
    pred = gi["pred"]
    kk = np.arange(1, K + 1)
    t_idx = np.round(kk * dt / cfg.dt_s).astype(int)
    # Reference speed per (column, row): v_target capped by EHMPP's regen envelope of every
    # stop/lead constraint (`planner.phases.reference_cap`; no cap for the baseline).
    vref = np.minimum(vt[None, :], reference_cap(graph, t_idx, sg, vehicle, cfg, grid=True))
    vref = np.concatenate([vref[:1], vref])  # (K + 1, R)
    over_c, over_cd, hard = speed_dp_tables.speed_terms(lim, pred, vg, v0, ds, dt, w.w_over, wdec.w_over)
    # Obstacles and decelerate zones: small per-region vectors here, the (K + 1, R, V) tables in
    # one kernel (`planner.kernels.speed_dp_tables`).
    half = int(round(0.5 * dt / cfg.dt_s))
    half_ot = half + int(round(cfg.safety.overtake_time_s / cfg.dt_s))
    grade0 = float(grade[0])
    rc = [r for r in (_region_inputs(reg, vg, t_idx, half, half_ot, grade0, vehicle, cfg) for reg in graph.regions)
          if r is not None]
    zn = [z for z in (_zone_inputs(reg, vg, t_idx, grade0, vehicle, cfg) for reg in graph.regions) if z is not None]
    node, zone = speed_dp_tables.tables(
        vg, sg, vref, over_c, over_cd, hard, w.w_ref, wdec.w_ref, dt, w.w_obs,
        _stack([r[0] for r in rc], K), _stack([r[1] for r in rc], K), _stack([r[2] for r in rc], V),
        _stack([r[3] for r in rc], V), _stack([r[4] for r in rc], V, bool), _stack([r[5] for r in rc], V),
        np.array([r[6] for r in rc], np.int64), np.array([r[7] for r in rc], np.bool_), over_speed,
        _stack([z[0] for z in zn], K), _stack([z[1] for z in zn], V), _stack([z[2] for z in zn], V, bool))
    wd = wdec
    vfin = phase.v_final if phase.phase == Phase.DECELERATE else 0.0
    vi = gi["vi"]  # (A, V) predecessor speed index
    a_step = (da * ds / (dt * dt))[:, None]
    # The targets are element-wise in the speed: evaluated once per grid speed and at v0 (the
    # first step's), in one call per phase, then gathered for the (A, V) predecessor speeds
    # (the same numbers as evaluating them on (A, V) and on [v0] separately).
    v_eval = np.append(vg, v0)
    vt_eval = np.full(V + 1, vt[0])
    gr = np.full(V + 1, grade0)
    tb, mb = accel_targets(base_phase, v_eval, vt_eval, gr, vehicle, cfg)
    td, md = accel_targets(Phase.DECELERATE, v_eval, vt_eval, gr, vehicle, cfg, v_final=vfin)
    acc_base = w.w_acc * mb[vi] * (a_step - tb[vi]) ** 2 * dt
    acc_dec = wd.w_acc * md[vi] * (a_step - td[vi]) ** 2 * dt
    a1 = (vg[np.minimum(np.arange(R), V - 1)] - v0) / dt
    acc1_base = w.w_acc * mb[V] * (a1 - tb[V]) ** 2 * dt
    acc1_dec = wd.w_acc * md[V] * (a1 - td[V]) ** 2 * dt
    top = w.w_ref * (vg - vt[-1]) ** 2 * dt
    return SpeedDpProblem(dt, ds, K, R, V, da, v0, float(a0), g.a_min_mps2, g.a_max_mps2, node, zone,
                          acc_base, acc_dec, acc1_base, acc1_dec, max(w.w_jerk, wd.w_jerk), top)


def vi_tab_for(da: np.ndarray, V: int) -> np.ndarray:
    """Predecessor speed index (A, V) of each (step, incoming speed), clipped to the grid."""
    return np.clip(np.arange(V)[None, :] - np.asarray(da)[:, None], 0, V - 1)


def _stack(rows: list[np.ndarray], n: int, dtype=np.float64) -> np.ndarray:
    """Rows (each (n,)) as one C-contiguous (len(rows), n) array (also when there are none)."""
    if not rows:
        return np.zeros((0, n), dtype)
    return np.ascontiguousarray(np.array(rows, dtype))


def _zone_inputs(reg: StRegion, vg: np.ndarray, t_idx: np.ndarray, grade0: float, vehicle: Vehicle,
                 cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """This constraint's decelerate zone (gap <= d1(v -> v_f)) for the tables kernel: the gap
    bound per column (K,), d1 per speed (V,) and the speeds still closing on it (V,); None when
    it has no zone."""
    if not reg.holds_ego:
        return None
    lo = reg.lo[t_idx]
    if not np.any(np.isfinite(lo)):
        return None
    v_f = reg.final_speed()
    d1 = trigger_distance(vg, np.full(len(vg), v_f), grade0, vehicle, cfg)  # (V,)
    return lo - reg.hard_gap(cfg), np.asarray(d1, float), vg > v_f + 0.2


def _region_inputs(reg: StRegion, vg: np.ndarray, t_idx: np.ndarray, half: int, half_ot: int, grade0: float,
                   vehicle: Vehicle, cfg: PlannerConfig) -> tuple | None:
    """One region's obstacle-cost inputs for the tables kernel (see
    `planner.kernels.speed_dp_tables`): bound and hi per column (K,), d1, d2, closing and the
    terminal stopping need per speed (V,), mode and whether the terminal check applies; None
    when the region costs nothing."""
    if reg.decision not in ("stop", "follow", "yield", "overtake"):
        return None
    gap = reg.hard_gap(cfg)
    two_sided = reg.decision in ("yield", "overtake")
    lo = window_stats(reg.lo, t_idx, half_ot if two_sided else half)  # (K,)
    if not np.any(np.isfinite(lo)):
        return None
    bound = lo - gap
    v_f = reg.final_speed()
    d1, d2 = slow_distances(vg, np.full(len(vg), v_f), grade0, vehicle, cfg)  # (V,)
    if reg.window_end_s is not None:
        # A SPaT window (`planner.spat`): until it opens the ego must stay able to stop at the safe
        # deceleration (the red may outlast its promised end), not only at the braking limit.
        d2 = np.maximum(d2, stop_need(vg, cfg.spat.safe_decel_mps2, cfg.spat.brake_delay_s))
        d1 = np.maximum(d1, d2)
    closing = vg > v_f + 0.1
    hi = (window_stats(reg.hi, t_idx, half_ot, take_max=True) + cfg.safety.overtake_margin_m if two_sided
          else np.full(len(bound), np.nan))
    # Terminal: at the end of the horizon the ego must still be able to stop (or match a lead's
    # speed) before the bound at the terminal braking deceleration.
    b = cfg.safety.terminal_brake_mps2
    need = np.maximum(vg * vg - v_f * v_f, 0.0) / (2 * b)
    mode = {"yield": 1, "overtake": 2}.get(reg.decision, 0)
    terminal = bool(np.isfinite(bound[-1]) and not two_sided)
    return bound, hi, np.broadcast_to(d1, vg.shape), np.broadcast_to(d2, vg.shape), closing, need, mode, terminal
