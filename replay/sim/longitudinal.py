"""Ego longitudinal model for closed-loop replay: what the car can actually do with a command.

The replayed ego follows the planned speed at the next tick; the model clips the acceleration
that needs to what the vehicle can deliver and integrates speed and distance exactly for a
constant acceleration over the tick:

* traction: net acceleration <= ``max_accel_mps2`` and the motor's wheel power
  ``motor_power_w * drivetrain_efficiency`` divided by ``m v`` minus the road load
  (drag + rolling + grade) per unit mass, i.e. ``(P_wheel / v - F_resist) / m``;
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
from planner.vehicle import Vehicle


@dataclass(frozen=True)
class Step:
    """Result of one tick: new distance travelled ``ds``, new speed ``v``, applied accel ``a``."""

    ds: float
    v: float
    a: float
    limited: bool  # the command was clipped by a vehicle limit


def accel_limits(v: float, grade: float, vehicle: Vehicle) -> tuple[float, float]:
    """(a_min, a_max) the vehicle can deliver at speed ``v`` on ``grade`` (m/s^2)."""
    m = vehicle.mass_kg
    f_res = float(resist_force(v, grade, vehicle))
    p_wheel = vehicle.motor_power_w * vehicle.drivetrain_efficiency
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
        return Step(ds=0.0, v=0.0, a=0.0, limited=limited)
    v_new = v + a * dt
    if v_new < 0.0:
        # stops within the tick: stretch the stop to the full tick (a gentler deceleration)
        a = -v / dt
        return Step(ds=0.5 * v * dt, v=0.0, a=a, limited=limited)
    return Step(ds=v * dt + 0.5 * a * dt * dt, v=v_new, a=a, limited=limited)


def command_from_plan(plan_t: np.ndarray, plan_v: np.ndarray, v: float, dt: float) -> float:
    """Acceleration that reaches the plan's speed at ``dt`` from the current speed ``v``.

    ``plan_t`` is relative to the planning time (plan_t[0] = 0). Tracking the planned speed
    (rather than the planned station) keeps the ego from accumulating a speed error when a
    limit clipped an earlier step.
    """
    v_target = float(np.interp(dt, plan_t, plan_v))
    return (v_target - v) / dt
