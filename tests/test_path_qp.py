"""Path QP: corridor construction, bounds respected, conflicts/relax, and path-stack scenarios
(parked car partly in the lane; lane blocked with a free left lane) checked in the world frame."""

from __future__ import annotations

import numpy as np
import pytest

from planner.path_config import PathConfig, baseline_path_config, ehmpp_path_config
from planner.path_dp import plan_path_dp
from planner.path_qp import path_corridor, plan_path_qp
from planner.reference_line import ReferenceLine
from planner.route import Route
from planner.sl_obstacles import predict_obstacles, sl_boxes
from planner.types import Obstacle

HW, LEN, KMAX, WB = 0.9, 4.5, 0.19, 2.7


def _stack(route: Route, obstacles: list[Obstacle], cfg: PathConfig, *, s_ego: float = 20.0, l_ego: float = 0.0,
           v: float = 8.0, relax: float = 0.0):
    ref = ReferenceLine.for_route(route)
    x, y = ref.to_cartesian(s_ego, l_ego)
    win, s0, l0 = ref.around(float(x), float(y))
    boxes = sl_boxes(win, obstacles)
    start = (s0, l0, 0.0, 0.0)
    dp = plan_path_dp(start, v, route, boxes, d1=22.0, d2=6.0, half_width=HW, length=LEN, config=cfg,
                      max_curvature=KMAX, wheelbase=WB)
    qp = plan_path_qp(dp, start, v, route, win, boxes, half_width=HW, length=LEN, max_curvature=KMAX,
                      wheelbase=WB, config=cfg, relax=relax)
    return win, boxes, dp, qp


def _rect(cx, cy, yaw, length, width):
    c, s = np.cos(yaw), np.sin(yaw)
    hl, hw = length / 2, width / 2
    loc = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
    return np.column_stack([cx + loc[:, 0] * c - loc[:, 1] * s, cy + loc[:, 0] * s + loc[:, 1] * c])


