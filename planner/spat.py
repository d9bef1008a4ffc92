"""Signal-aware approach (SPaT / GLOSA) for EHMPP, ``strategy.spat = true``: beyond the paper.

A signal's SPaT timing (`planner.types.Signal.min_end_s`, ``likely_end_s``: seconds to the
earliest and the likely end of its state, as SAE J2735 gives them) turns a red from a wall into a
time window, and lets the planner shape the approach so that it reaches the line after it turns
green instead of stopping and launching again. Applied to the ST graph after it is built
(`apply_spat`), before the phase rule and the speed DP:

* **Red with a known end.** The line opens at ``t_open = min_end_s + spat.window_margin_s``
  (the EARLIEST end: the likely one is a prediction; the margin keeps one DP column behind the
  line after it). Within the horizon the stop-line region exists only before ``t_open``
  (``StRegion.window_end_s``): the DP and the QP keep the ego behind the line until then, and the
  DP's hard d2 rule on every column before it keeps the ego able to stop, so a red that outlasts
  its promise is a wall again on the next cycle (``min_end_s`` counts down to 0; an expired
  countdown is no window) and the ego stops as without SPaT. The phase rule and the regen
  envelope ignore a window (the ego need not stop for it).
  The approach, for a line up to ``spat.lookahead_m`` ahead (also beyond the path): with D the
  distance from the front bumper to the stop position,

  - cruising on arrives after ``t_open``: nothing to do;
  - coasting from now arrives after ``t_open``, by at most ``spat.coast_slack_s``: coast
    (`planner.coasting`; ``strategy.coast``), the reference speed capped by the coasting profile
    up to the line; earlier than that the ego holds its speed (no acceleration toward the red)
    and starts coasting later;
  - coasting still arrives too early: the reference is capped at the glide speed D / t_open
    (reached by braking in the regen band), never below ``spat.min_speed_mps``: below it the
    ego stops as without SPaT.
* **Green with a known end** that the ego cannot reach before it ends (at its current speed or
  target, whichever is higher): coast toward the line (the reference capped by the coasting
  profile), so that the stop that follows, or the next green, is met slower.
* Yellow, and signals without timing, are handled as without SPaT.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.coasting import coast_profile, coast_state_after
from planner.config import PlannerConfig
from planner.st_graph import PathGeom, StGraph, StRegion
from planner.types import Signal
from planner.vehicle import Vehicle
from planner.interp1d import interp as _interp


@dataclass
class SpatDecision:
    """What SPaT did for one signal this cycle (diagnostics)."""

    signal_id: str
    mode: str  # window | coast | hold | glide | none
    distance_m: float
    t_open_s: float | None = None
    cap_mps: float | None = None


def apply_spat(graph: StGraph, signals: list[Signal] | tuple, geom: PathGeom, s_ego: float, v0: float,
               vehicle: Vehicle, cfg: PlannerConfig) -> list[SpatDecision]:
    """Turn red stop lines with a known end into time windows and cap the reference speed for the
    approach (module docstring), in place on ``graph``. Returns one decision per signal ahead."""
    sp = cfg.spat
    regions = {r.id: r for r in graph.regions if r.kind == "stop_line"}
    half_len = 0.5 * vehicle.length_m
    out: list[SpatDecision] = []
    v0 = max(float(v0), 0.0)
    grade0 = float(graph.grade_at(0.0))
    v_tar0 = float(graph.target_at(0.0))
    for sig in sorted(signals, key=lambda s: s.s_m):
        if sig.min_end_s is None:
            continue
        d_line = _line_distance(sig, geom, s_ego)
        if d_line is None or d_line - half_len <= 0.0 or d_line > sp.lookahead_m:
            continue
        D = d_line - half_len - cfg.safety.stop_buffer_m  # front bumper to where it would stop
        state = sig.state.lower()
        if state == "red":
            reg = regions.get(f"stop:{sig.id}")
            if reg is not None and reg.decision != "stop":
                continue  # e.g. cannot stop before the line any more: as without SPaT
            if sig.min_end_s <= 0.0:
                out.append(SpatDecision(sig.id, "none", D))  # overstayed its promise: a wall
                continue
            t_open = float(sig.min_end_s) + sp.window_margin_s
            if reg is not None and t_open < float(graph.t[-1]):
                _open_window(reg, graph.t, t_open)
            dec = _red_approach(sig.id, D, float(sig.min_end_s), t_open, v0, v_tar0, grade0, vehicle, cfg)
        elif state == "green":
            dec = _green_approach(sig.id, D, float(sig.min_end_s), v0, v_tar0, grade0, vehicle, cfg)
        else:
            continue
        if dec.mode in ("coast", "hold", "glide"):
            _cap_target(graph, dec, d_line, v0, grade0, vehicle, cfg)
        out.append(dec)
    return out


def _line_distance(sig: Signal, geom: PathGeom, s_ego: float) -> float | None:
    """Distance along the path from the ego centre to the stop line (along the route beyond the
    path's end); None when the line is behind."""
    if geom.s[0] <= sig.s_m <= geom.s[-1]:
        return float(_interp(sig.s_m, geom.s, geom.d))
    if sig.s_m > geom.s[-1]:
        return float(geom.d[-1] + (sig.s_m - geom.s[-1]))
    return None


def _open_window(reg: StRegion, t: np.ndarray, t_open: float) -> None:
    """The stop-line region exists only before ``t_open`` (the line is open from then on)."""
    after = t >= t_open
    reg.lo = np.where(after, np.nan, reg.lo)
    reg.hi = np.where(after, np.nan, reg.hi)
    reg.window_end_s = t_open
    reg.reason = f"{reg.reason}; SPaT: open from t = {t_open:.1f} s"


def stop_need(v: np.ndarray | float, b: float, delay: float) -> np.ndarray:
    """Distance to stop from ``v`` at the deceleration ``b`` after ``delay`` seconds at ``v``
    (the jerk-limited ramp from a gentle acceleration into the braking)."""
    v = np.maximum(np.asarray(v, float), 0.0)
    return v * delay + v * v / (2.0 * b)


def stoppable(D: float, x: float, v: float, b: float, delay: float) -> bool:
    """Whether a car ``x`` metres into a ``D``-metre approach at speed ``v`` can still stop before
    its end (`stop_need`)."""
    return D - x >= float(stop_need(v, b, delay))


def glide_speed(D: float, t_min: float, b: float, delay: float) -> float:
    """The highest constant speed v that keeps a ``D``-metre approach stoppable (`stop_need`)
    until ``t_min`` (the red's earliest end): v (t_min + delay) + v^2 / (2 b) = D."""
    t = t_min + delay
    return float(b * (np.sqrt(t * t + 2.0 * max(D, 0.0) / b) - t))


def _red_approach(sid: str, D: float, t_min: float, t_open: float, v0: float, v_tar0: float, grade: float,
                  vehicle: Vehicle, cfg: PlannerConfig) -> SpatDecision:
    sp = cfg.spat
    b = sp.safe_decel_mps2
    v_floor = sp.min_speed_mps
    dl = sp.brake_delay_s
    v_glide = glide_speed(D, t_min, b, dl)
    if v0 <= v_glide + 0.05:
        return SpatDecision(sid, "window", D, t_open)  # cruising on stays stoppable: nothing to do
    if v0 >= v_floor and cfg.strategy.coast:
        x, v = coast_state_after(t_min, v0, grade, vehicle, v_floor)
        if stoppable(D, x, v, b, dl):  # coasting from now is slow enough
            slack = min(sp.coast_slack_s, t_min)
            x2, v2 = coast_state_after(t_min - slack, v0, grade, vehicle, v_floor)
            if stoppable(D, v0 * slack + x2, v2, b, dl):  # ... and would still be after holding v0 a while
                return SpatDecision(sid, "hold", D, t_open, cap_mps=v0)
            return SpatDecision(sid, "coast", D, t_open)
    if v_glide >= v_floor:
        return SpatDecision(sid, "glide", D, t_open, cap_mps=v_glide)
    return SpatDecision(sid, "window", D, t_open)


def _green_approach(sid: str, D: float, t_end: float, v0: float, v_tar0: float, grade: float,
                    vehicle: Vehicle, cfg: PlannerConfig) -> SpatDecision:
    v = max(v0, v_tar0)
    if not cfg.strategy.coast or v0 < cfg.spat.min_speed_mps or v <= 0.1 or D / v <= t_end:
        return SpatDecision(sid, "none", D)
    return SpatDecision(sid, "coast", D)


def _cap_target(graph: StGraph, dec: SpatDecision, d_line: float, v0: float, grade: float,
                vehicle: Vehicle, cfg: PlannerConfig) -> None:
    """Cap the graph's reference speed before the line (coasting profile or a constant)."""
    d = graph.limit_d
    before = d < d_line
    if dec.mode == "coast":
        cap = coast_profile(np.maximum(d, 0.0), v0, grade, vehicle, cfg.spat.min_speed_mps)
        graph.coast_until_d = max(graph.coast_until_d, d_line)
    else:
        cap = np.full(d.shape, float(dec.cap_mps))
    base = graph.target_v if graph.target_v is not None else graph.limit_v
    graph.target_v = np.where(before, np.minimum(base, cap), base)
    c0 = float(cap[0]) if cap.size else float(dec.cap_mps or v0)
    graph.spat_cap_mps = c0 if graph.spat_cap_mps is None else min(graph.spat_cap_mps, c0)
    dec.cap_mps = c0
