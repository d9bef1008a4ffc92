"""Energy model against hand-computed values (constants written out, not read from the code)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner.energy import (air_drag_force, battery_loss_w, motor_efficiency, power_split,
                            regen_decel_band, regen_efficiency_at, regen_force_band, resist_force,
                            rolling_force, slope_force, trace_energy)
from planner.vehicle import PRESETS, Vehicle

BOLT = PRESETS["bolt_2020"]
# Bolt constants, written out (FASTSim 3.1.0 vehicle file; planner/vehicle.py cites each)
M, CD, AREA, CRR, RHO, G = 1626.1, 0.309, 2.397, 0.00777, 1.196, 9.80665
MI = M + 4 * 0.815 / 0.3234**2  # + wheel inertia: 1657.27 kg
P_MOTOR, ETA_T, P_REGEN_MAX, AUX = 149.14e3, 0.98, 70e3, 250.0
FRAC = [0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0]
EFF = [0.8736, 0.8943, 0.9151, 0.9358, 0.9462, 0.9565, 0.9772, 0.9876, 0.9876, 0.9772, 0.9669]
V_OC, R_BATT = 350.0, 0.0388
# The same car with the pre-map model: constant efficiencies, no wheel inertia, no battery model
CONST = replace(BOLT, efficiency_model="constant", wheel_inertia_kg_m2=0.0,
                battery_resistance_ohm=0.0, battery_ocv_v=0.0)
ETA_D, ETA_R = 0.875, 0.82
CYCLES = Path(__file__).resolve().parents[1] / "data" / "drive_cycles"


def f_flat(v: float) -> float:
    return 0.5 * RHO * CD * AREA * v**2 + CRR * M * G


def eta_motor(x: float) -> float:
    """The Bolt's map by hand: linear between the two grid points around x."""
    for i in range(len(FRAC) - 1):
        if FRAC[i] <= x <= FRAC[i + 1]:
            return EFF[i] + (x - FRAC[i]) / (FRAC[i + 1] - FRAC[i]) * (EFF[i + 1] - EFF[i])
    return EFF[-1] if x > 1 else EFF[0]


def battery_for(wheel_w: float) -> float:
    shaft = wheel_w / ETA_T
    return shaft / eta_motor(shaft / P_MOTOR)


def regen_back(wheel_w: float) -> float:
    shaft = wheel_w * ETA_T
    return shaft * eta_motor(shaft / P_MOTOR)


def i2r(p_terminal: float) -> float:
    # P = V I - R I^2 solved for I by the quadratic formula
    i = (V_OC - math.sqrt(V_OC**2 - 4 * R_BATT * p_terminal)) / (2 * R_BATT)
    return R_BATT * i * i


def test_forces_hand_values() -> None:
    assert float(air_drag_force(20.0, BOLT)) == pytest.approx(0.5 * 1.196 * 0.309 * 2.397 * 400)
    th = math.atan(0.05)
    assert float(rolling_force(0.05, BOLT)) == pytest.approx(0.00777 * 1626.1 * 9.80665 * math.cos(th))
    assert float(slope_force(0.05, BOLT)) == pytest.approx(1626.1 * 9.80665 * math.sin(th))
    assert float(slope_force(-0.05, BOLT)) == pytest.approx(-1626.1 * 9.80665 * math.sin(th))
    # vectorised
    f = resist_force(np.array([0.0, 10.0, 20.0]), np.array([0.0, 0.0, -0.1]), BOLT)
    assert f.shape == (3,)
    assert f[2] < 0  # steep downhill: gravity outweighs drag + rolling at 20 m/s


def test_inertial_mass_adds_the_wheels() -> None:
    assert BOLT.inertial_mass_kg == pytest.approx(1657.27, abs=0.01)  # +31.2 kg, 1.9 %
    assert CONST.inertial_mass_kg == M


def test_motor_map_by_hand() -> None:
    assert float(motor_efficiency(0.0, BOLT)) == pytest.approx(0.8736)
    assert float(motor_efficiency(0.05, BOLT)) == pytest.approx(0.5 * (0.9151 + 0.9358))
    assert float(motor_efficiency(0.5, BOLT)) == pytest.approx(0.9876)
    assert float(motor_efficiency(1.7, BOLT)) == pytest.approx(0.9669)  # clamped above the map


