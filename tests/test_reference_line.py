"""Reference line smoothing and Frenet conversions on straight, circular and curvy routes."""

from __future__ import annotations

import numpy as np
import pytest

from planner.frenet import cartesian_to_frenet_state, frenet_to_cartesian_state
from planner.reference_line import ReferenceLine, ReferenceLineParams
from planner.route import Route


def _sine_route(length: float = 600.0, spacing: float = 10.0, amp: float = 20.0, wave: float = 200.0) -> Route:
    """A recorded-like route: vertices every ``spacing`` m along a winding road."""
    s = np.arange(0.0, length + 1e-9, spacing)
    return Route(np.column_stack([s, amp * np.sin(2 * np.pi * s / wave)]))


def _corner_route() -> Route:
    """Straight, a 90 degree left turn of radius 25 m sampled every ~5 m, straight."""
    a = np.column_stack([np.arange(-100.0, 0.0, 5.0), np.zeros(20)])
    th = np.linspace(0.0, np.pi / 2, 9)
    arc = np.column_stack([25 * np.sin(th), 25 - 25 * np.cos(th)])
    b = np.column_stack([np.full(20, 25.0), 25 + np.arange(5.0, 105.0, 5.0)])
    return Route(np.vstack([a, arc, b]))


def _circle_route(radius: float = 50.0) -> Route:
    th = np.arange(0.0, 1.6 * np.pi, 1.0 / radius)  # ~1 m vertex spacing, counter-clockwise
    return Route(np.column_stack([radius * np.cos(th), radius * np.sin(th)]))


@pytest.mark.parametrize("make", [_sine_route, _corner_route, _circle_route])
def test_smoothing_stays_close_to_centerline(make):
    route = make()
    ref = ReferenceLine.for_route(route)
    assert ref.max_deviation_m < 0.2
    # Independent check: distance of the smoothed samples to the original polyline vertices' chain.
    c = route.centerline
    seg_a, seg_e = c[:-1], np.diff(c, axis=0)
    p = np.column_stack([ref.x, ref.y])
    t = np.clip(np.einsum("mkd,kd->mk", p[:, None, :] - seg_a[None], seg_e) / np.sum(seg_e ** 2, 1), 0, 1)
    d = np.linalg.norm(p[:, None, :] - (seg_a[None] + t[..., None] * seg_e[None]), axis=2).min(axis=1)
    assert d.max() < 0.2
    assert ref.stretch < 0.02
    assert ref.s[0] == 0.0 and ref.s[-1] == pytest.approx(route.length_m)


def test_for_route_is_cached_per_route():
    route = _sine_route()
    a = ReferenceLine.for_route(route)
    b = ReferenceLine.for_route(route)
    assert a._g is b._g
    assert a is b  # the whole-route line itself (and its k-d tree) is shared, not rebuilt per call
    assert ReferenceLine.for_route(route, ReferenceLineParams()) is a  # explicit default params: same line
    assert ReferenceLine.for_route(_sine_route())._g is not a._g
    other = ReferenceLine.for_route(route, ReferenceLineParams(ds=1.0))
    assert other is not a and other._g is not a._g and other.s[1] - other.s[0] == pytest.approx(1.0, rel=1e-3)


@pytest.mark.filterwarnings("ignore:invalid value encountered in subtract")  # np.ptp of an infinite hint
@pytest.mark.parametrize("make", [_sine_route, _corner_route, _circle_route])
def test_one_point_projection_equals_the_general_one(make):
    """`to_frenet` of one point with a scalar hint (its fast path) gives the general path's exact
    numbers (forced there by the hint given as an array), for hints near, far, none, NaN, inf;
    and so do several points (1-D and 2-D, up to the k-d tree's 32-point switch and beyond)."""
    rng = np.random.default_rng(7)
    full = ReferenceLine.for_route(make())
    lines = [full, full.window(120.0, 30.0, 90.0)]
    for ref in lines:
        for _ in range(60):
            s = rng.uniform(ref.s_start - 20.0, ref.s_end + 20.0)
            x, y = ref.to_cartesian(s, rng.uniform(-4.0, 4.0))
            px, py = np.array([float(x)]), np.array([float(y)])
            for hint in (s + rng.normal(0.0, 5.0), s + 200.0, None, float("nan"), float("inf"), 3):
                for radius in (50.0, 1e4, 0.2):
                    got = ref.to_frenet(px, py, s_hint=hint, hint_radius_m=radius)
                    want = ref.to_frenet(px, py, s_hint=None if hint is None else np.array([float(hint)]),
                                         hint_radius_m=radius)
                    np.testing.assert_array_equal(got[0], want[0])
                    np.testing.assert_array_equal(got[1], want[1])
                    assert got[0].shape == (1,)
        for n, shape in ((3, (3,)), (8, (2, 4)), (40, (40,)), (36, (9, 4))):
            s = rng.uniform(ref.s_start - 20.0, ref.s_end + 20.0, n)
            x, y = ref.to_cartesian(s, rng.uniform(-4.0, 4.0, n))
            x, y = x.reshape(shape), y.reshape(shape)
            for hint in (float(s[0]), None, float("nan"), float(s[0]) + 500.0):
                got = ref.to_frenet(x, y, s_hint=hint)
                want = ref.to_frenet(x, y, s_hint=None if hint is None else np.full(shape, hint))
                np.testing.assert_array_equal(got[0], want[0])
                np.testing.assert_array_equal(got[1], want[1])
                assert got[0].shape == shape


