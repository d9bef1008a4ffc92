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

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from planner.config import PlannerConfig, SpeedWeights
from planner.kernels import speed_dp_build, speed_dp_solve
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
    index: dict[str, np.ndarray] | None = None  # `_grid_index` of this grid (None: looked up)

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
    """Run the DP of the module docstring; returns the best profile (always, see BIG). The whole
    solve (column 1, forward pass, end choice, backtrack, profile) is one kernel call
    (`planner.kernels.speed_dp_solve`)."""
    R, V, K = p.R, p.V, p.K
    gi = p.index if p.index is not None else _grid_index(R, V, tuple(np.asarray(p.da).tolist()))
    cost, k_end, rows_arr, prof = speed_dp_solve.solve(
        p.v0, p.a0, p.dt, p.ds, p.a_min, p.a_max, p.w_jerk, R, V, K, p.da, p.zone, p.node_cost, p.acc_base,
        p.acc_dec, p.acc1_base, p.acc1_dec, p.top_cost, gi["idx"], gi["top_flat"], gi["top_v"])
    if not math.isfinite(cost):
        raise RuntimeError("speed DP: no reachable state")  # cannot happen: column 1 always has one
    return SpeedDpResult(prof[0], prof[1], prof[2], prof[3], cost, rows_arr.tolist(), cost < BIG_D2,
                         {"ds": p.ds, "rows": R, "speeds": V, "cols": K})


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
    v_cap = max(v0, float(graph.limit_v.max())) + 1.0
    s_reach = min(v0 * T + 0.5 * g.a_max_mps2 * T * T, v_cap * T)
    s_max = max(min(s_reach, max(graph.path_end_d, 1.0)), 5.0)
    ds = max(g.ds_m, s_max / (g.max_rows - 1))
    R = int(np.ceil(s_max / ds)) + 1
    V = int(np.floor(v_cap * dt / ds)) + 2
    gd = _grid(R, V, float(ds), float(dt), K, float(cfg.dt_s), float(g.a_min_mps2), float(g.a_max_mps2))
    da, sg, vg, t_idx, gi = gd.da, gd.sg, gd.vg, gd.t_idx, gd.index
    wdec: SpeedWeights = cfg.dp_weights["decelerate"]
    base_phase = phase.phase if phase.phase != Phase.DECELERATE else Phase.CRUISE
    over_speed = phase.phase == Phase.DECELERATE and phase.constraint_id is None
    w: SpeedWeights = wdec if over_speed else cfg.dp_weights[base_phase.value]
    lim = graph.speed_limit_at(sg)
    grade = graph.grade_at(sg)
    vt = graph.target_at(sg) if graph.target_v is not None else v_target(lim, grade, vehicle, cfg)
    # Reference speed per (column, row): v_target capped by EHMPP's regen envelope of every
    # stop/lead constraint (`planner.phases.reference_cap`; no cap for the baseline).
    cap = reference_cap(graph, t_idx, sg, vehicle, cfg, grid=True)
    grade0 = float(grade[0])
    # Obstacles and decelerate zones: small per-region vectors here, the tables in one kernel.
    half = int(round(0.5 * dt / cfg.dt_s))
    half_ot = half + int(round(cfg.safety.overtake_time_s / cfg.dt_s))
    rc = _region_inputs(graph.regions, vg, t_idx, half, half_ot, grade0, vehicle, cfg)
    zn = _zone_inputs(graph.regions, vg, t_idx, grade0, vehicle, cfg)
    vfin = phase.v_final if phase.phase == Phase.DECELERATE else 0.0
    # The targets are element-wise in the speed: evaluated once per grid speed and at v0 (the
    # first step's), in one call per phase; the kernel gathers them for the (A, V) predecessor
    # speeds (the same numbers as evaluating them on (A, V) and on [v0] separately).
    v_eval = np.empty(V + 1)
    v_eval[:V] = vg
    v_eval[V] = v0
    vt_eval = np.full(V + 1, vt[0])
    gr = np.full(V + 1, grade0)
    tb, mb = accel_targets(base_phase, v_eval, vt_eval, gr, vehicle, cfg)
    td, md = accel_targets(Phase.DECELERATE, v_eval, vt_eval, gr, vehicle, cfg, v_final=vfin)
    sc = np.array([v0, ds, dt, w.w_over, wdec.w_over, w.w_ref, wdec.w_ref, w.w_obs, w.w_acc, wdec.w_acc], float)
    node, zone, acc_base, acc_dec, acc1_base, acc1_dec, top = speed_dp_build.problem_tables(
        vg, sg, vt, cap, lim, gi["pred"], gi["vi"], da, gd.row_v, tb, mb, td, md, sc, over_speed, *rc, *zn)
    return SpeedDpProblem(dt, ds, K, R, V, da, v0, float(a0), g.a_min_mps2, g.a_max_mps2, node, zone,
                          acc_base, acc_dec, acc1_base, acc1_dec, max(w.w_jerk, wdec.w_jerk), top, gi)


