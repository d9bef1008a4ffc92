"""Longitudinal EV energy model: road-load forces (paper eq. 1-5), the per-instant power split
between traction, regeneration and friction brakes, and energy over a whole speed trace.

Conventions: speed ``v`` in m/s (negative values are clipped to 0: this model does not drive in
reverse), acceleration ``a`` in m/s^2, ``grade`` as rise over run (0.05 = 5 %), road angle
``theta = atan(grade)``. All functions take scalars or numpy arrays and broadcast.

Efficiency by operating point (``vehicle.efficiency_model == "map"``, the presets): traction
power P_w at the wheel needs P_w / eta_t at the motor shaft and P_w / (eta_t eta_m(x)) from the
battery, x = shaft power / peak motor power; regen returns P_r eta_t eta_m(x) of the wheel power
P_r it absorbs, x = P_r eta_t / peak. eta_m is the vehicle's motor map (linear, clamped). The
"constant" model uses the fixed ``drivetrain_efficiency`` and ``regen_efficiency`` instead.
FASTSim 3.1 reads its map in traction only and regenerates at the map's first point (0.8736 for
the Bolt) whatever the power; reading the same map at the absorbed power, as here, is what a
motor does (its losses depend on torque and speed, not on the direction of the power flow).
There is no low-speed regen fade (FASTSim 3.1 has none either).

Rotating inertia: the inertial term uses ``vehicle.inertial_mass_kg`` (mass plus n J / r^2 of
the wheels); rolling and grade forces use the mass.

Battery (optional, ``vehicle.has_battery_model``): a pack of open-circuit voltage V_oc and
internal resistance R delivering terminal power P (positive = discharge) carries the current
I = (V_oc - sqrt(V_oc^2 - 4 R P)) / (2 R) and loses I^2 R in heat: ``battery_loss_w``. The
battery power ``battery_w`` stays the terminal power (traction + aux - regen), the quantity
FASTSim reports as the battery's electrical output; the loss is reported beside it.

Regen band (one definition, `regen_force_band`, shared with `planner.targets`): the motor
regenerates a braking demand F_b (the force the brakes must absorb, -(m_i a + F_resist)) only
when F_b >= m * ``regen_min_decel_mps2`` (the paper: regen cannot engage below 0.5 m/s^2), and
at most min(m * ``regen_max_decel_mps2``, ``max_regen_power_w`` / v); the friction brakes take
the rest. The paper states the lower edge on the vehicle's deceleration; it is read on the brake
demand because that is what the motor sees: holding speed down a hill with the brakes at a = 0
regenerates once the hill needs at least 0.5 m/s^2 of braking (steeper than about 6 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.vehicle import G, Vehicle, load_vehicle

_J_PER_KWH = 3.6e6
# Relative slack of the regen band's lower edge: a deceleration target placed exactly on the edge
# (a_dec_opt at high speed) must not fall out of the band by a rounding error.
_BAND_REL_TOL = 1e-9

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
    # rolling_force + slope_force with the grade angle computed once (the same float operations).
    theta = np.arctan(np.asarray(grade, dtype=float))
    return (air_drag_force(v, vehicle) + vehicle.crr * vehicle.mass_kg * G * np.cos(theta)
            + vehicle.mass_kg * G * np.sin(theta))


def motor_efficiency(frac: ArrayLike, vehicle: Vehicle) -> np.ndarray:
    """Motor efficiency at shaft power fraction ``frac`` of the peak (the vehicle's map, linear
    in between, clamped beyond its ends)."""
    return np.interp(np.asarray(frac, dtype=float), vehicle.motor_map_power_frac,
                     vehicle.motor_map_efficiency)


def battery_side_w(traction_wheel_w: ArrayLike, regen_wheel_w: ArrayLike,
                   vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """(battery power for the traction power, battery power back from the regen power) of wheel
    powers that never overlap (each >= 0, at most one non-zero per element), W. The motor map is
    read once: at the shaft output in traction, at the shaft input in regen."""
    trac = np.maximum(np.asarray(traction_wheel_w, dtype=float), 0.0)
    regen = np.maximum(np.asarray(regen_wheel_w, dtype=float), 0.0)
    if vehicle.efficiency_model != "map":
        return trac / vehicle.drivetrain_efficiency, regen * vehicle.regen_efficiency
    shaft_out = trac / vehicle.transmission_efficiency
    shaft_in = regen * vehicle.transmission_efficiency
    eta = motor_efficiency((shaft_out + shaft_in) / vehicle.motor_power_w, vehicle)
    return shaft_out / eta, shaft_in * eta


def traction_battery_w(p_wheel_w: ArrayLike, vehicle: Vehicle) -> np.ndarray:
    """Battery power that delivers wheel traction power ``p_wheel_w`` (W; values < 0 count as 0)."""
    return battery_side_w(p_wheel_w, 0.0, vehicle)[0]


def regen_battery_w(p_wheel_w: ArrayLike, vehicle: Vehicle) -> np.ndarray:
    """Battery power returned by regenerating wheel power ``p_wheel_w`` (W, >= 0 absorbed)."""
    return battery_side_w(0.0, p_wheel_w, vehicle)[1]


def regen_efficiency_at(p_wheel_w: ArrayLike, vehicle: Vehicle) -> ArrayLike:
    """Wheel -> battery efficiency of regenerating ``p_wheel_w`` (W > 0) at the wheel, the battery
    model's charging loss included. Scalars in, float out."""
    p = np.maximum(np.asarray(p_wheel_w, dtype=float), 1e-9)
    back = regen_battery_w(p, vehicle)
    eta = (back - battery_loss_w(-back, vehicle)) / p
    return float(eta) if np.ndim(p_wheel_w) == 0 else eta


