"""Compiled kernels (planner/kernels/) against their numpy references: bit-identical results on
random inputs and on the inputs the planners pass them on frames of the sample logs; and the
whole planner giving the same trajectories with the kernels on and off."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planner import kernels
from planner.kernels import (path_dp_levels, polyline_projection, speed_dp_build, speed_dp_forward, speed_dp_solve,
                             st_target)
from planner.pipeline import make_planner
from planner.types import EgoState, PlanningRequest
from planner.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]

# name -> (module, reference function name, compiled function name)
KERNELS = {
    "speed_dp_forward": (speed_dp_forward, "forward_reference", "forward_compiled"),
    "speed_dp_build": (speed_dp_build, "problem_tables_reference", "_problem_tables_compiled"),
    "polyline_projection": (polyline_projection, "project_reference", "_project_compiled"),
    "speed_dp_solve": (speed_dp_solve, "solve_reference", "_solve_compiled"),
    "st_target": (st_target, "envelope_reference", "_envelope_compiled"),
}


def _same(a, b) -> bool:
    """Bitwise equality of nested results (arrays compared with NaN == NaN)."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


def _frames(n: int = 40) -> list[list[PlanningRequest]]:
    """Requests at ``n`` logged ego states spread over the urban sample log (signals, leads,
    parked cars), with the ego's s from the route projection as the replay engine passes it."""
    from replay.logs import read_drive
    from replay.sim.results import project_path

    drive = read_drive(ROOT / "sample_logs" / "urban_udds.mcap")
    ego = drive.ego
    t = ego["t"].to_numpy()
    x, y, yaw, v = (ego[c].to_numpy() for c in ("x", "y", "yaw", "v"))
    a = np.nan_to_num(ego["a"].to_numpy())
    s_hint, _ = project_path(drive.route, x, y)
    return [[PlanningRequest(EgoState(float(x[i]), float(y[i]), float(yaw[i]), float(v[i]), float(a[i])), drive.route,
                             drive.obstacles_at(float(t[i])), drive.signals_at(float(t[i])), float(t[i]),
                             float(s_hint[i]))
             for i in np.linspace(0, len(t) - 1, n).astype(int)]]


def _run(frames, name: str) -> list:
    veh = load_vehicle()
    out = []
    for reqs in frames:
        planner = make_planner(name, veh)
        out.extend(planner.plan(r) for r in reqs)
    return out


@pytest.fixture(scope="module")
def frames():
    return _frames()


@pytest.fixture(scope="module")
def recorded(frames):
    """The arguments each kernel's reference is called with by both planners (kernels off)."""
    calls: dict[str, list[tuple]] = {k: [] for k in KERNELS}
    saved = {}
    for key, (mod, ref_name, _) in KERNELS.items():
        fn = getattr(mod, ref_name)
        saved[key] = fn

        def rec(*args, _fn=fn, _key=key):
            calls[_key].append(tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args))
            return _fn(*args)
        setattr(mod, ref_name, rec)
    prev = kernels.set_enabled(False)
    try:
        for name in ("ehmpp", "baseline"):
            _run(frames, name)
    finally:
        kernels.set_enabled(prev)
        for key, (mod, ref_name, _) in KERNELS.items():
            setattr(mod, ref_name, saved[key])
    return calls


@pytest.mark.parametrize("key", sorted(KERNELS))
def test_kernel_equals_reference_on_recorded_inputs(recorded, key):
    mod, ref_name, jit_name = KERNELS[key]
    calls = recorded[key]
    assert len(calls) >= 40, "the planners should call every kernel on these frames"
    ref, jit = getattr(mod, ref_name), getattr(mod, jit_name)
    for args in calls:
        assert _same(ref(*args), jit(*args))


