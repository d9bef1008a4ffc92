"""The shared planning pipeline: `Planner(vehicle, config).plan(request) -> Trajectory`.

Stages (each its own module; timings in `Diagnostics.stage_ms`):
  1. reference_line  window of the route's smoothed reference line around the ego's projection
  2. obstacles       static obstacles as SL boxes (path stack); decide whether the path stage runs
  3. path_dp         lattice DP (path engineer's)
  4. path_qp         piecewise-jerk path QP (path engineer's)
  -  st_graph        obstacles/stop lines into the ST graph along the chosen path
  5. speed_dp        ST-graph DP with phase costs
  6. speed_qp        piecewise-jerk speed QP, with the failure ladder of `planner.fallback` (7)

EHMPP and the baseline are the same code with different `PlannerConfig`s (`make_planner`).
A Planner is stateful across cycles: it keeps the last good path (used when the path stage
fails) and the previous phase decision (hysteresis of the phase rule).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from planner.clearance import pass_speed_caps
from planner.config import PlannerConfig, default_config, ehmpp_config
from planner.cruise import check_top_speed, parse_cruise
from planner.emergency import assess, emergency_problem
from planner.lane_traffic import traffic_ghosts
from planner.errors import UserError
from planner.obstacle_tracks import ObstacleMemory, ObstacleTracker
from planner.fallback import SpeedOutcome, closed_form_stop, solve_with_fallback
from planner.phases import PhaseDecision, select_phase
from planner.path_dp import plan_path_dp
from planner.path_qp import plan_path_qp
from planner.reference_line import ReferenceLine
from planner.sl_obstacles import sl_boxes
from planner.speed_dp import build_dp_problem, solve_speed_dp
from planner.speed_qp import build_speed_qp, dp_profile_at, finalize_decisions
from planner.speed_targets import stop_distances_fast, v_opt_fast
from planner.coasting import coast_into_limits
from planner.spat import apply_spat
from planner.st_graph import PathGeom, build_st_graph
from planner.types import Diagnostics, FallbackRung, Phase, PlanningRequest, Trajectory
from planner.vehicle import Vehicle
from planner.kernels import ev_targets


@dataclass
class _WorldPath:
    """A path kept in world coordinates (the last good one), re-anchored each cycle."""

    s: np.ndarray
    l: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    kappa: np.ndarray


class Planner:
    """One planner instance (EHMPP or baseline, by configuration). Not thread safe."""

    def __init__(self, vehicle: Vehicle, config: PlannerConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config or ehmpp_config()
        check_top_speed(parse_cruise(self.config.strategy.cruise), vehicle.v_max_mps)
        self._last_path: _WorldPath | None = None
        self._prev_phase: PhaseDecision | None = None
        self._path_state: dict[str, Any] = {}
        self._tracks = ObstacleTracker()
        self._memory = ObstacleMemory(self.config.emergency.hold_missing_s)

    # ------------------------------------------------------------------------------------
    def plan(self, request: PlanningRequest) -> Trajectory:
        """Plan one cycle. Always returns a trajectory (81 points by default); if anything
        unexpected fails, a closed-form stop along the last good path, rung FALLBACK_STOP."""
        t0 = time.perf_counter()
        try:
            return self._plan(request, t0)
        except Exception as exc:  # a plan must always come back; the reason says what broke
            return self._emergency(request, f"pipeline error: {type(exc).__name__}: {exc}", t0)

    def _plan(self, req: PlanningRequest, t0: float) -> Trajectory:
        cfg, veh = self.config, self.vehicle
        ego = req.ego
        diag = Diagnostics()
        ms = diag.stage_ms
        if not (math.isfinite(ego.x) and math.isfinite(ego.y) and math.isfinite(ego.yaw) and math.isfinite(ego.v)
                and math.isfinite(ego.a)):
            raise ValueError(f"non-finite ego state {ego}")
        v0 = max(float(ego.v), 0.0)
        # obstacle tracks (acceleration estimates) and perception dropouts held for a moment
        tic = time.perf_counter()
        accel = self._tracks.update(req.t, req.obstacles)
        held, accel = self._memory.fill(req.t, req.obstacles, accel, cfg.emergency.brake_threshold_mps2)
        if len(held) != len(req.obstacles):
            req = replace(req, obstacles=held)
        tracks_ms = (time.perf_counter() - tic) * 1e3  # counted with the ST graph (its user)
        # ---- 1. reference line ------------------------------------------------------------
        tic = time.perf_counter()
        d1_now, _ = stop_distances_fast(v0, 0.0, float(req.route.grade_at(req.s_hint if req.s_hint is not None else 0.0)), veh)
        length = min(max(cfg.path_length_min_m, v0 * cfg.horizon_s + 0.5 * veh.max_accel_mps2 * cfg.horizon_s ** 2,
                          float(d1_now) + 20.0), 400.0)
        full = ReferenceLine.for_route(req.route)
        ref, s_ego, l_ego = full.around(ego.x, ego.y, s_hint=req.s_hint, behind_m=10.0, ahead_m=length + 20.0)
        ms["reference_line"] = (time.perf_counter() - tic) * 1e3
        # ---- 2-4. obstacles into the frame, path DP, path QP ---------------------------------
        path = _plan_path(ref, req, s_ego, l_ego, length, veh, cfg, self._path_state, diag)
        if path is None:  # path stage failed: last good path, else the reference line
            path = self._reuse_last_path(ref, s_ego, length, diag)
        if diag.qp_path_s is None:  # skipped / reused: the chosen path is what the speed stage uses
            diag.qp_path_s, diag.qp_path_l = path.s, path.l
        geom = PathGeom.from_arrays(path.s, path.l, path.x, path.y, path.yaw, path.kappa, (ego.x, ego.y))
        # ---- ST graph ---------------------------------------------------------------------
        tic = time.perf_counter()
        caps = pass_speed_caps(geom.d, geom.x, geom.y, geom.yaw, _standing(req.obstacles, cfg), veh.length_m,
                               veh.width_m, cfg.clearance, v0)
        graph = build_st_graph(geom, req.route, ego, s_ego, req.obstacles, req.signals, veh, cfg, accel, caps)
        spat = apply_spat(graph, req.signals, geom, s_ego, v0, veh, cfg) if cfg.strategy.spat else []
        coast = coast_into_limits(graph, req.route, geom, v0, veh, cfg) if cfg.strategy.coast else None
        phase = select_phase(v0, graph, veh, cfg, self._prev_phase)
        emerg = assess(graph, v0, cfg.safety.min_gap_m, veh.comfort_decel_mps2, veh.max_decel_mps2, cfg.emergency)
        ms["st_graph"] = (time.perf_counter() - tic) * 1e3 + tracks_ms
        # ---- 5. speed DP --------------------------------------------------------------------
        tic = time.perf_counter()
        dp_prob = build_dp_problem(graph, phase, v0, float(ego.a), veh, cfg)
        dp = solve_speed_dp(dp_prob)
        tt = graph.t
        dp_knots = dp_profile_at(dp, tt)  # the DP's s(t), v(t) on the QP's knots, for every QP build below
        finalize_decisions(graph, dp_knots[0])
        ms["speed_dp"] = (time.perf_counter() - tic) * 1e3
        # ---- 6-7. speed QP with the failure ladder ---------------------------------------------
        tic = time.perf_counter()
        def build(relax: int):
            if not emerg.emergency:
                return build_speed_qp(graph, dp, phase, v0, float(ego.a), veh, cfg, relax=relax, profile=dp_knots)
            setup = build_speed_qp(graph, dp, phase, v0, float(ego.a), veh, cfg, relax=relax,
                                   emergency_decel=emerg.b_use, profile=dp_knots)
            setup.problem = emergency_problem(setup.problem, veh.max_decel_mps2, emerg.b_use, v0)
            return setup

        out, setup = solve_with_fallback(build, v0, float(ego.a), veh, cfg.qp_solver, cfg.safety.terminal_brake_mps2,
                                         min_stop_decel=emerg.b_use if emerg.emergency else 0.0)
        closed_form = out.rung == FallbackRung.FALLBACK_STOP
        if emerg.emergency:  # the emergency rung: the QP (or the closed-form stop) braking up to max_decel at once
            out.rung = FallbackRung.EMERGENCY
            out.reason = "; ".join(x for x in (emerg.reason, out.reason) if x)
        ms["speed_qp"] = (time.perf_counter() - tic) * 1e3
        if not dp.feasible:
            out.reason = "; ".join(x for x in ("speed DP found no violation-free profile", out.reason) if x)
        # ---- assemble -------------------------------------------------------------------------
        traj = self._assemble(req, geom, out, phase, diag)
        diag.phase = phase.phase
        diag.fallback_rung = out.rung
        diag.fallback_reason = out.reason
        diag.solver.update(out.solver)
        if spat:
            diag.solver["spat"] = {"status": "; ".join(
                f"{d.signal_id}: {d.mode} at {d.distance_m:.0f} m"
                + (f", opens in {d.t_open_s:.1f} s" if d.t_open_s is not None else "")
                + (f", cap {d.cap_mps:.1f} m/s" if d.cap_mps is not None else "") for d in spat)}
        if coast is not None:
            diag.solver["coast"] = {"status": f"coasting into {coast[1] * 3.6:.0f} km/h at {coast[0]:.0f} m"}
        diag.st_obstacles = [{"id": r.id, "decision": r.decision, "t": tt, "s_lo": r.lo, "s_hi": r.hi,
                              "motion": r.motion, "reason": r.reason} for r in graph.regions]
        diag.st_decisions = {r.id: r.decision for r in graph.regions}
        diag.speed_dp_t, diag.speed_dp_s = dp.t, dp.s
        diag.speed_qp_t, diag.speed_qp_s = tt, out.s
        diag.speed_limit = setup.v_limit
        grade0 = float(graph.grade_at(0.0))
        a_acc0, a_dec0 = ev_targets.a_opt_pair(np.array([v0]), veh, np.array([grade0]))
        diag.targets = {
            "v_target": phase.v_target,
            "v_opt": float(v_opt_fast(veh, grade0)),
            "a_acc_opt": float(a_acc0[0]),
            "a_dec_opt": float(a_dec0[0]),
            "d1": float(phase.d1), "d2": float(phase.d2), "v_final": float(phase.v_final),
            "energy_aware": float(cfg.strategy.energy_aware), "dp_cost": float(dp.cost),
            "dp_ds": float(dp.grid["ds"]),
        }
        diag.solver.setdefault("speed_dp", {"status": "solved" if dp.feasible else "violations",
                                            "iterations": dp_prob.K, "objective": dp.cost})
        self._prev_phase = phase if not closed_form else None
        if not closed_form:
            self._last_path = _WorldPath(geom.s, geom.l, geom.x, geom.y, geom.yaw, geom.kappa)
        ms["total"] = (time.perf_counter() - t0) * 1e3
        return traj

    # ------------------------------------------------------------------------------------
    def _assemble(self, req: PlanningRequest, geom: PathGeom, out: SpeedOutcome, phase: PhaseDecision,
                  diag: Diagnostics) -> Trajectory:
        cfg = self.config
        n = cfg.n_knots
        tau = np.arange(n) * cfg.dt_s
        d = np.maximum.accumulate(np.maximum(np.asarray(out.s, float), 0.0))
        p = geom.interp(d)
        return Trajectory(t=req.t + tau, s=p["s"], l=p["l"], x=p["x"], y=p["y"], yaw=p["yaw"],
                          kappa=p["kappa"], v=np.asarray(out.v, float), a=np.asarray(out.a, float),
                          jerk=np.asarray(out.jerk, float), phase=phase.phase, diagnostics=diag)

    def _reuse_last_path(self, ref: ReferenceLine, s_ego: float, length: float, diag: Diagnostics):
        """The last good path if it still covers the ego, else the reference line (l = 0)."""
        lp = self._last_path
        if lp is not None and lp.s[0] <= s_ego <= lp.s[-1] - 5.0:
            diag.solver["path"] = {"status": "reused last good path"}
            return lp
        diag.solver["path"] = {"status": "reference line (l = 0)"}
        return _reference_path(ref, s_ego, length)

    def _emergency(self, req: PlanningRequest, reason: str, t0: float) -> Trajectory:
        """Closed-form stop along the last good path (or the route centerline)."""
        cfg, veh = self.config, self.vehicle
        ego = req.ego
        n = cfg.n_knots
        diag = Diagnostics(fallback_rung=FallbackRung.FALLBACK_STOP, fallback_reason=reason)
        v0 = max(float(ego.v), 0.0) if np.isfinite(ego.v) else 0.0
        a0 = float(ego.a) if np.isfinite(ego.a) else 0.0
        s, v, a, j = closed_form_stop(v0, a0, n, cfg.dt_s, veh.comfort_decel_mps2, 2 * abs(cfg.safety.jerk_min_mps3))
        try:
            lp = self._last_path
            if lp is None:
                full = ReferenceLine.for_route(req.route)
                ref, s_ego, _ = full.around(ego.x, ego.y, s_hint=req.s_hint, behind_m=10.0, ahead_m=v0 * v0 / 2 + 40.0)
                lp = _reference_path(ref, s_ego, v0 * v0 / 2 + 30.0)
            geom = PathGeom.from_arrays(lp.s, lp.l, lp.x, lp.y, lp.yaw, lp.kappa, (ego.x, ego.y))
            p = geom.interp(s)
        except Exception:  # even the geometry failed: straight ahead along the ego heading
            c, sn = np.cos(ego.yaw), np.sin(ego.yaw)
            s0 = float(req.s_hint or 0.0)
            p = {"s": s0 + s, "l": np.zeros(n), "x": ego.x + c * s, "y": ego.y + sn * s,
                 "yaw": np.full(n, ego.yaw), "kappa": np.zeros(n)}
        diag.stage_ms["total"] = (time.perf_counter() - t0) * 1e3
        self._prev_phase = None
        return Trajectory(t=req.t + np.arange(n) * cfg.dt_s, s=p["s"], l=p["l"], x=p["x"], y=p["y"],
                          yaw=p["yaw"], kappa=p["kappa"], v=v, a=a, jerk=j, phase=Phase.DECELERATE,
                          diagnostics=diag)


def _reference_path(ref: ReferenceLine, s_ego: float, length: float, step: float = 1.0) -> _WorldPath:
    """The reference line itself as the path (l = 0), from 5 m behind the ego to ``length`` ahead."""
    s = np.arange(s_ego - 5.0, s_ego + length + step, step)
    x, y, yaw, kappa, _ = ref.evaluate(s)
    return _WorldPath(s, np.zeros_like(s), x, y, yaw, kappa)


def _static_near_path(ref: ReferenceLine, req: PlanningRequest, s_ego: float, cfg: PlannerConfig) -> list:
    """Static obstacles ahead within the skip lookahead and near the reference line."""
    sk = cfg.skip
    # a standing pedestrian is stopped for (speed stage), never steered around: it may walk on
    stat = [o for o in _standing(req.obstacles, cfg) if o.kind != "pedestrian"]
    if not stat:
        return []
    ox = np.array([o.x for o in stat])
    oy = np.array([o.y for o in stat])
    s, l = ref.to_frenet(ox, oy, s_hint=s_ego)
    lo, hi, lat = s_ego - 5.0, s_ego + sk.lookahead_m, sk.lateral_m
    near = []
    for o, si, li in zip(stat, s.tolist(), l.tolist()):  # a few obstacles: scalar tests, no arrays
        half = 0.5 * np.hypot(o.length, o.width)
        if si + half > lo and si - half < hi and abs(li) - half < lat:
            near.append(o)
    return near


def _standing(obstacles, cfg: PlannerConfig) -> list:
    """Obstacles that do not move (kind static, or slower than ``safety.static_speed_mps``)."""
    return [o for o in obstacles if o.kind == "static" or abs(o.v) < cfg.safety.static_speed_mps]


def _plan_path(ref: ReferenceLine, req: PlanningRequest, s_ego: float, l_ego: float, length: float,
               vehicle: Vehicle, cfg: PlannerConfig, state: dict[str, Any], diag: Diagnostics) -> _WorldPath | None:
    """Stages 2-4 (adapter over the path engineer's modules). Returns None if the path stage
    failed (the caller then reuses the last good path). When nothing static is near the path
    ahead and the ego is on the reference line, the path DP/QP are skipped (l = 0)."""
    ms = diag.stage_ms
    tic = time.perf_counter()
    near = _static_near_path(ref, req, s_ego, cfg)
    ms["obstacles"] = (time.perf_counter() - tic) * 1e3
    if cfg.skip.enabled and not near and abs(l_ego) < cfg.skip.ego_l_m:
        ms["path_dp"] = ms["path_qp"] = 0.0
        diag.solver["path"] = {"status": "skipped: nothing static near the path ahead (l = 0)"}
        return _reference_path(ref, s_ego, length)
    ego = req.ego
    # traffic in the other lanes blocks them where the ego would meet it (planner.lane_traffic)
    near = near + traffic_ghosts(ref, req.obstacles, s_ego, float(ego.v), vehicle.length_m, req.route.lane_width_m,
                                 vehicle.comfort_decel_mps2, cfg.safety.static_speed_mps)
    pc = cfg.path
    # Clearance at the current speed (planner.clearance): the DP's cost-free lateral distance and
    # the QP corridor's margin grow to it where the road allows (the QP retries with the path
    # config's own margin where it does not; the speed caps then slow the pass).
    clr = float(cfg.clearance.keep_m(max(float(ego.v), 0.0), static=True))
    pc_wide = pc.with_(qp_obstacle_margin_m=max(pc.qp_obstacle_margin_m, clr), lat_d1_m=max(pc.lat_d1_m, clr + 0.2))
    tic = time.perf_counter()
    boxes = sl_boxes(ref, near, s_hint=s_ego)
    start = ref.frenet_state(ego.x, ego.y, ego.yaw, ego.kappa, s_hint=s_ego)
    v0 = max(float(ego.v), 0.0)
    d1, d2 = stop_distances_fast(v0, 0.0, float(req.route.grade_at(s_ego)), vehicle)
    ms["obstacles"] += (time.perf_counter() - tic) * 1e3
    tic = time.perf_counter()
    hw, ln = 0.5 * vehicle.width_m, vehicle.length_m
    dp = plan_path_dp(start, v0, req.route, boxes, d1=float(d1), d2=float(d2), half_width=hw, length=ln,
                      config=pc_wide, max_curvature=vehicle.max_curvature, wheelbase=vehicle.wheelbase_m)
    ms["path_dp"] = (time.perf_counter() - tic) * 1e3
    diag.lattice_s, diag.lattice_l = dp.lattice_s, dp.lattice_l
    diag.dp_path_s, diag.dp_path_l = dp.s, dp.l
    tic = time.perf_counter()
    qp = None
    for conf, relax in ((pc_wide, 0.0), (pc, 0.0), (pc, 1.0)):
        if conf is pc and relax == 0.0 and pc_wide == pc:
            continue
        qp = plan_path_qp(dp, start, v0, req.route, ref, boxes, half_width=hw, length=ln,
                          max_curvature=vehicle.max_curvature, wheelbase=vehicle.wheelbase_m, config=conf,
                          relax=relax, solver=cfg.qp_solver)
        if qp.ok:
            break
    ms["path_qp"] = (time.perf_counter() - tic) * 1e3
    diag.solver["path_dp"] = {"status": "ok" if dp.ok else f"violations: {dp.reason}", "iterations": dp.n_edges,
                              "objective": dp.cost}
    diag.solver["path_qp"] = {"status": qp.status, "iterations": qp.iterations, "objective": qp.objective,
                              "relax": qp.relax, "conflicts": qp.conflicts[:5], "solve_ms": qp.solve_ms}
    diag.corridor_s, diag.corridor_lo, diag.corridor_hi = qp.s, qp.corridor_lo, qp.corridor_hi
    if qp.ok:
        s, l, dl, ddl = qp.s, qp.l, qp.dl, qp.ddl
        diag.qp_path_s, diag.qp_path_l = qp.s, qp.l
        diag.solver["path"] = {"status": "path DP + QP" + ("" if dp.ok else " (DP path not collision-free)")}
    elif np.all(np.isfinite(dp.l)):
        s, l, dl, ddl = dp.s, dp.l, dp.dl, dp.ddl
        diag.solver["path"] = {"status": f"path QP failed ({qp.status}): DP path used"}
    else:
        return None
    x, y, yaw, kappa = ref.frenet_to_cartesian_path(s, l, dl, ddl)
    # Beyond the path horizon: keep the last lateral offset along the reference line.
    if s[-1] < s_ego + length:
        se = np.arange(s[-1] + 1.0, s_ego + length + 1.0, 1.0)
        le = np.full(se.shape, l[-1])
        xe, ye, yawe, ke = ref.frenet_to_cartesian_path(se, le, np.zeros_like(se), np.zeros_like(se))
        s, l = np.concatenate([s, se]), np.concatenate([l, le])
        x, y = np.concatenate([x, xe]), np.concatenate([y, ye])
        yaw, kappa = np.concatenate([yaw, yawe]), np.concatenate([kappa, ke])
    # Behind the ego (the path starts at it): a short stretch of the reference line for projection.
    sb = np.arange(s[0] - 5.0, s[0] - 0.5, 1.0)
    if len(sb):
        xb, yb, yawb, kb, _ = ref.evaluate(sb)
        xb = xb - l[0] * np.sin(yawb)
        yb = yb + l[0] * np.cos(yawb)
        s, l = np.concatenate([sb, s]), np.concatenate([np.full(sb.shape, l[0]), l])
        x, y = np.concatenate([xb, x]), np.concatenate([yb, y])
        yaw, kappa = np.concatenate([yawb, yaw]), np.concatenate([kb, kappa])
    return _WorldPath(s, l, x, y, yaw, kappa)


def make_planner(name: str, vehicle: Vehicle, config: PlannerConfig | None = None) -> Planner:
    """``"ehmpp"``, ``"ehmpp_spat"`` (EHMPP with SPaT and coasting) or ``"baseline"`` (UserError
    otherwise); ``config`` overrides the tuning."""
    key = str(name).strip().lower()
    if key in ("ehmpp", "ehmpp_spat", "baseline"):
        return Planner(vehicle, config or default_config(key))
    raise UserError("planner", f"unknown planner '{name}' (choose 'ehmpp', 'ehmpp_spat' or 'baseline')")
