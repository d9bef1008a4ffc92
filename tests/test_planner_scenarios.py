"""Closed-loop scenarios for both planners: execute the first 0.1 s of each plan (the plan's own
state at t = 0.1 s: simple kinematics), replan, and check the behaviour."""

from __future__ import annotations

from typing import Callable

import numpy as np
import pytest

from planner.clearance import ClearanceConfig
from planner.pipeline import make_planner
from planner.route import Route
from planner.types import EgoState, FallbackRung, Obstacle, PlanningRequest, Signal
from planner.vehicle import load_vehicle

VEH = load_vehicle()
PLANNERS = ["ehmpp", "baseline"]


def straight(limit: float = 15.0, grade: float = 0.0, lanes_left: int = 0) -> Route:
    return Route(centerline=np.column_stack([np.linspace(0, 1500, 151), np.zeros(151)]),
                 speed_limit_mps=np.array([limit]), grade_s=np.array([0.0]), grade=np.array([grade]),
                 lanes_left=lanes_left)


def simulate(name: str, route: Route, v0: float, T: float,
             obstacles: Callable[[float], list] = lambda t: [],
             signals: Callable[[float], list] = lambda t: [], config=None) -> dict[str, np.ndarray]:
    p = make_planner(name, VEH, config)
    x, y, yaw, v, a, s = 0.0, 0.0, 0.0, v0, 0.0, 0.0
    log = {k: [] for k in ("t", "s", "x", "y", "v", "a", "rung", "plan_a_min", "plan_a_max")}
    for k in range(int(round(T / 0.1))):
        t = k * 0.1
        tr = p.plan(PlanningRequest(EgoState(x, y, yaw, v, a), route, obstacles(t), signals(t), t, s))
        assert len(tr.t) == 81 and np.all(np.isfinite(tr.v))
        for key, val in (("t", t), ("s", s), ("x", x), ("y", y), ("v", v), ("a", a),
                         ("rung", int(tr.diagnostics.fallback_rung)),
                         ("plan_a_min", float(tr.a.min())), ("plan_a_max", float(tr.a.max()))):
            log[key].append(val)
        s, x, y, yaw, v, a = (float(arr[1]) for arr in (tr.s, tr.x, tr.y, tr.yaw, tr.v, tr.a))
    return {k: np.asarray(val) for k, val in log.items()}


@pytest.mark.parametrize("name", PLANNERS)
def test_stops_at_red_and_goes_on_green(name: str) -> None:
    line, t_green = 120.0, 17.0
    log = simulate(name, straight(), 13.0, 22.0,
                   signals=lambda t: [Signal("tl", line, "red" if t < t_green else "green")])
    red = log["t"] < t_green
    front = log["s"] + 0.5 * VEH.length_m
    assert front[red].max() <= line + 1e-6  # the front never crosses the line while red
    assert log["v"][red][-10:].max() < 0.3  # standing at the line before green
    assert front[red].max() > line - 6.0  # ... and not far before it
    assert log["v"][-1] > 3.0 and log["s"][-1] > line  # goes on when green


@pytest.mark.parametrize("name", PLANNERS)
def test_follows_slower_lead_without_closing_below_gap(name: str) -> None:
    vl = 7.0
    lead = lambda t: [Obstacle("lead", "vehicle", 35.0 + vl * t, 0.0, 0.0, vl, 4.5, 1.8)]
    log = simulate(name, straight(), 14.0, 20.0, obstacles=lead)
    gap = (35.0 + vl * log["t"] - 2.25) - (log["s"] + 0.5 * VEH.length_m)
    assert gap.min() >= 4.0 - 0.2  # min_gap_m: never closer
    assert abs(log["v"][-1] - vl) < 1.0  # settled behind it at its speed
    assert gap[-1] < 25.0  # actually following, not dropping back forever


@pytest.mark.parametrize("name", PLANNERS)
def test_yields_to_crossing_vehicle(name: str) -> None:
    # A car crossing the road at x = 70 from the right, arriving about when the ego would.
    cross = lambda t: [Obstacle("c", "vehicle", 70.0, -25.0 + 6.0 * t, np.pi / 2, 6.0, 4.5, 1.8)]
    log = simulate(name, straight(), 12.0, 12.0, obstacles=cross)
    t = log["t"]
    cy = -25.0 + 6.0 * t
    overlap = (np.abs(log["x"] - 70.0) < 0.5 * (VEH.length_m + 1.8)) & (np.abs(log["y"] - cy) < 0.5 * (VEH.width_m + 4.5))
    assert not overlap.any()
    assert log["s"][-1] > 75.0  # continued after it passed


@pytest.mark.parametrize("name", PLANNERS)
def test_holds_speed_limit(name: str) -> None:
    log = simulate(name, straight(limit=11.0), 6.0, 12.0)
    assert log["v"].max() <= 11.0 + 0.05
    assert log["v"][-1] > 10.0


@pytest.mark.parametrize("name", PLANNERS)
def test_launch_from_standstill_within_the_planning_accel_limit(name: str) -> None:
    """The vehicle could do 4 m/s^2; both planners plan within the 2 m/s^2 planning limit
    (Apollo's) that their speed DP also uses."""
    log = simulate(name, straight(limit=25.0), 0.0, 10.0)
    assert VEH.max_accel_mps2 > 3.0
    assert log["plan_a_max"].max() <= 2.0 + 1e-6
    assert log["v"][-1] > 8.0