def _poly_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between two convex quadrilaterals (0 if they overlap: separating-axis test)."""
    separated = False
    for poly in (a, b):
        for i in range(4):
            e = poly[(i + 1) % 4] - poly[i]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            separated = separated or pa.max() < pb.min() or pb.max() < pa.min()
    if not separated:
        return 0.0
    best = np.inf
    for p, q in ((a, b), (b, a)):
        for v in p:
            for i in range(4):
                s0, s1 = q[i], q[(i + 1) % 4]
                e = s1 - s0
                t = np.clip(np.dot(v - s0, e) / np.dot(e, e), 0, 1)
                best = min(best, float(np.linalg.norm(v - (s0 + t * e))))
    return best


def _min_clearance(win: ReferenceLine, qp, obstacle: Obstacle) -> float:
    x, y, yaw, _ = win.frenet_to_cartesian_path(qp.s, qp.l, qp.dl, qp.ddl)
    box = predict_obstacles([obstacle], 0.0)[0, 0]
    return min(_poly_distance(_rect(x[i], y[i], yaw[i], LEN, 2 * HW), box) for i in range(len(x)))


def _residuals_ok(qp) -> None:
    assert np.all(qp.l >= qp.corridor_lo - 1e-6) and np.all(qp.l <= qp.corridor_hi + 1e-6)
    h = qp.s[1] - qp.s[0]
    pos = qp.l[1:] - qp.l[:-1] - h * qp.dl[:-1] - h * h / 3 * qp.ddl[:-1] - h * h / 6 * qp.ddl[1:]
    assert np.max(np.abs(pos)) < 1e-6


@pytest.mark.parametrize("make_cfg", [ehmpp_path_config, baseline_path_config])
def test_parked_car_partly_in_lane_is_passed_with_clearance_and_path_returns(make_cfg):
    route = Route(np.array([[0.0, 0.0], [400.0, 0.0]]))
    car = Obstacle("parked", "static", 50.0, 1.6, 0.0, 0.0, 4.5, 1.8)  # 0.95 m into the 3.5 m lane
    cfg = make_cfg().with_(path_min_length_m=100.0)
    win, boxes, dp, qp = _stack(route, [car], cfg)
    assert dp.ok and qp.ok, (dp.reason, qp.status, qp.conflicts)
    assert qp.decisions == {"parked": "pass_right"}
    _residuals_ok(qp)
    clearance = _min_clearance(win, qp, car)
    assert clearance >= cfg.qp_obstacle_margin_m - 0.02  # rotated footprint, world frame
    beside = np.abs(qp.s - 50.0) < (LEN + 4.5) / 2
    assert np.all(qp.l[beside] < -0.3)  # it did move over
    assert np.all(qp.l - HW >= route.right_bound_m + cfg.road_margin_m - 1e-6)  # stayed on the road
    after = qp.s > 80.0
    assert np.max(np.abs(qp.l[after])) < 0.1  # back to the lane centre after the car
    # and the path curvature respects the steering limit
    _, _, _, kappa = win.frenet_to_cartesian_path(qp.s, qp.l, qp.dl, qp.ddl)
    assert np.max(np.abs(kappa)) <= KMAX + 1e-6


@pytest.mark.parametrize("make_cfg", [ehmpp_path_config, baseline_path_config])
def test_blocked_lane_with_free_left_lane_changes_lanes(make_cfg):
    route = Route(np.array([[0.0, 0.0], [400.0, 0.0]]), lanes_left=1)
    car = Obstacle("stopped", "static", 50.0, 0.0, 0.0, 0.0, 4.5, 1.8)
    cfg = make_cfg().with_(path_min_length_m=100.0)
    win, boxes, dp, qp = _stack(route, [car], cfg)
    assert dp.ok and qp.ok
    assert qp.decisions == {"stopped": "pass_left"}
    _residuals_ok(qp)
    beside = np.abs(qp.s - 50.0) < (LEN + 4.5) / 2
    assert np.all(qp.l[beside] > route.lane_width_m / 2)  # centre in the left lane while passing
    assert _min_clearance(win, qp, car) >= cfg.qp_obstacle_margin_m - 0.02


def test_no_left_lane_means_no_lane_change():
    """Same blocker without a left lane: nothing to pass through; the corridor is not cut (the
    obstacle is 'blocking', for the speed planner) and the path stays in the lane."""
    route = Route(np.array([[0.0, 0.0], [400.0, 0.0]]))
    car = Obstacle("stopped", "static", 50.0, 0.0, 0.0, 0.0, 4.5, 1.8)
    win, boxes, dp, qp = _stack(route, [car], ehmpp_path_config())
    assert not dp.ok and dp.blocking_ids == ["stopped"]
    assert qp.ok and qp.decisions == {"stopped": "blocking"}
    assert np.max(np.abs(qp.l)) < 1e-3


def test_corridor_cut_values():
    route = Route(np.array([[0.0, 0.0], [400.0, 0.0]]), lanes_left=1)
    boxes = sl_boxes(ReferenceLine.for_route(route), [Obstacle("p", "static", 50.0, 1.6, 0.0, 0.0, 4.0, 1.8)])
    cfg = PathConfig(qp_obstacle_margin_m=0.25, road_margin_m=0.2, lon_buffer_m=1.0)
    s = np.arange(20.0, 100.0, 1.0)
    lo, hi, dec = path_corridor(s, np.full(s.size, -0.5), boxes, route, half_width=HW, length=LEN, config=cfg)
    assert dec == {"p": "pass_right"}
    cut = (s > 48.0 - 2.25 - 1.0) & (s < 52.0 + 2.25 + 1.0)
    np.testing.assert_allclose(hi[cut], 0.7 - HW - 0.25, atol=1e-9)
    np.testing.assert_allclose(hi[~cut], 5.25 - HW - 0.2, atol=1e-9)
    np.testing.assert_allclose(lo, -1.75 + HW + 0.2, atol=1e-9)
    lo, hi, dec = path_corridor(s, np.full(s.size, 3.5), boxes, route, half_width=HW, length=LEN, config=cfg)
    assert dec == {"p": "pass_left"}
    np.testing.assert_allclose(lo[cut], 2.5 + HW + 0.25, atol=1e-9)
    # relax=1 removes the margins
    lo, hi, _ = path_corridor(s, np.full(s.size, 3.5), boxes, route, half_width=HW, length=LEN, config=cfg, relax=1.0)
    np.testing.assert_allclose(lo[cut], 2.5 + HW, atol=1e-9)


def test_inconsistent_corridor_is_reported_not_solved_and_relax_fixes_it():
    """A 2.1 m lane with a 1.8 m car: 0.15 m each side < the 0.2 m road margin."""
    route = Route(np.array([[0.0, 0.0], [400.0, 0.0]]), lane_width_m=2.1)
    win, boxes, dp, qp = _stack(route, [], ehmpp_path_config(), v=5.0)
    assert not qp.ok and qp.status == "bound_conflict"
    assert qp.conflicts and qp.conflicts[0].startswith("x[")
    assert np.all(np.isnan(qp.l))
    win, boxes, dp, qp = _stack(route, [], ehmpp_path_config(), v=5.0, relax=1.0)
    assert qp.ok and qp.relax == 1.0
    assert np.max(np.abs(qp.l)) < 1e-3


def test_ego_starting_outside_its_corridor_recovers():
    """Ego 0.3 m closer to the road edge than the margin allows: the QP must still solve and
    bring it back inside within start_recover_m."""
    route = Route(np.array([[0.0, 0.0], [400.0, 0.0]]))
    cfg = ehmpp_path_config()
    nominal_lo = route.right_bound_m + HW + cfg.road_margin_m
    win, boxes, dp, qp = _stack(route, [], cfg, l_ego=nominal_lo - 0.3)
    assert qp.ok
    assert qp.l[0] == pytest.approx(nominal_lo - 0.3, abs=1e-6)
    inside = qp.s - qp.s[0] >= 25.0  # the ramp length the jerk bound needs at 8 m/s: ~19 m
    assert np.all(qp.l[inside] >= nominal_lo - 1e-6)
    assert qp.corridor_lo[0] == pytest.approx(nominal_lo - 0.3)


def test_obstacle_too_close_to_swerve_needs_relax():
    """A parked car 12 m ahead, 0.95 m into the lane, at 12 m/s: the DP finds a collision-free lattice path, flags it as
    beyond the jerk bound; the nominal QP is infeasible (ok False, no exception) and the relaxed
    retry solves it, still clear of the car."""
    route = Route(np.array([[0.0, 0.0], [400.0, 0.0]]), lanes_left=1)
    car = Obstacle("close", "static", 32.0, -0.8, 0.0, 0.0, 4.5, 1.8)
    cfg = ehmpp_path_config()
    win, boxes, dp, qp = _stack(route, [car], cfg, v=12.0)
    assert dp.ok and dp.kinematic_violations > 0 and dp.n_kinematic_edges > 0
    assert not qp.ok and qp.status != "solved" and np.all(np.isnan(qp.l))
    win, boxes, dp, qp = _stack(route, [car], cfg, v=12.0, relax=1.0)
    assert qp.ok
    _residuals_ok(qp)
    assert _min_clearance(win, qp, car) > 0.0


def test_kinematic_tier_prefers_a_followable_path():
    """With the kinematic check, a car 30 m ahead at 12 m/s is passed by a path the nominal QP
    can follow (no kinematic violations) and the QP solves without relaxing."""
    route = Route(np.array([[0.0, 0.0], [400.0, 0.0]]), lanes_left=1)
    car = Obstacle("ahead", "static", 50.0, 0.0, 0.0, 0.0, 4.5, 1.8)
    win, boxes, dp, qp = _stack(route, [car], ehmpp_path_config(), v=12.0)
    assert dp.ok and dp.kinematic_violations == 0
    assert qp.ok and qp.decisions == {"ahead": "pass_left"}


def test_parked_car_on_a_curve_world_frame_clearance():
    """A 60 m radius left curve (vertices every 5 m) with a car parked 0.9 m into the lane on the
    arc: the path passes it with the margin in the WORLD frame and respects the steering limit."""
    th = np.linspace(0.0, np.pi / 2, 20)
    arc = np.column_stack([60 * np.sin(th), 60 - 60 * np.cos(th)])
    pre = np.column_stack([np.arange(-60.0, 0.0, 5.0), np.zeros(12)])
    post = np.column_stack([np.full(12, 60.0), 60 + np.arange(5.0, 65.0, 5.0)])
    route = Route(np.vstack([pre, arc, post]))
    ref = ReferenceLine.for_route(route)
    s_car = 60.0 + 15.0  # on the arc, 25 m ahead of the ego
    x, y = ref.to_cartesian(s_car, -1.65)  # right side: l_max = -0.75
    _, _, h, _, _ = ref.evaluate(s_car)
    car = Obstacle("parked", "static", float(x), float(y), float(h[0]), 0.0, 4.5, 1.8)
    cfg = ehmpp_path_config().with_(path_min_length_m=100.0)
    win, boxes, dp, qp = _stack(route, [car], cfg, s_ego=50.0)
    assert dp.ok and qp.ok and qp.decisions == {"parked": "pass_left"}
    _residuals_ok(qp)
    assert _min_clearance(win, qp, car) >= cfg.qp_obstacle_margin_m - 0.03
    _, _, _, kappa = win.frenet_to_cartesian_path(qp.s, qp.l, qp.dl, qp.ddl)
    assert np.max(np.abs(kappa)) <= KMAX + 1e-6
    assert np.max(np.abs(qp.l[qp.s > s_car + 30])) < 0.1  # back on the lane centre
