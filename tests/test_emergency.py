"""Emergency braking (planner.emergency), braking-obstacle prediction (planner.obstacle_tracks)
and the speed-dependent clearance rule (planner.clearance), on closed-loop scenarios with
hand-checkable answers."""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np
import pytest

from planner.clearance import ClearanceConfig, pass_speed_caps
from planner.config import baseline_config, ehmpp_config, load_config
from planner.emergency import braking_floor
from planner.footprint import box_distance
from planner.obstacle_tracks import ObstacleTracker, speed_at, travel
from planner.pipeline import make_planner
from planner.route import Route
from planner.types import EgoState, FallbackRung, Obstacle, PlanningRequest
from planner.vehicle import load_vehicle

VEH = load_vehicle()
PLANNERS = ["ehmpp", "baseline"]


def road(lanes_left: int = 0, limit: float = 20.0) -> Route:
    return Route(centerline=np.column_stack([np.linspace(0, 1500, 151), np.zeros(151)]),
                 speed_limit_mps=np.array([limit]), grade_s=np.array([0.0]), grade=np.array([0.0]),
                 lanes_left=lanes_left)


def drive(name: str, route: Route, v0: float, T: float, obstacles: Callable[[float], list], config=None):
    """Closed loop with exact plan tracking (the plan's state at t = 0.1 s), as in
    test_planner_scenarios; returns per tick t, x, y, yaw, v, a, rung and the obstacles."""
    p = make_planner(name, VEH, config)
    x, y, yaw, v, a, s = 0.0, 0.0, 0.0, v0, 0.0, 0.0
    log: dict[str, list] = {k: [] for k in ("t", "x", "y", "yaw", "v", "a", "rung", "obs")}
    for k in range(int(round(T / 0.1))):
        t = k * 0.1
        obs = obstacles(t)
        tr = p.plan(PlanningRequest(EgoState(x, y, yaw, v, a), route, obs, (), t, s))
        for key, val in (("t", t), ("x", x), ("y", y), ("yaw", yaw), ("v", v), ("a", a),
                         ("rung", int(tr.diagnostics.fallback_rung)), ("obs", obs)):
            log[key].append(val)
        s, x, y, yaw, v, a = (float(arr[1]) for arr in (tr.s, tr.x, tr.y, tr.yaw, tr.v, tr.a))
    return {k: (np.asarray(val) if k != "obs" else val) for k, val in log.items()}


def clearances(log) -> np.ndarray:
    """Footprint clearance per tick to the nearest obstacle (inf without any)."""
    out = np.full(len(log["t"]), np.inf)
    for k, obs in enumerate(log["obs"]):
        for o in obs:
            out[k] = min(out[k], float(box_distance(log["x"][k], log["y"][k], log["yaw"][k], VEH.length_m,
                                                    VEH.width_m, o.x, o.y, o.yaw, o.length, o.width)))
    return out


# ---- obstacle tracks -----------------------------------------------------------------------

def test_tracker_estimates_braking_from_history() -> None:
    tr = ObstacleTracker()
    est = {}
    for k in range(6):  # braking from t = 0.1 s; at t = 0.5 s the 0.2 s window sees only braking
        est = tr.update(k * 0.1, [Obstacle("a", "vehicle", 0, 0, 0, 20.0 - 8.0 * max(k - 1, 0) * 0.1, 4.6, 1.8),
                                  Obstacle("b", "vehicle", 0, 5, 0, 10.0, 4.6, 1.8)])
        if k == 0:
            assert "a" not in est  # one sample of history is no estimate
    assert est["a"] == pytest.approx(-8.0, abs=1e-6)
    assert est["b"] == pytest.approx(0.0, abs=1e-9)
    # an id not seen for longer than forget_s is dropped; time going back restarts the tracks
    assert "b" not in tr.update(2.0, [])
    assert tr.update(0.0, [Obstacle("a", "vehicle", 0, 0, 0, 5.0, 4.6, 1.8)]) == {}


