"""The ST graph's limit / target-profile kernel (`planner.kernels.st_target`) and the one-call
speed DP solve (`planner.kernels.speed_dp_solve`): compiled == numpy reference bit for bit on
random inputs (NaN / inf limits and caps, every cruise policy, empty paths, top exits, no
reachable row), hand-computed values, and the planner's callers giving the same graph / profile
with kernels on and off."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner import kernels
from planner.config import baseline_config, ehmpp_config, with_cruise
from planner.kernels import speed_dp_solve, st_target
from planner.route import Route
from planner.speed_dp import _grid_index, build_dp_problem, profile_cost, solve_speed_dp
from planner.speed_targets import V_TAB, dist_tables, profile_grade_key, target_profile, v_opt_table
from planner.st_graph import PathGeom, StGraph, StRegion, build_st_graph, curvature_speed_limit
from planner.phases import select_phase
from planner.types import EgoState
from planner.vehicle import load_vehicle


def _same(a, b) -> bool:
    """Bitwise equality of nested results (arrays compared with NaN == NaN, dtype and shape too)."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


class _KernelsOff:
    def __enter__(self):
        self.prev = kernels.set_enabled(False)

    def __exit__(self, *exc):
        kernels.set_enabled(self.prev)


def test_searchsorted_right_equals_numpy():
    from planner.kernels.searchsorted import searchsorted_right

    xp = np.array([0.0, 1.0, 1.0, 5.0, 9.5])
    for x in (-1.0, 0.0, 0.5, 1.0, 4.9, 5.0, 9.5, 11.0, np.inf, -np.inf, np.nan):
        assert searchsorted_right(xp, x) == np.searchsorted(xp, x, side="right"), x
    assert searchsorted_right(np.empty(0), 1.0) == 0


