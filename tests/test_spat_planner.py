"""EHMPP with SPaT and coasting (`ehmpp_spat`, `planner.spat`, `planner.coasting`): scenarios with
known right answers, a property test over generated signal timings, and the coasting physics."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.coasting import coast_accel, coast_profile, coast_state_after
from planner.config import ehmpp_config, ehmpp_spat_config, load_config
from planner import scoring
from planner.end_state import normalised_net_kwh
from planner.energy import power_split
from planner.route import Route
from planner.spat import glide_speed, stop_need
from planner.types import Signal
from tests.test_planner_scenarios import VEH, simulate, straight

LINE = 200.0  # stop line 200 m ahead of the ego's start


def spat_signal(t_green: float, overstay: float = 0.0, timing: bool = True):
    """Red until ``t_green + overstay`` while promising ``min_end_s`` = time to ``t_green``."""
    def at(t: float) -> list[Signal]:
        if t >= t_green + overstay:
            return [Signal("tl", LINE, "green", 60.0 if timing else None, 60.0 if timing else None)]
        left = max(t_green - t, 0.0) if timing else None
        return [Signal("tl", LINE, "red", left, left)]
    return at


def front(log) -> np.ndarray:
    return log["s"] + 0.5 * VEH.length_m


def test_config_switches_are_off_by_default_and_on_for_ehmpp_spat(tmp_path):
    assert not ehmpp_config().strategy.spat and not ehmpp_config().strategy.coast
    cfg = ehmpp_spat_config()
    assert cfg.strategy.spat and cfg.strategy.coast and cfg.name == "ehmpp_spat"
    f = tmp_path / "c.toml"
    f.write_text("[strategy]\nspat = true\n[spat]\nwindow_margin_s = 2.0\n")
    c = load_config(f)
    assert c.strategy.spat and not c.strategy.coast and c.spat.window_margin_s == 2.0


def test_red_with_known_end_is_crossed_after_green_without_a_stop():
    t_green = 20.0
    spat = simulate("ehmpp_spat", straight(), 14.0, 32.0, signals=spat_signal(t_green))
    paper = simulate("ehmpp", straight(), 14.0, 32.0, signals=spat_signal(t_green))
    red = spat["t"] < t_green
    assert front(spat)[red].max() <= LINE  # never past the line while red
    assert spat["v"].min() > 5.0  # no stop: it glides
    i = int(np.argmax(front(spat) > LINE))
    assert spat["t"][i] >= t_green and spat["v"][i] > 7.0  # crosses after green, at speed
    assert spat["s"][-1] > paper["s"][-1] + 20.0  # and is further on than the stop-and-go EHMPP
    assert paper["v"].min() < 0.5  # (which stopped at the line)


def test_red_that_overstays_min_end_is_met_with_a_safe_stop():
    t_green, overstay = 20.0, 8.0
    log = simulate("ehmpp_spat", straight(), 14.0, 34.0, signals=spat_signal(t_green, overstay))
    red = log["t"] < t_green + overstay
    assert front(log)[red].max() <= LINE  # no red crossing
    assert log["v"][red][-10:].max() < 0.3  # stopped at the line until the late green
    assert log["a"].min() >= -4.5  # a firm stop, not emergency braking (limit 7 m/s^2)
    assert log["s"][-1] > LINE  # and goes on after green


def test_without_timing_it_behaves_like_ehmpp():
    sig = spat_signal(17.0, timing=False)
    a = simulate("ehmpp_spat", straight(), 13.0, 10.0, signals=sig)
    b = simulate("ehmpp", straight(), 13.0, 10.0, signals=sig)
    np.testing.assert_allclose(a["v"], b["v"], atol=1e-9)


def test_coasts_toward_a_green_that_ends_before_arrival():
    # Green for 5 more s, 200 m ahead at 14 m/s: cannot make it, so it coasts (no traction, no
    # regen) instead of cruising on and braking later.
    def sig(t):
        return [Signal("tl", LINE, "green", max(5.0 - t, 0.0), max(5.0 - t, 0.0))]
    log = simulate("ehmpp_spat", straight(), 14.0, 4.0, signals=sig)
    sp = power_split(log["v"], log["a"], np.zeros_like(log["v"]), VEH)
    late = log["t"] > 1.5  # after the jerk-limited entry
    a_c = coast_accel(log["v"][late], 0.0, VEH)
    assert np.abs(log["a"][late] - a_c).max() < 0.12
    assert sp.traction_w[late].max() < 3000.0 and sp.regen_w[late].max() < 3000.0
    ref = simulate("ehmpp", straight(), 14.0, 4.0, signals=sig)
    assert ref["a"][late].min() > -0.05  # EHMPP cruises on


def test_coasting_physics_by_hand():
    v = 10.0
    f = 0.5 * VEH.air_density * VEH.cd * VEH.frontal_area_m2 * v * v + VEH.crr * VEH.mass_kg * 9.80665
    assert float(coast_accel(v, 0.0, VEH)) == pytest.approx(-f / VEH.inertial_mass_kg, rel=1e-6)
    sp = power_split(np.array([v]), np.array([float(coast_accel(v, 0.0, VEH))]), np.array([0.0]), VEH)
    assert abs(sp.wheel_w[0]) < 1e-6 and sp.traction_w[0] == pytest.approx(0.0, abs=1e-6)
    assert sp.regen_w[0] == pytest.approx(0.0, abs=1e-6) and sp.friction_w[0] == pytest.approx(0.0, abs=1e-6)
    # v^2 falls by 2 |a| per metre; floored
    vd = coast_profile(np.array([0.0, 50.0]), v, 0.0, VEH)
    assert vd[0] == v and vd[1] ** 2 == pytest.approx(v * v - 2 * f / VEH.inertial_mass_kg * 50, rel=0.02)
    assert coast_profile(np.array([1e4]), v, 0.0, VEH, v_floor=3.0)[0] == pytest.approx(3.0)
    x, v1 = coast_state_after(10.0, v, 0.0, VEH)
    assert 0.0 < v - v1 < 2.0 and x == pytest.approx(10.0 * 0.5 * (v + v1), rel=0.01)


def test_glide_speed_keeps_the_approach_stoppable():
    for D, t, b, dl in ((200.0, 20.0, 3.0, 0.6), (50.0, 3.0, 3.0, 0.0), (400.0, 10.0, 2.0, 1.0)):
        v = glide_speed(D, t, b, dl)
        assert v * t + float(stop_need(v, b, dl)) == pytest.approx(D, rel=1e-9)


timing = st.tuples(st.floats(60.0, 300.0), st.floats(3.0, 15.0), st.floats(0.0, 40.0), st.floats(0.0, 10.0),
                   st.booleans())


@settings(max_examples=8, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(timing)
def test_never_crosses_a_red_whatever_the_timing(case):
    line, v0, red_left, overstay, timed = case
    t_green = red_left + overstay

    def sig(t):
        if t >= t_green:
            return [Signal("tl", line, "green", 30.0 if timed else None, 30.0 if timed else None)]
        left = max(red_left - t, 0.0) if timed else None
        return [Signal("tl", line, "red", left, left)]
    T = min(t_green + 2.0, 30.0)
    log = simulate("ehmpp_spat", straight(), v0, T, signals=sig)
    red = log["t"] < t_green
    cannot_stop = v0 * v0 / (2 * VEH.max_decel_mps2) > line - 0.5 * VEH.length_m  # red at once, too close
    if not cannot_stop and red.any():
        assert front(log)[red].max() <= line + 1e-6
    assert np.isfinite(log["v"]).all() and log["v"].min() >= -1e-6


DROP = 1200.0  # a 70 -> 50 km/h limit from here on (the sign's position, route arc length)


def limit_drop() -> Route:
    return Route(centerline=np.column_stack([np.linspace(0, 2500, 251), np.zeros(251)]),
                 speed_limit_s=np.array([0.0, DROP]), speed_limit_mps=np.array([70 / 3.6, 50 / 3.6]))


@pytest.fixture(scope="module")
def drop_runs():
    """ehmpp_spat toward a lower limit with coasting into it, and without (limit_lookahead_m 0)."""
    base = ehmpp_spat_config()
    off = replace(base, spat=replace(base.spat, limit_lookahead_m=0.0))
    return {name: simulate("ehmpp_spat", limit_drop(), 70 / 3.6, 90.0, config=cfg)
            for name, cfg in (("coast", base), ("brake", off))}


def test_coasts_into_a_lower_limit_instead_of_braking_late(drop_runs):
    log = drop_runs["coast"]
    at = front(log) >= DROP
    assert log["v"][at].max() * 3.6 <= 50.0 + 0.5  # never above the new limit past its start
    lift = int(np.argmax(log["v"] < 70 / 3.6 - 0.3))
    assert DROP - front(log)[lift] > 400.0  # lifted off well before the sign ...
    brake_late = drop_runs["brake"]
    assert DROP - front(brake_late)[int(np.argmax(brake_late["v"] < 70 / 3.6 - 0.3))] < 150.0  # ... not at it
    # between lift-off and the sign it rolls: the coasting deceleration, no traction, no regen
    roll = (np.arange(log["t"].size) > lift + 20) & (front(log) < DROP - 20.0)
    assert np.abs(log["a"][roll] - coast_accel(log["v"][roll], 0.0, VEH)).max() < 0.05
    sp = power_split(log["v"][roll], log["a"][roll], np.zeros(int(roll.sum())), VEH)
    assert sp.traction_w.max() < 2000.0 and sp.regen_w.max() < 2000.0
    assert brake_late["a"].min() < -0.5 and log["a"].min() > -0.3  # braking vs rolling


@pytest.mark.parametrize("model", ["paper", "physical"])
def test_coasting_into_a_lower_limit_saves_energy(drop_runs, model):
    # the same 1500 m, from the same start; coasting is slower by a few seconds
    out = {}
    for name, log in drop_runs.items():
        j = int(np.argmax(log["s"] >= 1500.0))
        e = scoring.trace(model, log["t"][:j + 1], log["v"][:j + 1], None, np.zeros(j + 1), VEH)
        out[name] = (normalised_net_kwh(e.net_kwh, float(log["v"][j]), VEH), float(log["t"][j]))
    (e_c, t_c), (e_b, t_b) = out["coast"], out["brake"]
    assert e_c < 0.93 * e_b  # > 7 % less over these 1.5 km (about 12 Wh of 93)
    assert 0.0 < t_c - t_b < 8.0  # for a few seconds


def test_limit_coasting_ignores_clearance_caps_of_this_cycles_path():
    """A clearance cap (a parked car the current path passes too close to: 2 m/s, 200 m ahead)
    is this cycle's, not the road's: the ego does not coast down to it (on urban_udds that made
    ehmpp_spat crawl); a route limit drop at the same place it does coast into."""
    from planner.coasting import coast_into_limits
    from planner.st_graph import PathGeom, StGraph

    n = 301
    s = np.linspace(0.0, 300.0, n)
    geom = PathGeom.from_arrays(s, np.zeros(n), s, np.zeros(n), np.zeros(n), np.zeros(n), (0.0, 0.0))
    cfg = ehmpp_spat_config()
    v0 = 50 / 3.6

    def graph(cap_v):
        lim = np.minimum(np.full(n, v0), cap_v)
        return StGraph(np.arange(cfg.n_knots) * cfg.dt_s, [], geom.d, lim, np.zeros(n), 300.0,
                       target_v=lim.copy(), cap_v=cap_v)
    caps = np.where((s > 200.0) & (s < 210.0), 2.0, np.inf)
    g = graph(caps)
    flat = Route(centerline=np.column_stack([np.linspace(0, 2000, 201), np.zeros(201)]),
                 speed_limit_mps=np.array([v0]))
    assert coast_into_limits(g, flat, geom, v0, VEH, cfg) is None
    assert g.spat_cap_mps is None and np.isneginf(g.coast_until_d)
    drop = Route(centerline=flat.centerline, speed_limit_s=np.array([0.0, 200.0]),
                 speed_limit_mps=np.array([v0, 30 / 3.6]))
    g = graph(np.full(n, np.inf))
    d_drop, v_new = coast_into_limits(g, drop, geom, v0, VEH, cfg)
    assert d_drop == pytest.approx(200.0, abs=1.0) and v_new == pytest.approx(30 / 3.6)
    assert g.spat_cap_mps < v0 and g.coast_until_d == pytest.approx(200.0, abs=1.0)