def test_flat_constant_speed() -> None:
    s = power_split(20.0, 0.0, 0.0, BOLT)
    wheel = f_flat(20.0) * 20.0  # 6021.5 W: 6144 W at the shaft, x = 0.0412, eta_m = 0.9163
    assert float(s.wheel_w) == pytest.approx(wheel)
    assert float(s.traction_w) == pytest.approx(battery_for(wheel))
    assert float(s.traction_w) == pytest.approx(6705.3, abs=0.1)
    assert float(s.battery_w) == pytest.approx(battery_for(wheel) + AUX)
    assert float(s.regen_w) == 0.0 and float(s.friction_w) == 0.0
    assert float(s.aux_w) == AUX
    assert float(s.battery_loss_w) == pytest.approx(i2r(battery_for(wheel) + AUX))  # ~16 W


def test_constant_model_stays_available() -> None:
    s = power_split(20.0, 0.0, 0.0, CONST)
    assert float(s.traction_w) == pytest.approx(f_flat(20.0) * 20.0 / ETA_D)
    assert float(s.battery_loss_w) == 0.0
    b = power_split(10.0, -1.5, 0.0, CONST)
    assert float(b.regen_w) == pytest.approx(ETA_R * (1.5 * M - f_flat(10.0)) * 10.0)


def test_hill_adds_slope_force() -> None:
    th = math.atan(0.05)
    f = 0.5 * RHO * CD * AREA * 100 + CRR * M * G * math.cos(th) + M * G * math.sin(th)
    s = power_split(10.0, 0.0, 0.05, BOLT)
    assert float(s.traction_w) == pytest.approx(battery_for(f * 10))  # ~10.9 kW
    assert float(s.battery_w) == pytest.approx(battery_for(f * 10) + AUX)


def test_regen_inside_band() -> None:
    # -1.5 m/s^2 at 10 m/s on the flat: braking force 1.5 m_i - F_resist(10) = 2318 N, below both
    # caps (3 m = 4878 N, 70 kW / 10 m/s = 7000 N): all of it regenerated, through the map.
    s = power_split(10.0, -1.5, 0.0, BOLT)
    braking_w = (1.5 * MI - f_flat(10.0)) * 10.0
    assert float(s.wheel_w) == pytest.approx(-braking_w)
    assert float(s.regen_wheel_w) == pytest.approx(braking_w)
    assert float(s.regen_w) == pytest.approx(regen_back(braking_w))  # ~21.8 kW (eff 0.94)
    assert float(s.friction_w) == pytest.approx(0.0, abs=1e-9)
    assert float(s.traction_w) == 0.0
    assert float(s.battery_w) == pytest.approx(AUX - regen_back(braking_w))
    # charging: the loss is I^2 R of the (negative) terminal power
    assert float(s.battery_loss_w) == pytest.approx(i2r(AUX - regen_back(braking_w)))


def test_below_band_is_all_friction() -> None:
    s = power_split(10.0, -0.3, 0.0, BOLT)
    braking_w = (0.3 * MI - f_flat(10.0)) * 10.0  # 3290 W
    assert float(s.friction_w) == pytest.approx(braking_w)
    assert float(s.regen_w) == 0.0 and float(s.traction_w) == 0.0
    assert float(s.battery_w) == pytest.approx(AUX)


def test_holding_speed_downhill_is_regenerated() -> None:
    # 6 % down at 15 m/s, a = -0.2 m/s^2: the vehicle barely decelerates, but the brakes must
    # supply -(m_i a + F_resist) / m ~ 0.66 m/s^2 against the slope's pull: inside the band.
    th = math.atan(-0.06)
    f = 0.5 * RHO * CD * AREA * 225 + CRR * M * G * math.cos(th) + M * G * math.sin(th)
    braking_force = -(MI * -0.2 + f)
    assert braking_force / M > 0.5
    s = power_split(15.0, -0.2, -0.06, BOLT)
    assert float(s.regen_wheel_w) == pytest.approx(braking_force * 15.0)
    assert float(s.regen_w) == pytest.approx(regen_back(braking_force * 15.0))
    assert float(s.friction_w) == pytest.approx(0.0, abs=1e-9)