def _random_dp(seed: int, w_jerk: float):
    rng = np.random.default_rng(seed)
    R, V, K = int(rng.integers(5, 40)), int(rng.integers(3, 15)), int(rng.integers(2, 9))
    da = np.arange(-int(rng.integers(1, 4)), int(rng.integers(1, 3)) + 1)
    n, vo, d = np.arange(R)[None, :, None], np.arange(V)[None, None, :], da[:, None, None]
    ok = (n - vo >= 0) & (vo - d >= 0) & (vo - d < V)
    idx = np.where(ok, (n - vo) * V + vo - d, R * V)  # predecessor flat index, R*V = none
    C = rng.uniform(0, 10, (R, V))
    C[rng.uniform(size=C.shape) < 0.4] = np.inf  # unreachable states
    Aacc = rng.uniform(-3, 2, (R, V))
    acc_b = rng.uniform(0, 5, (len(da), V))
    acc_b[0] = np.inf  # a disallowed step
    acc_d = rng.uniform(0, 5, (len(da), V))
    zone = rng.uniform(size=(K + 1, R, V)) < 0.3
    node = rng.uniform(0, 100, (K + 1, R, V))
    node[rng.uniform(size=node.shape) < 0.1] = 1e6
    node[..., 0] = 0.0  # exact ties between candidates
    a_steps = da * 1.0
    top_flat = np.flatnonzero(np.arange(R)[:, None] + np.arange(V)[None, :] >= R)
    top_v = rng.uniform(0, 3, V)[top_flat % V]
    return C, Aacc, idx, acc_b, acc_d, zone, node, a_steps, w_jerk, top_flat, top_v, K


@pytest.mark.parametrize("seed", range(25))
@pytest.mark.parametrize("w_jerk", [0.0, 0.35])
def test_speed_dp_forward_equals_reference_on_random_grids(seed, w_jerk):
    args = _random_dp(seed, w_jerk)
    assert _same(speed_dp_forward.forward_reference(*args), speed_dp_forward.forward_compiled(*args))


@pytest.mark.parametrize("seed", range(30))
def test_polyline_projection_equals_reference_on_random_paths(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(2, 60))
    heading = np.cumsum(rng.normal(0, 0.2, m))
    step = rng.uniform(0.0, 2.0, m)
    step[rng.uniform(size=m) < 0.1] = 0.0  # repeated vertices (zero-length segments)
    x, y = np.cumsum(step * np.cos(heading)), np.cumsum(step * np.sin(heading))
    d = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))]) - rng.uniform(0, 5)
    q = int(rng.integers(1, 90))
    qx = rng.uniform(x.min() - 10, x.max() + 10, q)  # beyond both ends too
    qy = rng.uniform(y.min() - 10, y.max() + 10, q)
    assert _same(polyline_projection.project_reference(x, y, d, qx, qy),
                 polyline_projection._project_compiled(x, y, d, qx, qy))


@pytest.mark.parametrize("seed", range(12))
def test_reference_line_projection_same_with_kernel_on_and_off(seed):
    """to_frenet / around on a winding route (points near it, far off it, beyond both ends, with
    and without a hint) give bit-identical (s, l) with the compiled projection and without."""
    from planner.reference_line import ReferenceLine
    from planner.route import Route

    rng = np.random.default_rng(seed)
    th = np.linspace(0, rng.uniform(1, 4) * np.pi, int(rng.integers(50, 400)))
    centre = np.column_stack([rng.uniform(20, 90) * th, rng.uniform(5, 70) * np.sin(th)])
    ref = ReferenceLine.for_route(Route(centerline=centre, lanes_left=1, speed_limit_mps=np.array([15.0])))
    n = int(rng.integers(1, 33))
    x = rng.uniform(centre[:, 0].min() - 30, centre[:, 0].max() + 30, n)
    y = rng.uniform(centre[:, 1].min() - 30, centre[:, 1].max() + 30, n)
    hint = float(rng.uniform(0, ref.s_end))
    win = ref.window(hint, 40.0, 150.0)
    cases = [(ref, None), (ref, hint), (win, None), (win, hint)]
    for line, h in cases:
        on = line.to_frenet(x, y, s_hint=h)
        prev = kernels.set_enabled(False)
        try:
            off = line.to_frenet(x, y, s_hint=h)
        finally:
            kernels.set_enabled(prev)
        assert _same(on, off)
    on = ref.around(float(x[0]), float(y[0]), s_hint=hint, behind_m=10.0, ahead_m=120.0)
    prev = kernels.set_enabled(False)
    try:
        off = ref.around(float(x[0]), float(y[0]), s_hint=hint, behind_m=10.0, ahead_m=120.0)
    finally:
        kernels.set_enabled(prev)
    assert on[1:] == off[1:] and _same(on[0].s, off[0].s)