def battery_loss_w(p_terminal_w: ArrayLike, vehicle: Vehicle) -> np.ndarray:
    """I^2 R loss (W, >= 0) of the pack at terminal power ``p_terminal_w`` (positive =
    discharge); zeros without a battery model. I = 2 P / (V_oc + sqrt(V_oc^2 - 4 R P)), the
    cancellation-free root of P = V_oc I - R I^2."""
    p = np.asarray(p_terminal_w, dtype=float)
    if not vehicle.has_battery_model:
        return np.zeros(p.shape)
    v_oc, r = vehicle.battery_ocv_v, vehicle.battery_resistance_ohm
    current = 2.0 * p / (v_oc + np.sqrt(np.maximum(v_oc * v_oc - 4.0 * r * p, 0.0)))
    return r * current * current


def regen_force_band(v: ArrayLike, vehicle: Vehicle) -> tuple[float, np.ndarray]:
    """The regen band as brake forces at speed ``v`` (N): (f_lo, f_hi). A braking demand
    F_b >= f_lo = m * regen_min_decel_mps2 is regenerated up to f_hi = min(m *
    regen_max_decel_mps2, max_regen_power_w / v); below f_lo it is all friction. The one
    definition `power_split` and `planner.targets.a_dec_opt` share."""
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    m = vehicle.mass_kg
    power_cap = np.where(v > 0.0, vehicle.max_regen_power_w / np.where(v > 0.0, v, 1.0), np.inf)
    return m * vehicle.regen_min_decel_mps2, np.minimum(m * vehicle.regen_max_decel_mps2, power_cap)


