"""The paper's energy targets as functions of speed and grade: V_OPT (eq. 6), a_acc_opt (eq. 7),
a_dec_opt (eq. 8), a_dec_max (eq. 13-14) and the stop distances d1, d2 (eq. 15).

Scalars in give floats out; arrays in give arrays out (broadcast over ``v`` and ``grade``).
The constants P_opt, P2, P_m are the vehicle's ``p_opt_w``, ``p2_w``, ``p_m_w`` (free constants
of the paper, chosen per preset in `planner.vehicle`).
"""

from __future__ import annotations

import numpy as np

from planner.energy import regen_decel_band, resist_force
from planner.vehicle import Vehicle

ArrayLike = float | np.ndarray

# Below this speed P/v is evaluated at V_EPS: P/v -> inf as v -> 0 and the result is clamped anyway.
V_EPS = 0.1  # m/s
# Floor of a_acc_opt: where P2 no longer beats the road load (steep climb, high speed) the
# acceleration target would be <= 0; a small positive floor keeps an "accelerate" phase meaningful.
A_ACC_OPT_MIN = 0.1  # m/s^2
# Floor of a_dec_opt on descents steep enough that the regen band starts below 0 (the brakes
# regenerate while the car still speeds up): a decelerate phase should still slow the car.
A_DEC_OPT_MIN = 0.1  # m/s^2
_BISECT_ITERS = 60  # halves [0, v_max] to ~1e-17 of its width: converged to float precision


def _out(x: np.ndarray, *inputs: ArrayLike) -> ArrayLike:
    """Return a float when every input was a scalar, else the array."""
    if all(np.ndim(i) == 0 for i in inputs):
        return float(np.asarray(x).reshape(()))
    return x


def v_opt(vehicle: Vehicle, grade: ArrayLike = 0.0) -> ArrayLike:
    """Optimal cruise speed V_OPT (m/s) on ``grade``: the speed where the road-load power equals
    P_opt, i.e. F_resist(v, grade) * v = p_opt_w, capped at ``vehicle.v_max_mps``.

    The paper's eq. 6 writes V_OPT = (F_air + F_friction + F_slope) / P_opt, which has units
    N/W = s/m, not m/s. We implement the power balance it means, P_opt = F_resist(V_OPT) V_OPT.
    F_resist(v) v = k v^3 + c v - P_opt crosses zero exactly once for v > 0 (c may be negative
    downhill: the function dips below zero first, then rises monotonically), so bisection on
    [0, v_max] is robust. On a steep downhill where F_resist(v) v <= P_opt up to v_max (gravity
    alone supplies the power), there is no root below the cap and V_OPT = v_max_mps.
    """
    g = np.asarray(grade, dtype=float)
    lo = np.zeros(g.shape)
    hi = np.full(g.shape, float(vehicle.v_max_mps))
    p = vehicle.p_opt_w

    def excess(v: np.ndarray) -> np.ndarray:
        return resist_force(v, g, vehicle) * v - p

    capped = excess(hi) <= 0.0
    for _ in range(_BISECT_ITERS):
        mid = 0.5 * (lo + hi)
        above = excess(mid) > 0.0
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    result = np.where(capped, vehicle.v_max_mps, 0.5 * (lo + hi))
    return _out(result, grade)


def a_acc_opt(v: ArrayLike, vehicle: Vehicle, grade: ArrayLike = 0.0) -> ArrayLike:
    """Eq. 7: a_acc_opt = (P2 / v - F_resist(v, grade)) / m_i (m/s^2), constant-power
    acceleration (m_i = `Vehicle.inertial_mass_kg`: the wheels' rotating inertia accelerates too).

    Clamped to [A_ACC_OPT_MIN, comfort_accel_mps2] (comfort_accel <= max_accel by validation): the
    raw formula grows without bound as v -> 0 and is not an "eco" target above the comfort limit.
    P2/v is evaluated at max(v, V_EPS).
    """
    vv = np.maximum(np.asarray(v, dtype=float), V_EPS)
    raw = (vehicle.p2_w / vv - resist_force(vv, grade, vehicle)) / vehicle.inertial_mass_kg
    hi = min(vehicle.comfort_accel_mps2, vehicle.max_accel_mps2)
    return _out(np.clip(raw, A_ACC_OPT_MIN, hi), v, grade)