def test_travel_brakes_to_a_stop_or_holds_speed() -> None:
    t = np.array([0.0, 1.0, 2.0, 4.0])
    # 20 m/s braking at 8 m/s^2: stops after 2.5 s and 25 m
    assert travel(20.0, -8.0, t, 1.5) == pytest.approx([0.0, 16.0, 24.0, 25.0])
    assert speed_at(20.0, -8.0, t, 1.5) == pytest.approx([20.0, 12.0, 4.0, 0.0])
    # gentle braking (below the threshold) and accelerating: constant velocity
    assert travel(20.0, -1.0, t, 1.5) == pytest.approx(20.0 * t)
    assert travel(20.0, 2.0, t, 1.5) == pytest.approx(20.0 * t)


def test_braking_floor_at_once_vs_ramped() -> None:
    t = np.arange(81) * 0.1
    at_once = braking_floor(20.0, 0.0, t, 0.1, 7.0, None)
    ramped = braking_floor(20.0, 0.0, t, 0.1, 7.0, -4.0)
    assert at_once[-1] == pytest.approx(20.0 ** 2 / 14.0, abs=0.05)  # v^2 / 2b
    assert np.all(at_once <= ramped + 1e-12) and ramped[-1] - at_once[-1] > 3.0


# ---- emergency braking ---------------------------------------------------------------------

def _hard_brake_lead(gap: float = 30.0, v: float = 20.0, b: float = 8.0, t_b: float = 1.0):
    x0 = gap + 0.5 * (VEH.length_m + 4.6)

    def obs(t: float) -> list:
        tau = min(max(t - t_b, 0.0), v / b)
        x = x0 + v * min(t, t_b) + v * tau - 0.5 * b * tau * tau
        vv = v if t < t_b else max(v - b * (t - t_b), 0.0)
        return [Obstacle("lead", "vehicle", x, 0.0, 0.0, vv, 4.6, 1.85)]
    return obs


@pytest.mark.parametrize("name", PLANNERS)
def test_brakes_at_once_for_a_hard_braking_lead(name: str) -> None:
    """The issue's case: lead 30 m ahead at 20 m/s brakes at 8 m/s^2. Braking must be strong
    within 0.4 s (the old ramp reached -1.8 m/s^2 by then), on the emergency rung, never beyond
    the vehicle's limit, and stop with room to spare."""
    log = drive(name, road(), 20.0, 12.0, _hard_brake_lead())
    a, t, rung = log["a"], log["t"], log["rung"]
    assert a[(t > 1.0) & (t <= 1.45)].min() <= -5.0
    assert a.min() >= -VEH.max_decel_mps2 - 1e-6
    assert np.any(rung == int(FallbackRung.EMERGENCY))
    assert not np.any(rung[t < 0.95] == int(FallbackRung.EMERGENCY))  # not before the lead brakes
    clear = clearances(log)
    assert clear.min() > 4.0  # stopped well behind it
    assert log["v"][-1] < 1.0  # (nearly) standing behind it (the baseline creeps up to its stop gap)


@pytest.mark.parametrize("name", PLANNERS)
def test_no_emergency_for_a_gently_braking_lead(name: str) -> None:
    log = drive(name, road(), 20.0, 6.0, _hard_brake_lead(gap=40.0, b=1.0))
    assert not np.any(log["rung"] == int(FallbackRung.EMERGENCY))


def test_emergency_can_be_switched_off_and_is_configurable(tmp_path) -> None:
    cfg = ehmpp_config()
    off = replace(cfg, emergency=replace(cfg.emergency, enabled=False))
    log = drive("ehmpp", road(), 20.0, 3.0, _hard_brake_lead(), config=off)
    assert not np.any(log["rung"] == int(FallbackRung.EMERGENCY))
    f = tmp_path / "c.toml"
    f.write_text('name = "baseline"\n[emergency]\nbrake_threshold_mps2 = 2.5\n[clearance]\nstatic_m = 0.5\n')
    c = load_config(f)
    assert c.emergency.brake_threshold_mps2 == 2.5 and c.clearance.static_m == 0.5 and c.name == "baseline"


