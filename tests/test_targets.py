"""Energy targets against the paper's formulas, computed by hand with the constants written out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.energy import trace_energy
from planner.targets import a_acc_opt, a_dec_max, a_dec_opt, stop_distances, v_opt
from planner.vehicle import PRESETS, Vehicle

BOLT = PRESETS["bolt_2020"]
M, CD, AREA, CRR, RHO, G = 1626.1, 0.309, 2.397, 0.00777, 1.196, 9.80665
MI = M + 4 * 0.815 / 0.3234**2  # FASTSim's wheel inertia: 1657.27 kg in the inertial term
P_OPT, P2, P_M = 6000.0, 21000.0, 20000.0
P_REGEN_MAX = 70e3


def f_res(v: float, grade: float = 0.0) -> float:
    th = math.atan(grade)
    return 0.5 * RHO * CD * AREA * v**2 + CRR * M * G * math.cos(th) + M * G * math.sin(th)


@pytest.mark.parametrize("grade", [-0.02, 0.0, 0.02, 0.05])
def test_v_opt_satisfies_power_balance(grade: float) -> None:
    v = v_opt(BOLT, grade)
    assert isinstance(v, float)
    assert f_res(v, grade) * v == pytest.approx(P_OPT, rel=1e-9)


def test_v_opt_values_and_shape() -> None:
    flat = v_opt(BOLT)
    assert 15.0 <= flat <= 25.0
    vs = v_opt(BOLT, np.array([0.05, 0.0, -0.02]))
    assert vs.shape == (3,) and vs[0] < vs[1] < vs[2]  # slower uphill, faster downhill
    assert v_opt(BOLT, -0.05) == BOLT.v_max_mps  # gravity alone supplies P_opt: cap
    for veh in PRESETS.values():
        assert 15.0 <= v_opt(veh) <= 25.0


def test_a_acc_opt_formula_and_clamps() -> None:
    for v in (10.0, 15.0, 20.0):
        assert a_acc_opt(v, BOLT) == pytest.approx((P2 / v - f_res(v)) / MI)
    assert a_acc_opt(10.0, BOLT, 0.03) == pytest.approx((P2 / 10 - f_res(10.0, 0.03)) / MI)
    assert 1.0 <= a_acc_opt(10.0, BOLT) <= 1.5
    assert a_acc_opt(5.0, BOLT) == 2.0  # raw 2.5 clamped to comfort_accel_mps2
    assert a_acc_opt(0.0, BOLT) == 2.0  # finite at standstill
    assert a_acc_opt(40.0, BOLT) == pytest.approx(0.1)  # raw negative: floor
    arr = a_acc_opt(np.array([0.0, 10.0, 40.0]), BOLT)
    assert arr.shape == (3,) and np.all(np.isfinite(arr))


def test_a_dec_opt_formula_and_band() -> None:
    # Inside the band: the paper's formula with the inertial mass (brake force = P_m / v).
    for v in (10.0, 20.0):
        assert a_dec_opt(v, BOLT) == pytest.approx((P_M / v + f_res(v)) / MI)
    # From ~24 m/s the raw target asks the brakes for less than 0.5 m/s^2 (drag and rolling do
    # the rest): it sits on the band's lower edge, brake demand = 0.5 m exactly.
    for v in (25.0, 30.0, 40.6):
        assert (P_M / v + f_res(v)) / MI < (0.5 * M + f_res(v)) / MI
        assert a_dec_opt(v, BOLT) == pytest.approx((0.5 * M + f_res(v)) / MI)
    assert a_dec_opt(30.0, BOLT) == pytest.approx(0.806, abs=1e-3)
    assert 0.5 <= a_dec_opt(10.0, BOLT) <= 3.0
    assert a_dec_opt(1.0, BOLT) == 3.0  # raw 12.1: top of the regen band
    assert a_dec_opt(0.0, BOLT) == 3.0
    # 20 m/s on a 5 % downhill: raw (1000 - 495) / m_i = 0.305: the brakes supply P_m / v =
    # 1000 N = 0.61 m/s^2 per kg of mass, inside the band, so the raw target stands.
    raw = (P_M / 20 + f_res(20.0, -0.05)) / MI
    assert raw == pytest.approx(0.305, abs=1e-3)
    assert a_dec_opt(20.0, BOLT, -0.05) == pytest.approx(raw)
    # 10 % down at 10 m/s: the band starts below 0 (the hill needs braking at a = 0): floor 0.1
    assert a_dec_opt(10.0, BOLT, -0.10) == pytest.approx(max(0.1, (P_M / 10 + f_res(10.0, -0.10)) / MI))


@pytest.mark.parametrize("v0", [20.0, 24.6, 30.0, 35.0, 40.6])
@pytest.mark.parametrize("grade", [0.0, 0.03, -0.03])
def test_stop_along_a_dec_opt_is_regenerative(v0: float, grade: float) -> None:
    # Euler stop along the target at 0.05 s steps, accounted by the energy model: friction
    # <= 1 % of the braking energy at every speed up to v_max (issue 12: it was 27 % from 30 m/s).
    dt, v = 0.05, [v0]
    while v[-1] > 0.0:
        v.append(max(v[-1] - float(a_dec_opt(v[-1], BOLT, grade)) * dt, 0.0))
    v = np.array(v)
    t = np.arange(v.size) * dt
    e = trace_energy(t, v, grade=grade, vehicle=BOLT)
    braking = e.regen_wheel_kwh + e.friction_kwh
    assert braking > 0
    assert e.friction_kwh <= 0.01 * braking


def test_a_dec_max_no_double_counting() -> None:
    # tyre-limited braking (7 m/s^2, regen + friction together) plus the road load
    assert a_dec_max(15.0, BOLT) == pytest.approx(7.0 + f_res(15.0) / M)
    assert a_dec_max(15.0, BOLT, -0.05) == pytest.approx(7.0 + f_res(15.0, -0.05) / M)
    assert a_dec_max(15.0, BOLT, -0.05) < a_dec_max(15.0, BOLT) < a_dec_max(15.0, BOLT, 0.05)


def test_stop_distances_bolt() -> None:
    d1, d2 = stop_distances(15.0, BOLT)
    assert isinstance(d1, float) and d1 > d2 > 0
    # d2 close to v^2 / (2 a_dec_max(15)); a bit longer since drag fades as the car slows
    assert d2 == pytest.approx(15.0**2 / (2 * (7.0 + f_res(15.0) / M)), rel=0.01)
    assert d2 > 15.0**2 / (2 * (7.0 + f_res(15.0) / M))
    d1b, d2b = stop_distances(15.0, BOLT, v_final=10.0)
    assert d1b < d1 and d2b < d2
    assert stop_distances(5.0, BOLT, v_final=10.0) == (0.0, 0.0)
    d1s, d2s = stop_distances(np.array([0.0, 10.0, 20.0]), BOLT)
    assert d1s.shape == (3,) and d1s[0] == 0.0 and np.all(np.diff(d1s) > 0) and np.all(d1s >= d2s)


def test_stop_distances_analytic_profile() -> None:
    # No road load: a_dec_opt(u) = P_m / (m u) = 10 / u, clamped to [0.5, 3] -> 3 below 10/3 m/s.
    # d1 = int_0^(10/3) u/3 du + int_(10/3)^15 u^2/10 du; a_dec_max = max_decel = 7 exactly.
    veh = Vehicle(name="noload", mass_kg=1500.0, cd=0.0, frontal_area_m2=2.0, crr=0.0,
                  p_m_w=15000.0, max_regen_power_w=60e3, max_decel_mps2=7.0)
    u0 = 10.0 / 3.0
    d1_hand = u0**2 / 6 + (15.0**3 - u0**3) / 30
    d1, d2 = stop_distances(15.0, veh)
    assert d1 == pytest.approx(d1_hand, rel=2e-3)  # 113.1 m
    assert d2 == pytest.approx(15.0**2 / 14.0, rel=1e-9)  # 16.07 m