@pytest.mark.parametrize("make", [_sine_route, _corner_route])
def test_frenet_round_trip_on_curvy_route(make):
    ref = ReferenceLine.for_route(make())
    rng = np.random.default_rng(42)
    s = rng.uniform(2.0, ref.s_end - 2.0, 2000)
    l = rng.uniform(-6.0, 6.0, 2000)
    x, y = ref.to_cartesian(s, l)
    s2, l2 = ref.to_frenet(x, y, s_hint=s)
    assert np.max(np.abs(s2 - s)) < 0.01
    assert np.max(np.abs(l2 - l)) < 0.01
    # And world -> Frenet -> world for random world points near the road.
    px = x + rng.normal(0, 0.5, x.shape)
    py = y + rng.normal(0, 0.5, y.shape)
    xb, yb = ref.to_cartesian(*ref.to_frenet(px, py, s_hint=s))
    assert np.max(np.hypot(xb - px, yb - py)) < 0.01


def test_circle_curvature_is_one_over_radius():
    r = 50.0
    ref = ReferenceLine.for_route(_circle_route(r))
    inner = slice(len(ref.s) // 10, -len(ref.s) // 10)
    np.testing.assert_allclose(ref.kappa[inner], 1.0 / r, rtol=2e-3)
    assert np.max(np.abs(ref.dkappa[inner])) < 1e-4
    # l of a point at the center of the circle is +R (left of a counter-clockwise circle).
    s, l = ref.to_frenet(0.0, 0.0, s_hint=100.0)
    assert float(l) == pytest.approx(r, abs=0.05)


def test_straight_line_heading_and_point_behind_start():
    ang = np.deg2rad(30.0)
    u = np.array([np.cos(ang), np.sin(ang)])
    route = Route(np.outer(np.linspace(0.0, 200.0, 11), u) + np.array([10.0, -5.0]))
    ref = ReferenceLine.for_route(route)
    np.testing.assert_allclose(ref.heading, ang, atol=1e-9)
    np.testing.assert_allclose(ref.kappa, 0.0, atol=1e-9)
    left = np.array([-u[1], u[0]])
    # 7 m behind the start and 2 m to the right
    p = np.array([10.0, -5.0]) - 7.0 * u - 2.0 * left
    s, l = ref.to_frenet(p[0], p[1])
    assert float(s) == pytest.approx(-7.0, abs=1e-6)
    assert float(l) == pytest.approx(-2.0, abs=1e-6)
    x, y = ref.to_cartesian(s, l)
    assert np.hypot(float(x) - p[0], float(y) - p[1]) < 1e-6
    # Beyond the end: extrapolated straight.
    q = np.array([10.0, -5.0]) + 215.0 * u + 1.0 * left
    s, l = ref.to_frenet(q[0], q[1])
    assert (float(s), float(l)) == pytest.approx((215.0, 1.0), abs=1e-6)


def test_s_is_route_arc_length():
    straight = Route(np.array([[0.0, 0.0], [50.0, 0.0], [300.0, 0.0]]))
    ref = ReferenceLine.for_route(straight)
    s, l = ref.to_frenet(100.0, 0.0)
    assert float(s) == pytest.approx(100.0, abs=1e-6) and float(l) == pytest.approx(0.0, abs=1e-6)
    curvy = _sine_route()
    ref = ReferenceLine.for_route(curvy)
    for s_route in (100.0, 250.0, 437.0):
        x = np.interp(s_route, curvy.s, curvy.centerline[:, 0])
        y = np.interp(s_route, curvy.s, curvy.centerline[:, 1])
        s, l = ref.to_frenet(x, y)
        assert float(s) == pytest.approx(s_route, abs=0.05)  # stop lines stay where they are
        assert abs(float(l)) < 0.2


def test_s_hint_keeps_the_right_branch_of_a_hairpin():
    """Out along y=0, a tight U-turn, back along y=6: a point 4 m left of the outbound leg is
    closer to the return leg; with the hint it projects onto the outbound leg."""
    out = np.column_stack([np.arange(0.0, 101.0, 5.0), np.zeros(21)])
    th = np.linspace(-np.pi / 2, np.pi / 2, 13)
    turn = np.column_stack([100 + 3 * np.cos(th), 3 + 3 * np.sin(th)])[1:-1]
    back = np.column_stack([np.arange(100.0, -1.0, -5.0), np.full(21, 6.0)])
    route = Route(np.vstack([out, turn, back]))
    ref = ReferenceLine.for_route(route)
    s, l = ref.to_frenet(50.0, 4.0)
    assert float(s) > 100.0  # nearest is the return leg
    s, l = ref.to_frenet(50.0, 4.0, s_hint=48.0)
    assert float(s) == pytest.approx(50.0, abs=0.05) and float(l) == pytest.approx(4.0, abs=0.05)
    win, s0, l0 = ref.around(50.0, 1.0, s_hint=45.0, behind_m=10.0, ahead_m=40.0)
    assert s0 == pytest.approx(50.0, abs=0.05) and l0 == pytest.approx(1.0, abs=0.05)
    assert win.s_start <= 40.0 + 0.5 and win.s_end >= 90.0 - 0.5 and win.s_end < 95.0


def test_window_view_and_extrapolation():
    ref = ReferenceLine.for_route(_sine_route())
    win = ref.window(300.0, behind_m=30.0, ahead_m=150.0)
    assert win.s_start == pytest.approx(270.0, abs=0.5) and win.s_end == pytest.approx(450.0, abs=0.5)
    inside = np.linspace(280, 440, 50)
    np.testing.assert_allclose(np.column_stack(win.to_cartesian(inside, 1.0)),
                               np.column_stack(ref.to_cartesian(inside, 1.0)), atol=1e-12)
    # Behind the window start the window continues straight along its first heading.
    x, y = win.to_cartesian(win.s_start - 10.0, 0.0)
    h = win.heading[0]
    assert float(x) == pytest.approx(win.x[0] - 10 * np.cos(h), abs=1e-9)
    assert float(y) == pytest.approx(win.y[0] - 10 * np.sin(h), abs=1e-9)


def test_frenet_path_conversion_on_circle():
    """A constant offset l on a CCW circle of radius R is a circle of radius R - l."""
    r = 50.0
    ref = ReferenceLine.for_route(_circle_route(r))
    s = np.linspace(50, 150, 101)
    for l in (-2.0, 1.5):
        x, y, yaw, kappa = ref.frenet_to_cartesian_path(s, np.full_like(s, l), np.zeros_like(s), np.zeros_like(s))
        np.testing.assert_allclose(np.hypot(x, y), r - l, atol=2e-3)
        np.testing.assert_allclose(kappa, 1.0 / (r - l), rtol=3e-3)
        np.testing.assert_allclose(np.cos(yaw - (np.arctan2(y, x) + np.pi / 2)), 1.0, atol=1e-5)


def test_frenet_path_conversion_matches_finite_differences():
    ref = ReferenceLine.for_route(_sine_route())
    s = np.linspace(100.0, 180.0, 8001)
    l = 1.5 * np.sin(s / 9.0)
    dl = 1.5 / 9.0 * np.cos(s / 9.0)
    ddl = -1.5 / 81.0 * np.sin(s / 9.0)
    x, y, yaw, kappa = ref.frenet_to_cartesian_path(s, l, dl, ddl)
    dx, dy = np.gradient(x), np.gradient(y)
    yaw_fd = np.arctan2(dy, dx)
    ddx, ddy = np.gradient(dx), np.gradient(dy)
    kappa_fd = (dx * ddy - dy * ddx) / (dx * dx + dy * dy) ** 1.5
    inner = slice(10, -10)
    assert np.max(np.abs(np.angle(np.exp(1j * (yaw - yaw_fd)))[inner])) < 1e-4
    assert np.max(np.abs(kappa - kappa_fd)[inner]) < 2e-3 * np.max(np.abs(kappa)) + 1e-5
    # Inverse: the Cartesian state at a point maps back to (s, l, l', l'').
    i = 4321
    s0, l0, dl0, ddl0 = ref.frenet_state(x[i], y[i], yaw[i], kappa[i], s_hint=s[i])
    assert (s0, l0, dl0, ddl0) == pytest.approx((s[i], l[i], dl[i], ddl[i]), abs=1e-6)


def test_state_formulas_are_inverse():
    rng = np.random.default_rng(7)
    th, kr, dkr = rng.uniform(-3, 3, 100), rng.uniform(-0.05, 0.05, 100), rng.uniform(-0.01, 0.01, 100)
    l, dl, ddl = rng.uniform(-3, 3, 100), rng.uniform(-0.5, 0.5, 100), rng.uniform(-0.05, 0.05, 100)
    theta, kappa = frenet_to_cartesian_state(th, kr, dkr, l, dl, ddl)
    dl2, ddl2 = cartesian_to_frenet_state(th, kr, dkr, l, theta, kappa)
    np.testing.assert_allclose(dl2, dl, atol=1e-12)
    np.testing.assert_allclose(ddl2, ddl, atol=1e-12)


def test_degenerate_routes():
    short = ReferenceLine.for_route(Route(np.array([[0.0, 0.0], [0.1, 0.0]])))
    assert (float(short.to_frenet(0.5, 1.0)[0]), float(short.to_frenet(0.5, 1.0)[1])) == pytest.approx((0.5, 1.0))
    dup = ReferenceLine.for_route(Route(np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 0.0]])))
    assert dup.s_end == pytest.approx(5.0)
    from planner.errors import UserError
    with pytest.raises(UserError, match="zero length"):
        ReferenceLine.for_route(Route(np.array([[1.0, 1.0], [1.0, 1.0]])))