def a_dec_opt(v: ArrayLike, vehicle: Vehicle, grade: ArrayLike = 0.0) -> ArrayLike:
    """Eq. 8: a_dec_opt = (P_m / v + F_resist(v, grade)) / m_i, a positive deceleration magnitude
    (m_i = `Vehicle.inertial_mass_kg`).

    The braking force the wheels then need is P_m / v, all of it regenerative. Clamped into
    `planner.energy.regen_decel_band`, the decelerations whose braking the energy model books
    entirely as regen (brake demand inside the regen band, below the regen force and power
    caps), so a stop along a_dec_opt needs no friction brake at any speed up to ``v_max_mps``.
    The paper's band [0.5, 3] m/s^2 is on the brake demand (see `planner.energy`): at high speed
    drag and rolling resistance supply part of the deceleration, so the target sits above
    0.5 m/s^2 by F_resist / m_i there (0.81 m/s^2 at 30 m/s for the Bolt), and it never
    exceeds ``regen_max_decel_mps2`` either (the band's top). Where the band is
    empty (never below v_max, by validation) the result is its lower edge. P/v is evaluated at
    max(v, V_EPS). On a steep descent the band's lower edge can be below 0 (the brakes hold the
    car at a = 0); the target is then floored at A_DEC_OPT_MIN, a gentle deceleration, which
    is still regenerative there.
    """
    vv = np.maximum(np.asarray(v, dtype=float), V_EPS)
    f = resist_force(vv, grade, vehicle)
    raw = (vehicle.p_m_w / vv + f) / vehicle.inertial_mass_kg
    lo, hi = regen_decel_band(vv, grade, vehicle, resist=f)
    lo = np.maximum(lo, A_DEC_OPT_MIN)
    hi = np.minimum(hi, vehicle.regen_max_decel_mps2)  # the paper's band top, on the vehicle too
    return _out(np.clip(raw, lo, np.maximum(hi, lo)), v, grade)


def a_dec_max(v: ArrayLike, vehicle: Vehicle, grade: ArrayLike = 0.0) -> ArrayLike:
    """Eq. 13-14: a_dec_max = F_stop_max / m (m/s^2, positive magnitude, >= 0.1).

    F_stop_max = F_regen_max + F_brake_max + F_resist. Regen and friction brakes both act through
    the tyres, so together they are limited by adhesion: F_regen_max + F_brake_max =
    m * max_decel_mps2 (the friction brakes make up whatever regen does not; counting a separate
    regen force on top would double count). Hence a_dec_max = max_decel + F_resist / m, where
    F_resist (drag + rolling + slope, eq. 1-3) helps uphill and hurts downhill.
    """
    vv = np.maximum(np.asarray(v, dtype=float), 0.0)
    f = resist_force(vv, grade, vehicle)
    a = vehicle.max_decel_mps2 + f / vehicle.mass_kg
    return _out(np.maximum(a, 0.1), v, grade)


_N_QUAD = 129  # grid points for the distance integral (trapezoid over speed)


def _decel_distance(v0: np.ndarray, vf: np.ndarray, decel, grade: np.ndarray) -> np.ndarray:
    """Distance to slow from v0 to vf following deceleration profile decel(u, grade) > 0:
    d = integral_{vf}^{v0} u / decel(u) du (since u du/ds = -decel). Zero where v0 <= vf."""
    frac = np.linspace(0.0, 1.0, _N_QUAD)
    top = np.maximum(v0, vf)
    u = vf[..., None] + (top - vf)[..., None] * frac  # (..., N)
    integrand = u / decel(u, grade[..., None])
    return np.trapezoid(integrand, u, axis=-1)


def stop_distances(v: ArrayLike, vehicle: Vehicle, grade: ArrayLike = 0.0,
                   v_final: ArrayLike = 0.0) -> tuple[ArrayLike, ArrayLike]:
    """(d1, d2) in metres to slow from ``v`` to ``v_final`` (0 when v <= v_final).

    d1: following a_dec_opt (the energy-optimal, regen-only deceleration): where to start
    decelerating. d2: following a_dec_max (the shortest stop, eq. 15). Both integrate
    d = integral u / a(u) du over the speed range, because a_dec_opt (P_m/u) and the drag part of
    a_dec_max change as the car slows; with a constant a this is the paper's eq. 15,
    (v_cur^2 - v_f^2) / (2 a). The paper writes (v_f^2 - v_cur^2) / (2 a) with a signed
    (negative) deceleration; we use magnitudes so distances are positive. d1 >= d2 on any road
    grade above about -40 % (a_dec_opt <= regen_max_decel <= max_decel + F_resist/m = a_dec_max).
    """
    v0 = np.maximum(np.asarray(v, dtype=float), 0.0)
    vf = np.maximum(np.asarray(v_final, dtype=float), 0.0)
    g = np.asarray(grade, dtype=float)
    v0, vf, g = np.broadcast_arrays(v0, vf, g)
    d1 = _decel_distance(v0, vf, lambda u, gg: a_dec_opt(u, vehicle, gg), g)
    d2 = _decel_distance(v0, vf, lambda u, gg: a_dec_max(u, vehicle, gg), g)
    return _out(d1, v, grade, v_final), _out(d2, v, grade, v_final)