def test_holding_speed_down_5_percent_is_below_the_paper_band() -> None:
    # The docstring's numbers: 0.39 m/s^2 of braking at 10 m/s, 0.17 at 30 m/s.
    th = math.atan(-0.05)
    for v, need in ((10.0, 0.386), (30.0, 0.168)):
        f = 0.5 * RHO * CD * AREA * v * v + CRR * M * G * math.cos(th) + M * G * math.sin(th)
        assert -f / M == pytest.approx(need, abs=1e-3)
        s = power_split(v, 0.0, -0.05, BOLT)
        assert float(s.regen_w) == 0.0 and float(s.friction_w) == pytest.approx(-f * v)


def test_gentle_braking_below_the_band_is_friction() -> None:
    # Flat, 10 m/s, a = -0.4: the brakes supply (0.4 m_i - F_resist)/m ~ 0.31 m/s^2 < 0.5: no regen.
    braking_force = 0.4 * MI - f_flat(10.0)
    assert 0 < braking_force / M < 0.5
    s = power_split(10.0, -0.4, 0.0, BOLT)
    assert float(s.friction_w) == pytest.approx(braking_force * 10.0)
    assert float(s.regen_w) == 0.0


def test_above_band_regen_capped_rest_friction() -> None:
    s = power_split(10.0, -4.0, 0.0, BOLT)
    braking_force = 4.0 * MI - f_flat(10.0)  # 6461 N
    regen_force = 3.0 * M  # cap m * regen_max_decel = 4878 N (< 7000 N power cap)
    assert float(s.regen_wheel_w) == pytest.approx(regen_force * 10)
    assert float(s.regen_w) == pytest.approx(regen_back(regen_force * 10))
    assert float(s.friction_w) == pytest.approx((braking_force - regen_force) * 10)  # ~15.8 kW


def test_regen_power_cap() -> None:
    # 25 m/s, -2.5 m/s^2: braking force 2.5 m_i - F(25) = 3742 N > 70 kW / 25 = 2800 N.
    s = power_split(25.0, -2.5, 0.0, BOLT)
    braking_w = (2.5 * MI - f_flat(25.0)) * 25.0
    assert float(s.regen_wheel_w) == pytest.approx(P_REGEN_MAX)
    assert float(s.regen_w) == pytest.approx(regen_back(P_REGEN_MAX))
    assert float(s.friction_w) == pytest.approx(braking_w - P_REGEN_MAX)  # ~23.6 kW


def test_regen_band_is_one_definition() -> None:
    # the deceleration band the targets clamp into is exactly where power_split books all regen
    for v, g in ((10.0, 0.0), (30.0, 0.0), (40.6, 0.0), (25.0, 0.04), (25.0, -0.04)):
        lo, hi = (float(x) for x in regen_decel_band(v, g, BOLT))
        for d in (lo, 0.5 * (lo + hi), hi):
            s = power_split(v, -d, g, BOLT)
            assert float(s.friction_w) == pytest.approx(0.0, abs=1e-6)
            assert float(s.regen_wheel_w) > 0
        assert float(power_split(v, -(lo - 0.01), g, BOLT).regen_w) == 0.0  # just below: friction
        assert float(power_split(v, -(hi + 0.01), g, BOLT).friction_w) > 0  # just above: friction too
    f_lo, f_hi = regen_force_band(30.0, BOLT)
    assert f_lo == pytest.approx(0.5 * M) and float(f_hi) == pytest.approx(P_REGEN_MAX / 30.0)


