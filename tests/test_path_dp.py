"""Path DP: quintic edges, obstacle cost shape, brute-force optimality, rejections, static filter."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planner.path_config import PathConfig, baseline_path_config, ehmpp_path_config
from planner.path_dp import (
    eval_quintic,
    lateral_samples,
    obstacle_cost,
    plan_path_dp,
    quintic_coeffs,
)
from planner.reference_line import ReferenceLine
from planner.route import Route
from planner.sl_obstacles import predict_obstacles, sl_boxes
from planner.types import Obstacle

HW, LEN = 0.9, 4.5  # ego half width, length


def _straight(lanes_left: int = 0) -> Route:
    return Route(np.array([[0.0, 0.0], [600.0, 0.0]]), lanes_left=lanes_left)


def _boxes(route: Route, obstacles: list[Obstacle]):
    return sl_boxes(ReferenceLine.for_route(route), obstacles)


def test_quintic_meets_boundary_conditions():
    c = quintic_coeffs(np.array([0.3, -1.0]), np.array([0.1, 0.0]), np.array([-0.02, 0.01]), np.array([2.0, 0.5]), 12.0)
    u = np.array([0.0, 12.0])
    np.testing.assert_allclose(eval_quintic(c, u), [[0.3, 2.0], [-1.0, 0.5]], atol=1e-12)
    np.testing.assert_allclose(eval_quintic(c, u, 1), [[0.1, 0.0], [0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(eval_quintic(c, u, 2), [[-0.02, 0.0], [0.01, 0.0]], atol=1e-12)
    # third derivative against a finite difference of the second
    h = 1e-5
    fd = (eval_quintic(c, np.array([5.0 + h]), 2) - eval_quintic(c, np.array([5.0 - h]), 2)) / (2 * h)
    np.testing.assert_allclose(eval_quintic(c, np.array([5.0]), 3), fd, rtol=1e-6)


def test_lateral_samples_span_usable_road_and_include_lane_centres():
    cfg = PathConfig(n_lateral=7)
    lat = lateral_samples(_straight(lanes_left=1), HW, cfg)
    assert lat[0] == pytest.approx(-1.75 + HW + cfg.road_margin_m)
    assert lat[-1] == pytest.approx(1.75 + 3.5 - HW - cfg.road_margin_m)
    assert np.any(np.isclose(lat, 0.0)) and np.any(np.isclose(lat, 3.5))
    assert np.all(np.diff(lat) > 0)


def test_obstacle_cost_shape_hand_values():
    """One 4 x 2 m box at s in [48, 52], l in [1, 3]; ego 4.5 m long, 1.8 m wide."""
    route = _straight()
    cfg = PathConfig(lat_d1_m=1.0, lat_d2_m=0.2, w_obs_lon=1.0, obs_cost_cap=1e9)
    boxes = _boxes(route, [Obstacle("o", "static", 50.0, 2.0, 0.0, 0.0, 4.0, 2.0)])
    np.testing.assert_allclose([boxes.s_min[0], boxes.s_max[0], boxes.l_min[0], boxes.l_max[0]], [48, 52, 1, 3], atol=1e-9)
    s = np.array([50.0, 50.0, 50.0, 50.0, 50.0])
    gaps = np.array([1.2, 1.0, 0.5, 0.3, 0.1])  # lateral body-to-box gaps
    l = 1.0 - HW - gaps  # ego to the right of the box
    cost, coll = obstacle_cost(s, l, boxes, d1=30.0, d2=10.0, half_width=HW, length=LEN, config=cfg)
    expected = [0.0, 0.0, 0.5 / 0.3, 0.7 / 0.1, 0.0]
    np.testing.assert_allclose(cost[:4], expected[:4], rtol=1e-6)
    assert list(coll[:, 0]) == [False, False, False, False, True]
    assert cost[3] > cost[2] > cost[1]  # closer costs more (the paper's eq. 10 has it backwards)
    # Longitudinal, in line behind the box: bumper gap g = 48 - (s + 2.25).
    g = np.array([40.0, 30.0, 20.0, 10.0])
    s2 = 48.0 - 2.25 - g
    cost, coll = obstacle_cost(s2, np.full(4, 2.0), boxes, d1=30.0, d2=10.0, half_width=HW, length=LEN, config=cfg)
    np.testing.assert_allclose(cost, [0.0, 0.0, 0.25, 1.0], rtol=1e-6)
    assert not coll.any()
    # Baseline has no stop-distance term.
    cost, _ = obstacle_cost(s2, np.full(4, 2.0), boxes, d1=30.0, d2=10.0, half_width=HW, length=LEN,
                            config=baseline_path_config())
    np.testing.assert_allclose(cost, 0.0)


def _tiny_config() -> PathConfig:
    return PathConfig(n_levels=3, n_lateral=3, level_min_m=10.0, level_max_m=10.0, path_min_length_m=40.0,
                      path_max_length_m=40.0, dp_sample_ds=1.0)


def test_dp_matches_brute_force_on_tiny_lattice():
    """3 levels x 3 samples = 27 paths; brute force with independent dense quadrature of the
    smoothness/reference integrals must find the DP's optimum and cost."""
    route = _straight()
    cfg = _tiny_config()
    obstacles = [Obstacle("a", "static", 21.0, 1.3, 0.0, 0.0, 3.0, 1.0), Obstacle("b", "static", 33.0, -1.5, 0.2, 0.0, 2.0, 1.0)]
    boxes = _boxes(route, obstacles)
    start = (0.0, 0.2, 0.05, -0.01)
    d1, d2 = 25.0, 8.0
    res = plan_path_dp(start, 5.0, route, boxes, d1=d1, d2=d2, half_width=HW, length=LEN, config=cfg)
    lat = res.lattice_l[0]
    assert lat.size == 3 and res.lattice_s.tolist() == [10.0, 20.0, 30.0]

    def path_cost(idx: tuple[int, int, int]) -> tuple[int, float]:
        l_prev, dl_prev, ddl_prev, s_prev = start[1], start[2], start[3], 0.0
        total, viol = 0.0, 0
        for k, j in enumerate(idx):
            c = quintic_coeffs(l_prev, dl_prev, ddl_prev, lat[j], 10.0)
            uu = np.linspace(0, 10, 20001)
            dense = [eval_quintic(c, uu, d) for d in range(4)]
            sm = np.trapezoid(cfg.w_dl * dense[1] ** 2 + cfg.w_ddl * dense[2] ** 2 + cfg.w_dddl * dense[3] ** 2, uu)
            re = np.trapezoid(dense[0] ** 2, uu)
            us = np.linspace(0, 10, 11)
            ls = eval_quintic(c, us)
            oc, coll = obstacle_cost(s_prev + us, ls, boxes, d1=d1, d2=d2, half_width=HW, length=LEN, config=cfg)
            off = (ls - HW < route.right_bound_m) | (ls + HW > route.left_bound_m)
            viol += int((coll.any(-1) | off).sum())
            total += cfg.w_sm * sm + cfg.w_re * re + cfg.w_obs * np.trapezoid(oc, s_prev + us)
            l_prev, dl_prev, ddl_prev, s_prev = lat[j], 0.0, 0.0, s_prev + 10.0
        st = np.linspace(30, 40, 11)
        oc, coll = obstacle_cost(st, np.full(11, lat[idx[-1]]), boxes, d1=d1, d2=d2, half_width=HW, length=LEN, config=cfg)
        viol += int(coll.any(-1).sum())
        total += cfg.w_obs * np.trapezoid(oc, st) + cfg.w_re * lat[idx[-1]] ** 2 * 10.0
        return viol, total

    results = {idx: path_cost(idx) for idx in itertools.product(range(3), repeat=3)}
    best = min(results, key=lambda k: results[k])  # lexicographic: violations, then cost
    assert tuple(res.node_index) == best
    assert res.violations == results[best][0]
    assert res.cost == pytest.approx(results[best][1], rel=1e-6)
    # The scenario must make the choice non-trivial: the all-centre path is not the optimum.
    assert best != (1, 1, 1)
    assert res.n_edges == 3 + 9 + 9 + 3


