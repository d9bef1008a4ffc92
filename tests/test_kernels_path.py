"""Path-stage kernels (planner/kernels/path_quintic.py, path_obstacle_cost.py) against their numpy
references, bit for bit, on random inputs and edge cases; hand-computed values; and the path DP's
caches (lateral samples, edge grid, between-level edges) giving fresh results for changed inputs."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from planner import kernels, path_dp
from planner.kernels import path_obstacle_cost, path_quintic
from planner.kernels.path_dp_levels import obstacle_cost_arrays
from planner.path_config import PathConfig, baseline_path_config, ehmpp_path_config
from planner.path_dp import lateral_samples, plan_path_dp
from planner.reference_line import ReferenceLine
from planner.route import Route
from planner.sl_obstacles import sl_boxes
from planner.types import Obstacle


def _same(a, b) -> bool:
    """Bitwise equality (NaN == NaN, and -0.0 != 0.0)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _reference(fn, *args):
    prev = kernels.set_enabled(False)
    try:
        return fn(*args)
    finally:
        kernels.set_enabled(prev)


# ---- quintic edges ------------------------------------------------------------------------------
def test_quintic_hand_computed():
    # 0 -> 1 over t = 1 with zero end derivatives: the smoothstep 10 u^3 - 15 u^4 + 6 u^5.
    np.testing.assert_array_equal(path_quintic.first(0.0, 0.0, 0.0, np.array([1.0]), 1.0),
                                  [[0.0, 0.0, 0.0, 10.0, -15.0, 6.0]])
    c = path_quintic.between(np.array([0.0, 2.0]), 2.0)  # h = 2, t = 2: a3 = 40/16, a4 = -60/32, a5 = 24/64
    np.testing.assert_array_equal(c[0, 1], [0.0, 0.0, 0.0, 2.5, -1.875, 0.375])
    np.testing.assert_array_equal(c[1, 1], [2.0, 0.0, 0.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("seed", range(6))
def test_quintic_compiled_equals_reference(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(0, 14))
    lat = rng.normal(0.0, 3.0, m)
    if m > 2:
        lat[rng.integers(0, m)] = [np.nan, np.inf, -np.inf][seed % 3]
    for t in (8.0, float(rng.uniform(8.0, 25.0)), 25.0, 1e-3):
        l0, dl0, ddl0 = rng.normal(0.0, 1.0, 3)
        got = path_quintic.first(l0, dl0, ddl0, lat, t)
        ref = path_quintic.quintic_reference(l0, dl0, ddl0, lat, t)
        assert _same(got, ref)
        assert _same(got, _reference(path_quintic.first, l0, dl0, ddl0, lat, t))
        got_b = path_quintic.between(lat, t)
        assert got_b.shape == (m, m, 6)
        assert _same(got_b, path_quintic.quintic_reference(lat[:, None], 0.0, 0.0, lat[None, :], t))
        assert _same(got_b, _reference(path_quintic.between, lat, t))


# ---- obstacle cost ------------------------------------------------------------------------------
_PARAMS = dict(d1=30.0, d2=12.0, half_width=0.9, length=4.5, lon_buffer=0.5, lat_d1=1.2, lat_d2=0.15, cap=100.0,
               w_obs_lon=1.0)


def _cost_args(p: dict) -> tuple:
    return tuple(p[k] for k in ("d1", "d2", "half_width", "length", "lon_buffer", "lat_d1", "lat_d2", "cap",
                                "w_obs_lon"))


def test_obstacle_cost_hand_computed():
    # One box s in [20, 24], l in [1.5, 3.3]; the ego (half width 0.9, length 4.5) at s = 22:
    # alongside; at l = 0 the lateral gap is 1.5 - 0.9 = 0.6: (1.2 - 0.6) / (0.6 - 0.15) = 4/3.
    # At s = 0, l = 2 the box is ahead in line: gap 20 - 2.25 = 17.75, ((30 - 17.75) / 18)^2.
    box = [np.array([v]) for v in (20.0, 24.0, 1.5, 3.3)]
    cost, coll = path_obstacle_cost.cost(np.array([22.0]), np.array([0.0]), *box, *_cost_args(_PARAMS))
    assert cost[0] == pytest.approx(0.6 / 0.45, rel=1e-12) and not coll.any()
    cost, coll = path_obstacle_cost.cost(np.array([0.0, 22.0]), np.array([2.0, 2.0]), *box, *_cost_args(_PARAMS))
    assert cost[0] == pytest.approx(((30.0 - 17.75) / 18.0) ** 2, rel=1e-12)
    assert coll.tolist() == [[False], [True]]


@pytest.mark.parametrize("seed", range(8))
def test_obstacle_cost_compiled_equals_reference(seed):
    rng = np.random.default_rng(100 + seed)
    n_obs = int(rng.integers(0, 10))  # 8 and more take the reference
    s_min = rng.uniform(-10.0, 60.0, n_obs)
    s_max = s_min + rng.uniform(0.5, 6.0, n_obs)
    l_min = rng.uniform(-4.0, 3.0, n_obs)
    l_max = l_min + rng.uniform(0.2, 2.5, n_obs)
    if n_obs and seed % 2:
        for arr in (s_min, l_max):
            arr[rng.integers(0, n_obs)] = [np.nan, np.inf, -np.inf][seed % 3]
    u = int(rng.integers(0, 30)) if seed else 0  # no samples at all on seed 0
    s = np.sort(rng.uniform(-5.0, 70.0, u))
    shapes = [(u,), (int(rng.integers(0, 5)), u), (3, 4, u)]
    params = dict(_PARAMS)
    if seed % 4 == 3:
        params.update(w_obs_lon=0.0)
    if seed % 4 == 2:
        params.update(d1=12.0, d2=12.0)  # span falls back to d1
    for shape in shapes:
        l = rng.uniform(-5.0, 5.0, shape)
        if l.size and seed % 3 == 0:
            l.flat[0] = np.nan
        args = (s, l, s_min, s_max, l_min, l_max, *_cost_args(params))
        got = path_obstacle_cost.cost(*args)
        ref = obstacle_cost_arrays(*args)
        assert _same(got[0], ref[0]) and _same(got[1], ref[1])
        assert got[0].shape == shape and got[1].shape == shape + (n_obs,)
    # a broadcast (non-contiguous) l, as the DP's tail passes it
    lt = np.broadcast_to(rng.uniform(-3.0, 3.0, (5, 1)), (5, u))
    args = (s, lt, s_min, s_max, l_min, l_max, *_cost_args(params))
    got, ref = path_obstacle_cost.cost(*args), obstacle_cost_arrays(*args)
    assert _same(got[0], ref[0]) and _same(got[1], ref[1])


# ---- the DP's caches ----------------------------------------------------------------------------
def _scene(lanes_left: int = 1):
    route = Route(np.array([[0.0, 0.0], [600.0, 0.0]]), lanes_left=lanes_left)
    obstacles = [Obstacle("parked", "static", 40.0, -0.8, 0.0, 0.0, 4.6, 1.9),
                 Obstacle("cone", "static", 75.0, 1.8, 0.0, 0.0, 0.5, 0.5)]
    return route, sl_boxes(ReferenceLine.for_route(route), obstacles)


def _fields(res) -> dict:
    d = dataclasses.asdict(res)
    d.pop("dp_ms")
    return d


def _same_result(a, b) -> bool:
    fa, fb = _fields(a), _fields(b)
    return all(_same(fa[k], fb[k]) if isinstance(fa[k], np.ndarray) else fa[k] == fb[k] for k in fa)


def _plan(route, boxes, config: PathConfig, v: float = 6.0, half_width: float = 0.9):
    return plan_path_dp((0.0, 0.3, 0.05, -0.01), v, route, boxes, d1=25.0, d2=10.0, half_width=half_width, length=4.5,
                        config=config, max_curvature=0.2, wheelbase=2.8)


def _clear_caches() -> None:
    for fn in (path_dp._lateral_samples, path_dp._edge_grid, path_dp._between_edges):
        fn.cache_clear()


@pytest.mark.parametrize("cfg", [ehmpp_path_config(), baseline_path_config()])
def test_dp_same_with_kernels_on_and_off_and_cold_caches(cfg):
    route, boxes = _scene()
    for v in (2.0, 6.0, 14.0, 30.0):  # spacing at the clip limits and between them
        warm = _plan(route, boxes, cfg, v)
        _clear_caches()
        cold = _plan(route, boxes, cfg, v)
        assert _same_result(warm, cold)
        assert _same_result(warm, _reference(_plan, route, boxes, cfg, v))


def test_dp_caches_give_fresh_results_for_changed_inputs():
    route, boxes = _scene()
    cfg = ehmpp_path_config()
    _plan(route, boxes, cfg)  # fill the caches
    changes = [dict(config=cfg.with_(w_ddl=cfg.w_ddl * 50.0)), dict(config=cfg.with_(w_re=cfg.w_re * 40.0)),
               dict(config=cfg.with_(n_lateral=5)), dict(config=cfg.with_(road_margin_m=0.6)),
               dict(config=cfg.with_(dp_sample_ds=0.5)), dict(half_width=1.2), dict(v=6.3)]
    base = _plan(route, boxes, cfg)
    for change in changes:
        kw = dict(config=cfg, v=6.0, half_width=0.9)
        kw.update(change)
        hot = _plan(route, boxes, **kw)
        _clear_caches()
        fresh = _plan(route, boxes, **kw)
        assert _same_result(hot, fresh), change
        assert not _same_result(hot, base), change  # the change mattered (so a stale cache would show)
    # another road: wider, so more lateral samples
    route2, boxes2 = _scene(lanes_left=2)
    hot = _plan(route2, boxes2, cfg)
    _clear_caches()
    assert _same_result(hot, _plan(route2, boxes2, cfg))
    assert hot.lattice_l.shape[1] > base.lattice_l.shape[1]


def test_lateral_samples_cached_copy_is_private():
    route, _ = _scene()
    cfg = ehmpp_path_config()
    a = lateral_samples(route, 0.9, cfg)
    a[:] = 99.0  # the caller's copy: the cache is untouched
    b = lateral_samples(route, 0.9, cfg)
    assert not np.any(b == 99.0)
    assert b[0] == pytest.approx(route.right_bound_m + 0.9 + cfg.road_margin_m)
    assert b[-1] == pytest.approx(route.left_bound_m - 0.9 - cfg.road_margin_m)
    assert 0.0 in b and route.lane_width_m in b  # the lane centres
    # the cached arrays themselves are read-only: writing into one raises, the cache stays right
    cached = path_dp._lateral_samples(route.right_bound_m, route.left_bound_m, route.lane_width_m, route.lanes_left,
                                      route.lanes_right, 0.9, cfg.road_margin_m, cfg.n_lateral)
    grid = path_dp._edge_grid(10.0, 11)
    for arr in (cached, grid.u, grid.w_u, grid.bu[0], grid.bg[3]):
        with pytest.raises(ValueError):
            arr[0] = 1.0


def test_scalar_clip_is_numpy_clip_bit_for_bit():
    vals = [0.0, -0.0, 1.0, -1.0, 2.5, -2.5, 1e-300, np.nan, np.inf, -np.inf]
    for x, lo, hi in itertools.product(vals, repeat=3):
        with np.errstate(invalid="ignore"):
            want = np.float64(np.clip(x, lo, hi))
        assert want.tobytes() == np.float64(path_dp._clip(x, lo, hi)).tobytes(), (x, lo, hi)


def test_stacked_bases_equal_single_derivative_bases():
    rng = np.random.default_rng(7)
    for _ in range(200):
        u = rng.uniform(0.0, 25.0, int(rng.integers(1, 30)))
        c = rng.normal(0.0, 1.0, 6) * 10.0 ** rng.integers(-6, 2, 6)
        stacked = c @ path_dp._basis_matrices(u, (0, 1, 2))
        for d in range(3):
            assert _same(stacked[d], path_dp.eval_quintic(c, u, d))
    # hand value: l = 1 + 2u + 3u^2 at u = 2: 17, l' = 14, l'' = 6
    c = np.array([1.0, 2.0, 3.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(c @ path_dp._basis_matrices(np.array([2.0]), (0, 1, 2)), [[17.0], [14.0], [6.0]])
