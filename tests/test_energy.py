"""Energy model against hand-computed values (constants written out, not read from the code)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planner.energy import (air_drag_force, power_split, resist_force, rolling_force, slope_force,
                            trace_energy)
from planner.vehicle import PRESETS, Vehicle

BOLT = PRESETS["bolt_2020"]
# Bolt constants, written out
M, CD, AREA, CRR, RHO, G = 1626.1, 0.309, 2.397, 0.00777, 1.2, 9.81
ETA_D, ETA_R, P_REGEN_MAX, AUX = 0.875, 0.82, 70e3, 250.0
CYCLES = Path(__file__).resolve().parents[1] / "data" / "drive_cycles"


def f_flat(v: float) -> float:
    return 0.5 * RHO * CD * AREA * v**2 + CRR * M * G


def test_forces_hand_values() -> None:
    assert float(air_drag_force(20.0, BOLT)) == pytest.approx(0.5 * 1.2 * 0.309 * 2.397 * 400)
    th = math.atan(0.05)
    assert float(rolling_force(0.05, BOLT)) == pytest.approx(0.00777 * 1626.1 * 9.81 * math.cos(th))
    assert float(slope_force(0.05, BOLT)) == pytest.approx(1626.1 * 9.81 * math.sin(th))
    assert float(slope_force(-0.05, BOLT)) == pytest.approx(-1626.1 * 9.81 * math.sin(th))
    # vectorised
    f = resist_force(np.array([0.0, 10.0, 20.0]), np.array([0.0, 0.0, -0.1]), BOLT)
    assert f.shape == (3,)
    assert f[2] < 0  # steep downhill: gravity outweighs drag + rolling at 20 m/s


def test_flat_constant_speed() -> None:
    s = power_split(20.0, 0.0, 0.0, BOLT)
    wheel = f_flat(20.0) * 20.0  # 6034 W
    assert float(s.wheel_w) == pytest.approx(wheel)
    assert float(s.traction_w) == pytest.approx(wheel / ETA_D)
    assert float(s.battery_w) == pytest.approx(wheel / ETA_D + AUX)
    assert float(s.regen_w) == 0.0 and float(s.friction_w) == 0.0
    assert float(s.aux_w) == AUX


def test_hill_adds_slope_force() -> None:
    th = math.atan(0.05)
    f = 0.5 * RHO * CD * AREA * 100 + CRR * M * G * math.cos(th) + M * G * math.sin(th)
    s = power_split(10.0, 0.0, 0.05, BOLT)
    assert float(s.traction_w) == pytest.approx(f * 10 / ETA_D)  # ~10.9 kW
    assert float(s.battery_w) == pytest.approx(f * 10 / ETA_D + AUX)


def test_regen_inside_band() -> None:
    # -1.5 m/s^2 at 10 m/s on the flat: braking force 1.5 m - F_resist(10) = 2270.7 N, below both
    # caps (3 m = 4878 N, 70 kW / 10 m/s = 7000 N): all of it regenerated.
    s = power_split(10.0, -1.5, 0.0, BOLT)
    braking_w = (1.5 * M - f_flat(10.0)) * 10.0
    assert float(s.wheel_w) == pytest.approx(-braking_w)
    assert float(s.regen_wheel_w) == pytest.approx(braking_w)
    assert float(s.regen_w) == pytest.approx(ETA_R * braking_w)  # ~18.6 kW
    assert float(s.friction_w) == pytest.approx(0.0, abs=1e-9)
    assert float(s.traction_w) == 0.0
    assert float(s.battery_w) == pytest.approx(AUX - ETA_R * braking_w)


def test_below_band_is_all_friction() -> None:
    s = power_split(10.0, -0.3, 0.0, BOLT)
    braking_w = (0.3 * M - f_flat(10.0)) * 10.0  # 3194 W
    assert float(s.friction_w) == pytest.approx(braking_w)
    assert float(s.regen_w) == 0.0 and float(s.traction_w) == 0.0
    assert float(s.battery_w) == pytest.approx(AUX)


def test_holding_speed_downhill_is_regenerated() -> None:
    # 6 % down at 15 m/s, a = -0.2 m/s^2: the vehicle barely decelerates, but the brakes must
    # supply -(m a + F_resist) / m ~ 0.65 m/s^2 against the slope's pull: inside the band.
    th = math.atan(-0.06)
    f = 0.5 * RHO * CD * AREA * 225 + CRR * M * G * math.cos(th) + M * G * math.sin(th)
    braking_force = -(M * -0.2 + f)
    assert braking_force / M > 0.5
    s = power_split(15.0, -0.2, -0.06, BOLT)
    assert float(s.regen_wheel_w) == pytest.approx(braking_force * 15.0)
    assert float(s.regen_w) == pytest.approx(ETA_R * braking_force * 15.0)
    assert float(s.friction_w) == pytest.approx(0.0, abs=1e-9)


def test_gentle_braking_below_the_band_is_friction() -> None:
    # Flat, 10 m/s, a = -0.4: the brakes supply 0.4 - F_resist/m ~ 0.30 m/s^2 < 0.5: no regen.
    braking_force = 0.4 * M - f_flat(10.0)
    assert 0 < braking_force / M < 0.5
    s = power_split(10.0, -0.4, 0.0, BOLT)
    assert float(s.friction_w) == pytest.approx(braking_force * 10.0)
    assert float(s.regen_w) == 0.0


def test_above_band_regen_capped_rest_friction() -> None:
    s = power_split(10.0, -4.0, 0.0, BOLT)
    braking_force = 4.0 * M - f_flat(10.0)  # 6336 N
    regen_force = 3.0 * M  # cap m * regen_max_decel = 4878 N (< 7000 N power cap)
    assert float(s.regen_wheel_w) == pytest.approx(regen_force * 10)
    assert float(s.regen_w) == pytest.approx(ETA_R * regen_force * 10)
    assert float(s.friction_w) == pytest.approx((braking_force - regen_force) * 10)  # ~14.6 kW


def test_regen_power_cap() -> None:
    # 25 m/s, -2.5 m/s^2: braking force 2.5 m - F(25) = 3663 N > 70 kW / 25 = 2800 N.
    s = power_split(25.0, -2.5, 0.0, BOLT)
    braking_w = (2.5 * M - f_flat(25.0)) * 25.0
    assert float(s.regen_wheel_w) == pytest.approx(P_REGEN_MAX)
    assert float(s.regen_w) == pytest.approx(ETA_R * P_REGEN_MAX)
    assert float(s.friction_w) == pytest.approx(braking_w - P_REGEN_MAX)  # ~21.6 kW


def test_power_split_invariants_vectorised() -> None:
    rng = np.random.default_rng(7)
    v = rng.uniform(0, 40, 5000)
    a = rng.uniform(-8, 4, 5000)
    g = rng.uniform(-0.1, 0.1, 5000)
    s = power_split(v, a, g, BOLT)
    assert s.battery_w.shape == (5000,)
    assert np.all(s.traction_w >= 0) and np.all(s.regen_w >= 0) and np.all(s.friction_w >= 0)
    assert np.all(s.traction_w * s.regen_w == 0)  # mutually exclusive
    assert np.all(s.regen_wheel_w <= np.minimum(3.0 * M * v, P_REGEN_MAX) + 1e-6)
    assert np.all(s.regen_wheel_w[-s.wheel_w / np.maximum(v, 1e-9) < 0.5 * M] == 0)
    np.testing.assert_allclose(s.traction_w * ETA_D - s.regen_wheel_w - s.friction_w, s.wheel_w,
                               atol=1e-6)
    np.testing.assert_allclose(s.battery_w, s.traction_w + AUX - s.regen_w)


def test_trace_energy_hand_trace() -> None:
    # 0 -> 2 -> 0 m/s in two 1 s steps: step means v = 1, a = +2 then -2.
    e = trace_energy([0.0, 1.0, 2.0], [0.0, 2.0, 0.0], vehicle=BOLT)
    f1 = f_flat(1.0)
    up_w = (2 * M + f1) * 1.0
    down_w = (2 * M - f1) * 1.0  # in band, below caps: regenerated
    assert e.traction_kwh == pytest.approx(up_w / ETA_D / 3.6e6)
    assert e.regen_kwh == pytest.approx(ETA_R * down_w / 3.6e6)
    assert e.friction_kwh == pytest.approx(0.0, abs=1e-15)
    assert e.aux_kwh == pytest.approx(2 * AUX / 3.6e6)
    assert e.net_kwh == pytest.approx(e.traction_kwh + e.aux_kwh - e.regen_kwh)
    assert e.distance_m == pytest.approx(2.0) and e.duration_s == 2.0
    assert e.wh_per_km == pytest.approx(e.net_kwh * 1e3 / 0.002)
    assert e.inertia_kwh == pytest.approx(0.0, abs=1e-15)


def test_closed_trace_lossless_nets_to_zero() -> None:
    ideal = Vehicle(name="ideal", mass_kg=1500.0, cd=0.0, frontal_area_m2=2.0, crr=0.0,
                    drivetrain_efficiency=1.0, regen_efficiency=1.0, max_regen_power_w=1e9,
                    regen_min_decel_mps2=0.0, regen_max_decel_mps2=1e6, max_decel_mps2=1e6,
                    comfort_decel_mps2=3.0, aux_power_w=0.0)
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
    lhs = e.traction_kwh * ETA_D - e.regen_wheel_kwh - e.friction_kwh
    assert lhs == pytest.approx(drag + roll, rel=1e-9)
    assert e.regen_kwh == pytest.approx(ETA_R * e.regen_wheel_kwh)
    assert e.distance_m == pytest.approx(11990, rel=2e-3)
    assert e.aux_kwh == pytest.approx(AUX * 1369 / 3.6e6, rel=1e-3)


def test_cycles_plausible_against_fastsim() -> None:
    # FASTSim 3.1: ~89 (UDDS) and ~112 (HWFET) Wh/km with efficiency maps and regen on all
    # braking; ours is higher (constant 0.875, and no regen below 0.5 m/s^2): within +25 %.
    udds = trace_energy(*_cycle("udds"), vehicle=BOLT).wh_per_km
    hwfet = trace_energy(*_cycle("hwfet"), vehicle=BOLT).wh_per_km
    assert 89 <= udds <= 89 * 1.25
    assert 112 <= hwfet <= 112 * 1.25
    assert udds < hwfet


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
