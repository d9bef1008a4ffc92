"""End-state normalisation against a hand computation."""

from dataclasses import replace

import pytest

from planner.end_state import end_kinetic_kwh, normalised_net_kwh, recoverable_end_kwh
from planner.vehicle import load_vehicle


def test_end_state_by_hand() -> None:
    veh = load_vehicle("bolt_2020")
    # 0.5 * m_i * 20^2 J = 200 m_i J, m_i = 1626.1 + 4 x 0.815 / 0.3234^2 (the wheels spin too)
    mi = 1626.1 + 4 * 0.815 / 0.3234**2
    ke = 200.0 * mi / 3.6e6
    assert end_kinetic_kwh(20.0, veh) == pytest.approx(ke, rel=1e-12)
    # A stop along a_dec_opt regenerates at P_m = 20 kW at the wheel: 19.6 kW at the shaft
    # (transmission 0.98), x = 19.6 / 149.14 = 0.1314 of the motor's peak, map 0.9565 + 0.3142 x
    # (0.9772 - 0.9565) = 0.9630: 18.875 kW at the terminals; charging 350 V / 0.0388 ohm takes
    # I = (-350 + sqrt(350^2 + 4 x 0.0388 x 18875)) / (2 x 0.0388) = 53.6 A, loss 111.5 W.
    shaft = 20e3 * 0.98
    x = shaft / 149.14e3
    eta_m = 0.9565 + (x - 0.1) / 0.1 * (0.9772 - 0.9565)
    back = shaft * eta_m
    i = (-350.0 + (350.0**2 + 4 * 0.0388 * back) ** 0.5) / (2 * 0.0388)
    eta = (back - 0.0388 * i * i) / 20e3
    assert eta == pytest.approx(0.9382, abs=1e-4)
    assert recoverable_end_kwh(20.0, veh) == pytest.approx(eta * ke, rel=1e-9)
    assert normalised_net_kwh(1.5, 20.0, veh) == pytest.approx(1.5 - eta * ke, rel=1e-9)
    assert normalised_net_kwh(1.5, 0.0, veh) == 1.5
    assert end_kinetic_kwh(-1.0, veh) == 0.0


def test_end_state_constant_model() -> None:
    veh = replace(load_vehicle("bolt_2020"), efficiency_model="constant", wheel_inertia_kg_m2=0.0,
                  battery_resistance_ohm=0.0)
    ke = 200.0 * 1626.1 / 3.6e6
    assert recoverable_end_kwh(20.0, veh) == pytest.approx(0.82 * ke, rel=1e-12)
