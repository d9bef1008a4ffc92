"""Longitudinal EV energy model: road-load forces (paper eq. 1-5), the per-instant power split
between traction, regeneration and friction brakes, and energy over a whole speed trace.

Conventions: speed ``v`` in m/s (negative values are clipped to 0: this model does not drive in
reverse), acceleration ``a`` in m/s^2, ``grade`` as rise over run (0.05 = 5 %), road angle
``theta = atan(grade)``. All functions take scalars or numpy arrays and broadcast.

Efficiencies are constant (battery->wheel `drivetrain_efficiency`, wheel->battery
`regen_efficiency`); there is no motor efficiency map and no low-speed regen fade (FASTSim has
both). That keeps the model simple and the planners' targets consistent with the metrics, at the
price of over-crediting regen at very low speed and under-charging very light loads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.vehicle import G, Vehicle, load_vehicle

_J_PER_KWH = 3.6e6

ArrayLike = float | np.ndarray


def air_drag_force(v: ArrayLike, vehicle: Vehicle) -> np.ndarray:
    """Eq. 1: aerodynamic drag 0.5 rho v^2 Cd A (N, >= 0)."""
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    return 0.5 * vehicle.air_density * vehicle.cd * vehicle.frontal_area_m2 * v * v


def rolling_force(grade: ArrayLike, vehicle: Vehicle) -> np.ndarray:
    """Eq. 2: rolling resistance mu m g cos(theta) (N, >= 0)."""
    theta = np.arctan(np.asarray(grade, dtype=float))
    return vehicle.crr * vehicle.mass_kg * G * np.cos(theta)


def slope_force(grade: ArrayLike, vehicle: Vehicle) -> np.ndarray:
    """Eq. 3: grade force m g sin(theta) (N, signed: negative downhill, i.e. it pushes forward)."""
    theta = np.arctan(np.asarray(grade, dtype=float))
    return vehicle.mass_kg * G * np.sin(theta)


def resist_force(v: ArrayLike, grade: ArrayLike, vehicle: Vehicle) -> np.ndarray:
    """F_resist = drag + rolling + slope (N, signed; can be negative on a downhill).

    Applies for v >= 0 (rolling resistance is counted even at v = 0, where it does no work).
    """
    return air_drag_force(v, vehicle) + rolling_force(grade, vehicle) + slope_force(grade, vehicle)


@dataclass(frozen=True)
class PowerSplit:
    """Where the power goes at each instant (W, arrays broadcast from the inputs).

    ``wheel_w`` = (m a + F_resist) v, signed. ``traction_w`` = positive wheel power /
    drivetrain efficiency (battery side). ``regen_wheel_w`` = braking power absorbed by the
    motor as a generator (wheel side), ``regen_w`` = regen_efficiency of it (battery side).
    ``friction_w`` = the rest of the braking demand, dissipated in the friction brakes.
    ``battery_w`` = traction_w + aux_w - regen_w (positive = drawn from the battery).
    """

    wheel_w: np.ndarray
    traction_w: np.ndarray
    regen_wheel_w: np.ndarray
    regen_w: np.ndarray
    friction_w: np.ndarray
    aux_w: np.ndarray
    battery_w: np.ndarray


def power_split(v: ArrayLike, a: ArrayLike, grade: ArrayLike, vehicle: Vehicle) -> PowerSplit:
    """Split the wheel power of motion (v, a, grade) into traction, regen, friction and aux.

    Regen model (paper section V, docs/ARCHITECTURE.md): a braking demand (wheel force < 0) is
    regenerated only when the deceleration the brakes must supply, F_brake / m, is at least
    ``regen_min_decel_mps2`` (the paper: regen cannot engage below 0.5 m/s^2). The paper states
    its band on the vehicle's deceleration; on a flat road the two differ only by the road-load
    deceleration (~0.1 m/s^2), but holding speed down a 5 % hill needs ~0.4 m/s^2 of braking at
    a = 0, which the motor regenerates: reading the band on the vehicle's deceleration would book
    every descent as friction loss, which is physically wrong. The regenerative force is capped at
    ``m * regen_max_decel_mps2`` and at ``max_regen_power_w / v``; the excess goes to friction.
    Gentle braking below the band is all friction, as the paper assumes. Traction and regen are
    mutually exclusive (paper eq. 4-5).
    Nothing here enforces the motor power or braking limits: the motion is accounted as given.
    """
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    a = np.asarray(a, dtype=float)
    grade = np.asarray(grade, dtype=float)
    m = vehicle.mass_kg
    wheel_force = m * a + resist_force(v, grade, vehicle)
    wheel_w = wheel_force * v
    traction_w = np.maximum(wheel_w, 0.0) / vehicle.drivetrain_efficiency

    braking_force = np.maximum(-wheel_force, 0.0)  # N the wheels must absorb
    in_band = (braking_force >= m * vehicle.regen_min_decel_mps2) & (wheel_w < 0.0)
    power_cap_force = np.where(v > 0.0, vehicle.max_regen_power_w / np.where(v > 0, v, 1.0), np.inf)
    regen_force = np.minimum(np.minimum(braking_force, m * vehicle.regen_max_decel_mps2),
                             power_cap_force)
    regen_wheel_w = np.where(in_band, regen_force * v, 0.0)
    friction_w = np.maximum(-wheel_w, 0.0) - regen_wheel_w
    friction_w = np.maximum(friction_w, 0.0)  # guard against -0.0 / rounding
    regen_w = vehicle.regen_efficiency * regen_wheel_w
    aux_w = np.full(np.broadcast(wheel_w, regen_w).shape, float(vehicle.aux_power_w))
    battery_w = traction_w + aux_w - regen_w
    return PowerSplit(wheel_w=wheel_w, traction_w=traction_w, regen_wheel_w=regen_wheel_w,
                      regen_w=regen_w, friction_w=friction_w, aux_w=aux_w, battery_w=battery_w)


@dataclass(frozen=True)
class EnergySummary:
    """Energy over a trace (kWh unless stated).

    Battery side: ``traction_kwh``, ``regen_kwh`` (recovered), ``aux_kwh``, ``net_kwh`` =
    traction + aux - regen. Wheel side: ``regen_wheel_kwh`` (absorbed by regen before its
    efficiency), ``friction_kwh`` (friction brakes), and the road-load work ``drag_kwh``,
    ``rolling_kwh``, ``grade_kwh`` (signed potential-energy change) and ``inertia_kwh`` (kinetic
    energy change, signed). Balance: traction*eta_d - regen_wheel - friction = drag + rolling +
    grade + inertia. ``wh_per_km`` = net Wh per km (NaN when the distance is 0).
    """

    traction_kwh: float
    regen_kwh: float
    friction_kwh: float
    aux_kwh: float
    net_kwh: float
    regen_wheel_kwh: float
    drag_kwh: float
    rolling_kwh: float
    grade_kwh: float
    inertia_kwh: float
    distance_m: float
    duration_s: float
    wh_per_km: float


def trace_energy(t: ArrayLike, v: ArrayLike, a: ArrayLike | None = None,
                 grade: ArrayLike | None = None, vehicle: Vehicle | None = None) -> EnergySummary:
    """Integrate `power_split` over a sampled trace with the per-step mean rule (as FASTSim).

    ``vehicle`` None = the default preset (bolt_2020).

    Step i (between samples i-1 and i, dt = t_i - t_(i-1)) uses the mean speed
    (v_(i-1) + v_i)/2, the mean grade, and, when ``a`` is None, the step acceleration
    (v_i - v_(i-1))/dt. Then the inertia power m a v_mean = m/(2 dt) (v_i^2 - v_(i-1)^2) exactly,
    so a trace that starts and ends at the same speed has zero net inertia energy.
    With ``a`` given, the step uses the mean of the sampled accelerations (the telescoping
    property then holds only as far as ``a`` matches the derivative of ``v``).
    ``grade`` None = flat; scalars broadcast. ``t`` must be strictly increasing.
    Fewer than two samples: all zeros (wh_per_km NaN).
    """
    if vehicle is None:
        vehicle = load_vehicle(None)
    t = np.asarray(t, dtype=float).ravel()
    n = t.size

    def per_sample(x: ArrayLike, what: str) -> np.ndarray:
        arr = np.asarray(x, dtype=float)
        if arr.ndim == 0:
            return np.full(n, float(arr))
        if arr.shape != (n,):
            raise ValueError(f"trace_energy: {what} has shape {arr.shape}, t has {n} samples")
        return arr

    v = per_sample(v, "v")
    g = np.zeros(n) if grade is None else per_sample(grade, "grade")
    if n < 2:
        return EnergySummary(*([0.0] * 12), wh_per_km=float("nan"))
    dt = np.diff(t)
    if not np.all(dt > 0):
        raise ValueError("trace_energy: t must be strictly increasing")
    v_mean = 0.5 * (v[1:] + v[:-1])
    g_mean = 0.5 * (g[1:] + g[:-1])
    if a is None:
        a_step = np.diff(v) / dt
    else:
        a_arr = per_sample(a, "a")
        a_step = 0.5 * (a_arr[1:] + a_arr[:-1])
    split = power_split(v_mean, a_step, g_mean, vehicle)
    vm = np.maximum(v_mean, 0.0)

    def kwh(p: np.ndarray) -> float:
        return float(np.sum(p * dt) / _J_PER_KWH)

    traction = kwh(split.traction_w)
    regen = kwh(split.regen_w)
    aux = kwh(split.aux_w)
    net = traction + aux - regen
    distance = float(np.sum(vm * dt))
    return EnergySummary(
        traction_kwh=traction,
        regen_kwh=regen,
        friction_kwh=kwh(split.friction_w),
        aux_kwh=aux,
        net_kwh=net,
        regen_wheel_kwh=kwh(split.regen_wheel_w),
        drag_kwh=kwh(air_drag_force(vm, vehicle) * vm),
        rolling_kwh=kwh(rolling_force(g_mean, vehicle) * vm),
        grade_kwh=kwh(slope_force(g_mean, vehicle) * vm),
        inertia_kwh=kwh(vehicle.mass_kg * a_step * vm),
        distance_m=distance,
        duration_s=float(t[-1] - t[0]),
        wh_per_km=net * 1e3 / (distance / 1e3) if distance > 0 else float("nan"),
    )