def test_regen_efficiency_at_the_target_power() -> None:
    # 20 kW at the wheel: 19.6 kW at the shaft (x = 0.1314, eta_m = 0.9630), 18.87 kW at the
    # terminals, minus 111 W of I^2 R loss charging (-53.6 A)
    back = regen_back(20e3)
    assert regen_efficiency_at(20e3, BOLT) == pytest.approx((back - i2r(-back)) / 20e3)
    assert regen_efficiency_at(20e3, BOLT) == pytest.approx(0.9382, abs=1e-4)
    assert regen_efficiency_at(20e3, CONST) == pytest.approx(ETA_R)


def test_battery_loss_by_hand() -> None:
    assert float(battery_loss_w(66e3, BOLT)) == pytest.approx(i2r(66e3))  # 1C: ~1.44 kW
    assert 1 - float(battery_loss_w(66e3, BOLT)) / (66e3 + float(battery_loss_w(66e3, BOLT))) \
        == pytest.approx(0.9786, abs=5e-4)  # FASTSim's 1C one-way efficiency, the fit point
    assert float(battery_loss_w(-20e3, BOLT)) == pytest.approx(i2r(-20e3))
    assert float(battery_loss_w(0.0, BOLT)) == 0.0
    assert np.all(battery_loss_w(np.array([1e3, 5e4]), CONST) == 0.0)


def test_power_split_invariants_vectorised() -> None:
    rng = np.random.default_rng(7)
    v = rng.uniform(0, 40, 5000)
    a = rng.uniform(-8, 4, 5000)
    g = rng.uniform(-0.1, 0.1, 5000)
    s = power_split(v, a, g, BOLT)
    assert s.battery_w.shape == (5000,)
    assert np.all(s.traction_w >= 0) and np.all(s.regen_w >= 0) and np.all(s.friction_w >= 0)
    assert np.all(s.traction_w * s.regen_w == 0)  # mutually exclusive
    assert np.all(s.battery_loss_w >= 0)
    assert np.all(s.regen_wheel_w <= np.minimum(3.0 * M * v, P_REGEN_MAX) + 1e-6)
    assert np.all(s.regen_wheel_w[-s.wheel_w / np.maximum(v, 1e-9) < 0.5 * M * (1 - 1e-6)] == 0)
    # traction at the wheel is what the battery supplies through motor and transmission
    pos = s.wheel_w > 0
    eta = np.interp(s.wheel_w[pos] / ETA_T / P_MOTOR, FRAC, EFF) * ETA_T
    np.testing.assert_allclose(s.traction_w[pos] * eta, s.wheel_w[pos], rtol=1e-9)
    np.testing.assert_allclose(s.regen_wheel_w + s.friction_w, np.maximum(-s.wheel_w, 0), atol=1e-6)
    np.testing.assert_allclose(s.battery_w, s.traction_w + AUX - s.regen_w)


def test_trace_energy_hand_trace() -> None:
    # 0 -> 2 -> 0 m/s in two 1 s steps: step means v = 1, a = +2 then -2.
    e = trace_energy([0.0, 1.0, 2.0], [0.0, 2.0, 0.0], vehicle=BOLT)
    f1 = f_flat(1.0)
    up_w = (2 * MI + f1) * 1.0
    down_w = (2 * MI - f1) * 1.0  # in band, below caps: regenerated
    assert e.traction_kwh == pytest.approx(battery_for(up_w) / 3.6e6)
    assert e.regen_kwh == pytest.approx(regen_back(down_w) / 3.6e6)
    assert e.friction_kwh == pytest.approx(0.0, abs=1e-15)
    assert e.aux_kwh == pytest.approx(2 * AUX / 3.6e6)
    assert e.net_kwh == pytest.approx(e.traction_kwh + e.aux_kwh - e.regen_kwh)
    assert e.battery_loss_kwh == pytest.approx(
        (i2r(battery_for(up_w) + AUX) + i2r(AUX - regen_back(down_w))) / 3.6e6)
    assert e.wheel_traction_kwh == pytest.approx(up_w / 3.6e6)
    assert e.distance_m == pytest.approx(2.0) and e.duration_s == 2.0
    assert e.wh_per_km == pytest.approx(e.net_kwh * 1e3 / 0.002)
    assert e.inertia_kwh == pytest.approx(0.0, abs=1e-15)