def test_dense_path_passes_through_chosen_nodes():
    route = _straight(lanes_left=1)
    cfg = ehmpp_path_config()
    res = plan_path_dp((10.0, 0.0, 0.0, 0.0), 10.0, route, _boxes(route, [Obstacle("b", "static", 50.0, 0.0, 0.0, 0.0, 4.5, 1.8)]),
                       d1=27.0, d2=7.0, half_width=HW, length=LEN, config=cfg)
    assert res.ok and res.blocking_ids == []
    for k, s_k in enumerate(res.lattice_s):
        i = np.argmin(np.abs(res.s - s_k))
        assert res.s[i] == pytest.approx(s_k)
        assert res.l[i] == pytest.approx(res.lattice_l[k, res.node_index[k]], abs=1e-9)
    assert res.s[0] == 10.0 and res.l[0] == 0.0
    assert np.all(np.abs(np.diff(res.s) - cfg.qp_ds) < 1e-9)
    assert res.s[-1] == pytest.approx(10.0 + res.length_m)


def test_blocked_single_lane_reports_rejections_and_blocking_obstacle():
    route = _straight()
    boxes = _boxes(route, [Obstacle("wall", "static", 40.0, 0.0, 0.0, 0.0, 4.5, 3.5)])
    res = plan_path_dp((0.0, 0.0, 0.0, 0.0), 8.0, route, boxes, d1=20.0, d2=6.0, half_width=HW, length=LEN,
                       config=ehmpp_path_config())
    assert not res.ok
    assert res.blocking_ids == ["wall"]
    assert "wall" in res.reason
    assert res.n_collision_edges > 0 and res.violations > 0
    assert np.allclose(res.l, 0.0, atol=1e-9)  # least-violating, then cheapest: stay centred (speed planner stops)


