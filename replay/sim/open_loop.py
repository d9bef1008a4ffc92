"""Open-loop replay: plan from the logged ego state at every tick and compare with the log.

Nothing is executed: at each tick the planner gets the recorded ego state (interpolated at the
tick time), obstacles and signals, and its plan is compared with what the recorded driver then
did ``h`` seconds later (h = 1, 3, 5 s by default): position error (Euclidean, m) and speed error
(plan minus log, m/s). Horizons beyond the log's end are skipped (null).

The planner's rows in the results table carry the logged pose and speed of the tick, and as
``a`` the acceleration the plan commands for the next ``dt`` (so the acceleration histogram and
regen-band shares describe the planner's commands; energy and progress are the log's path).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import polars as pl

from planner.types import EgoState, PlanningRequest
from planner.vehicle import Vehicle
from replay.sim.closed_loop import tick_times
from replay.logs.drive import Drive
from replay.sim.longitudinal import command_from_plan
from replay.sim.results import TIMING_COLUMNS, DriverTrace, phase_str, plan_tick

HORIZONS_S = (1.0, 3.0, 5.0)

OPEN_LOOP_SCHEMA = {"driver": pl.Utf8, "tick": pl.Int64, "t": pl.Float64, "horizon_s": pl.Float64,
                    "disp_err_m": pl.Float64, "speed_err_mps": pl.Float64}


def run_open_loop(drive: Drive, planner: Any, vehicle: Vehicle, driver: str, logged: DriverTrace,
                  *, hz: float = 10.0, horizons: tuple[float, ...] = HORIZONS_S,
                  keep_plans: str = "compact",
                  progress: Callable[[int, int], None] | None = None, plans: Any = None,
                  ) -> tuple[DriverTrace, pl.DataFrame, Any]:
    """Open-loop replay of ``planner``; returns its trace, the error table, and the plans (appended
    to ``plans``, default a new list)."""
    times = tick_times(drive, hz)
    n = times.size
    dt = 1.0 / hz
    lt = logged.t
    yaw_u = np.unwrap(logged.yaw)
    at = lambda arr: np.interp(times, lt, arr)  # noqa: E731
    x, y, yaw, v = at(logged.x), at(logged.y), at(yaw_u), at(logged.v)
    acc, s, l = at(logged.a), at(logged.s), at(logged.l)
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    a_cmd = np.zeros(n)
    rung = np.zeros(n, np.int64)
    timings = {k: np.full(n, np.nan) for k in TIMING_COLUMNS}
    phase: list[str] = []
    plans = [] if plans is None else plans  # a list, or a sink such as PlanSpool
    err_rows: dict[str, list[Any]] = {k: [] for k in OPEN_LOOP_SCHEMA}
    t_end = float(lt[-1]) if lt.size else 0.0
    for k in range(n):
        t = float(times[k])
        req = PlanningRequest(ego=EgoState(x=float(x[k]), y=float(y[k]), yaw=float(yaw[k]),
                                           v=max(float(v[k]), 0.0), a=float(acc[k])),
                              route=drive.route, obstacles=drive.obstacles_at(t),
                              signals=drive.signals_at(t), t=t, s_hint=float(s[k]))
        plan = plan_tick(planner, req, driver, k, timings, rung, plans, keep_plans)
        phase.append(phase_str(plan.phase))
        tau = np.asarray(plan.t, float)
        tau = tau - tau[0]
        a_cmd[k] = command_from_plan(tau, np.asarray(plan.v, float), float(v[k]), dt)
        for h in horizons:
            if t + h > t_end + 1e-9 or h > tau[-1] + 1e-9:
                continue
            px, py, pv = (float(np.interp(h, tau, np.asarray(arr, float)))
                          for arr in (plan.x, plan.y, plan.v))
            lx, ly, lv = (float(np.interp(t + h, lt, arr)) for arr in (logged.x, logged.y, logged.v))
            for key, val in (("driver", driver), ("tick", k), ("t", t), ("horizon_s", float(h)),
                             ("disp_err_m", float(np.hypot(px - lx, py - ly))),
                             ("speed_err_mps", pv - lv)):
                err_rows[key].append(val)
        if progress is not None:
            progress(k + 1, n)
    trace = DriverTrace(driver=driver, t=times, s=s, l=l, x=x, y=y, yaw=yaw, v=v, a=a_cmd,
                        phase=phase, fallback_rung=rung, timings=timings, completed=True,
                        behind_m=0.0, end_reason="open_loop")
    return trace, pl.DataFrame(err_rows, schema=OPEN_LOOP_SCHEMA), plans
