"""Speed DP: exactness against brute force on tiny grids, hand-checked cost pieces, stop walls."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planner.config import ehmpp_config
from planner.speed_dp import SpeedDpProblem, profile_cost, solve_speed_dp


def _tiny(seed: int, R: int = 7, V: int = 5, K: int = 3, w_jerk: float = 0.0) -> SpeedDpProblem:
    rng = np.random.default_rng(seed)
    da = np.arange(-2, 2)
    A = len(da)
    node = rng.uniform(0, 10, (K + 1, R, V))
    node[rng.uniform(size=node.shape) < 0.15] = 1e6  # some walls
    zone = rng.uniform(size=(K + 1, R, V)) < 0.3
    return SpeedDpProblem(dt=1.0, ds=1.0, K=K, R=R, V=V, da=da, v0=1.3, a0=0.2, a_min=-2.0, a_max=1.0,
                          node_cost=node, zone=zone, acc_base=rng.uniform(0, 3, (A, V)),
                          acc_dec=rng.uniform(0, 3, (A, V)), acc1_base=rng.uniform(0, 3, R),
                          acc1_dec=rng.uniform(0, 3, R), w_jerk=w_jerk, top_cost=rng.uniform(0, 2, V))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("K", [3, 4])
def test_dp_equals_brute_force(seed: int, K: int) -> None:
    p = _tiny(seed, K=K)
    res = solve_speed_dp(p)
    best = min(profile_cost(p, list(rows)) for k in range(1, K + 1)
               for rows in itertools.product(range(p.R), repeat=k))
    assert res.cost == pytest.approx(best, rel=1e-12, abs=1e-9)
    assert profile_cost(p, res.rows) == pytest.approx(res.cost, rel=1e-12, abs=1e-9)


def test_dp_with_jerk_reports_its_own_path_cost() -> None:
    p = _tiny(3, K=4, w_jerk=0.7)
    res = solve_speed_dp(p)
    # With jerk the DP is Apollo-greedy in the jerk term only: its reported cost is the true cost
    # of the profile it returns, and it is no worse than the jerk-free optimum plus that path's jerk.
    assert profile_cost(p, res.rows) == pytest.approx(res.cost, rel=1e-9)


def test_profile_cost_hand_computed() -> None:
    da = np.arange(-2, 2)
    R, V, K = 5, 4, 2
    node = np.zeros((K + 1, R, V))
    node[1, 1, 1] = 2.0
    node[2, 3, 2] = 5.0
    acc_base = np.zeros((4, V))
    acc_base[3, 2] = 0.5  # step da=+1 into speed index 2
    p = SpeedDpProblem(1.0, 1.0, K, R, V, da, 1.0, 0.0, -2.0, 1.0, node, np.zeros((K + 1, R, V), bool),
                       acc_base, acc_base * 0, np.full(R, 0.25), np.zeros(R), 1.0, np.zeros(V))
    # rows 1 -> 3: v 1 -> 2, a 0 -> 1: acc1 0.25 + jerk (0-0)^2 + node 2 + acc 0.5 + jerk 1 + node 5
    assert profile_cost(p, [1, 3]) == pytest.approx(0.25 + 2.0 + 0.5 + 1.0 + 5.0)


def test_pipeline_dp_stops_before_wall() -> None:
    from planner.phases import select_phase
    from planner.speed_dp import build_dp_problem
    from planner.st_graph import StGraph, StRegion
    from planner.vehicle import load_vehicle
    cfg = ehmpp_config()
    veh = load_vehicle()
    t = np.arange(cfg.n_knots) * cfg.dt_s
    wall = StRegion("stop:x", "stop_line", "stop_line", np.full(len(t), 40.0), np.full(len(t), 44.0), 0.0, "stop")
    g = StGraph(t, [wall], np.array([0.0, 500.0]), np.array([15.0, 15.0]), np.zeros(2), 300.0)
    ph = select_phase(12.0, g, veh, cfg)
    res = solve_speed_dp(build_dp_problem(g, ph, 12.0, 0.0, veh, cfg))
    assert res.feasible
    assert res.s.max() <= 40.0 - cfg.safety.stop_buffer_m + 1e-9
    assert np.all(np.diff(res.s) >= 0)


def _straight_geom():
    from planner.st_graph import PathGeom
    x = np.arange(-5.0, 200.0, 1.0)
    z = np.zeros_like(x)
    return PathGeom.from_arrays(x + 5.0, z, x, z, z, z, (0.0, 0.0))  # route s = x + 5


def test_st_region_of_lead_hand_computed() -> None:
    from planner.st_graph import build_st_graph
    from planner.route import Route
    from planner.types import EgoState, Obstacle
    from planner.vehicle import load_vehicle
    veh = load_vehicle()
    cfg = ehmpp_config()
    route = Route(centerline=np.array([[-5.0, 0.0], [300.0, 0.0]]))
    lead = Obstacle("L", "vehicle", 30.0, 0.5, 0.0, 5.0, 4.0, 2.0)
    far = Obstacle("F", "vehicle", 30.0, 0.5 + 1.0 + 0.5 * veh.width_m + cfg.safety.lateral_margin_m + 0.05, 0.0, 5.0, 4.0, 2.0)
    g = build_st_graph(_straight_geom(), route, EgoState(0, 0, 0, 10.0), 0.0, [lead, far], [], veh, cfg)
    assert [r.id for r in g.regions] == ["L"]  # F's footprint stays outside the ego half width + margin
    r = g.regions[0]
    t = g.t
    # centre at 30 + 5 t, half length 2 (+ ego half length): [28 - L/2, 32 + L/2] + 5 t
    assert np.allclose(r.lo, 28.0 + 5.0 * t - 0.5 * veh.length_m, atol=1e-9)
    assert np.allclose(r.hi, 32.0 + 5.0 * t + 0.5 * veh.length_m, atol=1e-9)
    assert r.decision == "follow" and r.v_along == pytest.approx(5.0)
    assert r.hard_gap(cfg) == pytest.approx(cfg.safety.min_gap_m + cfg.safety.time_gap_s * 5.0)


@pytest.mark.parametrize("dist,v,state,decision", [
    (60.0, 10.0, "yellow", "stop"),      # 25 m needed at 2 m/s^2: stops
    (15.0, 10.0, "yellow", "ignore"),    # cannot stop comfortably: go through
    (15.0, 10.0, "red", "stop"),         # red: stops (7 m/s^2 suffices)
    (3.5, 10.0, "red", "ignore"),        # cannot stop even at max braking
    (40.0, 10.0, "green", None),
])
def test_stop_line_rules(dist, v, state, decision) -> None:
    from planner.route import Route
    from planner.st_graph import build_st_graph
    from planner.types import EgoState, Signal
    from planner.vehicle import load_vehicle
    veh = load_vehicle()
    cfg = ehmpp_config()
    route = Route(centerline=np.array([[-5.0, 0.0], [300.0, 0.0]]))
    line = 0.5 * veh.length_m + dist + 5.0  # route s of the line (route starts 5 m behind the ego)
    g = build_st_graph(_straight_geom(), route, EgoState(0, 0, 0, v), 5.0, [], [Signal("x", line, state)], veh, cfg)
    if decision is None:
        assert g.regions == []
    else:
        assert g.regions[0].decision == decision
        assert g.regions[0].lo[0] == pytest.approx(dist, abs=1e-6)  # front bumper at the line
