"""The speed DP's table construction (`planner.kernels.speed_dp_build`, `planner.speed_dp`):
compiled == numpy reference bit for bit on random inputs (regions of every mode, absent and
infinite bounds, zones, no regions at all), a hand-computed tiny grid, and the batched region
inputs equal to the per-region formulas."""

from __future__ import annotations

import numpy as np
import pytest

from planner import kernels
from planner.config import baseline_config, ehmpp_config
from planner.kernels import speed_dp_build
from planner.kernels.speed_dp_tables import BIG, BIG_D2
from planner.phases import select_phase, slow_distances, trigger_distance
from planner.speed_dp import build_dp_problem, solve_speed_dp, vi_tab_for
from planner.spat import stop_need
from planner.st_graph import StGraph, StRegion
from planner.vehicle import load_vehicle


def _same(a, b) -> bool:
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


def _random_args(seed: int, m: int | None = None, z: int | None = None):
    rng = np.random.default_rng(seed)
    R, V, K = int(rng.integers(2, 40)), int(rng.integers(2, 20)), int(rng.integers(1, 9))
    ds, dt = float(rng.uniform(0.5, 3.0)), float(rng.choice([0.5, 1.0]))
    sg, vg = np.arange(R) * ds, np.arange(V) * ds / dt
    da = np.arange(-int(rng.integers(1, 4)), int(rng.integers(1, 3)) + 1)
    vt = rng.uniform(3, 25, R)
    cap = rng.uniform(0, 30, (K, R))
    cap[rng.uniform(size=cap.shape) < 0.3] = np.inf  # nothing caps there
    cap[rng.uniform(size=cap.shape) < 0.05] = np.nan
    lim = np.repeat(rng.uniform(5, 30, R // 3 + 1), 3)[:R]
    pred = np.clip(np.arange(R)[:, None] - np.arange(V)[None, :], 0, R - 1)
    tgt = (rng.uniform(-2, 2, V + 1), rng.choice([0.3, 1.0], V + 1), rng.uniform(-2, 0, V + 1),
           rng.choice([0.3, 1.0], V + 1))
    sc = np.array([rng.uniform(0, 20), ds, dt, 3.0, 7.0, 2.0, 0.3, 40.0, 1.5, 4.0])
    m = int(rng.integers(0, 4)) if m is None else m
    rc_k = np.empty((m, 2, K))
    rc_k[:, 0] = rng.uniform(-5, 40, (m, K))
    rc_k[:, 0][rng.uniform(size=(m, K)) < 0.2] = np.nan  # region absent at some columns
    rc_k[:, 0][rng.uniform(size=(m, K)) < 0.05] = np.inf
    rc_k[:, 1] = rc_k[:, 0] + rng.uniform(2, 10, (m, K))
    rc_v = np.empty((m, 4, V))
    rc_v[:, 1] = rng.uniform(0, 10, (m, V))
    rc_v[:, 0] = rc_v[:, 1] + rng.uniform(0, 30, (m, V))
    rc_v[:, 2] = rng.uniform(size=(m, V)) < 0.7
    rc_v[:, 3] = rng.uniform(0, 30, (m, V))
    rc_i = np.column_stack([rng.integers(0, 3, m), rng.uniform(size=m) < 0.5]).astype(np.int64).reshape(m, 2)
    z = int(rng.integers(0, 3)) if z is None else z
    zn_k = rng.uniform(-5, 40, (z, K))
    zn_k[rng.uniform(size=zn_k.shape) < 0.2] = np.inf
    zn_v = np.empty((z, 2, V))
    zn_v[:, 0] = rng.uniform(0, 30, (z, V))
    zn_v[:, 1] = rng.uniform(size=(z, V)) < 0.7
    return (vg, sg, vt, cap, lim, pred, vi_tab_for(da, V), da, np.minimum(np.arange(R), V - 1), *tgt, sc, bool(rng.uniform() < 0.2), rc_k, rc_v, rc_i, zn_k, zn_v)


@pytest.mark.parametrize("seed", range(40))
def test_problem_tables_compiled_equals_reference(seed):
    args = _random_args(seed)
    assert _same(speed_dp_build.problem_tables_reference(*args), speed_dp_build._problem_tables_compiled(*args))


@pytest.mark.parametrize("m,z", [(0, 0), (3, 0), (0, 2)])
def test_problem_tables_without_regions_or_zones(m, z):
    for seed in range(5):
        args = _random_args(100 + seed, m, z)
        assert _same(speed_dp_build.problem_tables_reference(*args), speed_dp_build._problem_tables_compiled(*args))


def test_problem_tables_detect_a_changed_operation():
    """The comparison can fail: a last-bit change of one weight changes the tables."""
    args = list(_random_args(7, 2, 1))
    sc = args[13].copy()
    sc[8] = np.nextafter(sc[8], np.inf)
    ref = speed_dp_build.problem_tables_reference(*args)
    args[13] = sc
    assert not _same(ref, speed_dp_build._problem_tables_compiled(*args))


@pytest.mark.parametrize("compiled", [False, True])
def test_problem_tables_hand_computed(compiled):
    """R = 2 rows (s = 0, 2), V = 2 speeds (0, 2 m/s), K = 1, ds = 2, dt = 1, steps da = -1..1;
    one stop bound at s = 1 with d1 = 3, d2 = 0.5, closing at every speed, terminal check."""
    vg, sg = np.array([0.0, 2.0]), np.array([0.0, 2.0])
    vt, cap = np.array([2.0, 1.0]), np.array([[np.inf, 0.5]])
    lim = np.array([10.0, 1.0])
    pred = np.clip(np.arange(2)[:, None] - np.arange(2)[None, :], 0, 1)
    da = np.array([-1, 0, 1])
    tgt = np.array([[0.0, -1.0, 0.5], [1.0, 1.0, 1.0], [0.0, -0.5, -0.5], [0.3, 1.0, 1.0]])  # tb, mb, td, md
    sc = np.array([1.0, 2.0, 1.0, 3.0, 7.0, 2.0, 0.5, 10.0, 1.5, 4.0])
    rc_k = np.array([[[1.0], [np.nan]]])
    rc_v = np.array([[[3.0, 3.0], [0.5, 0.5], [1.0, 1.0], [0.0, 5.0]]])
    rc_i = np.array([[0, 1]], np.int64)
    args = (vg, sg, vt, cap, lim, pred, vi_tab_for(da, 2), da, np.array([0, 1]), *tgt, sc, False, rc_k, rc_v, rc_i,
            np.zeros((0, 1)), np.zeros((0, 2, 2)))
    fn = speed_dp_build._problem_tables_compiled if compiled else speed_dp_build.problem_tables_reference
    node, zone, acc_b, acc_d, acc1_b, acc1_d, top = fn(*args)
    # vref: column 1 = min(vt, cap) = [2, 0.5]; column 0 a copy.
    # Row 1 (s = 2): limit min(1, lim[pred]); speed 2 over the limit 1 by 1 <= tol ds/dt + (v0 - 1)_+ = 2:
    # over cost 3 * 1 * 1 = 3, not hard. Row 0: limit 10, nothing over.
    assert node[0, 0, 1] == 2.0 * (2.0 - 2.0) ** 2  # w_ref (v - vref)^2 dt + 0
    assert node[0, 1, 1] == 2.0 * 1.5 ** 2 + 3.0
    # Obstacle at column 1: dd = 1 - s. Row 0 (dd = 1): in [d2, d1) closing: 10 (1/1.5 - 1/3.5);
    # terminal need 0 / 5: at speed 2 need 5 > 1: + BIG_D2 (1 + 5 - 1).
    assert node[1, 0, 0] == 2.0 * 2.0 ** 2 + 10.0 * (1.0 / 1.5 - 1.0 / 3.5)
    assert node[1, 0, 1] == 0.0 + 10.0 * (1.0 / 1.5 - 1.0 / 3.5) + BIG_D2 * 5.0
    # Row 1 (dd = -1, behind the bound): BIG (1 + 1) on top of the speed terms.
    assert node[1, 1, 1] == 2.0 * 1.5 ** 2 + 3.0 + BIG * 2.0
    assert not zone.any()
    # acc_base[i, v] = w_acc m[vi] (a_step[i] - t[vi])^2 dt, vi = clip(v - da[i], 0, 1).
    assert acc_b[2, 1] == 1.5 * 1.0 * (2.0 - 0.0) ** 2  # da = +1 into v = 1 from vi = 0
    assert acc_b[0, 0] == 1.5 * 1.0 * (-2.0 - (-1.0)) ** 2  # da = -1 into v = 0 from vi = 1
    assert acc_d[1, 0] == 4.0 * 0.3 * 0.0  # da = 0 at vi = 0: target 0, mask 0.3
    # first step from v0 = 1 (targets at v0: index V = 2): a1 = (vg[row] - 1) / 1
    assert acc1_b[1] == 1.5 * 1.0 * (1.0 - 0.5) ** 2 and acc1_d[0] == 4.0 * 1.0 * (-1.0 + 0.5) ** 2
    assert list(top) == [2.0 * 1.0, 2.0 * 1.0]  # w_ref (v - vt[-1])^2 dt


def _regions(t):
    n = len(t)
    stop = StRegion("stop:a", "stop_line", "stop_line", np.full(n, 60.0), np.full(n, 64.0), 0.0, "stop")
    lead = StRegion("L", "vehicle", "along", 35.0 + 4.0 * t, 40.0 + 4.0 * t, 4.0, "follow")
    lo = np.where(t < 3.0, 25.0, np.nan)
    cross = StRegion("C", "vehicle", "crossing", lo, lo + 6.0, 0.0, "yield")
    passing = StRegion("P", "vehicle", "along", 15.0 + 2.0 * t, 20.0 + 2.0 * t, 2.0, "overtake")
    spat = StRegion("spat:b", "stop_line", "stop_line", np.full(n, 80.0), np.full(n, 84.0), 0.0, "stop")
    spat.window_end_s = 4.0
    ignored = StRegion("I", "vehicle", "oncoming", np.full(n, 30.0), np.full(n, 33.0), -5.0, "ignore")
    gone = StRegion("G", "vehicle", "along", np.full(n, np.nan), np.full(n, np.nan), 3.0, "follow")
    return [stop, lead, cross, passing, spat, ignored, gone]


def _graph(cfg, regions):
    t = np.arange(cfg.n_knots) * cfg.dt_s
    return StGraph(t, regions(t) if callable(regions) else regions, np.array([0.0, 200.0, 500.0]),
                   np.array([15.0, 12.0, 15.0]), np.array([0.0, 0.02, -0.01]), 300.0)


@pytest.mark.parametrize("make_cfg", [ehmpp_config, baseline_config])
@pytest.mark.parametrize("v0", [0.0, 6.0, 14.0, 30.0])
def test_build_dp_problem_kernels_on_equals_off(make_cfg, v0):
    cfg, veh = make_cfg(), load_vehicle()
    for regions in (_regions, []):
        g = _graph(cfg, regions)
        ph = select_phase(v0, g, veh, cfg)
        prev = kernels.set_enabled(False)
        try:
            off = build_dp_problem(g, ph, v0, 0.3, veh, cfg)
        finally:
            kernels.set_enabled(prev)
        on = build_dp_problem(g, ph, v0, 0.3, veh, cfg)
        for name in ("node_cost", "zone", "acc_base", "acc_dec", "acc1_base", "acc1_dec", "top_cost", "da"):
            assert _same(getattr(on, name), getattr(off, name)), name
        assert (on.R, on.V, on.ds) == (off.R, off.V, off.ds)
        assert solve_speed_dp(on).rows == solve_speed_dp(off).rows


@pytest.mark.parametrize("v0", [0.0, 14.0])
def test_the_problem_carries_its_grid_index_and_the_dp_gives_what_a_lookup_gives(v0):
    """`build_dp_problem` hands its grid's index tables to the DP (no second cache lookup); a
    problem without them (built by hand) looks them up: the same profile either way."""
    import dataclasses

    cfg, veh = ehmpp_config(), load_vehicle()
    g = _graph(cfg, _regions)
    p = build_dp_problem(g, select_phase(v0, g, veh, cfg), v0, 0.3, veh, cfg)
    assert p.index is not None and p.index["idx"].shape == (len(p.da), p.R, p.V)
    a, b = solve_speed_dp(p), solve_speed_dp(dataclasses.replace(p, index=None))
    assert a.rows == b.rows and a.cost == b.cost and _same(a.s, b.s) and _same(a.v, b.v)


def test_batched_region_inputs_equal_per_region_formulas():
    """Each row of the batched distances is what the per-region call gives (bit for bit)."""
    from planner.speed_dp import _region_inputs, _zone_inputs  # the module's own helpers
    from planner.kernels.window_stats import window_stats
    cfg, veh = ehmpp_config(), load_vehicle()
    g = _graph(cfg, _regions)
    vg = np.arange(12) * 1.7
    t_idx = np.round(np.arange(1, 9) * 1.0 / cfg.dt_s).astype(int)
    half = int(round(0.5 / cfg.dt_s))
    half_ot = half + int(round(cfg.safety.overtake_time_s / cfg.dt_s))
    rc_k, rc_v, rc_i = _region_inputs(g.regions, vg, t_idx, half, half_ot, 0.02, veh, cfg)
    used = [r for r in g.regions if r.decision != "ignore" and r.id != "G"]
    assert rc_k.shape == (len(used), 2, 8) and list(rc_i[:, 0]) == [0, 0, 1, 2, 0]
    assert list(rc_i[:, 1]) == [1, 1, 0, 0, 1]
    for i, reg in enumerate(used):
        d1, d2 = slow_distances(vg, np.full(len(vg), reg.final_speed()), 0.02, veh, cfg)
        if reg.window_end_s is not None:
            d2 = np.maximum(d2, stop_need(vg, cfg.spat.safe_decel_mps2, cfg.spat.brake_delay_s))
            d1 = np.maximum(d1, d2)
        assert _same(rc_v[i, 0], d1) and _same(rc_v[i, 1], d2)
        win = window_stats(reg.lo, t_idx, half_ot if rc_i[i, 0] else half)
        assert _same(rc_k[i, 0], win - reg.hard_gap(cfg))
    zn_k, zn_v = _zone_inputs(g.regions, vg, t_idx, 0.02, veh, cfg)
    holds = [r for r in g.regions if r.holds_ego and np.isfinite(r.lo[t_idx]).any()]
    assert zn_k.shape == (len(holds), 8)
    for j, reg in enumerate(holds):
        d1 = trigger_distance(vg, np.full(len(vg), reg.final_speed()), 0.02, veh, cfg)
        assert _same(zn_v[j, 0], np.asarray(d1, float))
        assert _same(zn_v[j, 1] != 0, vg > reg.final_speed() + 0.2)
