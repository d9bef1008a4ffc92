"""The energy-optimal oracle driver: the least net battery energy any driver could have used on
a drive, from the log's initial state to distance D at time T.

The oracle is CLAIRVOYANT: it knows the whole signal schedule and every lead vehicle's motion in
advance, which no real driver or planner does. It is a bound to measure planners against, not a
planner. It drives on the lane centre, longitudinally only.

Problem. Minimise the end-state-normalised net battery energy (`planner.end_state`: net minus
what the final kinetic energy would return through regen; the final speed is free) of a
longitudinal profile s(t) with s(0) = the log's initial station, v(0) and a(0) the log's, and
s(T) = s(0) + D, subject to:
  * speed <= the route limit, the planners' curvature limit (a_lat 2 m/s^2) and the vehicle's
    top speed, over every step's reach;
  * the front bumper never crosses a stop line during any step in which that line is red;
  * s(t) <= s_lead(t) - the planners' minimum gap (bumper to bumper) for every vehicle driving
    along the ego's lane ahead of it, at every 1/n_sub of a step (a car that enters the lane
    behind every feasible profile is no lead; matched to a replayed driver, only the cars that
    driver had ahead of it count: `replay.sim.oracle_world`);
  * acceleration within the vehicle's braking limit and its acceleration and traction-power
    limits (power checked at each step's end speed), jerk within the planners' jerk bounds;
  * grade from the route. Energy: `planner.energy.power_split`, the metrics' model, on n_sub
    sub-steps per step (the metrics' 10 Hz rule), so the oracle and a driver's executed trace
    are scored identically; the reported energy is `trace_energy` of the oracle's own trace.

Method: forward dynamic programming in time (`replay.sim.oracle_kernel`), steps of dt <= 1 s at
constant acceleration between grid speeds (quantum <= 0.25 m/s), positions exact on the lattice
of `replay.sim.oracle_grid`, nearby lattice points merged into buckets of ``bucket_m``. The
first step starts from the log's off-grid speed; the last step ends exactly at D at T with a
free (continuous) final speed. Jerk is checked against the acceleration of each cell's best
label (the planners' speed DP does the same for its jerk cost): exact when the bound does not
bind, otherwise a restriction; leaving a standstill is exempt (the brakes hold a stopped car,
its acceleration drops to 0 without a jerk). ``OracleConfig(jerk=False)`` drops it.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable

import numpy as np

from planner.config import SafetyConfig
from planner.end_state import normalised_net_kwh, recoverable_end_kwh_many
from planner.energy import EnergySummary, trace_energy
from planner.errors import UserError
from planner.route import Route
from planner.vehicle import Vehicle
from replay.logs.drive import Drive
from replay.sim.results import DriverTrace, phase_from_accel, project_path, route_heading
from replay.sim.oracle_grid import (Lattice, accel_cap, latest_times, make_lattice, step_caps, step_energy,
                                    step_tables)
from replay.sim.oracle_kernel import INF, dp_stage, next_walls
from replay.sim.oracle_world import LeadBound, RedIntervals, ahead_of, lead_bound, red_intervals, speed_cap

_J_PER_KWH = 3.6e6


@dataclass(frozen=True)
class OracleConfig:
    """Grid and constraint settings. ``dt_max_s``: longest time step (the step is T / ceil(T /
    dt_max_s)); ``dv_mps``: speed quantum; ``bucket_m``: positions merged per DP cell (0 = the
    exact lattice, dt dv / 2); ``n_sub``: energy sub-steps per step (10 = the metrics' 10 Hz);
    ``grade_quantum``: grade bins of the step-energy table (the reported energy uses the exact
    grade). Two passes (``corridor_m`` > 0): a coarse DP over every reachable position
    (``coarse_dv_mps``, ``coarse_bucket_m``) finds the corridor, the fine DP (``dv_mps``,
    ``bucket_m``) runs within ``corridor_m`` of it; ``corridor_m = 0``: the fine DP over every
    reachable position (exact on its grid, slower). Safety numbers are the planners'
    (`planner.config.SafetyConfig`)."""

    dt_max_s: float = 1.0
    dv_mps: float = 0.25
    bucket_m: float = 1.0
    corridor_m: float = 50.0
    coarse_dv_mps: float = 1.0
    coarse_bucket_m: float = 5.0
    n_sub: int = 10
    grade_quantum: float = 5e-4
    jerk: bool = True
    min_gap_m: float = SafetyConfig.min_gap_m
    a_lat_max_mps2: float = SafetyConfig.a_lat_max_mps2
    jerk_min_mps3: float = SafetyConfig.jerk_min_mps3
    jerk_max_mps3: float = SafetyConfig.jerk_max_mps3


@dataclass
class OracleResult:
    """The optimal profile (``t, s, v, a`` sampled ``n_sub`` times per step, ``a[i]`` applied
    over ``[t[i], t[i+1]]``), its energy (`trace_energy`), the end-state-normalised net energy
    and how the solve went (grid, cells, wall time)."""

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    energy: EnergySummary
    normalised_net_kwh: float
    time_s: float
    distance_m: float
    v_end_mps: float
    grid: dict[str, Any]
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def normalised_wh_per_km(self) -> float:
        """End-state-normalised net energy per km."""
        return self.normalised_net_kwh * 1e6 / self.distance_m if self.distance_m > 0 else float("nan")

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays)."""
        e = self.energy
        return {
            "clairvoyant": True,
            "time_s": self.time_s, "distance_m": self.distance_m, "v_end_mps": self.v_end_mps,
            "net_kwh": e.net_kwh, "wh_per_km": e.wh_per_km,
            "normalised_net_kwh": self.normalised_net_kwh,
            "normalised_wh_per_km": self.normalised_wh_per_km,
            "traction_kwh": e.traction_kwh, "regen_kwh": e.regen_kwh,
            "friction_kwh": e.friction_kwh, "aux_kwh": e.aux_kwh,
            "grid": self.grid, "stats": self.stats,
        }


@dataclass(frozen=True)
class _Start:
    t0: float
    s0: float
    v0: float
    a0: float


def initial_state(drive: Drive) -> _Start:
    """Time, route station, speed and acceleration of the log's first ego sample."""
    ego = drive.ego.sort("t")
    if ego.height < 2:
        raise UserError(drive.path, "the ego track has fewer than 2 samples in the chosen window")
    r = ego.row(0, named=True)
    s, _ = project_path(drive.route, np.array([r["x"]]), np.array([r["y"]]))
    a = r.get("a")
    return _Start(t0=float(r["t"]), s0=float(s[0]), v0=max(float(r["v"]), 0.0),
                  a0=float(a) if a is not None and math.isfinite(a) else 0.0)


@dataclass
class _World:
    """Everything per lattice point and per stage the DP reads."""

    lat: Lattice
    start: _Start
    cap: np.ndarray  # speed cap (m/s) at lattice points 0 .. p_end + 2J
    vstep: np.ndarray
    grade: np.ndarray  # at lattice points 0 .. p_end
    t_latest: np.ndarray  # latest time (from t0) to pass each lattice point and still arrive
    reds: RedIntervals
    leads: LeadBound
    vehicle: Vehicle
    cfg: OracleConfig
    route: Route
    t_total: float

    def walls(self, t_a: float, t_b: float) -> np.ndarray:
        """Stop lines red at any time in [t_a, t_b], as sorted ego-centre positions (lattice units)."""
        r = self.reds
        on = (r.t_from <= t_b) & (r.t_to > t_a)
        w = self.lat.units(np.unique(r.s_m[on]) - 0.5 * self.vehicle.length_m)
        return np.sort(w)

    def lead_sub(self, t_a: float) -> np.ndarray:
        """Lead bound (lattice units) at the n_sub sub-sample ends of the step from ``t_a``."""
        tau = (np.arange(self.cfg.n_sub) + 1) * self.lat.dt / self.cfg.n_sub
        return self.lat.units(self.leads.at(t_a + tau))

    def cap_at(self, s: float) -> float:
        """Speed cap (m/s) at one station."""
        return float(speed_cap(self.route, np.array([s]), self.vehicle, self.cfg.a_lat_max_mps2)[0])


def _world(drive: Drive, vehicle: Vehicle, start: _Start, s_end: float, dt: float,
           cfg: OracleConfig, t_total: float) -> _World:
    probe = np.linspace(start.s0, s_end, 64)
    v_top = float(max(np.max(speed_cap(drive.route, probe, vehicle, cfg.a_lat_max_mps2)), start.v0))
    v_top = min(max(v_top, float(np.max(drive.route.speed_limit_mps))), vehicle.v_max_mps)
    lat = make_lattice(start.s0, start.v0, s_end, dt, cfg.dv_mps, v_top)
    n_cap = max(lat.p_end, 0) + 2 * lat.J + 2
    cap = speed_cap(drive.route, lat.station(np.arange(n_cap)), vehicle, cfg.a_lat_max_mps2)
    vstep = step_caps(cap / lat.dv, lat.J)[:max(lat.p_end, 0) + 1]
    grade = drive.route.grade_at(lat.station(np.arange(max(lat.p_end, 0) + 1)))
    reds = red_intervals(drive)
    walls = [(float(lat.units(s_m - 0.5 * vehicle.length_m)), reds.t_from[reds.s_m == s_m] - start.t0,
              reds.t_to[reds.s_m == s_m] - start.t0) for s_m in np.unique(reds.s_m)]
    t_latest = latest_times(cap[:max(lat.p_end, 0) + 1], lat.q, t_total, walls)
    w = _World(lat=lat, start=start, cap=cap, vstep=vstep.astype(np.int32), grade=grade,
               t_latest=t_latest, reds=reds,
               leads=lead_bound(drive, vehicle, cfg.min_gap_m, _earliest_station(lat, start, t_latest)),
               vehicle=vehicle, cfg=cfg, route=drive.route, t_total=t_total)
    return w


def _earliest_station(lat: Lattice, start: _Start, t_latest: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The lowest station a feasible profile can be at, at absolute times ``t``: the first
    lattice point whose latest passing time (`latest_times`, never later than any real
    profile's) is not yet over (the start station before t0; -inf without a time limit)."""
    t_ok = np.maximum.accumulate(t_latest) if t_latest.size else t_latest

    def floor(t: np.ndarray) -> np.ndarray:
        tau = np.asarray(t, float) - start.t0
        if not t_ok.size or not np.isfinite(t_ok[-1]):
            return np.full(tau.shape, -np.inf)
        p = np.searchsorted(t_ok, tau - 1e-9, side="left")
        return np.where(tau <= 0.0, start.s0, lat.station(np.minimum(p, t_ok.size - 1)))
    return floor


def _jerk_bounds(cfg: OracleConfig, dt: float) -> tuple[float, float]:
    if not cfg.jerk:
        return -np.inf, np.inf
    return cfg.jerk_min_mps3 * dt - 1e-9, cfg.jerk_max_mps3 * dt + 1e-9


def _sub_positions(s0: np.ndarray, v0: np.ndarray, a: np.ndarray, dt: float, n_sub: int) -> np.ndarray:
    """Stations at the n_sub sub-sample ends of constant-acceleration steps, shape (n, n_sub)."""
    tau = (np.arange(n_sub) + 1) * dt / n_sub
    return s0[:, None] + v0[:, None] * tau[None, :] + 0.5 * a[:, None] * tau[None, :] ** 2


def _first_stage(w: _World) -> tuple[np.ndarray, ...]:
    """Cells reached by the first step, from the log's (off-grid) initial state."""
    lat, st, veh, cfg = w.lat, w.start, w.vehicle, w.cfg
    j1 = np.arange(lat.J)
    v1 = j1 * lat.dv
    a = (v1 - st.v0) / lat.dt
    p1 = j1.copy()
    ok = p1 <= lat.p_end
    pc = np.minimum(p1, max(lat.p_end, 0))
    g = 0.5 * (float(w.route.grade_at(st.s0)) + w.grade[pc])
    ok &= a >= -veh.max_decel_mps2 - 1e-9
    ok &= a <= accel_cap(v1, g, veh) + 1e-9
    run_min = np.minimum.accumulate(w.cap[:lat.J])  # the step spans lattice points 0 .. j1
    ok &= v1 <= np.minimum(w.cap_at(st.s0), run_min[j1]) + 1e-9
    lo, hi = _jerk_bounds(cfg, lat.dt)
    ok &= ((a - st.a0 >= lo) & (a - st.a0 <= hi)) | (st.v0 <= 0.0)
    walls = w.walls(st.t0, st.t0 + lat.dt)
    s1 = lat.station(p1)
    for wall_s in lat.station(walls):  # ego-centre stations at which the front is on a red line
        ok &= ~((st.s0 < wall_s) & (s1 >= wall_s - 1e-9))
    ub = w.leads.at(st.t0 + (np.arange(cfg.n_sub) + 1) * lat.dt / cfg.n_sub)
    subs = _sub_positions(np.full(lat.J, st.s0), np.full(lat.J, st.v0), a, lat.dt, cfg.n_sub)
    ok &= np.all(subs <= ub[None, :] + 1e-9, axis=1)
    ok &= lat.dt <= w.t_latest[pc] + 1e-9
    cost = step_energy(np.full(lat.J, st.v0), a, g, lat.dt, cfg.n_sub, veh)
    return j1[ok], p1[ok], cost[ok], a[ok]


def _final_step(w: _World, j: np.ndarray, p: np.ndarray, cost: np.ndarray, acc: np.ndarray,
                t_a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(feasible mask, final speed, objective J) of the last step from cells (j, p) at ``t_a``
    to exactly s_end at t_a + dt."""
    lat, veh, cfg = w.lat, w.vehicle, w.cfg
    s = lat.station(p)
    v = j * lat.dv
    v_end = 2.0 * (lat.s_end - s) / lat.dt - v
    a = (v_end - v) / lat.dt
    g = 0.5 * (w.grade[p] + float(w.route.grade_at(lat.s_end)))
    ok = v_end >= -1e-9
    v_end = np.maximum(v_end, 0.0)
    ok &= a >= -veh.max_decel_mps2 - 1e-9
    ok &= a <= accel_cap(v_end, g, veh) + 1e-9
    cap_end = w.cap_at(lat.s_end)
    suffix = np.minimum.accumulate(w.cap[:lat.p_end + 1][::-1])[::-1]
    ok &= np.maximum(v, v_end) <= np.minimum(suffix[p], cap_end) + 1e-9
    lo, hi = _jerk_bounds(cfg, lat.dt)
    ok &= ((a - acc >= lo) & (a - acc <= hi)) | (v <= 0.0)
    for wall in w.walls(t_a, t_a + lat.dt):
        ok &= ~((p < wall) & (lat.units(lat.s_end) >= wall - 1e-9))
    ub = w.leads.at(t_a + (np.arange(cfg.n_sub) + 1) * lat.dt / cfg.n_sub)
    ok &= np.all(_sub_positions(s, v, a, lat.dt, cfg.n_sub) <= ub[None, :] + 1e-9, axis=1)
    e = step_energy(v, a, g, lat.dt, cfg.n_sub, veh)
    credit = recoverable_end_kwh_many(v_end, veh) * _J_PER_KWH
    return ok, v_end, cost + e - credit


def solve_oracle(drive: Drive, vehicle: Vehicle, time_s: float, distance_m: float,
                 config: OracleConfig | None = None,
                 progress: Callable[[str, int, int], None] | None = None) -> OracleResult:
    """The energy-optimal profile over ``drive`` covering ``distance_m`` in ``time_s`` (module
    doc). `UserError` for impossible T/D (naming the minimum feasible time when T is too short).
    ``progress(pass, stage, stages)`` hears each time stage of the DP (``coarse``, ``fine``)."""
    cfg = config or OracleConfig()
    for name, val in (("--time", time_s), ("--distance", distance_m)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise UserError(name, f"must be a positive number of {'seconds' if name == '--time' else 'metres'}, got {val!r}")
    if not (0 < cfg.dv_mps <= 0.25 + 1e-12 and 0 < cfg.dt_max_s <= 1.0 + 1e-12):
        raise UserError("oracle", "the grid must have dt <= 1 s and dv <= 0.25 m/s")
    c0 = time.perf_counter()
    start = initial_state(drive)
    s_end = start.s0 + float(distance_m)
    if s_end > drive.route.length_m + 1e-6:
        raise UserError("--distance", f"{distance_m:.1f} m from the start (station {start.s0:.1f} m) "
                                      f"runs past the route end ({drive.route.length_m:.1f} m)")
    K = max(1, int(math.ceil(time_s / cfg.dt_max_s - 1e-9)))
    dt = float(time_s) / K
    w = _world(drive, vehicle, start, s_end, dt, cfg, float(time_s))
    if float(w.t_latest[0]) < -dt and K > 1:
        _too_short(drive, vehicle, start, distance_m, time_s, cfg)
    first, corridor, coarse = None, None, {}
    if cfg.corridor_m > 0:
        first, corridor, coarse = _coarse_pass(drive, vehicle, start, s_end, dt, K, cfg, float(time_s), progress)
        coarse["coarse_s"] = round(time.perf_counter() - c0, 3)
    out = _forward(w, K, float(time_s), keep=True, corridor=corridor,
                   progress=_pass(progress, "fine" if corridor is not None else "solve"))
    if out is None and corridor is not None:
        out = first  # a merge in the fine corridor dead-ended: keep the coarse optimum
        coarse["refined"] = False
    if out is None:
        _too_short(drive, vehicle, start, distance_m, time_s, cfg)
    v_grid, s_grid, stats = out
    stats.update(coarse)
    stats["solve_s"] = round(time.perf_counter() - c0, 3)
    return _result(w, v_grid, s_grid, float(time_s), float(distance_m), stats)


def _coarse_pass(drive: Drive, vehicle: Vehicle, start: _Start, s_end: float, dt: float, K: int,
                 cfg: OracleConfig, time_s: float, progress: Callable[[str, int, int], None] | None
                 ) -> tuple[Any, tuple[np.ndarray, np.ndarray] | None, dict[str, Any]]:
    """The coarse DP that gives the fine pass its corridor: (its result or None, the corridor
    or None, its stats). Grids are tried coarsest first. Near the fastest feasible time (a
    matched driver who kept to the caps, or drove above them) a 1 m/s grid, whose speeds sit up
    to 1 m/s under a cap, finds no profile where the fine grid does (5 m cells: aggressive_us06
    at 560 s) or a corridor far from the optimum (2 m cells: 143 vs 124 Wh/km there); a
    0.5 m/s, 2 m grid finds the optimum's corridor (within 0.2 %) at 4-5x the coarse cost.
    If no grid finds a profile, there is no corridor and the fine pass searches everything."""
    grids = [(max(cfg.coarse_dv_mps, cfg.dv_mps), cfg.coarse_bucket_m)]
    finer = (max(min(cfg.coarse_dv_mps, 0.5), cfg.dv_mps), min(cfg.coarse_bucket_m, 2.0))
    if finer != grids[0]:
        grids.append(finer)
    for tried, (dv, bucket) in enumerate(grids):
        wc = _world(drive, vehicle, start, s_end, dt, replace(cfg, dv_mps=dv, bucket_m=bucket), time_s)
        first = _forward(wc, K, time_s, keep=True, progress=_pass(progress, "coarse"))
        if first is not None:
            stats = {"coarse_" + k: v for k, v in first[2].items()}
            stats.update(coarse_dv_mps=dv, coarse_bucket_m=bucket, coarse_retries=tried)
            return first, (first[1] - cfg.corridor_m, first[1] + cfg.corridor_m), stats
    return None, None, {"coarse_failed": True, "coarse_retries": len(grids)}


def _too_short(drive: Drive, vehicle: Vehicle, start: _Start, distance_m: float, time_s: float,
               cfg: OracleConfig) -> None:
    t_min = min_feasible_time(drive, vehicle, distance_m, cfg, start=start)
    if t_min is None:
        raise UserError("--distance", f"{distance_m:.1f} m cannot be covered on this log within "
                                      "the vehicle's limits, the signals and the lead vehicles")
    if t_min > time_s:
        raise UserError("--time", f"{time_s:.1f} s is too short to cover {distance_m:.1f} m: the "
                                  f"minimum feasible time is about {t_min:.0f} s")
    raise UserError("--time", f"no profile covers {distance_m:.1f} m in exactly {time_s:.1f} s on "
                              "this grid within the limits, signals and leads, though the minimum "
                              f"feasible time is about {t_min:.0f} s (try a slightly longer time)")


def min_feasible_time(drive: Drive, vehicle: Vehicle, distance_m: float,
                      config: OracleConfig | None = None, *, start: _Start | None = None,
                      t_max_s: float | None = None) -> float | None:
    """The earliest time (s, on a 1 s grid) at which any profile within the oracle's
    constraints can have covered ``distance_m`` (None if none can by ``t_max_s``)."""
    cfg = config or OracleConfig()
    start = start or initial_state(drive)
    s_end = start.s0 + float(distance_m)
    dt = cfg.dt_max_s
    w = _world(drive, vehicle, start, s_end, dt, cfg, float("inf"))
    fast = latest_times(w.cap[:max(w.lat.p_end, 0) + 1], w.lat.q, 0.0, [])[0]  # -(time at the caps)
    horizon = t_max_s if t_max_s is not None else 4.0 * float(-fast) + 600.0
    return _forward(w, int(math.ceil(horizon / dt)), float("inf"), keep=False)


def _pass(progress: Callable[[str, int, int], None] | None, name: str) -> Callable[[int, int], None] | None:
    return None if progress is None else (lambda k, n: progress(name, k, n))


def _forward(w: _World, K: int, t_total: float, keep: bool,
             corridor: tuple[np.ndarray, np.ndarray] | None = None,
             progress: Callable[[int, int], None] | None = None):
    """Run the DP. ``keep``: the cost DP over K steps, returning (speeds, stations, stats) or
    None if infeasible; ``corridor``: (lowest, highest) station at each grid time 0..K.
    Otherwise a reachability sweep (labels keep the furthest position): the first time the end
    can be reached in one more step, or None."""
    lat, cfg, st = w.lat, w.cfg, w.start
    m = max(1, int(round(cfg.bucket_m / lat.q))) if cfg.bucket_m > 0 else 1
    tabs = step_tables(lat.J, lat.dt, lat.dv, w.grade if w.grade.size else np.zeros(1),
                       cfg.grade_quantum, cfg.n_sub, w.vehicle)
    energy = tabs.energy
    if not keep:  # reachability: the cheapest label is the furthest one
        d = np.arange(tabs.d_min, tabs.d_min + energy.shape[2])
        energy = np.where(np.isfinite(energy), -(2 * np.arange(lat.J)[None, :, None] + d[None, None, :]) * 1.0, INF)
    jlo, jhi = _jerk_bounds(cfg, lat.dt)
    def window(k: int) -> tuple[int, int]:
        if corridor is None:
            return -1, lat.p_end
        return (int(math.ceil(float(lat.units(corridor[0][k])) - 1e-9)),
                min(lat.p_end, int(math.floor(float(lat.units(corridor[1][k])) + 1e-9))))

    j1, p1, c1, a1 = _first_stage(w)
    lo1, hi1 = window(1)
    keep1 = (p1 >= lo1) & (p1 <= hi1)
    j1, p1, c1, a1 = j1[keep1], p1[keep1], c1[keep1], a1[keep1]
    if j1.size == 0:
        return None
    nb = int(p1.max()) // m + 1
    cost = np.full((lat.J, nb), INF)
    pos = np.zeros((lat.J, nb), np.int64)
    acc = np.zeros((lat.J, nb), np.float32)
    b = p1 // m
    cost[j1, b] = c1 if keep else -p1.astype(float)
    pos[j1, b] = p1
    acc[j1, b] = a1
    b_off = 0
    backs: list[tuple[int, np.ndarray]] = [(0, np.zeros((lat.J, nb), np.int8))]
    cells = int(j1.size)
    peak = nb * lat.J
    # cells of stage k (time k dt) -> stage k + 1; the cost DP stops at stage K - 1, whose cells
    # take the exact last step to the end at K dt = T
    for k in range(1, K - 1 if keep else K):
        t_a = st.t0 + k * lat.dt
        if progress is not None:
            progress(k, K)
        if not keep:
            jj, bb = np.nonzero(np.isfinite(cost))
            ok, _, _ = _final_step(w, jj, pos[jj, bb], np.zeros(jj.size), acc[jj, bb], t_a)
            if ok.any():
                return (k + 1) * lat.dt
        wn = next_walls(cost, pos, w.walls(t_a, t_a + lat.dt))
        ub = w.lead_sub(t_a)
        reached = np.isfinite(cost)
        p_lo = int(pos[reached].min())
        w_lo, w_hi = window(k + 1)
        p_hi = min(int(pos[reached].max()) + 2 * (lat.J - 1), w_hi)
        p_lo = max(p_lo, w_lo)
        if p_hi < p_lo:
            return None
        b_lo, b_hi = p_lo // m, p_hi // m
        nbn = b_hi - b_lo + 1
        cost_n = np.full((lat.J, nbn), INF)
        pos_n = np.zeros((lat.J, nbn), np.int64)
        acc_n = np.zeros((lat.J, nbn), np.float32)
        back_n = np.zeros((lat.J, nbn), np.int8)
        dp_stage(cost, pos, acc, wn, cost_n, pos_n, acc_n, back_n, b_lo, m, w.vstep, w.grade,
                 tabs.g_lo, tabs.g_q, energy, tabs.d_cap, tabs.d_min, jlo, jhi, ub, float(ub.min()),
                 w.t_latest + 1e-9, (k + 1) * lat.dt, w_lo, w_hi, lat.dv, lat.dt, lat.q)
        peak = max(peak, nbn * lat.J)
        hit = np.isfinite(cost_n)
        cols = np.nonzero(hit.any(axis=0))[0]
        if cols.size == 0:
            return None
        c_lo, c_hi = int(cols[0]), int(cols[-1]) + 1
        cost, pos, acc = cost_n[:, c_lo:c_hi], pos_n[:, c_lo:c_hi], acc_n[:, c_lo:c_hi]
        b_off = b_lo + c_lo
        cells += int(hit.sum())
        if keep:
            backs.append((b_off, np.ascontiguousarray(back_n[:, c_lo:c_hi])))
    if not keep:
        return None
    jj, bb = np.nonzero(np.isfinite(cost))
    t_a = st.t0 + (K - 1) * lat.dt
    if K == 1:  # a single step straight from the initial state
        return _single_step(w, t_total)
    ok, v_end, obj = _final_step(w, jj, pos[jj, bb], cost[jj, bb], acc[jj, bb], t_a)
    if not ok.any():
        return None
    i = int(np.argmin(np.where(ok, obj, np.inf)))
    j, p = int(jj[i]), int(pos[jj[i], bb[i]])
    speeds, stations = [float(v_end[i])], [lat.s_end]
    for k in range(K - 1, 0, -1):
        speeds.append(j * lat.dv)
        stations.append(float(lat.station(p)))
        if k == 1:
            break
        d = int(backs[k - 1][1][j, p // m - backs[k - 1][0]])
        j0 = j - d
        p, j = p - (j0 + j), j0
    if p != j:  # stage 1 sits at lattice point j1: anything else is a back-pointer bug
        raise RuntimeError(f"oracle back-tracking reached p={p} at stage 1 for speed index {j}")
    speeds.append(st.v0)
    stations.append(st.s0)
    stats = {"stages": K, "bucket_lattice_points": m, "cells_reached": cells,
             "peak_cells_per_stage": int(peak),
             "back_pointer_mb": round(sum(b.nbytes for _, b in backs) / 1e6, 1)}
    return np.array(speeds[::-1]), np.array(stations[::-1]), stats


def _single_step(w: _World, t_total: float):
    raise UserError("--time", f"{t_total:.2f} s is a single oracle step; give at least 2 s")


def _result(w: _World, v_grid: np.ndarray, s_grid: np.ndarray, time_s: float, distance_m: float,
            stats: dict[str, Any]) -> OracleResult:
    """Sample the grid profile n_sub times per step and score it as the metrics do."""
    lat, cfg, st = w.lat, w.cfg, w.start
    n = cfg.n_sub
    a_step = np.diff(v_grid) / lat.dt
    tau = np.arange(n) * lat.dt / n
    t = (st.t0 + np.arange(v_grid.size - 1)[:, None] * lat.dt + tau[None, :]).ravel()
    v = (v_grid[:-1, None] + a_step[:, None] * tau[None, :]).ravel()
    s = (s_grid[:-1, None] + v_grid[:-1, None] * tau[None, :] + 0.5 * a_step[:, None] * tau[None, :] ** 2).ravel()
    a = np.repeat(a_step, n)
    t = np.append(t, st.t0 + time_s)
    v = np.append(v, v_grid[-1])
    s = np.append(s, s_grid[-1])
    a = np.append(a, a_step[-1])
    v = np.maximum(v, 0.0)
    e = trace_energy(t, v, None, w.route.grade_at(s), w.vehicle)
    grid = {"dt_s": lat.dt, "dv_mps": lat.dv, "lattice_m": lat.q,
            "bucket_m": lat.q * stats.get("bucket_lattice_points", 1), "n_sub": n,
            "jerk_checked": cfg.jerk}
    return OracleResult(t=t, s=s, v=v, a=a, energy=e,
                        normalised_net_kwh=normalised_net_kwh(e.net_kwh, float(v[-1]), w.vehicle),
                        time_s=time_s, distance_m=distance_m, v_end_mps=float(v[-1]), grid=grid,
                        stats=stats)


def oracle_trace(result: OracleResult, drive: Drive) -> DriverTrace:
    """The oracle as the driver ``oracle`` of the results table: on the lane centre (l = 0),
    x, y and yaw from the route centerline at its stations."""
    route = drive.route
    x = np.interp(result.s, route.s, route.centerline[:, 0])
    y = np.interp(result.s, route.s, route.centerline[:, 1])
    n = result.t.size
    return DriverTrace(driver="oracle", t=result.t, s=result.s, l=np.zeros(n), x=x, y=y,
                       yaw=route_heading(route, result.s), v=result.v, a=result.a,
                       phase=phase_from_accel(result.a), fallback_rung=np.zeros(n, np.int64),
                       timings={}, completed=True, behind_m=0.0, end_reason="route_end")


def oracle_driver(drive: Drive, vehicle: Vehicle, matched: DriverTrace,
                  config: OracleConfig | None = None) -> tuple[DriverTrace | None, dict[str, Any]]:
    """The oracle as a fourth driver of a replay, matched to ``matched``'s trip time and distance
    (its executed trace as the metrics measure it), bounded by the vehicles ``matched`` had ahead
    of it (`replay.sim.oracle_world.ahead_of`). Never raises: on any failure the trace is
    None and the info says why, so the other drivers' results are written regardless.
    Info: ``{"ok", "match", "time_s", "distance_m", "reason", "summary"}``."""
    info: dict[str, Any] = {"ok": False, "match": matched.driver, "clairvoyant": True, "reason": None}
    try:
        e = trace_energy(matched.t, matched.v, None, drive.route.grade_at(matched.s), vehicle)
        info["time_s"], info["distance_m"] = e.duration_s, e.distance_m
        # the cars the matched driver had ahead of it (`ahead_of`): its own profile stays feasible
        result = solve_oracle(ahead_of(drive, matched.t, matched.s), vehicle, e.duration_s, e.distance_m, config)
    except UserError as err:
        info["reason"] = err.problem
        return None, info
    except Exception as err:  # noqa: BLE001 - the oracle must never spoil the other drivers
        info["reason"] = f"oracle failed: {err!r}"
        return None, info
    info["ok"] = True
    info["summary"] = result.summary()
    return oracle_trace(result, drive), info


def oracle_frontier(drive: Drive, vehicle: Vehicle, distance_m: float, times_s: list[float],
                    config: OracleConfig | None = None) -> list[dict[str, Any]]:
    """The oracle's energy as a function of trip time over the same distance: one solve per
    time in ``times_s`` (sorted); ``{"time_s", "normalised_net_kwh", "net_kwh", "wh_per_km",
    "normalised_wh_per_km"}`` per feasible time, ``{"time_s", "reason"}`` for the others."""
    out: list[dict[str, Any]] = []
    for t in sorted(float(x) for x in times_s):
        try:
            r = solve_oracle(drive, vehicle, t, distance_m, config)
        except UserError as err:
            out.append({"time_s": t, "reason": err.problem})
            continue
        out.append({"time_s": t, "normalised_net_kwh": r.normalised_net_kwh,
                    "net_kwh": r.energy.net_kwh, "wh_per_km": r.energy.wh_per_km,
                    "normalised_wh_per_km": r.normalised_wh_per_km})
    return out


def config_dict(cfg: OracleConfig) -> dict[str, Any]:
    """``OracleConfig`` as a plain dict."""
    return asdict(cfg)


__all__ = ["OracleConfig", "OracleResult", "solve_oracle", "min_feasible_time",
           "oracle_trace", "oracle_driver", "oracle_frontier", "initial_state", "config_dict"]