def vi_tab_for(da: np.ndarray, V: int) -> np.ndarray:
    """Predecessor speed index (A, V) of each (step, incoming speed), clipped to the grid."""
    return np.clip(np.arange(V)[None, :] - np.asarray(da)[:, None], 0, V - 1)


@lru_cache(maxsize=64)
def _empty(shape: tuple[int, ...], dtype=np.float64) -> np.ndarray:
    """A zero-size array (cached: it holds no element that could change)."""
    return np.zeros(shape, dtype)


def _zone_inputs(regions: list[StRegion], vg: np.ndarray, t_idx: np.ndarray, grade0: float, vehicle: Vehicle,
                 cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """The decelerate zones (gap <= d1(v -> v_f)) for `planner.kernels.speed_dp_build`, one row
    per constraint that holds the ego and is present at some column: the gap bound per column
    (z, K) and [d1, closing] per speed (z, 2, V). The distances are element-wise in (v, v_f), so
    one call for every zone gives each row's numbers exactly."""
    gaps, v_fs = [], []
    for reg in regions:
        if not reg.holds_ego:
            continue
        lo = reg.lo[t_idx]
        if np.any(np.isfinite(lo)):
            gaps.append(lo - reg.hard_gap(cfg))
            v_fs.append(reg.final_speed())
    V = len(vg)
    if not gaps:
        return _empty((0, len(t_idx))), _empty((0, 2, V))
    vf = np.array(v_fs)[:, None]
    zn_v = np.empty((len(v_fs), 2, V))
    zn_v[:, 0] = trigger_distance(np.broadcast_to(vg, (len(v_fs), V)), vf, grade0, vehicle, cfg)
    zn_v[:, 1] = vg[None, :] > vf + 0.2
    return np.array(gaps), zn_v


_MODES = {"stop": 0, "follow": 0, "yield": 1, "overtake": 2}


def _region_inputs(regions: list[StRegion], vg: np.ndarray, t_idx: np.ndarray, half: int, half_ot: int,
                   grade0: float, vehicle: Vehicle, cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The obstacle-cost inputs of `planner.kernels.speed_dp_build`, one row per region that
    costs something (stop/follow/yield/overtake, present at some column): [bound, hi] per column
    (m, 2, K), [d1, d2, closing, terminal stopping need] per speed (m, 4, V), [mode, terminal
    check applies] (m, 2). The per-speed terms are element-wise in (v, v_f): computed for all
    rows at once they are each row's numbers."""
    bounds, his, v_fs, spat, modes = [], [], [], [], []
    K, V = len(t_idx), len(vg)
    for reg in regions:
        mode = _MODES.get(reg.decision)
        if mode is None:
            continue
        two_sided = mode != 0
        lo = window_stats(reg.lo, t_idx, half_ot if two_sided else half)  # (K,)
        if not np.any(np.isfinite(lo)):
            continue
        bounds.append(lo - reg.hard_gap(cfg))
        his.append(window_stats(reg.hi, t_idx, half_ot, take_max=True) + cfg.safety.overtake_margin_m
                   if two_sided else np.full(K, np.nan))
        v_fs.append(reg.final_speed())
        spat.append(reg.window_end_s is not None)
        modes.append(mode)
    m = len(modes)
    if not m:
        return _empty((0, 2, K)), _empty((0, 4, V)), _empty((0, 2), np.int64)
    vf = np.array(v_fs)[:, None]
    rc_k = np.empty((m, 2, K))
    rc_k[:, 0] = bounds
    rc_k[:, 1] = his
    rc_v = np.empty((m, 4, V))
    rc_v[:, 0], rc_v[:, 1] = slow_distances(np.broadcast_to(vg, (m, V)), vf, grade0, vehicle, cfg)
    w = np.array(spat)
    if w.any():
        # A SPaT window (`planner.spat`): until it opens the ego must stay able to stop at the safe
        # deceleration (the red may outlast its promised end), not only at the braking limit.
        d2 = np.maximum(rc_v[w, 1], stop_need(vg, cfg.spat.safe_decel_mps2, cfg.spat.brake_delay_s))
        rc_v[w, 1] = d2
        rc_v[w, 0] = np.maximum(rc_v[w, 0], d2)
    rc_v[:, 2] = vg[None, :] > vf + 0.1
    # Terminal: at the end of the horizon the ego must still be able to stop (or match a lead's
    # speed) before the bound at the terminal braking deceleration.
    b = cfg.safety.terminal_brake_mps2
    rc_v[:, 3] = np.maximum(vg * vg - vf * vf, 0.0) / (2 * b)
    rc_i = np.empty((m, 2), np.int64)
    rc_i[:, 0] = modes
    rc_i[:, 1] = np.isfinite(rc_k[:, 0, -1]) & (rc_i[:, 0] == 0)
    return rc_k, rc_v, rc_i


class _Grid(NamedTuple):
    """The arrays of a DP grid (read-only where cached)."""

    da: np.ndarray  # integer acceleration steps
    sg: np.ndarray  # row positions (R,)
    vg: np.ndarray  # grid speeds (V,)
    t_idx: np.ndarray  # fine-knot index of each column 1..K
    index: dict[str, np.ndarray]  # `_grid_index`
    row_v: np.ndarray  # (R,) speed index of the first step to each row (clipped to the grid)


def _grid(R: int, V: int, ds: float, dt: float, K: int, dt_fine: float, a_min: float, a_max: float) -> _Grid:
    """The grid of `build_dp_problem`: R rows every ds, V speeds, K columns every dt (fine knots
    every dt_fine), the integer steps of accelerations in [a_min, a_max]. The parts that do not
    depend on ds itself (ds varies continuously with the ego speed) come from a cache."""
    lo, hi = math.ceil(a_min * dt * dt / ds - 1e-9), math.floor(a_max * dt * dt / ds + 1e-9)
    da, ar_r, ar_v, t_idx, gi, row_v = _grid_steps(R, V, K, lo, hi, dt, dt_fine)
    return _Grid(da, ar_r * ds, ar_v * ds / dt, t_idx, gi, row_v)


@lru_cache(maxsize=256)
def _grid_steps(R: int, V: int, K: int, lo: int, hi: int, dt: float, dt_fine: float) -> tuple:
    """The integer parts of `_grid` (read-only, cached): the steps da = lo..hi (with 0), aranges
    of R and V, the columns' fine-knot indices, `_grid_index` and the speed index of the first
    step to each row."""
    da = np.arange(lo, hi + 1)
    if not np.any(da == 0):
        da = np.union1d(da, [0])
    out = (da, np.arange(R), np.arange(V), np.round(np.arange(1, K + 1) * dt / dt_fine).astype(int),
           _grid_index(R, V, tuple(da.tolist())), np.minimum(np.arange(R), V - 1))
    for a in out:
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    return out