def regen_decel_band(v: ArrayLike, grade: ArrayLike, vehicle: Vehicle,
                     resist: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The vehicle decelerations (m/s^2, positive = slowing) whose braking `power_split` books
    entirely as regen at (v, grade): [(f_lo + F_resist) / m_i, (f_hi + F_resist) / m_i] with
    `regen_force_band` and the inertial mass m_i. Empty (lo > hi) only where the regen power cap
    is below f_lo, which validation rules out below ``v_max_mps``. ``resist``: F_resist(v, grade)
    when the caller has it already."""
    f_lo, f_hi = regen_force_band(v, vehicle)
    f = resist_force(v, grade, vehicle) if resist is None else resist
    mi = vehicle.inertial_mass_kg
    return (f_lo + f) / mi, (f_hi + f) / mi


@dataclass(frozen=True)
class PowerSplit:
    """Where the power goes at each instant (W, arrays broadcast from the inputs).

    ``wheel_w`` = (m_i a + F_resist) v, signed (m_i = `Vehicle.inertial_mass_kg`).
    ``traction_w`` = battery power for the positive wheel power (`battery_side_w`).
    ``regen_wheel_w`` = braking power absorbed by the motor as a generator (wheel side),
    ``regen_w`` = what of it reaches the battery (`battery_side_w`). ``friction_w`` = the rest
    of the braking demand, dissipated in the friction brakes. ``battery_w`` = traction_w + aux_w
    - regen_w, the battery's terminal power (positive = drawn from the battery).
    ``battery_loss_w`` = the pack's I^2 R loss at that power (0 without a battery model).
    """

    wheel_w: np.ndarray
    traction_w: np.ndarray
    regen_wheel_w: np.ndarray
    regen_w: np.ndarray
    friction_w: np.ndarray
    aux_w: np.ndarray
    battery_w: np.ndarray
    battery_loss_w: np.ndarray


def power_split(v: ArrayLike, a: ArrayLike, grade: ArrayLike, vehicle: Vehicle) -> PowerSplit:
    """Split the wheel power of motion (v, a, grade) into traction, regen, friction and aux.

    Regen (module docstring, `regen_force_band`): a braking demand F_b = -(m_i a + F_resist) > 0
    is regenerated when F_b >= m * ``regen_min_decel_mps2``, up to m * ``regen_max_decel_mps2``
    and ``max_regen_power_w`` / v; the rest, and all of a demand below the band, goes to the
    friction brakes. On a flat road at 10 m/s a = -0.4 m/s^2 asks the brakes for 0.30 m/s^2
    (drag and rolling supply the rest): all friction with the paper's 0.5 m/s^2 edge. Holding
    speed down a 5 % hill needs 0.39 m/s^2 of braking at 10 m/s and 0.17 at 30 m/s (the Bolt):
    friction too, under the paper's edge; down 6 % at 15 m/s with a = -0.2 the brakes supply
    0.66 m/s^2: regenerated. With ``regen_min_decel_mps2 = 0`` (the ``physical`` scoring model)
    every braking demand regenerates up to the caps. Traction and regen are
    mutually exclusive (paper eq. 4-5). The efficiencies follow ``vehicle.efficiency_model``.
    Nothing here enforces the motor power or braking limits: the motion is accounted as given.
    Vectorised: arrays broadcast, no Python loop.
    """
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    a = np.asarray(a, dtype=float)
    grade = np.asarray(grade, dtype=float)
    wheel_force = vehicle.inertial_mass_kg * a + resist_force(v, grade, vehicle)
    wheel_w = wheel_force * v

    braking_force = np.maximum(-wheel_force, 0.0)  # N the wheels must absorb
    f_lo, f_hi = regen_force_band(v, vehicle)
    in_band = (braking_force >= f_lo * (1.0 - _BAND_REL_TOL)) & (wheel_w < 0.0)
    regen_wheel_w = np.where(in_band, np.minimum(braking_force, f_hi) * v, 0.0)
    friction_w = np.maximum(-wheel_w, 0.0) - regen_wheel_w
    friction_w = np.maximum(friction_w, 0.0)  # guard against -0.0 / rounding
    traction_w, regen_w = battery_side_w(wheel_w, regen_wheel_w, vehicle)
    aux_w = np.full(np.broadcast(wheel_w, regen_w).shape, float(vehicle.aux_power_w))
    battery_w = traction_w + aux_w - regen_w
    return PowerSplit(wheel_w=wheel_w, traction_w=traction_w, regen_wheel_w=regen_wheel_w,
                      regen_w=regen_w, friction_w=friction_w, aux_w=aux_w, battery_w=battery_w,
                      battery_loss_w=battery_loss_w(battery_w, vehicle))


@dataclass(frozen=True)
class EnergySummary:
    """Energy over a trace (kWh unless stated).

    Battery side (terminals): ``traction_kwh``, ``regen_kwh`` (recovered), ``aux_kwh``,
    ``net_kwh`` = traction + aux - regen; ``battery_loss_kwh`` = the pack's I^2 R loss on top
    (0 without a battery model; the cells give net + loss). Wheel side: ``wheel_traction_kwh``
    (positive wheel work), ``regen_wheel_kwh`` (absorbed by regen before its efficiency),
    ``friction_kwh`` (friction brakes), and the road-load work ``drag_kwh``, ``rolling_kwh``,
    ``grade_kwh`` (signed potential-energy change) and ``inertia_kwh`` (kinetic energy change of
    the inertial mass, signed). Balance: wheel_traction - regen_wheel - friction = drag +
    rolling + grade + inertia. ``wh_per_km`` = net Wh per km (NaN when the distance is 0).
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
    battery_loss_kwh: float = 0.0
    wheel_traction_kwh: float = 0.0


def trace_energy(t: ArrayLike, v: ArrayLike, a: ArrayLike | None = None,
                 grade: ArrayLike | None = None, vehicle: Vehicle | None = None) -> EnergySummary:
    """Integrate `power_split` over a sampled trace with the per-step mean rule (as FASTSim).

    ``vehicle`` None = the default preset (bolt_2020).

    Step i (between samples i-1 and i, dt = t_i - t_(i-1)) uses the mean speed
    (v_(i-1) + v_i)/2, the mean grade, and, when ``a`` is None, the step acceleration
    (v_i - v_(i-1))/dt. Then the inertia power m_i a v_mean = m_i/(2 dt) (v_i^2 - v_(i-1)^2)
    exactly (m_i = `Vehicle.inertial_mass_kg`),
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
        inertia_kwh=kwh(vehicle.inertial_mass_kg * a_step * vm),
        distance_m=distance,
        duration_s=float(t[-1] - t[0]),
        wh_per_km=net * 1e3 / (distance / 1e3) if distance > 0 else float("nan"),
        battery_loss_kwh=kwh(split.battery_loss_w),
        wheel_traction_kwh=kwh(np.maximum(split.wheel_w, 0.0)),
    )