def test_closed_trace_lossless_nets_to_zero() -> None:
    ideal = Vehicle(name="ideal", mass_kg=1500.0, cd=0.0, frontal_area_m2=2.0, crr=0.0,
                    drivetrain_efficiency=1.0, regen_efficiency=1.0, max_regen_power_w=1e9,
                    regen_min_decel_mps2=0.0, regen_max_decel_mps2=1e6, max_decel_mps2=1e6,
                    comfort_decel_mps2=3.0, aux_power_w=0.0, wheel_inertia_kg_m2=1.0)
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.05, 0.3, 800))
    v = np.abs(np.cumsum(rng.normal(0, 0.5, 800)))
    v[0] = v[-1] = 0.0
    e = trace_energy(t, v, vehicle=ideal)
    assert e.traction_kwh > 0.1
    assert e.traction_kwh - e.regen_kwh == pytest.approx(0.0, abs=1e-9 * e.traction_kwh)
    assert e.friction_kwh == pytest.approx(0.0, abs=1e-12)


def _cycle(name: str) -> tuple[np.ndarray, np.ndarray]:
    d = np.loadtxt(CYCLES / f"{name}.csv", delimiter=",", skiprows=1)
    return d[:, 0], d[:, 1]


def test_udds_energy_accounting_balances() -> None:
    t, v = _cycle("udds")
    e = trace_energy(t, v, vehicle=BOLT)
    vm, dt = 0.5 * (v[1:] + v[:-1]), np.diff(t)
    drag = np.sum(0.5 * RHO * CD * AREA * vm**3 * dt) / 3.6e6
    roll = np.sum(CRR * M * G * vm * dt) / 3.6e6
    assert e.drag_kwh == pytest.approx(drag) and e.rolling_kwh == pytest.approx(roll)
    assert e.inertia_kwh == pytest.approx(0.0, abs=1e-9)  # starts and ends at rest
    assert e.grade_kwh == 0.0
    lhs = e.wheel_traction_kwh - e.regen_wheel_kwh - e.friction_kwh
    assert lhs == pytest.approx(drag + roll, rel=1e-9)
    assert e.distance_m == pytest.approx(11990, rel=2e-3)
    assert e.aux_kwh == pytest.approx(AUX * 1369 / 3.6e6, rel=1e-3)
    # constant model: the battery side is the wheel side over fixed efficiencies
    c = trace_energy(t, v, vehicle=CONST)
    assert c.traction_kwh * ETA_D == pytest.approx(c.wheel_traction_kwh, rel=1e-12)
    assert c.regen_kwh == pytest.approx(ETA_R * c.regen_wheel_kwh, rel=1e-12)
    assert c.battery_loss_kwh == 0.0


def test_given_acceleration_matches_derived_on_a_ramp() -> None:
    t = np.linspace(0, 10, 11)
    v = 1.5 * t
    e1 = trace_energy(t, v, vehicle=BOLT)
    e2 = trace_energy(t, v, a=np.full(11, 1.5), grade=0.02, vehicle=BOLT)
    e3 = trace_energy(t, v, a=np.full(11, 1.5), grade=np.zeros(11), vehicle=BOLT)
    assert e3 == e1
    assert e2.grade_kwh > 0 and e2.traction_kwh > e1.traction_kwh


def test_degenerate_traces() -> None:
    for t, v in (([], []), ([0.0], [5.0])):
        e = trace_energy(t, v, vehicle=BOLT)
        assert e.net_kwh == 0.0 and e.distance_m == 0.0 and math.isnan(e.wh_per_km)
    e = trace_energy([0.0, 10.0], [0.0, 0.0], vehicle=BOLT)  # standing still: aux only
    assert e.net_kwh == pytest.approx(AUX * 10 / 3.6e6) and math.isnan(e.wh_per_km)
    with pytest.raises(ValueError):
        trace_energy([0.0, 0.0], [1.0, 1.0], vehicle=BOLT)


def test_trace_shape_mismatch_is_an_error() -> None:
    with pytest.raises(ValueError, match="v has shape"):
        trace_energy([0.0, 1.0, 2.0], [1.0, 2.0], vehicle=BOLT)