@pytest.mark.parametrize("seed", range(8))
def test_reference_line_evaluation_same_with_kernel_on_and_off(seed):
    """evaluate / to_cartesian / frenet_to_cartesian_path on a window of a winding route, at s
    inside it, beyond both ends, on knots and NaN: bit-identical with the compiled spline
    evaluation and without."""
    from planner.reference_line import ReferenceLine
    from planner.route import Route

    rng = np.random.default_rng(seed)
    th = np.linspace(0, 3 * np.pi, 300)
    centre = np.column_stack([rng.uniform(20, 90) * th, rng.uniform(5, 70) * np.sin(th)])
    ref = ReferenceLine.for_route(Route(centerline=centre, lanes_left=1, speed_limit_mps=np.array([15.0])))
    win = ref.window(float(rng.uniform(50, ref.s_end - 50)), 30.0, 120.0)
    s = np.concatenate([rng.uniform(win.s_start - 20, win.s_end + 20, 200), win.s[::7], [np.nan]])
    l = rng.uniform(-3, 3, s.shape)

    def outputs():
        return (win.evaluate(s), win.to_cartesian(s, l),
                win.frenet_to_cartesian_path(s[:-1], l[:-1], 0.1 * l[:-1], 0.01 * l[:-1]))
    on = outputs()
    prev = kernels.set_enabled(False)
    try:
        off = outputs()
    finally:
        kernels.set_enabled(prev)
    assert _same(on, off)


def test_planners_give_the_same_trajectories_with_kernels_on_and_off(frames):
    sub = [reqs[::2] for reqs in frames]
    for name in ("ehmpp", "baseline"):
        prev = kernels.set_enabled(False)
        try:
            ref = _run(sub, name)
        finally:
            kernels.set_enabled(prev)
        kernels.set_enabled(True)
        try:
            new = _run(sub, name)
        finally:
            kernels.set_enabled(prev)
        for a, b in zip(ref, new):
            for k in ("x", "y", "s", "v", "a"):
                np.testing.assert_allclose(getattr(b, k), getattr(a, k), rtol=0, atol=1e-9)
            assert a.diagnostics.st_decisions == b.diagnostics.st_decisions
            assert a.diagnostics.fallback_rung == b.diagnostics.fallback_rung


def _random_levels(seed: int):
    """Path DP level inputs: up to 13 lateral samples, 6 stations, 30 samples an edge and 14
    boxes (so both the short and the 8-way pairwise sums are exercised), exact cost ties."""
    rng = np.random.default_rng(seed)
    M, K, U, O = (int(rng.integers(1, 14)), int(rng.integers(1, 7)), int(rng.integers(2, 31)), int(rng.integers(0, 15)))
    step = float(rng.uniform(5, 25))
    lat = np.sort(rng.uniform(-3, 5, M))
    l_b = lat[:, None, None] + (lat[None, :, None] - lat[:, None, None]) * np.linspace(0, 1, U)[None, None, :] ** 2
    off_b = rng.uniform(size=(M, M, U)) < 0.05
    cost_b = np.round(rng.uniform(0, 50, (M, M)), 1)  # rounded: ties between predecessors
    kin_b = rng.integers(0, 2, (M, M)).astype(np.int64)
    tier = 1_000_000
    acc_c = np.round(rng.uniform(0, 100, M), 1)
    acc_v = rng.integers(0, 2, M).astype(np.int64) * tier
    stations = float(rng.uniform(0, 20)) + step * np.arange(1, K + 1)
    u = np.linspace(0.0, step, U)
    w_u = np.full(U, step / (U - 1))
    w_u[0] = w_u[-1] = 0.5 * step / (U - 1)
    s_min = rng.uniform(0, step * (K + 1), O)
    s_max = s_min + rng.uniform(1, 6, O)
    l_min = rng.uniform(-3, 4, O)
    l_max = l_min + rng.uniform(0.3, 2, O)
    near = rng.uniform(size=(max(K - 1, 0), O)) < 0.85
    d1 = float(rng.uniform(5, 40))
    d2 = float(rng.uniform(0, d1))
    w_obs_lon = float(rng.choice([0.0, 1.5]))
    return (l_b, off_b, cost_b, kin_b, acc_c, acc_v, stations, u, w_u, s_min, s_max, l_min, l_max, near, d1, d2,
            0.9, 4.6, 0.5, 1.0, 0.1, 50.0, w_obs_lon, 10.0, tier)


