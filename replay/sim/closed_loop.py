"""Closed-loop replay: a planner drives its own ego along the route through the recorded world.

From the logged ego's first state, at every tick (default 10 Hz) the planner gets the ego state,
the route, and the obstacles and signals recorded at that drive time (not reactive: a planner
that is slower or faster than the recorded driver meets the recorded world at its own time).
The ego then executes the first ``dt`` of the plan: longitudinally through
`replay.sim.longitudinal` (vehicle limits), laterally by taking the plan's path (l, x, y, yaw,
kappa) at the station actually reached, which is the plan's point at t = dt whenever the speed
was tracked exactly. The drive ends at the route's end or at the log's end; a planner left
behind at the log's end is reported (``completed`` False, ``behind_m``), not cut silently.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from planner.interp1d import interp
from planner.st_graph import unwrap_yaw
from planner.types import EgoState, PlanningRequest
from planner.vehicle import Vehicle
from replay.fast_construct import instance, require_plain
from replay.logs.drive import Drive
from replay.sim.longitudinal import command_from_plan, step
from replay.sim.results import TIMING_COLUMNS, DriverTrace, phase_str, plan_tick, project_path

require_plain(EgoState, PlanningRequest)

ProgressFn = Callable[[int, int, float], None]  # (ticks done, ticks total, share of the drive done)

ROUTE_END_TOL_M = 5.0  # stopped within this distance of the route end = arrived
ROUTE_END_HARD_M = 0.5  # this close to the end = arrived at any speed
BEHIND_TOL_M = 30.0  # at the log's end, further behind the logged ego than this = not completed


def tick_times(drive: Drive, hz: float) -> np.ndarray:
    """Drive times of the replay ticks: from the first ego sample to the last, every 1/hz s."""
    t = drive.ego["t"].to_numpy()
    if t.size == 0:
        return np.zeros(0)
    dt = 1.0 / hz
    n = int(math.floor((float(t[-1]) - float(t[0])) / dt + 1e-9)) + 1
    return float(t[0]) + dt * np.arange(n)


def _interp_path(plan: Any, s_new: float) -> tuple[float, float, float, float, float]:
    """(l, x, y, yaw, kappa) of the plan's path at route station ``s_new``."""
    ps = np.asarray(plan.s, float)
    if ps.size < 2 or ps[-1] - ps[0] < 1e-6:
        i = min(1, ps.size - 1)
        return (float(plan.l[i]), float(plan.x[i]), float(plan.y[i]), float(plan.yaw[i]),
                float(plan.kappa[i]))
    ps = np.maximum.accumulate(ps)  # guard against tiny numerical backsteps
    yaw = unwrap_yaw(np.asarray(plan.yaw, float))
    f = lambda arr: float(interp(s_new, ps, np.asarray(arr, float)))  # noqa: E731
    return f(plan.l), f(plan.x), f(plan.y), float(interp(s_new, ps, yaw)), f(plan.kappa)


def _request(x: float, y: float, yaw: float, v: float, a: float, kappa: float, route: Any,
             obstacles: Any, signals: Any, t: float, s_hint: float) -> PlanningRequest:
    """``PlanningRequest(ego=EgoState(x, y, yaw, v, a, kappa), route, obstacles, signals, t,
    s_hint)``, built as `replay.fast_construct.instance` does (once a tick; frozen dataclasses)."""
    ego = instance(EgoState, {"x": x, "y": y, "yaw": yaw, "v": v, "a": a, "kappa": kappa})
    return instance(PlanningRequest, {"ego": ego, "route": route, "obstacles": obstacles,
                                      "signals": signals, "t": t, "s_hint": s_hint})