def test_offroad_edges_are_counted_and_avoided():
    route = _straight()
    # Ego at the right edge of the usable road heading further right: some edges overshoot.
    res = plan_path_dp((0.0, -0.65, -0.2, 0.0), 5.0, route, _boxes(route, []), d1=10.0, d2=3.0, half_width=HW,
                       length=LEN, config=ehmpp_path_config())
    assert res.n_offroad_edges > 0
    assert res.ok and res.violations == 0
    assert np.all(res.l - HW >= route.right_bound_m - 1e-9)


def test_moving_obstacles_are_left_to_the_speed_planner():
    route = _straight()
    moving = Obstacle("car", "vehicle", 40.0, 0.0, 0.0, 8.0, 4.5, 1.8)
    slow = Obstacle("slow", "vehicle", 40.0, 0.0, 0.0, 0.3, 4.5, 1.8)
    cfg = ehmpp_path_config()
    kw = dict(d1=20.0, d2=6.0, half_width=HW, length=LEN, config=cfg)
    res = plan_path_dp((0.0, 0.0, 0.0, 0.0), 8.0, route, _boxes(route, [moving]), **kw)
    assert res.ok and np.allclose(res.l, 0.0)
    res = plan_path_dp((0.0, 0.0, 0.0, 0.0), 8.0, route, _boxes(route, [slow]), **kw)
    assert not res.ok and res.blocking_ids == ["slow"]  # slow = static for the path


def test_partial_blocker_swerve_is_deterministic_and_clear():
    route = _straight()
    boxes = _boxes(route, [Obstacle("p", "static", 40.0, 1.6, 0.0, 0.0, 4.5, 1.8)])
    kw = dict(d1=20.0, d2=6.0, half_width=HW, length=LEN, config=ehmpp_path_config())
    a = plan_path_dp((0.0, 0.0, 0.0, 0.0), 8.0, route, boxes, **kw)
    b = plan_path_dp((0.0, 0.0, 0.0, 0.0), 8.0, route, boxes, **kw)
    assert a.ok and np.array_equal(a.l, b.l) and a.cost == b.cost
    beside = np.abs(a.s - 40.0) < 2.25 + 2.25
    assert np.all(a.l[beside] + HW <= boxes.l_min[0] - 0.2 + 1e-9)


def test_prediction_constant_velocity_and_static():
    obs = [Obstacle("m", "vehicle", 10.0, 0.0, np.pi / 2, 2.0, 4.0, 2.0), Obstacle("s", "static", 0.0, 0.0, 0.0, 3.0, 2.0, 2.0)]
    t = np.array([0.0, 1.0, 2.5])
    c = predict_obstacles(obs, t)
    assert c.shape == (2, 3, 4, 2)
    centre = c.mean(axis=2)
    np.testing.assert_allclose(centre[0], [[10, 0], [10, 2], [10, 5]], atol=1e-12)
    np.testing.assert_allclose(centre[1], 0.0, atol=1e-12)  # kind "static" never moves
    # front-left corner of the northbound car at t=0: forward (0, 2), left (-1, 0)
    np.testing.assert_allclose(c[0, 0, 0], [9.0, 2.0], atol=1e-12)
    boxes = sl_boxes(ReferenceLine.for_route(_straight()), obs, t=t)
    assert boxes.s_min.shape == (2, 3)
    np.testing.assert_allclose(boxes.l_min[0], [-2, 0, 3], atol=1e-9)
    assert list(boxes.static) == [False, True]


def test_sl_boxes_of_rotated_obstacles():
    """A 4 x 2 m box turned 90 degrees spans 2 m in s and 4 m in l; a 45 degree one spans
    (4 + 2) / sqrt(2) in both. Empty input gives empty boxes."""
    ref = ReferenceLine.for_route(_straight())
    obs = [Obstacle("across", "static", 30.0, 1.0, np.pi / 2, 0.0, 4.0, 2.0),
           Obstacle("diag", "static", 60.0, -1.0, np.pi / 4, 0.0, 4.0, 2.0)]
    b = sl_boxes(ref, obs)
    np.testing.assert_allclose([b.s_min[0], b.s_max[0], b.l_min[0], b.l_max[0]], [29, 31, -1, 3], atol=1e-6)
    half = 3.0 / np.sqrt(2.0)
    np.testing.assert_allclose([b.s_min[1], b.s_max[1], b.l_min[1], b.l_max[1]],
                               [60 - half, 60 + half, -1 - half, -1 + half], atol=1e-6)
    empty = sl_boxes(ref, [])
    assert len(empty) == 0 and empty.s_min.shape == (0,)
    assert len(b.select(np.array([False, True]))) == 1
