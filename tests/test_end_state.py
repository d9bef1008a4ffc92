"""End-state normalisation against a hand computation."""

import pytest

from planner.end_state import end_kinetic_kwh, normalised_net_kwh, recoverable_end_kwh
from planner.vehicle import load_vehicle


def test_end_state_by_hand() -> None:
    veh = load_vehicle("bolt_2020")
    # 0.5 * m * 20^2 J = 200 m J; / 3.6e6 J/kWh
    ke = 200.0 * veh.mass_kg / 3.6e6
    assert end_kinetic_kwh(20.0, veh) == pytest.approx(ke, rel=1e-12)
    assert recoverable_end_kwh(20.0, veh) == pytest.approx(veh.regen_efficiency * ke, rel=1e-12)
    assert normalised_net_kwh(1.5, 20.0, veh) == pytest.approx(1.5 - veh.regen_efficiency * ke)
    assert normalised_net_kwh(1.5, 0.0, veh) == 1.5
    assert end_kinetic_kwh(-1.0, veh) == 0.0