@pytest.mark.parametrize("seed", range(10))
def test_interp_many_equals_np_interp(seed):
    """Sorted, reversed, jumping and constant queries; NaN / inf queries; knots with repeats and
    NaN values; queries on knots and outside them."""
    from planner.kernels.interp_many import interp_many

    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 40))
    xp = np.sort(rng.uniform(-5, 5, m))
    if m > 3:
        xp[2] = xp[1]  # a repeated knot
    fp = rng.uniform(-3, 3, m)
    if seed % 3 == 0:
        fp[rng.uniform(size=m) < 0.2] = np.nan
    n = int(rng.integers(0, 80))
    x = {0: np.sort(rng.uniform(-7, 7, n)), 1: np.sort(rng.uniform(-7, 7, n))[::-1].copy(),
         2: rng.uniform(-7, 7, n), 3: np.full(n, float(xp[m // 2]))}[seed % 4]
    if n > 4:
        x[1], x[3], x[4] = np.nan, np.inf, -np.inf
        x[0] = xp[-1]
    out = np.empty(n)
    interp_many(x, xp, fp, out)
    assert _same(out, np.interp(x, xp, fp))


def test_interp_between_hand_value():
    from planner.kernels.interp_at import interp_between

    assert interp_between(1.5, 1.0, 3.0, 10.0, 20.0) == 12.5


# ---- st_target ---------------------------------------------------------------------------

def test_envelope_hand_computed_baseline():
    """b = 1: D = v^2 / 2 = [50, 50, 0] at d = [0, 10, 30]; D + d = [50, 60, 30]; its reverse
    running minimum is 30 everywhere, so U = [30, 20, 0] and env = sqrt(2 U)."""
    d, vt = np.array([0.0, 10.0, 30.0]), np.array([10.0, 10.0, 0.0])
    want = np.array([np.sqrt(60.0), np.sqrt(40.0), 0.0])
    for on in (True, False):
        prev = kernels.set_enabled(on)
        try:
            got = st_target.envelope(d, vt, V_TAB, V_TAB, False, 1.0)
        finally:
            kernels.set_enabled(prev)
        assert np.array_equal(got, want)


@pytest.mark.parametrize("energy", [True, False])
@pytest.mark.parametrize("seed", range(12))
def test_envelope_compiled_equals_reference(energy, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 60))
    d = np.sort(rng.uniform(-10, 300, n))
    vt = rng.uniform(0, 30, n)
    vt[rng.uniform(size=n) < 0.1] = np.nan
    vt[rng.uniform(size=n) < 0.05] = np.inf
    vt[rng.uniform(size=n) < 0.05] = 0.0
    d1t = dist_tables(load_vehicle(), int(rng.integers(-10, 10)))[0]
    ref = st_target.envelope_reference(d, vt, d1t, V_TAB, energy, 1.3)
    assert _same(st_target.envelope(d, vt, d1t, V_TAB, energy, 1.3), ref)


def test_profile_grade_key_is_np_mean_key():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 9, 33, 130, 301):
        g = rng.uniform(-0.08, 0.08, n)
        want = int(round(float(np.mean(g[: max(n // 4, 1)])) / 0.005))
        assert profile_grade_key(g) == want


def _limit_target_numpy(s, kappa, d, route, caps, veh, cfg):
    """The reference: Route.speed_limit_at, the curvature limit, the caps, target_profile."""
    lv = np.minimum(route.speed_limit_at(s), curvature_speed_limit(kappa, cfg.safety.a_lat_max_mps2))
    if caps is not None:
        lv = np.minimum(lv, caps)
    lg = route.grade_at(s)
    with _KernelsOff():
        vt = target_profile(d, lv, lg, veh, cfg)
    return lv, vt


_POLICIES = ["v_opt", "limit", "0.9 limit", "45", "130"]


@pytest.mark.parametrize("policy", _POLICIES)
@pytest.mark.parametrize("make_cfg", [ehmpp_config, baseline_config])
@pytest.mark.parametrize("seed", range(6))
def test_limit_and_target_compiled_equals_numpy(policy, make_cfg, seed):
    rng = np.random.default_rng(seed)
    veh = load_vehicle()
    cfg = with_cruise(make_cfg(), policy)
    if seed % 3 == 1:
        cfg = dataclasses.replace(cfg, strategy=dataclasses.replace(cfg.strategy, v_target_floor_frac=0.8,
                                                                    climb_at_flat_v_opt=False))
    n = int(rng.integers(1, 200))
    s = np.sort(rng.uniform(0, 900, n)) + rng.uniform(-20, 5)  # may start before the route
    d = s - s[0] - rng.uniform(0, 10)
    kappa = rng.normal(0, 0.02, n)
    nl = int(rng.integers(1, 6))
    lim_s = np.sort(np.concatenate([[0.0], rng.uniform(0, 900, nl - 1)]))
    lim_v = rng.uniform(5, 30, nl)
    if seed == 2:
        s[n // 2] = lim_s[-1]  # exactly on a limit change (searchsorted side="right")
    route = Route(np.array([[0.0, 0.0], [1000.0, 0.0]]), speed_limit_s=lim_s, speed_limit_mps=lim_v,
                  grade_s=np.linspace(0, 1000, 7), grade=rng.uniform(-0.06, 0.06, 7))
    caps = None
    if seed % 2:
        caps = np.full(n, np.inf)
        caps[rng.uniform(size=n) < 0.3] = rng.uniform(0, 10)
        caps[rng.uniform(size=n) < 0.05] = np.nan
    ref = _limit_target_numpy(s, kappa, d, route, caps, veh, cfg)
    lg = route.grade_at(s)
    energy = bool(cfg.strategy.energy_aware)
    pol = st_target.POLICY_CODES[{"v_opt": "v_opt", "limit": "limit", "0.9 limit": "fraction"}.get(policy, "speed")]
    from planner.cruise import parse_cruise

    p = parse_cruise(cfg.strategy.cruise)
    assert st_target.POLICY_CODES[p.kind] == pol
    got = st_target.limit_and_target(s, curvature_speed_limit(kappa, cfg.safety.a_lat_max_mps2), lim_s, lim_v,
                                     caps, d, lg, *v_opt_table(veh), pol, p.value,
                                     bool(cfg.strategy.climb_at_flat_v_opt),
                                     min(cfg.strategy.v_target_floor_frac, 1.0),
                                     dist_tables(veh, profile_grade_key(lg))[0] if energy else V_TAB, V_TAB, energy,
                                     cfg.phase.trigger_decel_mps2)
    assert _same(got, ref)


def _geom_route(curvy: bool):
    th = np.linspace(0, 1.2 if curvy else 0.0, 200)
    r = 150.0
    x = r * np.sin(th) if curvy else np.linspace(0, 300, 200)
    y = r * (1 - np.cos(th)) if curvy else np.zeros(200)
    route = Route(np.column_stack([x, y]), speed_limit_s=np.array([0.0, 80.0, 160.0]),
                  speed_limit_mps=np.array([15.0, 8.0, 20.0]), grade_s=np.array([0.0, 300.0]),
                  grade=np.array([0.03, -0.04]))
    s = route.s
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    kappa = np.gradient(yaw) / np.gradient(s)
    geom = PathGeom.from_arrays(s, np.zeros(200), x, y, yaw, kappa, (float(x[10]), float(y[10])))
    return geom, route


@pytest.mark.parametrize("make_cfg", [ehmpp_config, baseline_config])
@pytest.mark.parametrize("curvy", [False, True])
@pytest.mark.parametrize("with_caps", [False, True])
def test_build_st_graph_limits_kernels_on_equals_off(make_cfg, curvy, with_caps):
    cfg, veh = make_cfg(), load_vehicle()
    geom, route = _geom_route(curvy)
    caps = None
    if with_caps:
        caps = np.full(len(geom.d), np.inf)
        caps[40:60] = 4.0
    ego = EgoState(float(geom.x[10]), float(geom.y[10]), float(geom.yaw[10]), 9.0, 0.0)
    on = build_st_graph(geom, route, ego, float(geom.s[10]), [], [], veh, cfg, None, caps)
    with _KernelsOff():
        off = build_st_graph(geom, route, ego, float(geom.s[10]), [], [], veh, cfg, None, caps)
    for name in ("limit_d", "limit_v", "grade_d", "target_v"):
        assert _same(getattr(on, name), getattr(off, name)), name
    assert (on.cap_v is None) == (off.cap_v is None) == (not with_caps)
    # the limit drops to 8 m/s at s = 80: the target is at most that there, and below it ahead
    k = int(np.searchsorted(geom.s, 100.0))
    assert on.limit_v[k] <= 8.0 and on.target_v[k] <= 8.0
    assert np.all(on.target_v <= on.limit_v)


def test_a_changed_limit_table_changes_the_target():
    """No state carried between calls: a lower route limit gives a lower profile."""
    cfg, veh = ehmpp_config(), load_vehicle()
    geom, route = _geom_route(False)
    ego = EgoState(float(geom.x[10]), float(geom.y[10]), 0.0, 9.0, 0.0)
    a = build_st_graph(geom, route, ego, float(geom.s[10]), [], [], veh, cfg)
    slow = dataclasses.replace(route, speed_limit_mps=np.array([15.0, 5.0, 20.0]))
    b = build_st_graph(geom, slow, ego, float(geom.s[10]), [], [], veh, cfg)
    k = int(np.searchsorted(geom.s, 100.0))
    assert b.limit_v[k] == 5.0 and a.limit_v[k] == 8.0 and b.target_v[k] < a.target_v[k]


# ---- speed_dp_solve ------------------------------------------------------------------------

def _random_problem(seed: int):
    rng = np.random.default_rng(seed)
    R, V, K = int(rng.integers(2, 30)), int(rng.integers(2, 14)), int(rng.integers(1, 8))
    ds, dt = float(rng.uniform(0.5, 2.5)), float(rng.choice([0.5, 1.0]))
    da = np.arange(-int(rng.integers(1, 4)), int(rng.integers(1, 3)) + 1)
    node = rng.uniform(0, 50, (K + 1, R, V))
    node[rng.uniform(size=node.shape) < 0.1] = np.inf
    node[rng.uniform(size=node.shape) < 0.01] = np.nan
    zone = rng.uniform(size=(K + 1, R, V)) < 0.3
    A = len(da)
    acc = [rng.uniform(0, 5, (A, V)), rng.uniform(0, 5, (A, V)), rng.uniform(0, 5, R), rng.uniform(0, 5, R)]
    top = rng.uniform(0, 20, V)
    if seed % 4 == 0:
        top[:] = np.inf  # no top exit is ever cheaper
    v0 = float(rng.uniform(0, V * ds / dt))
    a_min, a_max = -float(rng.uniform(0.5, 4)), float(rng.uniform(0.5, 3))
    w_jerk = float(rng.choice([0.0, 0.7]))
    gi = _grid_index(R, V, tuple(da.tolist()))
    return (v0, float(rng.uniform(-1, 1)), dt, ds, a_min, a_max, w_jerk, R, V, K, da, zone, node, *acc, top,
            gi["idx"], gi["top_flat"], gi["top_v"])


@pytest.mark.parametrize("seed", range(40))
def test_solve_compiled_equals_reference(seed):
    args = _random_problem(seed)
    ref = speed_dp_solve.solve_reference(*args)
    got = speed_dp_solve.solve(*args)
    assert ref[0] == got[0] or (np.isnan(ref[0]) and np.isnan(got[0]))
    assert ref[1] == got[1]
    assert _same(ref[2], got[2]) and _same(ref[3], got[3])


def _tiny_problem():
    """R = 6 rows, V = 4 speeds, ds = dt = 1, two columns, steps -1..1, all costs zero except
    every node but (row 2, speed 2) at column 1 and (row 4, speed 2) at column 2."""
    from planner.speed_dp import SpeedDpProblem

    R, V, K = 6, 4, 2
    node = np.full((K + 1, R, V), 100.0)
    node[1, 2, 2] = 0.0
    node[2, 4, 2] = 0.0
    z = np.zeros((K + 1, R, V), bool)
    da = np.array([-1, 0, 1])
    return SpeedDpProblem(1.0, 1.0, K, R, V, da, 2.0, 0.5, -1.0, 1.0, node, z, np.zeros((3, V)), np.zeros((3, V)),
                          np.zeros(R), np.zeros(R), 0.0, np.full(V, 1e9))


@pytest.mark.parametrize("on", [True, False])
def test_solve_hand_computed(on):
    prev = kernels.set_enabled(on)
    try:
        r = solve_speed_dp(_tiny_problem())
    finally:
        kernels.set_enabled(prev)
    assert r.rows == [2, 4] and r.cost == 0.0 and r.feasible
    assert np.array_equal(r.t, [0.0, 1.0, 2.0]) and np.array_equal(r.s, [0.0, 2.0, 4.0])
    assert np.array_equal(r.v, [2.0, 2.0, 2.0]) and np.array_equal(r.a, [0.5, 0.0, 0.0])
    assert profile_cost(_tiny_problem(), r.rows) == r.cost


def test_solve_top_exit_continues_at_constant_speed():
    """Top cost zero and every node but (row 5, speed 5) expensive: the cheapest end leaves the
    top at column 1 (row 5 at speed 5 leaves a 6-row grid), then constant speed."""
    from planner.speed_dp import SpeedDpProblem

    R, V, K = 6, 7, 4
    node = np.full((K + 1, R, V), 50.0)
    node[1, 5, 5] = 0.0
    da = np.array([-1, 0, 1])
    p = SpeedDpProblem(1.0, 1.0, K, R, V, da, 5.0, 0.0, -1.0, 1.0, node, np.zeros((K + 1, R, V), bool),
                       np.zeros((3, V)), np.zeros((3, V)), np.zeros(R), np.zeros(R), 0.0, np.zeros(V))
    for on in (True, False):
        prev = kernels.set_enabled(on)
        try:
            r = solve_speed_dp(p)
        finally:
            kernels.set_enabled(prev)
        assert r.rows == [5] and r.cost == 0.0
        assert np.array_equal(r.s, [0.0, 5.0, 10.0, 15.0, 20.0]) and np.array_equal(r.v, [5.0] * 5)
        assert np.array_equal(r.a, [0.0] * 5)


@pytest.mark.parametrize("make_cfg", [ehmpp_config, baseline_config])
@pytest.mark.parametrize("v0", [0.0, 7.0, 16.0])
def test_solve_speed_dp_on_equals_off_on_built_problems(make_cfg, v0):
    cfg, veh = make_cfg(), load_vehicle()
    t = np.arange(cfg.n_knots) * cfg.dt_s
    regions = [StRegion("stop:1", "stop_line", "stop_line", np.full(len(t), 60.0), np.full(len(t), 65.0), 0.0,
                        "stop"),
               StRegion("lead", "obstacle", "along", 30.0 + 5.0 * t, 35.0 + 5.0 * t, 5.0, "follow")]
    for regs in (regions, []):
        g = StGraph(t, regs, np.array([0.0, 200.0, 500.0]), np.array([15.0, 12.0, 15.0]),
                    np.array([0.0, 0.02, -0.01]), 300.0)
        p = build_dp_problem(g, select_phase(v0, g, veh, cfg), v0, 0.3, veh, cfg)
        on = solve_speed_dp(p)
        with _KernelsOff():
            off = solve_speed_dp(p)
        assert on.rows == off.rows and on.cost == off.cost and on.feasible == off.feasible
        for name in ("t", "s", "v", "a"):
            assert _same(getattr(on, name), getattr(off, name)), name
        if regs:
            assert on.s[-1] <= 60.0  # stays behind the stop line's region
