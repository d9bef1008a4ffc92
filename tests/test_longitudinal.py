"""The closed-loop longitudinal model: limits from the vehicle, exact integration, no reverse."""

from __future__ import annotations

import numpy as np
import pytest

from planner.energy import resist_force
from planner.vehicle import load_vehicle
from replay.sim.longitudinal import accel_limits, command_from_plan, step

VEH = load_vehicle("bolt_2020")


def test_power_limit_at_speed():
    v = 30.0
    a_min, a_max = accel_limits(v, 0.0, VEH)
    p_wheel = VEH.motor_power_w * VEH.drivetrain_efficiency
    expect = (p_wheel / v - float(resist_force(v, 0.0, VEH))) / VEH.mass_kg
    assert a_max == pytest.approx(expect)
    assert a_max < VEH.max_accel_mps2  # at 30 m/s power, not grip, limits
    assert a_min == -VEH.max_decel_mps2


def test_accel_limit_at_low_speed_and_uphill_power():
    assert accel_limits(1.0, 0.0, VEH)[1] == VEH.max_accel_mps2
    # steep uphill at speed: the power limit drops by about g * sin(theta)
    flat = accel_limits(25.0, 0.0, VEH)[1]
    hill = accel_limits(25.0, 0.10, VEH)[1]
    assert flat - hill == pytest.approx(9.81 * np.sin(np.arctan(0.1)), rel=0.01)


def test_step_exact_constant_accel():
    st = step(10.0, 1.0, 0.1, 0.0, VEH)
    assert st.v == pytest.approx(10.1)
    assert st.ds == pytest.approx(10.0 * 0.1 + 0.5 * 1.0 * 0.01)
    assert not st.limited


def test_step_clips_braking_and_stops_without_reverse():
    st = step(20.0, -50.0, 0.1, 0.0, VEH)
    assert st.limited and st.a == -VEH.max_decel_mps2
    # 0.3 m/s at -7 m/s^2 would cross zero within 0.1 s: stop exactly at the tick end
    st = step(0.3, -7.0, 0.1, 0.0, VEH)
    assert st.v == 0.0 and st.a == pytest.approx(-3.0) and st.ds == pytest.approx(0.015)
    # standstill + braking: held
    st = step(0.0, -2.0, 0.1, 0.0, VEH)
    assert st.v == 0.0 and st.a == 0.0 and st.ds == 0.0


def test_command_tracks_planned_speed():
    tau = np.linspace(0, 8, 81)
    v_plan = 10.0 + 0.5 * tau
    assert command_from_plan(tau, v_plan, 10.0, 0.1) == pytest.approx(0.5)
    # behind the plan's speed by 0.2 m/s: command catches up within the tick
    assert command_from_plan(tau, v_plan, 9.8, 0.1) == pytest.approx(2.5)