@pytest.mark.parametrize("name", PLANNERS)
def test_passes_parked_car_changing_lanes(name: str) -> None:
    parked = lambda t: [Obstacle("p", "static", 60.0, 0.0, 0.0, 0.0, 4.5, 1.8)]
    log = simulate(name, straight(limit=12.0, lanes_left=1), 10.0, 13.0, obstacles=parked)
    overlap = (np.abs(log["x"] - 60.0) < 0.5 * (VEH.length_m + 4.5)) & (np.abs(log["y"]) < 0.5 * (VEH.width_m + 1.8))
    assert not overlap.any()
    assert log["x"][-1] > 70.0  # got past it


@pytest.mark.parametrize("name", PLANNERS)
def test_downhill_slowdown_stays_in_regen_band(name: str) -> None:
    """Downhill (-6 %) entered 4 m/s above the limit, nothing ahead: a regen-only slowdown
    suffices (a_dec_opt..regen_max is available), so no plan may ask for a deceleration beyond
    the regen band's top (regen_max_decel: that part would need friction brakes), and the
    executed decelerations stay within it too; accelerations stay within the vehicle limit."""
    log = simulate(name, straight(limit=12.0, grade=-0.06), 16.0, 8.0)
    assert log["plan_a_min"].min() >= -VEH.regen_max_decel_mps2 - 1e-3
    assert log["a"].min() >= -VEH.regen_max_decel_mps2 - 1e-3
    assert log["plan_a_max"].max() <= VEH.max_accel_mps2 + 1e-3
    assert log["v"][-1] <= 12.0 + 0.3
    assert (log["rung"] == int(FallbackRung.NOMINAL)).all()


def _decel_shares(log: dict[str, np.ndarray], t_end: float) -> tuple[float, float]:
    a = log["a"][log["t"] < t_end]
    dec = -a[a < -0.05]
    return float(np.mean(dec < VEH.regen_min_decel_mps2)), float(np.mean(dec <= VEH.regen_max_decel_mps2))


def test_ehmpp_decelerates_for_stop_inside_regen_band_baseline_differs() -> None:
    """The property of the paper: approaching a red light, EHMPP's decelerating time below the
    regen band (0.5 m/s^2) is a smaller share than the baseline's, or the baseline needs
    decelerations above the band (friction) where EHMPP stays inside it."""
    red = lambda t: [Signal("tl", 140.0, "red")]
    res = {n: simulate(n, straight(), 14.0, 20.0, signals=red) for n in PLANNERS}
    below_e, inside_e = _decel_shares(res["ehmpp"], 20.0)
    below_b, inside_b = _decel_shares(res["baseline"], 20.0)
    assert inside_e == pytest.approx(1.0)  # EHMPP never exceeds the band
    assert below_e < below_b or inside_b < inside_e
    a_e = -res["ehmpp"]["a"]
    a_b = -res["baseline"]["a"]
    # And the profiles differ: the baseline brakes harder at its peak.
    assert a_b.max() > a_e.max() + 0.2


@pytest.mark.parametrize("name", PLANNERS)
def test_passes_parked_car_nudging_within_lane(name: str) -> None:
    """Single lane; a car parked half on the right shoulder (l = -1.6: its box reaches l = -0.7)
    leaves room to pass by nudging left inside the lane (the lane edge is at +1.75). The room left
    (about 0.45 m between footprints) is below the clearance rule's 0.4 m + 0.04 s * v plus its
    0.1 m buffer at any speed (planner.clearance), so the ego creeps past at `creep_mps`."""
    parked = lambda t: [Obstacle("p", "static", 60.0, -1.6, 0.0, 0.0, 4.5, 1.8)]
    log = simulate(name, straight(limit=12.0), 10.0, 40.0, obstacles=parked)
    near = np.abs(log["x"] - 60.0) < 0.5 * (VEH.length_m + 4.5)
    overlap = near & (log["y"] - 0.5 * VEH.width_m < -1.6 + 0.9)
    assert not overlap.any()
    assert log["y"].max() + 0.5 * VEH.width_m <= 1.75 + 1e-6  # stayed inside the lane
    assert log["y"][near].min() > 0.0  # nudged left while alongside
    assert log["v"][near].max() <= ClearanceConfig().creep_mps + 0.1  # slowed to pass
    assert log["x"][-1] > 70.0 and log["v"][-1] > 6.0  # passed without stopping, then sped up


@pytest.mark.parametrize("name", PLANNERS)
def test_overtakes_crossing_vehicle_when_clearly_ahead(name: str) -> None:
    """A car crossing at x = 60 that reaches the ego's lane only at t ~ 7.6 s: holding 14 m/s the
    ego is past it (plus the 5 m / 1 s overtake margins) by t ~ 5 s, so it goes ahead
    (decision overtake) without slowing down."""
    route = straight()
    p = make_planner(name, VEH)
    obs = [Obstacle("c", "vehicle", 60.0, -38.0, np.pi / 2, 5.0, 4.5, 1.8)]
    tr = p.plan(PlanningRequest(EgoState(0.0, 0.0, 0.0, 14.0, 0.0), route, obs, [], 0.0, 0.0))
    assert tr.diagnostics.st_decisions.get("c") == "overtake"
    assert tr.v[:40].min() > 13.0