@pytest.mark.parametrize("seed", range(40))
def test_path_dp_levels_equal_reference_on_random_lattices(seed):
    args = _random_levels(seed)
    assert _same(path_dp_levels.levels_reference(*args), path_dp_levels._levels_compiled(*args))


@pytest.mark.parametrize("kind", ["parked", "two_parked", "blocked"])
def test_path_dp_same_with_kernel_on_and_off(kind):
    """plan_path_dp around parked cars (and a blocked lane): every output equal bit for bit."""
    from planner.path_config import ehmpp_path_config
    from planner.path_dp import plan_path_dp
    from planner.reference_line import ReferenceLine
    from planner.route import Route
    from planner.sl_obstacles import sl_boxes
    from planner.types import Obstacle

    route = Route(np.array([[0.0, 0.0], [600.0, 0.0]]), lanes_left=0 if kind == "blocked" else 1)
    obs = [Obstacle("p1", "static", 40.0, 0.3, 0.0, 0.0, 4.5, 1.9)]
    if kind == "two_parked":
        obs.append(Obstacle("p2", "static", 62.0, 3.2, 0.0, 0.0, 4.5, 1.9))
    boxes = sl_boxes(ReferenceLine.for_route(route), obs)
    out = {}
    for on in (False, True):
        prev = kernels.set_enabled(on)
        try:
            out[on] = plan_path_dp((10.0, 0.1, 0.0, 0.0), 12.0, route, boxes, d1=40.0, d2=15.0, half_width=0.95,
                                   length=4.7, config=ehmpp_path_config(), max_curvature=0.2, wheelbase=2.6)
        finally:
            kernels.set_enabled(prev)
    a, b = out[False], out[True]
    for f in ("lattice_s", "node_index", "s", "l", "dl", "ddl"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert (a.ok, a.cost, a.violations, a.n_edges, a.n_collision_edges, a.n_offroad_edges, a.blocking_ids) == \
        (b.ok, b.cost, b.violations, b.n_edges, b.n_collision_edges, b.n_offroad_edges, b.blocking_ids)


@pytest.mark.parametrize("preset", ["bolt_2020", "tesla_model3_2022"])
@pytest.mark.parametrize("seed", [0, 1])
def test_ev_targets_equal_the_physics_reference(preset, seed):
    """a_acc_opt / a_dec_opt compiled: bit-identical to `planner.targets` (the definition) over
    speeds from standstill to the top speed, flat and on random grades (scalar or per speed),
    including the regen-band clamps at both ends."""
    from planner import targets
    from planner.kernels import ev_targets

    veh = load_vehicle(preset)
    rng = np.random.default_rng(seed)
    v = np.concatenate([[0.0, 0.05, 0.1], rng.uniform(0.0, veh.v_max_mps, 400), [veh.v_max_mps]])
    for grade in (0.0, float(rng.uniform(-0.15, 0.15)), rng.uniform(-0.3, 0.3, len(v))):
        acc = ev_targets.a_acc_opt(v, veh, grade)
        dec = ev_targets.a_dec_opt(v, veh, grade)
        assert _same(acc, np.asarray(targets.a_acc_opt(v, veh, grade), float))
        assert _same(dec, np.asarray(targets.a_dec_opt(v, veh, grade), float))
        assert np.all(acc >= targets.A_ACC_OPT_MIN) and np.all(dec >= targets.A_DEC_OPT_MIN)
    # kernels off: the dispatcher's reference path gives what the compiled loop gives
    compiled = ev_targets._dec_compiled(v, *ev_targets._trig(v, 0.02), ev_targets.vehicle_constants(veh))
    previous = kernels.set_enabled(False)
    try:
        assert _same(ev_targets.a_dec_opt(v, veh, 0.02), compiled)
    finally:
        kernels.set_enabled(previous)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_window_stats_equal_reference_on_random_series(seed):
    """Window minima / maxima: compiled == numpy reference on series with NaN gaps (all-NaN
    windows give NaN), infinities, windows running off either end, and centres past the end."""
    from planner.kernels import window_stats

    rng = np.random.default_rng(seed)
    T = int(rng.integers(5, 120))
    arr = rng.normal(0, 20, T)
    arr[rng.random(T) < 0.3] = np.nan
    arr[: int(rng.integers(0, 4))] = np.nan
    if seed == 2:
        arr[rng.integers(0, T, 3)] = np.inf
    centres = np.sort(rng.integers(-3, T + 3, 17))
    for half in (0, 2, 7):
        for take_max in (False, True):
            got = window_stats._window_stats_compiled(arr, centres, half, take_max)
            ref = window_stats.window_stats_reference(arr, centres, half, take_max)
            assert _same(got, ref)
    # a hand-checked case: NaN ignored, all-NaN window -> NaN
    a = np.array([np.nan, 3.0, 1.0, np.nan, np.nan, np.nan, 5.0])
    assert _same(window_stats.window_stats(a, np.array([0, 2, 4]), 1), np.array([3.0, 1.0, np.nan]))
    assert _same(window_stats.window_stats(a, np.array([2, 6]), 1, take_max=True), np.array([3.0, 5.0]))


@pytest.mark.parametrize("seed", [0, 1])
def test_min_sq_distance_equals_reference(seed):
    """Probe-to-polyline squared distances: compiled == numpy reference (and a hand-checked one)."""
    from planner.kernels import probe_distance

    rng = np.random.default_rng(seed)
    gx, gy = np.cumsum(rng.normal(1, 0.3, 300)), np.cumsum(rng.normal(0, 0.3, 300))
    px, py = rng.uniform(-20, 320, 45), rng.uniform(-50, 50, 45)
    def compiled(px, py, gx, gy):  # the kernel, probe by probe
        return np.array([probe_distance.min_sq_distance_to(a, b, gx, gy) for a, b in zip(px, py)])

    assert _same(compiled(px, py, gx, gy), probe_distance.min_sq_distance_reference(px, py, gx, gy))
    gx[7] = np.nan  # a NaN point: every probe's minimum is NaN, as numpy's
    assert _same(compiled(px, py, gx, gy), probe_distance.min_sq_distance_reference(px, py, gx, gy))
    got = compiled(np.array([0.0, 10.0]), np.array([3.0, 0.0]), np.array([0.0, 4.0, 8.0]), np.array([0.0, 0.0, 0.0]))
    assert _same(got, np.array([9.0, 4.0]))


@pytest.mark.parametrize("seed", [0, 1])
def test_clearance_caps_kernels_equal_reference(seed):
    """The clearance caps' near matrix and reach-back: compiled == numpy reference, and a
    hand-checked reach-back (a 3 m/s cap at d = 10 reaches back 4 m, not forward)."""
    from planner.kernels import clearance_caps

    rng = np.random.default_rng(seed)
    x, y = np.cumsum(rng.normal(1, 0.2, 250)), rng.normal(0, 0.5, 250)
    ox, oy, reach = rng.uniform(0, 250, 12), rng.uniform(-6, 6, 12), rng.uniform(2, 8, 12)
    assert _same(clearance_caps._near_matrix_compiled(x, y, ox, oy, reach),
                 clearance_caps.near_matrix_reference(x, y, ox, oy, reach))
    d = np.cumsum(rng.uniform(0.2, 1.5, 250))
    cap = np.where(rng.random(250) < 0.1, rng.uniform(1, 15, 250), np.inf)
    assert _same(clearance_caps._reach_back_compiled(cap, d, 7.5), clearance_caps.reach_back_reference(cap, d, 7.5))
    d = np.arange(0.0, 16.0, 1.0)
    cap = np.full(16, np.inf)
    cap[10] = 3.0
    out = clearance_caps.reach_back(cap, d, 4.0)
    assert _same(out, np.where((d >= 6.0) & (d <= 10.0), 3.0, np.inf))


@pytest.mark.parametrize("seed", [0, 1])
def test_box_distance_kernel_equals_footprint_reference(seed):
    """One box at many poses to one fixed box: compiled == `planner.footprint.box_distance`
    bit for bit, over poses that overlap (0), touch and clear it, at any heading."""
    from planner import footprint
    from planner.kernels import box_distance

    rng = np.random.default_rng(seed)
    zeros = 0
    for _ in range(60):
        m = int(rng.integers(1, 50))
        ax, ay, ayaw = rng.uniform(-10, 10, m), rng.uniform(-5, 5, m), rng.uniform(-np.pi, np.pi, m)
        b = (float(rng.uniform(-5, 5)), float(rng.uniform(-3, 3)), float(rng.uniform(-np.pi, np.pi)),
             float(rng.uniform(2, 6)), float(rng.uniform(1, 2.5)))
        ref = footprint.box_distance(ax, ay, ayaw, 4.7, 1.9, *b)
        assert _same(box_distance.box_distance_to_one(ax, ay, ayaw, 4.7, 1.9, *b), np.asarray(ref, float))
        zeros += int((ref == 0).sum())
    assert zeros > 0  # overlapping poses were exercised
    # hand-checked: two axis-aligned 4 x 2 boxes 6 m apart centre to centre leave 2 m
    got = box_distance.box_distance_to_one(np.array([0.0]), np.array([0.0]), np.array([0.0]), 4.0, 2.0,
                                           6.0, 0.0, 0.0, 4.0, 2.0)
    assert got[0] == pytest.approx(2.0, abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_slowdown_equals_reference(seed):
    """The jerk-limited slowdown (a, v, s): compiled == numpy reference, ramped and at once,
    from rest, stopping inside the horizon and not; and a hand-computed stop."""
    from planner.kernels import slowdown

    rng = np.random.default_rng(seed)
    t = np.arange(81) * 0.1
    for _ in range(200):
        args = (float(rng.uniform(0, 35)) * (rng.random() > 0.1), float(rng.uniform(-6, 2)), t, 0.1,
                float(rng.uniform(0.5, 9)), float(rng.uniform(-8, -0.5)), bool(rng.random() < 0.3))
        assert _same(slowdown._slowdown_compiled(*args), slowdown.slowdown_reference(*args))
    a, v, s = slowdown.slowdown(10.0, 0.0, t, 0.1, 5.0, at_once=True)
    assert v[20] == pytest.approx(0.0, abs=1e-12) and s[-1] == pytest.approx(10.0, abs=1e-9)  # 10^2 / (2 * 5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_speed_dp_end_and_backtrack_equal_reference(seed):
    """The DP's end choice (top exits vs the last column, ties to the first) and its backtrack:
    compiled == the Python reference, on random costs with ties, infinities and NaN (states a
    backtrack could not reach from column 1 are infinite, as in a real DP)."""
    from planner.kernels import speed_dp_backtrack

    rng = np.random.default_rng(seed)
    for _ in range(300):
        R, V, K = int(rng.integers(8, 40)), int(rng.integers(2, 6)), int(rng.integers(2, 6))
        da = np.array([-1, 0, 1])
        best_da = np.ones((K + 1, R, V), np.int8)  # step 0: row n - v, speed v, back to column 1
        n_idx, v_idx = np.meshgrid(np.arange(R), np.arange(V), indexing="ij")
        valid = n_idx >= v_idx * K
        C = np.round(rng.uniform(0, 5, (R, V)), 1)  # rounded: ties
        C[(rng.random((R, V)) < 0.3) | ~valid] = np.inf
        if rng.random() < 0.1:
            C[np.argwhere(valid)[rng.integers(valid.sum())][0], 0] = np.nan
        has_top = bool(rng.random() < 0.6)
        top_c = np.round(rng.uniform(0, 5, K), 1)
        top_c[rng.random(K) < 0.3] = np.inf
        flat_valid = np.flatnonzero(valid.ravel())
        top_s = flat_valid[rng.integers(0, len(flat_valid), K)]
        ref = speed_dp_backtrack.end_and_rows_reference(C, top_c, top_s, has_top, best_da, da, K)
        got = speed_dp_backtrack.end_and_rows_compiled(C, top_c, top_s, has_top, best_da, da, K)
        assert (ref[0] == got[0] or (np.isnan(ref[0]) and np.isnan(got[0]))) and ref[1] == got[1]
        assert np.array_equal(ref[2], got[2])
    # hand-checked: top exit at column 2 (cost 1.0) beats the last column's 1.5
    C = np.full((6, 2), np.inf)
    C[4, 1] = 1.5
    got = speed_dp_backtrack.end_and_rows(C, np.array([9.0, 3.0, 1.0]), np.array([0, 0, 3]), True,
                                          np.ones((4, 6, 2), np.int8), np.array([-1, 0, 1]), 3)
    assert got[0] == 1.0 and got[1] == 2 and list(got[2]) == [0, 1]  # state 3 = (row 1, speed 1)


@pytest.mark.parametrize("seed", [0, 1])
def test_speed_dp_column1_equals_reference(seed):
    """The DP's first column: compiled == numpy reference, with v0 reachable and (fallback to
    the nearest rows) unreachable from the grid."""
    rng = np.random.default_rng(seed)
    fallback = 0
    for _ in range(100):
        R, V = int(rng.integers(3, 60)), int(rng.integers(2, 25))
        ds, dt = float(rng.uniform(0.5, 3)), 0.5
        vg = np.arange(V) * ds / dt
        v0 = float(rng.uniform(0, vg[-1] * 1.5))
        a_min, a_max = -float(rng.uniform(1, 6)), float(rng.uniform(0.5, 3))
        args = (vg, v0, float(rng.uniform(-2, 1)), dt, a_min, a_max, rng.random((R, V)) < 0.3,
                rng.uniform(0, 5, R), rng.uniform(0, 5, R), rng.uniform(0, 9, (R, V)), 2.0, R, V)
        fallback += not np.any(((vg[:min(R, V)] - v0) / dt >= a_min - 1e-9) & ((vg[:min(R, V)] - v0) / dt <= a_max + 1e-9))
        assert _same(speed_dp_forward.column1_compiled(*args), speed_dp_forward.column1_reference(*args))
    assert fallback > 0  # the nearest-row fallback was exercised


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reference_cap_kernel_equals_reference(seed):
    """The reference-speed cap: compiled == numpy reference on random constraints (absent times,
    gaps behind, at and beyond the bound, positions off both ends of the distance table), on the
    DP grid and along a profile, energy aware and not; and the reference == the per-constraint
    `planner.phases.envelope_speed` it replaces."""
    from planner.config import default_config
    from planner.kernels import reference_cap as rc
    from planner.phases import envelope_speed
    from planner.speed_targets import GRADE_STEP, V_TAB, dist_tables
    from planner.interp1d import interp

    rng = np.random.default_rng(seed)
    veh = load_vehicle()
    for energy, name in ((True, "ehmpp"), (False, "baseline")):
        cfg = default_config(name)
        grade = float(rng.uniform(-0.04, 0.04))
        d1t = dist_tables(veh, int(round(grade / GRADE_STEP)))[0] if energy else V_TAB
        for _ in range(20):
            n_reg, K, R = int(rng.integers(1, 4)), int(rng.integers(1, 17)), int(rng.integers(1, 90))
            bounds = rng.uniform(-20, 400, (n_reg, K))
            bounds[rng.random((n_reg, K)) < 0.2] = np.inf
            vf0 = np.maximum(rng.uniform(-3, 15, n_reg), 0.0)
            vf0[rng.random(n_reg) < 0.4] = 0.0
            base = np.array([interp(v, V_TAB, d1t) for v in vf0]) if energy else np.zeros(n_reg)
            s_row = np.arange(R) * float(rng.uniform(0.5, 5.0))
            s_col = np.sort(rng.uniform(0, 300, K))
            s_col[rng.integers(0, K)] = bounds[0, 0] if np.isfinite(bounds[0, 0]) else 0.0  # a gap of exactly 0
            two_b = 2.0 * cfg.phase.trigger_decel_mps2
            for per_time in (False, True):
                args = (bounds, vf0, vf0 ** 2, base, s_row, s_col, per_time, energy, two_b, d1t, V_TAB)
                got = rc._envelope_cap_compiled(*args)
                ref = rc.envelope_cap_reference(*args)
                assert _same(got, ref)
                # the reference against the per-constraint envelope of planner.phases
                s = s_col[:, None] if per_time else np.broadcast_to(s_row, (K, R))
                old = np.full(s.shape, np.inf)
                for i in range(n_reg):
                    gap = bounds[i][:, None] - s
                    env = envelope_speed(np.where(np.isfinite(gap), gap, 1e9), float(vf0[i]), grade, veh, cfg)
                    old = np.minimum(old, np.where(np.isfinite(gap), env, np.inf))
                assert _same(ref, old)
    # hand-computed (baseline): bound 50 m, final speed 0, 2 b = 2 x trigger decel; 18 m behind
    # the bound -> sqrt(2 b * 32); at the bound -> 0; past it -> 0; an absent constraint -> inf
    cfg = default_config("baseline")
    tb = 2.0 * cfg.phase.trigger_decel_mps2
    got = rc.envelope_cap(np.array([[50.0, 50.0, 50.0, np.inf]]), np.zeros(1), np.zeros(1), np.zeros(1),
                          np.zeros(0), np.array([18.0, 50.0, 60.0, 0.0]), True, False, tb, V_TAB, V_TAB)
    assert got[:, 0].tolist() == [np.sqrt(tb * 32.0), 0.0, 0.0, np.inf]


@pytest.mark.parametrize("seed", [0, 1])
def test_curvature_kernel_equals_reference(seed):
    """Curvature and its arc-length derivative: compiled == numpy reference, also where the
    first derivative vanishes (0 / 0 gives NaN like numpy, never an exception: the kernels
    compile with numpy's error model)."""
    from planner import reference_line
    from planner.kernels import spline_eval

    rng = np.random.default_rng(seed)
    d1, d2, d3 = (rng.normal(0, 1, (300, 2)) for _ in range(3))
    d1[:5] = 0.0  # |d1| = 0: kappa = 0 / 0
    got = spline_eval.curvature(d1, d2, d3)
    prev = kernels.set_enabled(False)
    try:
        with np.errstate(all="ignore"):
            ref = reference_line._curvature(d1, d2, d3)
    finally:
        kernels.set_enabled(prev)
    assert _same(got, ref)
    assert np.isnan(got[0][:5]).all() and np.isnan(got[1][:5]).all() and np.isfinite(got[0][5:]).all()
    # hand-computed: a circle of radius 4 traversed at unit speed, d1 = (0, 1), d2 = (-1/4, 0)
    k, dk = spline_eval.curvature(np.array([[0.0, 1.0]]), np.array([[-0.25, 0.0]]), np.array([[0.0, -1 / 16]]))
    assert k[0] == 0.25 and dk[0] == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_interp_at_equals_numpy_interp(seed):
    """The compiled one-point interpolation the kernels share gives np.interp's numbers bit for
    bit: inside, on knots, outside both ends, NaN, repeated knots and an infinite slope."""
    from planner.kernels.interp_at import interp_at

    rng = np.random.default_rng(seed)
    xp = np.sort(rng.uniform(-5, 5, 30))
    xp[10] = xp[11]  # repeated knot
    fp = rng.normal(0, 3, 30)
    fp[20:22] = np.inf  # inf values: the NaN rule
    x = np.concatenate([rng.uniform(-7, 7, 200), xp, [np.nan, -np.inf, np.inf]])
    got = np.array([interp_at(float(v), xp, fp) for v in x])
    with np.errstate(all="ignore"):
        assert _same(got, np.interp(x, xp, fp))


def test_np_minmax_kernels_are_numpys_maximum_and_minimum():
    """The kernels' scalar maximum / minimum give numpy's result for every pair of special and
    ordinary values, NaN on either side included. (Of two zeros they return the first, where
    numpy may return the other sign: equal values, as in the numpy references they replace.)"""
    from planner.kernels.np_minmax import np_maximum, np_minimum

    vals = [np.nan, -np.inf, -1.5, -0.0, 0.0, 2.0, np.inf]
    for a in vals:
        for b in vals:
            for mine, ref in ((np_maximum(a, b), np.maximum(a, b)), (np_minimum(a, b), np.minimum(a, b))):
                assert _same(np.float64(mine), np.float64(ref)), (a, b)