# ---- clearance -------------------------------------------------------------------------------

def test_clearance_rule_defaults_and_pass_speed() -> None:
    c = ClearanceConfig()
    assert c.clearance_m(15.0, static=True) == pytest.approx(1.0)  # "about 1 m at 15 m/s"
    assert c.pass_speed(np.array([1.2 + c.buffer_m]), static=True)[0] == pytest.approx(20.0)
    assert c.pass_speed(np.array([0.3]), static=True)[0] == pytest.approx(c.creep_mps)
    assert c.pass_speed(np.array([0.0]), static=True)[0] == 0.0
    assert baseline_config().clearance == ehmpp_config().clearance  # same rule for both planners


def test_pass_speed_caps_along_a_path_beside_a_parked_car() -> None:
    d = np.arange(0.0, 100.0, 1.0)
    car = Obstacle("p", "static", 50.0, -2.6, 0.0, 0.0, 4.6, 1.8)  # inner edge at y = -1.7
    caps = pass_speed_caps(d, d, np.zeros_like(d), np.zeros_like(d), [car], VEH.length_m, VEH.width_m,
                           ClearanceConfig(), v_ego=10.0)
    c = 1.7 - 0.5 * VEH.width_m  # lateral gap from the ego's right side at y = 0 (about 0.8 m)
    alongside = np.abs(d - 50.0) < 0.5 * (VEH.length_m + 4.6)
    assert caps[alongside].max() == pytest.approx((abs(c) - 0.4 - 0.1) / 0.04, rel=1e-6)
    assert np.isinf(caps[d < 50.0 - 0.5 * (VEH.length_m + 4.6) - 5.0 - 5.0 - 4.0]).all()  # far before: none
    assert np.isinf(caps[d > 60.0]).all()  # after it: none


@pytest.mark.parametrize("name", PLANNERS)
def test_passes_stalled_car_with_speed_dependent_clearance(name: str) -> None:
    """The issue's stalled car (seen 45 m ahead at 20 m/s), a free lane to the left: the pass
    keeps >= 0.4 m + 0.04 s * v between footprints whenever faster than 5 m/s, and goes on."""
    car = Obstacle("stalled", "vehicle", 300.0, 0.0, 0.0, 0.0, 4.6, 1.85)
    seen = lambda t: [car] if 20.0 * t >= 300.0 - 45.0 - 20.0 else []  # noqa: E731
    log = drive(name, road(lanes_left=1), 20.0, 24.0, seen)
    clear, v = clearances(log), log["v"]
    fast = v > 5.0
    assert np.all(clear[fast] >= 0.4 + 0.04 * v[fast] - 1e-6)
    assert log["x"][-1] > 320.0  # passed it


@pytest.mark.parametrize("name", PLANNERS)
def test_slows_to_pass_where_the_corridor_is_narrow(name: str) -> None:
    """One lane only, a parked car intruding 0.75 m: at most 0.9 - 0.75 + ... m is left, so the
    ego may pass only slowly: never faster than what the clearance it leaves allows."""
    car = Obstacle("parked", "static", 200.0, -1.75 - 0.9 + 0.75, 0.0, 0.0, 4.6, 1.8)
    log = drive(name, road(lanes_left=0, limit=15.0), 15.0, 30.0, lambda t: [car])
    clear, v = clearances(log), log["v"]
    fast = v > 5.0
    assert np.all(clear[fast] >= 0.4 + 0.04 * v[fast] - 1e-6)
    assert clear.min() > 0.0 and log["x"][-1] > 210.0  # passed, slowly, without touching
