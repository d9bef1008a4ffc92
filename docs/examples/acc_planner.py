"""A constant-time-gap cruise planner (adaptive cruise control), written only against ehmpp's
public types, to replay beside EHMPP and the baseline::

    ehmpp replay sample_logs/urban_udds.mcap --end 120 \\
        --planner acc=docs/examples/acc_planner.py:make_planner

It follows the route centerline (l = 0) and sets the speed with the Intelligent Driver Model
(Treiber, Hennecke, Helbing 2000), whose desired gap grows with a constant time gap:
``gap* = min_gap + v * time_gap + v * dv / (2 sqrt(a_max * b))``, and
``a = a_max * (1 - (v / v_desired)^4 - (gap* / gap)^2)``.
The "lead" is the nearest obstacle ahead in the ego's lane (predicted at constant speed) or a
red stop line (a standing wall at the line); a yellow line is treated as red when the car can
stop before it at the comfortable deceleration. ``v_desired`` is the speed limit at the ego, and
the speed is slowed ahead of a lower limit; rising acceleration is jerk limited. No energy
model: it is the "typical ACC" reference.

A ``--config`` TOML whose ``name`` is the planner's driver name (e.g. ``name = "acc"``) may set
``time_gap_s``, ``min_gap_m``, ``max_accel_mps2``, ``comfort_decel_mps2`` and ``max_jerk_mps3``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from planner.errors import UserError
from planner.route import Route
from planner.types import Diagnostics, Obstacle, Phase, PlanningRequest, Signal, Trajectory
from planner.vehicle import Vehicle

HORIZON_S = 8.0
DT_S = 0.1
PHASE_DEADBAND_MPS2 = 0.05  # |a| below this is cruise


@dataclass(frozen=True)
class AccSettings:
    """IDM parameters (defaults: a calm passenger-car ACC)."""

    time_gap_s: float = 1.5
    min_gap_m: float = 2.0
    max_accel_mps2: float = 1.5
    comfort_decel_mps2: float = 2.0
    max_jerk_mps3: float = 2.5  # how fast the acceleration may rise (comfort)


def settings_from(config: Any | None) -> AccSettings:
    """`AccSettings` from a config table (None = defaults); UserError naming a bad key."""
    if config is None:
        return AccSettings()
    known = {f.name for f in fields(AccSettings)}
    values = {}
    for key, value in dict(config).items():
        if key == "name":
            continue
        if key not in known:
            raise UserError("acc config", f"unknown key {key!r}; keys: {', '.join(sorted(known))}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise UserError("acc config", f"{key} must be a positive number, got {value!r}")
        values[key] = float(value)
    return AccSettings(**values)


class AccPlanner:
    """Constant-time-gap cruise along the route centerline (see the module docstring)."""

    def __init__(self, vehicle: Vehicle, settings: AccSettings | None = None) -> None:
        self.vehicle = vehicle
        self.settings = settings or AccSettings()

    def plan(self, request: PlanningRequest) -> Trajectory:
        """One plan of ``HORIZON_S`` seconds from the ego's state."""
        route, ego, veh, cfg = request.route, request.ego, self.vehicle, self.settings
        s0 = station(route, ego.x, ego.y, request.s_hint)
        leads = [lead for lead in (_obstacle_lead(route, o, s0, veh) for o in request.obstacles) if lead]
        line = _stop_line(request.signals, s0, ego.v, veh, cfg)
        if line is not None:
            leads.append((line - veh.length_m / 2 - s0, 0.0))  # front bumper at the line
        n = int(round(HORIZON_S / DT_S)) + 1
        s, v, a = np.empty(n), np.empty(n), np.empty(n)
        s[0], v[0] = s0, max(ego.v, 0.0)
        a_prev = ego.a
        for k in range(n):
            tau = k * DT_S
            gaps = [(g + vl * tau - (s[k] - s0), vl) for g, vl in leads]
            # rising acceleration is jerk limited; braking is not (a lead may brake hard)
            a[k] = min(_idm(v[k], desired_speed(route, s[k], v[k], cfg), gaps, veh, cfg),
                       a_prev + cfg.max_jerk_mps3 * DT_S)
            if k + 1 < n:
                v_next = max(v[k] + a[k] * DT_S, 0.0)
                s[k + 1] = s[k] + 0.5 * (v[k] + v_next) * DT_S
                v[k + 1] = v_next
                a[k] = (v_next - v[k]) / DT_S  # what the step really did (stops at 0)
            a_prev = a[k]
        x, y, yaw, kappa = pose_on(route, s)
        jerk = np.gradient(a, DT_S)
        phase = (Phase.ACCELERATE if a[0] > PHASE_DEADBAND_MPS2
                 else Phase.DECELERATE if a[0] < -PHASE_DEADBAND_MPS2 else Phase.CRUISE)
        return Trajectory(t=request.t + DT_S * np.arange(n), s=s, l=np.zeros(n), x=x, y=y, yaw=yaw,
                          kappa=kappa, v=v, a=a, jerk=jerk, phase=phase,
                          diagnostics=Diagnostics(phase=phase))


def make_planner(name: str, vehicle: Vehicle, config: Any | None) -> AccPlanner:
    """The factory ehmpp calls: ``(name, vehicle, config) -> Planner``."""
    return AccPlanner(vehicle, settings_from(config))


