"""The planning cycle's fused kernels against their numpy references, bit for bit:

- `planner.kernels.path_stations` (`PathGeom.interp`: unwrap, six interpolations, extrapolation
  past the ends, yaw wrap in one call), including the cases it hands back to numpy (a heading
  step of pi or more, positions beyond the path's ends, an empty path);
- `planner.kernels.st_path_geom.anchored_arc_length` (`PathGeom.from_arrays`: the arc length
  from the ego's foot point);
- `planner.kernels.spline_eval.evaluate_with_curvature` (`ReferenceLine.evaluate` in one call);

plus hand-computed values for each, and `PathGeom` / `ReferenceLine` built with the kernels on
and off.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import same_bits

from planner import kernels
from planner.kernels import path_stations, st_path_geom
from planner.reference_line import ReferenceLine
from planner.route import Route
from planner.st_graph import PathGeom


@pytest.fixture
def kernels_on():
    previous = kernels.set_enabled(True)
    yield
    kernels.set_enabled(previous)


def _both(fn, *args):
    """``fn(*args)`` with the kernels on, then off."""
    previous = kernels.set_enabled(True)
    try:
        on = fn(*args)
        kernels.set_enabled(False)
        off = fn(*args)
    finally:
        kernels.set_enabled(previous)
    return on, off


def _random_path(rng: np.random.Generator, m: int, wrap: bool):
    """A wiggly path of m vertices: arc length from some ego position, route s, l, x, y, kappa and
    a heading wrapped to [-pi, pi) (``wrap``: turning through +-pi, so unwrapping has work)."""
    step = rng.uniform(0.5, 1.5, m)
    gd = np.cumsum(step) - rng.uniform(0.0, 10.0)
    yaw = np.cumsum(rng.normal(0.0, 0.05, m)) + (np.linspace(0.0, 2.5 * np.pi, m) if wrap else rng.uniform(-1, 1))
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    x = np.cumsum(step * np.cos(yaw))
    y = np.cumsum(step * np.sin(yaw))
    s = 100.0 + gd
    l = rng.normal(0.0, 0.5, m)
    kappa = rng.normal(0.0, 0.02, m)
    return gd, s, l, x, y, kappa, yaw


# ---- path_stations --------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("wrap", [False, True])
def test_path_stations_compiled_equals_reference(kernels_on, seed, wrap):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(2, 300))
    gd, s, l, x, y, kappa, yaw = _random_path(rng, m, wrap)
    cases = [
        np.sort(rng.uniform(0.0, gd[-1] * 0.9, 81)),  # inside (the usual trajectory)
        np.sort(rng.uniform(gd[0] - 20.0, gd[-1] + 30.0, 81)),  # past both ends
        np.concatenate([rng.uniform(gd[0], gd[-1], 40), [np.nan, np.inf, -np.inf, gd[0], gd[-1]]]),
        np.array([]),
        gd.copy(),  # exactly on the vertices
    ]
    for d in cases:
        got = path_stations.path_stations(d, gd, s, l, x, y, kappa, yaw)
        ref = path_stations.path_stations_reference(d, gd, s, l, x, y, kappa, yaw)
        assert same_bits(got, ref)


def test_path_stations_matches_the_steps_it_replaced(kernels_on):
    """The numpy code `PathGeom.interp` ran before (unwrap_yaw, stack, stations, wrap), written out."""
    rng = np.random.default_rng(7)
    for wrap in (False, True):
        gd, s, l, x, y, kappa, yaw = _random_path(rng, 150, wrap)
        d = np.sort(rng.uniform(gd[0] - 5.0, gd[-1] + 5.0, 81))
        yaw_u = st_path_geom.unwrap_yaw(yaw)
        ends = yaw_u[[0, 0, -1, -1]]
        ends[0::2] = np.cos(ends[0::2])
        ends[1::2] = np.sin(ends[1::2])
        before = st_path_geom.stations(d, gd, np.stack([s, l, x, y, kappa, yaw_u]), ends)
        before[5] = (before[5] + np.pi) % (2 * np.pi) - np.pi
        assert same_bits(path_stations.path_stations(d, gd, s, l, x, y, kappa, yaw), before)


def test_path_stations_hand_values(kernels_on):
    # a straight path along x (route s = 10 + d), heading turning from 3.0 rad through pi to -3.0
    gd = np.array([0.0, 1.0, 2.0])
    s, l = 10.0 + gd, np.array([0.0, 0.5, 1.0])
    x, y, kappa = gd.copy(), np.zeros(3), np.array([0.0, 0.1, 0.2])
    yaw = np.array([3.0, -3.0, -3.0])  # unwrapped: 3.0, 2 pi - 3.0, 2 pi - 3.0
    for on in (True, False):
        kernels.set_enabled(on)
        out = path_stations.path_stations(np.array([0.5, 1.5]), gd, s, l, x, y, kappa, yaw)
        assert out[0] == pytest.approx([10.5, 11.5], abs=1e-12)
        assert out[1] == pytest.approx([0.25, 0.75], abs=1e-12)
        assert out[4] == pytest.approx([0.05, 0.15], abs=1e-12)
        # halfway between 3.0 and 2 pi - 3.0 is pi: wrapped to -pi; then 2 pi - 3.0 wrapped is -3.0
        assert out[5] == pytest.approx([-np.pi, -3.0], abs=1e-12)
        # 2 m past the end: along the last heading (-3.0 rad), s grows by the distance
        past = path_stations.path_stations(np.array([4.0]), gd, s, l, x, y, kappa, yaw)
        assert past[0, 0] == pytest.approx(14.0, abs=1e-12)
        assert past[2, 0] == pytest.approx(2.0 + 2.0 * np.cos(-3.0), abs=1e-12)
        assert past[3, 0] == pytest.approx(2.0 * np.sin(-3.0), abs=1e-12)
    kernels.set_enabled(True)


def test_path_stations_empty_path_raises_as_numpy(kernels_on):
    e = np.array([])
    for on in (True, False):
        kernels.set_enabled(on)
        with pytest.raises((ValueError, IndexError)):
            path_stations.path_stations(np.array([1.0]), e, e, e, e, e, e, e)
    kernels.set_enabled(True)


def test_pathgeom_interp_kernels_on_off():
    rng = np.random.default_rng(3)
    for wrap in (False, True):
        gd, s, l, x, y, kappa, yaw = _random_path(rng, 120, wrap)
        ego = (float(x[10]) + 0.2, float(y[10]) - 0.1)
        on, off = _both(lambda: PathGeom.from_arrays(s, l, x, y, yaw, kappa, ego).interp(np.linspace(-2, 200, 81)))
        assert same_bits(on, off)


# ---- anchored_arc_length ----------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(10))
def test_anchored_arc_length_compiled_equals_reference(kernels_on, seed):
    rng = np.random.default_rng(100 + seed)
    m = int(rng.integers(2, 250))
    _, _, _, x, y, _, _ = _random_path(rng, m, seed % 2 == 1)
    for q in [(x[m // 2] + 0.3, y[m // 2] - 0.4), (x[0] - 10.0, y[0]), (x[-1] + 7.0, y[-1] + 1.0),
              (np.nan, 0.0), (np.inf, 1.0)]:
        got = st_path_geom.anchored_arc_length(x, y, *q)
        assert same_bits(got, st_path_geom.anchored_arc_length_reference(x, y, *q))
    xn = x.copy()
    xn[m // 3] = np.nan  # a NaN vertex: NaN segments lose, as numpy's argmin has them win first
    q = (x[m // 2], y[m // 2])
    assert same_bits(st_path_geom.anchored_arc_length(xn, y, *q), st_path_geom.anchored_arc_length_reference(xn, y, *q))


def test_anchored_arc_length_hand_value(kernels_on):
    x, y = np.array([0.0, 3.0, 6.0]), np.array([0.0, 4.0, 8.0])  # segments of 5 m
    for on in (True, False):
        kernels.set_enabled(on)
        assert st_path_geom.anchored_arc_length(x, y, 3.0, 4.0).tolist() == [-5.0, 0.0, 5.0]
        # a point left of the first segment, 1 m along it (and 2 m off): foot at arc length 1
        ux, uy = 0.6, 0.8
        d = st_path_geom.anchored_arc_length(x, y, ux - 2 * uy, uy + 2 * ux)
        assert d == pytest.approx([-1.0, 4.0, 9.0], abs=1e-12)
    kernels.set_enabled(True)


def test_anchored_arc_length_needs_two_vertices(kernels_on):
    with pytest.raises((ValueError, IndexError)):  # numpy's error, as `project_reference` raises it
        st_path_geom.anchored_arc_length(np.array([1.0]), np.array([2.0]), 0.0, 0.0)


def test_pathgeom_from_arrays_d_is_the_ego_anchored_arc_length():
    rng = np.random.default_rng(5)
    gd, s, l, x, y, kappa, yaw = _random_path(rng, 80, False)
    ego = (float(x[20]), float(y[20]))
    on, off = _both(lambda: PathGeom.from_arrays(s, l, x, y, yaw, kappa, ego).d)
    assert same_bits(on, off)
    assert on[20] == pytest.approx(0.0, abs=1e-9)  # the ego on a vertex: d = 0 there


# ---- ReferenceLine.evaluate ---------------------------------------------------------------------
def _line() -> ReferenceLine:
    t = np.linspace(0.0, 400.0, 401)
    return ReferenceLine.for_route(Route(np.column_stack([t, 8.0 * np.sin(2 * np.pi * t / 150.0)])))


def test_reference_evaluate_kernels_on_off():
    full = _line()
    win = full.window(200.0, 30.0, 80.0)
    rng = np.random.default_rng(11)
    for line in (full, win):
        for s in (np.sort(rng.uniform(line.s_start - 20.0, line.s_end + 20.0, 137)),
                  np.array([np.nan, np.inf, -np.inf, line.s_start, line.s_end]), np.array([]), 123.4):
            on, off = _both(line.evaluate, s)
            assert same_bits(on, off)


def test_reference_evaluate_hand_values(kernels_on):
    straight = ReferenceLine.for_route(Route(np.array([[0.0, 0.0], [100.0, 0.0]])))
    for on in (True, False):
        kernels.set_enabled(on)
        x, y, heading, kappa, dkappa = straight.evaluate(np.array([10.0, 50.0, 120.0]))  # 120: straight on
        assert x == pytest.approx([10.0, 50.0, 120.0], abs=1e-6)  # (the resampled spline's stations)
        assert np.abs(y).max() < 1e-9 and np.abs(heading).max() < 1e-9
        assert np.abs(kappa).max() < 1e-9 and np.abs(dkappa).max() < 1e-9
    kernels.set_enabled(True)
    # a circle of radius 50: curvature 1/50 inside
    th = np.linspace(0.0, np.pi, 400)
    circle = ReferenceLine.for_route(Route(np.column_stack([50.0 * np.cos(th), 50.0 * np.sin(th)])))
    _, _, _, kappa, _ = circle.evaluate(np.array([40.0, 80.0, 120.0]))
    assert kappa == pytest.approx([0.02] * 3, rel=2e-3)


# ---- ev_targets.a_opt_pair -----------------------------------------------------------------------
def test_a_opt_pair_equals_the_two_calls():
    from planner.kernels import ev_targets
    from planner.vehicle import load_vehicle

    veh = load_vehicle()
    rng = np.random.default_rng(21)
    for v, g in [(np.array([0.0]), np.array([0.0])), (np.array([12.3]), np.array([0.04])),
                 (rng.uniform(0, 35, 50), rng.uniform(-0.08, 0.08, 50)), (np.array([np.nan]), np.array([0.0])),
                 (np.array([]), np.array([]))]:
        for on in (True, False):
            previous = kernels.set_enabled(on)
            try:
                pair = ev_targets.a_opt_pair(v, veh, g)
                two = (ev_targets.a_acc_opt(v, veh, g), ev_targets.a_dec_opt(v, veh, g))
            finally:
                kernels.set_enabled(previous)
            assert same_bits(pair, two)
    on, off = _both(ev_targets.a_opt_pair, rng.uniform(0, 35, 40), veh, rng.uniform(-0.08, 0.08, 40))
    assert same_bits(on, off)


# ---- the speed QP's DP profile, computed once per cycle --------------------------------------------
@pytest.mark.parametrize("name", ["ehmpp", "baseline"])
def test_speed_qp_build_with_the_pipelines_profile_equals_its_own(monkeypatch, name):
    """Every QP build of a cycle (each rung of the ladder) gets the pipeline's DP profile; the
    setup must be the one `build_speed_qp` makes from the DP result itself."""
    import dataclasses

    import planner.pipeline as pipeline
    from planner.speed_qp import build_speed_qp
    from planner.types import EgoState, Obstacle, PlanningRequest, Signal
    from planner.vehicle import load_vehicle

    calls = []

    def checked(graph, dp, *args, profile=None, **kw):
        assert profile is not None
        mine = build_speed_qp(graph, dp, *args, profile=profile, **kw)
        own = build_speed_qp(graph, dp, *args, **kw)
        for f in dataclasses.fields(mine.problem):
            assert same_bits(getattr(mine.problem, f.name), getattr(own.problem, f.name)), f.name
        assert same_bits((mine.s_dp, mine.v_dp, mine.v_limit), (own.s_dp, own.v_dp, own.v_limit))
        assert mine.notes == own.notes and mine.stop_bounds == own.stop_bounds
        calls.append(1)
        return mine

    monkeypatch.setattr(pipeline, "build_speed_qp", checked)
    route = Route(centerline=np.column_stack([np.linspace(0, 1500, 151), np.zeros(151)]),
                  speed_limit_mps=np.array([15.0]))
    p = pipeline.make_planner(name, load_vehicle())
    lead = [Obstacle("lead", "vehicle", 45.0, 0.0, 0.0, 6.0, 4.5, 1.8)]
    red = [Signal("s1", 80.0, "red")]
    for obstacles, signals, v in (([], [], 10.0), (lead, [], 12.0), ([], red, 14.0)):
        tr = p.plan(PlanningRequest(EgoState(0.0, 0.0, 0.0, v, 0.0), route, obstacles, signals, 0.0, 0.0))
        assert np.all(np.isfinite(tr.v))
    assert len(calls) >= 3