def run_closed_loop(drive: Drive, planner: Any, vehicle: Vehicle, driver: str, *,
                    hz: float = 10.0, logged_s_end: float | None = None,
                    keep_plans: str = "compact", progress: ProgressFn | None = None,
                    behind_tol_m: float = BEHIND_TOL_M, plans: Any = None) -> tuple[DriverTrace, Any]:
    """Drive ``planner`` through ``drive`` in closed loop. Returns the trace and the plans
    (`PlanSnapshot` per tick with ``keep_plans="compact"``, the `Trajectory` with ``"full"``,
    none with ``"none"``) appended to ``plans`` (default: a new list). ``logged_s_end``: route
    station of the logged ego at the log's end (for ``behind_m``)."""
    route = drive.route
    times = tick_times(drive, hz)
    n_max = times.size
    dt = 1.0 / hz
    ego = drive.ego.sort("t")
    row0 = ego.row(0, named=True)
    x, y, yaw, v = float(row0["x"]), float(row0["y"]), float(row0["yaw"]), float(row0["v"])
    a0 = row0.get("a")
    a = float(a0) if a0 is not None and math.isfinite(a0) else 0.0
    kappa = 0.0
    s_arr, l_arr = project_path(route, np.array([x]), np.array([y]))
    s, l = float(s_arr[0]), float(l_arr[0])

    # per tick (t, s, l, x, y, yaw, v, a): Python lists, made arrays once at the end
    rows: list[tuple[float, ...]] = []
    timings = {k: np.full(n_max, np.nan) for k in TIMING_COLUMNS}
    rung = np.zeros(n_max, np.int64)
    phase: list[str] = []
    plans = [] if plans is None else plans  # a list, or a sink such as PlanSpool
    end_reason = "log_end"
    last_phase = "cruise"
    L = route.length_m
    s_start, route_left = s, max(L - ROUTE_END_TOL_M - s, 1.0)  # for the progress display
    n = 0
    for k, t in enumerate(times.tolist()):  # the same floats as float(times[k])
        arrived = s >= L - ROUTE_END_HARD_M or (s >= L - ROUTE_END_TOL_M and v < 0.2)
        n = k + 1
        if arrived:  # no plan on the arrival tick: the car still has the acceleration it had
            rows.append((t, s, l, x, y, yaw, v, a))
            phase.append(last_phase)
            end_reason = "route_end"
            break
        req = _request(x, y, yaw, v, a, kappa, route, drive.obstacles_at(t), drive.signals_at(t), t, s)
        plan = plan_tick(planner, req, driver, k, timings, rung, plans, keep_plans)
        last_phase = phase_str(plan.phase)
        phase.append(last_phase)
        tau = np.asarray(plan.t, float)
        tau = tau - tau[0]
        st = step(v, command_from_plan(tau, np.asarray(plan.v, float), v, dt), dt,
                  float(route.grade_at(s)), vehicle)
        rows.append((t, s, l, x, y, yaw, v, st.a))
        if progress is not None:
            # the drive ends at the route's end or the log's, whichever comes first
            progress(k + 1, n_max, min(1.0, max((k + 1) / n_max, (s - s_start) / route_left)))
        if k == n_max - 1:
            break  # the log ends: this row is the last state
        s_new = s + st.ds
        l, x, y, yaw, kappa = _interp_path(plan, s_new)
        s, v, a = s_new, st.v, st.a
    if progress is not None:
        progress(n_max, n_max, 1.0)
    table = np.array(rows, dtype=float).reshape(n, 8)
    trace_cols = {k: table[:, i].copy() for i, k in enumerate(("t", "s", "l", "x", "y", "yaw", "v", "a"))}
    behind = 0.0
    if end_reason == "log_end" and logged_s_end is not None:
        behind = max(0.0, float(logged_s_end) - float(trace_cols["s"][-1]))
    completed = end_reason == "route_end" or behind <= behind_tol_m
    return DriverTrace(driver=driver, phase=phase, fallback_rung=rung[:n],
                       timings={k: arr[:n] for k, arr in timings.items()}, completed=completed,
                       behind_m=behind, end_reason=end_reason, **trace_cols), plans
