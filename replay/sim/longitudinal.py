"""Ego longitudinal model for closed-loop replay: what the car can actually do with a command.

The replayed ego follows the planned speed at the next tick; the model clips the acceleration
that needs to what the vehicle can deliver and integrates speed and distance exactly for a
constant acceleration over the tick:

* traction: net acceleration <= ``max_accel_mps2`` and the motor's peak wheel power
  (`Vehicle.peak_wheel_power_w`) divided by ``v`` minus the road load (drag + rolling + grade)
  per unit inertial mass, i.e. ``(P_wheel / v - F_resist) / m_i``;
* braking: deceleration <= ``max_decel_mps2`` (tyre-limited, regen and friction brakes
  together). How the braking is split between regen (inside the band
  ``[regen_min_decel, regen_max_decel]``, capped by regen power) and friction is pure energy
  accounting, done by `planner.energy.power_split` on the executed motion; it does not limit
  the motion, because the friction brakes cover whatever regen cannot.
* no reverse: a deceleration that would take v below 0 within the tick stops the car exactly at
  the end of the tick (the applied acceleration becomes ``-v / dt``); at standstill a braking
  command holds the car (a = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.energy import resist_force
from planner.interp1d import interp
from planner.vehicle import Vehicle
from replay.fast_construct import instance, require_plain


@dataclass(frozen=True)
class Step:
    """Result of one tick: new distance travelled ``ds``, new speed ``v``, applied accel ``a``."""

    ds: float
    v: float
    a: float
    limited: bool  # the command was clipped by a vehicle limit


require_plain(Step)


def _step(ds: float, v: float, a: float, limited: bool) -> Step:
    """``Step(ds, v, a, limited)``, built as `replay.fast_construct.instance` does (once a tick)."""
    return instance(Step, {"ds": ds, "v": v, "a": a, "limited": limited})


def accel_limits(v: float, grade: float, vehicle: Vehicle) -> tuple[float, float]:
    """(a_min, a_max) the vehicle can deliver at speed ``v`` on ``grade`` (m/s^2)."""
    m = vehicle.inertial_mass_kg
    f_res = float(resist_force(v, grade, vehicle))
    p_wheel = vehicle.peak_wheel_power_w
    a_max = vehicle.max_accel_mps2
    if v > 1e-3:
        a_max = min(a_max, (p_wheel / v - f_res) / m)
    return -vehicle.max_decel_mps2, a_max


def step(v: float, a_cmd: float, dt: float, grade: float, vehicle: Vehicle) -> Step:
    """Apply the command ``a_cmd`` for ``dt`` seconds from speed ``v`` within the vehicle limits."""
    a_min, a_max = accel_limits(v, grade, vehicle)
    a = min(max(a_cmd, a_min), a_max)
    limited = a != a_cmd
    v = max(v, 0.0)
    if v <= 0.0 and a < 0.0:
        return _step(0.0, 0.0, 0.0, limited)
    v_new = v + a * dt
    if v_new < 0.0:
        # stops within the tick: stretch the stop to the full tick (a gentler deceleration)
        a = -v / dt
        return _step(0.5 * v * dt, 0.0, a, limited)
    return _step(v * dt + 0.5 * a * dt * dt, v_new, a, limited)


def command_from_plan(plan_t: np.ndarray, plan_v: np.ndarray, v: float, dt: float) -> float:
    """Acceleration that reaches the plan's speed at ``dt`` from the current speed ``v``.

    ``plan_t`` is relative to the planning time (plan_t[0] = 0). Tracking the planned speed
    (rather than the planned station) keeps the ego from accumulating a speed error when a
    limit clipped an earlier step.
    """
    v_target = float(interp(dt, plan_t, plan_v))  # np.interp's own C routine (bit for bit)
    return (v_target - v) / dt