# --- geometry on the route (public Route fields only) -------------------------------------------

def station(route: Route, x: float, y: float, s_hint: float | None = None) -> float:
    """Arc length of the point of the centerline nearest (x, y); near ``s_hint`` when given
    (within 100 m), so a route that comes back on itself is not confused."""
    pts, s = route.centerline, route.s
    a, b = pts[:-1], pts[1:]
    d = b - a
    seg_len2 = np.maximum((d * d).sum(axis=1), 1e-12)
    u = np.clip(((np.array([x, y]) - a) * d).sum(axis=1) / seg_len2, 0.0, 1.0)
    foot = a + u[:, None] * d
    dist2 = ((foot - np.array([x, y])) ** 2).sum(axis=1)
    s_foot = s[:-1] + u * np.sqrt(seg_len2)
    near = np.abs(s_foot - s_hint) <= 100.0 if s_hint is not None else None
    if near is not None and near.any():
        dist2 = np.where(near, dist2, np.inf)
    return float(s_foot[int(np.argmin(dist2))])


def pose_on(route: Route, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, yaw, curvature) of the centerline at arc lengths ``s``."""
    pts, rs = route.centerline, route.s
    x, y = np.interp(s, rs, pts[:, 0]), np.interp(s, rs, pts[:, 1])
    seg_yaw = np.unwrap(np.arctan2(np.diff(pts[:, 1]), np.diff(pts[:, 0])))
    idx = np.clip(np.searchsorted(rs, s, side="right") - 1, 0, len(seg_yaw) - 1)
    yaw = seg_yaw[idx]
    if s.size < 2:
        return x, y, yaw, np.zeros_like(s)
    ds, dyaw = np.gradient(s), np.gradient(yaw)
    kappa = np.where(ds > 1e-6, dyaw / np.where(ds > 1e-6, ds, 1.0), 0.0)
    return x, y, yaw, kappa


def _heading_at(route: Route, s: float) -> float:
    pts, rs = route.centerline, route.s
    i = int(np.clip(np.searchsorted(rs, s, side="right") - 1, 0, len(pts) - 2))
    return math.atan2(pts[i + 1, 1] - pts[i, 1], pts[i + 1, 0] - pts[i, 0])


def _obstacle_lead(route: Route, o: Obstacle, s_ego: float, veh: Vehicle) -> tuple[float, float] | None:
    """(bumper gap now, speed along the route) of an obstacle in the ego's lane ahead, else None."""
    s_o = station(route, o.x, o.y, s_ego)
    if s_o <= s_ego or s_o - s_ego > 200.0:
        return None
    x, y, _, _ = pose_on(route, np.array([s_o]))
    heading = _heading_at(route, s_o)
    lateral = -(o.x - x[0]) * math.sin(heading) + (o.y - y[0]) * math.cos(heading)
    if abs(lateral) > route.lane_width_m / 2 + o.width / 2 - 0.3:
        return None  # beside the lane, not in it
    v_along = o.v * math.cos(o.yaw - heading)
    return s_o - s_ego - (veh.length_m + o.length) / 2, max(v_along, 0.0)


def _stop_line(signals: tuple[Signal, ...] | list[Signal], s_ego: float, v: float, veh: Vehicle,
               cfg: AccSettings) -> float | None:
    """Station of the nearest red stop line ahead (or yellow one the car can stop for), else None."""
    best = None
    for sig in signals:
        dist = sig.s_m - veh.length_m / 2 - s_ego
        if dist < 0:
            continue
        stop = sig.state == "red" or (sig.state == "yellow" and v * v / (2 * cfg.comfort_decel_mps2) <= dist)
        if stop and (best is None or sig.s_m < best):
            best = sig.s_m
    return best


def desired_speed(route: Route, s: float, v: float, cfg: AccSettings) -> float:
    """The limit at ``s``, lowered so that a lower limit ahead is met at the comfortable
    deceleration (IDM alone would only see it when it arrives)."""
    look = np.linspace(s, s + v * v / (2 * cfg.comfort_decel_mps2) + 5.0, 20)
    limits = np.asarray(route.speed_limit_at(look), float)
    reachable = np.sqrt(limits ** 2 + 2 * cfg.comfort_decel_mps2 * np.maximum(look - s, 0.0))
    return float(max(np.min(reachable), 0.1))


def _idm(v: float, v_desired: float, gaps: list[tuple[float, float]], veh: Vehicle, cfg: AccSettings) -> float:
    """IDM acceleration, limited to what the vehicle can do."""
    a = cfg.max_accel_mps2 * (1.0 - (v / v_desired) ** 4)
    root = 2.0 * math.sqrt(cfg.max_accel_mps2 * cfg.comfort_decel_mps2)
    for gap, v_lead in gaps:
        desired = cfg.min_gap_m + v * cfg.time_gap_s + v * (v - v_lead) / root
        a = min(a, cfg.max_accel_mps2 * (1.0 - (v / v_desired) ** 4 - (max(desired, 0.0) / max(gap, 0.1)) ** 2))
    return float(np.clip(a, -veh.max_decel_mps2, min(veh.max_accel_mps2, cfg.max_accel_mps2)))
