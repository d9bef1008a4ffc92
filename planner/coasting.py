"""Coasting: rolling with no traction and no regeneration (wheel power 0), the road load alone
slowing the car, a = -F_resist(v, grade) / m_i.

A slowdown by coasting spends the kinetic energy on the road load that has to be overcome
anyway (efficiency 1), where braking by regen returns at best ~0.8 of it to the battery and the
drive train loses part of that again when it is spent; under the paper's scoring a deceleration
gentler than the regen band (0.5 m/s^2) is friction loss, so coasting is the only free slowdown.
It is slow (about 0.1-0.2 m/s^2 for a car at city speeds), so it pays when it starts early: a
signal known to be red on arrival (`planner.spat`).

Used by the speed stage with ``strategy.coast = true``: the knots before ``StGraph.coast_until_d``
aim at the coasting deceleration instead of the regen band's (`qp_targets`).
"""

from __future__ import annotations

import numpy as np

from planner.energy import resist_force
from planner.vehicle import Vehicle

STEP_M = 1.0  # integration step of the coasting profile along the path


def coast_accel(v: np.ndarray | float, grade: np.ndarray | float, vehicle: Vehicle) -> np.ndarray:
    """Acceleration of a coasting car (m/s^2; negative on the flat, positive down a steep hill)."""
    v = np.maximum(np.asarray(v, float), 0.0)
    return -np.asarray(resist_force(v, grade, vehicle), float) / vehicle.inertial_mass_kg


def coast_profile(d: np.ndarray, v0: float, grade: float, vehicle: Vehicle, v_floor: float = 0.0) -> np.ndarray:
    """Speed at path distances ``d`` (>= 0, increasing) of a car coasting from ``v0`` at d = 0 on
    the grade ``grade``, held at ``v_floor`` once it has slowed to it (v dv/dd = a_coast(v),
    integrated in `STEP_M` steps on v^2)."""
    d = np.asarray(d, float)
    n = int(np.ceil(max(float(d.max(initial=0.0)), 0.0) / STEP_M)) + 2
    grid = np.arange(n) * STEP_M
    v2 = np.empty(n)
    v2[0] = max(v0, 0.0) ** 2
    for i in range(1, n):
        a = float(coast_accel(np.sqrt(v2[i - 1]), grade, vehicle))
        v2[i] = max(v2[i - 1] + 2.0 * a * STEP_M, v_floor * v_floor)
    return np.interp(d, grid, np.sqrt(v2))


def coast_state_after(t: float, v0: float, grade: float, vehicle: Vehicle, v_floor: float = 0.0,
                      dt: float = 0.1) -> tuple[float, float]:
    """(distance, speed) after coasting ``t`` seconds from ``v0`` (held at ``v_floor`` once
    slowed to it), integrated in ``dt`` steps."""
    x, v = 0.0, max(float(v0), 0.0)
    for _ in range(int(np.ceil(max(t, 0.0) / dt))):
        v_new = max(v + float(coast_accel(v, grade, vehicle)) * dt, v_floor) if v > v_floor else v
        x += 0.5 * (v + v_new) * dt
        v = v_new
    return x, v


def qp_targets(a_tar: np.ndarray, w_acc: np.ndarray, s_dp: np.ndarray, v_dp: np.ndarray, grade: np.ndarray,
               coast_until_d: float, w_coast: float, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Speed-QP acceleration targets and weights with coasting on the knots whose DP position is
    before ``coast_until_d`` and whose target is a slowdown (a_tar < 0): there the target is the
    coasting deceleration at the DP speed, weighted ``w_coast``."""
    coast = (np.asarray(s_dp) < coast_until_d) & (np.asarray(a_tar) < 0.0)
    if not np.any(coast):
        return a_tar, w_acc
    a_c = np.minimum(coast_accel(v_dp, grade, vehicle), 0.0)
    return np.where(coast, a_c, a_tar), np.where(coast, w_coast, w_acc)
