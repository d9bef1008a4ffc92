"""The speed QP's assembly kernels (planner/kernels/speed_qp_build.py) and the piecewise-jerk cost
kernel (planner/kernels/pj_cost.py) against their numpy references: bit-identical on random
inputs (with no constraints, infinite and NaN bounds, empty and one-knot arrays), hand-computed
values, and `solve_piecewise_jerk(checked=True)` giving the same solution as the checked call."""

from __future__ import annotations

import numpy as np
import pytest

from planner import kernels
from planner.kernels import pj_cost, speed_qp_build
from planner.kernels.ev_targets import vehicle_constants
from planner.piecewise_jerk import PiecewiseJerkProblem, objective_value, solve_piecewise_jerk
from planner.speed_targets import V_TAB, dist_tables
from planner.vehicle import load_vehicle


def _same(a, b) -> bool:
    """Bitwise equality of nested results (arrays compared with NaN == NaN, dtypes equal)."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


def _both(module, name: str, *args):
    """(reference result, compiled-dispatcher result) of ``module.name``."""
    ref = getattr(module, name + "_reference")(*args)
    prev = kernels.set_enabled(True)
    try:
        out = getattr(module, name)(*args)
    finally:
        kernels.set_enabled(prev)
    return ref, out


def _decel_inputs(rng, n_reg: int, K: int):
    lo = rng.uniform(-5.0, 120.0, (n_reg, K))
    lo[rng.random((n_reg, K)) < 0.3] = np.inf  # absent at some knots
    if n_reg > 1:
        lo[1] = np.inf  # a constraint absent over the whole horizon
    if n_reg > 2:
        lo[2, : K // 2] = np.nan
    gap = rng.uniform(0.0, 8.0, n_reg)
    vf = np.where(rng.random(n_reg) < 0.5, 0.0, rng.uniform(0.0, 15.0, n_reg))
    s = np.sort(rng.uniform(0.0, 100.0, K))
    v = rng.uniform(-0.5, 25.0, K)
    if K > 3:
        v[3] = np.nan
    return lo, gap, vf, s, v


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("energy", [True, False])
def test_decel_zone_equals_reference(seed, energy):
    rng = np.random.default_rng(seed)
    veh = load_vehicle()
    d1t = dist_tables(veh, 0)[0] if energy else V_TAB
    for n_reg, K in ((0, 81), (1, 81), (4, 81), (3, 1), (2, 0)):
        args = (*_decel_inputs(rng, n_reg, K), energy, d1t, V_TAB, 2.0 * 1.5)
        ref, out = _both(speed_qp_build, "decel_zone", *args)
        assert _same(ref, out), (n_reg, K)
    assert ref[0].dtype == bool


def test_decel_zone_hand_computed():
    """Baseline (kinematic) d1 = (v^2 - vf^2) / (2 b): at v = 10 m/s, b = 2, vf = 0: 25 m. A stop
    line at 40 m with a 2 m gap: the knot at s = 13 (gap 25) is in the zone, s = 12.9 not."""
    lo = np.array([[40.0, 40.0, 40.0]])
    s = np.array([12.9, 13.0, 20.0])
    v = np.array([10.0, 10.0, 0.1])  # the last is slower than vf + 0.2: never in a zone
    for flag in (False, True):
        prev = kernels.set_enabled(flag)
        try:
            zone, vfin = speed_qp_build.decel_zone(lo, np.array([2.0]), np.array([0.0]), s, v, False, V_TAB,
                                                   V_TAB, 4.0)
        finally:
            kernels.set_enabled(prev)
        assert zone.tolist() == [False, True, False]
        assert vfin.tolist() == [np.inf, 0.0, np.inf]


@pytest.mark.parametrize("seed", range(12))
def test_extend_zone_equals_reference(seed):
    rng = np.random.default_rng(seed)
    for K in (81, 1, 5):
        zone = rng.random(K) < 0.1
        vfin = np.where(zone, rng.uniform(0.0, 10.0, K), np.inf)
        v_dp = rng.uniform(0.0, 20.0, K)
        v_ref0 = rng.uniform(0.0, 20.0, K)
        v_raw = v_ref0 + rng.uniform(-0.2, 0.2, K)
        if K > 4:
            v_ref0[4] = np.nan
            vfin[2] = np.nan
        for over_speed, v_final in ((False, 8.0), (True, 8.0), (True, np.nan)):
            ref, out = _both(speed_qp_build, "extend_zone", zone, vfin, v_dp, v_ref0, v_raw, over_speed, v_final)
            assert _same(ref, out), (K, over_speed, v_final)


def test_extend_zone_hand_computed():
    """The zone holds from its first knot on with the running-minimum final speed; a knot above
    its target (v_dp > v_ref0 + 0.3) before it aims at the lowest target ahead."""
    zone = np.array([False, False, True, False])
    vfin = np.array([np.inf, np.inf, 5.0, 7.0])
    v_dp = np.array([10.0, 10.0, 10.0, 10.0])
    v_ref0 = np.array([9.0, 12.0, 11.0, 12.0])  # knot 0 is above its target
    for flag in (False, True):
        prev = kernels.set_enabled(flag)
        try:
            z, f = speed_qp_build.extend_zone(zone, vfin, v_dp, v_ref0, v_ref0, False, 0.0)
        finally:
            kernels.set_enabled(prev)
        assert z.tolist() == [True, False, True, True]
        assert f.tolist() == [9.0, 0.0, 5.0, 5.0]


@pytest.mark.parametrize("seed", range(8))
def test_progress_reference_equals_reference(seed):
    rng = np.random.default_rng(seed)
    for K in (81, 1, 2):
        s_hi = rng.uniform(0.0, 150.0, K)
        v_tar = rng.uniform(0.0, 25.0, K) * 10.0 ** rng.uniform(-3, 1, K)
        if K > 2:
            s_hi[1] = np.inf
            v_tar[0] = np.nan if seed % 2 else v_tar[0]
        ref, out = _both(speed_qp_build, "progress_reference", s_hi, v_tar, 0.1)
        assert _same(ref, out)
    # hand-computed: s_ref = 0.1 x (0, 10, 30), the last capped at 2.5
    prev = kernels.set_enabled(True)
    try:
        out = speed_qp_build.progress_reference(np.array([5.0, 5.0, 2.5]), np.array([10.0, 20.0, 99.0]), 0.1)
    finally:
        kernels.set_enabled(prev)
    assert out.tolist() == [0.0, 1.0, 2.5]


@pytest.mark.parametrize("seed", range(8))
def test_traction_cap_equals_reference(seed):
    rng = np.random.default_rng(seed)
    veh = load_vehicle()
    v = rng.uniform(-1.0, 35.0, 81)
    v[5] = np.nan
    grade = rng.uniform(-0.12, 0.12, 81)
    ref, out = _both(speed_qp_build, "traction_cap", v, grade, veh, 2.0)
    assert _same(ref, out)
    # hand-computed at v = 20 m/s on the flat: (P / 20 - drag - rolling) / m_i
    k = vehicle_constants(veh)
    expect = max(min(2.0, (veh.peak_wheel_power_w / 20.0 - k[0] * 400.0 - k[1]) / k[3]), 0.1)
    prev = kernels.set_enabled(True)
    try:
        got = speed_qp_build.traction_cap(np.array([20.0]), np.array([0.0]), veh, 2.0)[0]
    finally:
        kernels.set_enabled(prev)
    assert got == pytest.approx(expect, rel=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_dp_profile_equals_reference(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(81) * 0.1
    dp_t = np.arange(9) * 1.0
    dp_s = np.concatenate([[0.0], np.cumsum(rng.uniform(0.0, 20.0, 8))])
    ref, out = _both(speed_qp_build, "dp_profile", t, dp_t, dp_s, 12.0)
    assert _same(ref, out)
    # outside the DP's times, NaN times, uneven and repeated DP times (the numpy fallback)
    t2 = np.concatenate([[-1.0, np.nan], t, [9.5]])
    ref, out = _both(speed_qp_build, "dp_profile", t2, dp_t, dp_s, 12.0)
    assert _same(ref, out)
    dp_t2 = np.array([0.0, 1.0, 1.0, 3.0, 8.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        ref, out = _both(speed_qp_build, "dp_profile", t, dp_t2, dp_s[:5], 3.0)
    assert _same(ref, out)
    # hand-computed: s(0.5) halfway along the first edge, v at the first edge's midpoint = its speed
    prev = kernels.set_enabled(True)
    try:
        s, v = speed_qp_build.dp_profile(np.array([0.5, 1.5]), np.array([0.0, 1.0, 2.0]),
                                         np.array([0.0, 10.0, 30.0]), 8.0)
    finally:
        kernels.set_enabled(prev)
    assert s.tolist() == [5.0, 20.0]
    assert v.tolist() == [10.0, 20.0]  # the edges' speeds 10 and 20 m/s sit at t = 0.5 and 1.5


@pytest.mark.parametrize("seed", range(10))
def test_cost_terms_equal_reference(seed):
    rng = np.random.default_rng(seed)
    for n in (2, 7, 8, 81, 128, 129, 300, 1000):
        base = rng.uniform(0.0, 2.0, 3)
        arrs = [rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3, n) for _ in range(6)]
        arrs[5] = np.zeros(n)  # an all-zero weight: the term does not count
        if n > 10:
            arrs[0][3] = np.inf  # an infinite reference under a weight
        for has in ([True, True, True], [False, True, True], [True, False, False]):
            ref, out = _both(pj_cost, "cost_terms", base, *arrs, np.array(has))
            assert _same(ref[:2], out[:2]) and (ref[2] == out[2] or (np.isnan(ref[2]) and np.isnan(out[2]))), n
            assert type(out[2]) is float


def test_cost_terms_hand_computed():
    """w (x - r)^2 with w = 2, r = 3 at two knots: diag += 2, lin = -12, constant 2 x 18 = 36."""
    two, r = np.full(2, 2.0), np.full(2, 3.0)
    zero = np.zeros(2)
    prev = kernels.set_enabled(True)
    try:
        diag, lin, const = pj_cost.cost_terms(np.array([1.0, 0.0, 0.5]), r, two, zero, zero, zero, zero,
                                              np.array([True, False, True]))
    finally:
        kernels.set_enabled(prev)
    assert diag.tolist() == [3.0, 3.0, 0.0, 0.0, 0.5, 0.5]
    assert lin.tolist() == [-12.0, -12.0, 0.0, 0.0, 0.0, 0.0]
    assert const == 36.0


def _problem(rng, n: int = 81) -> PiecewiseJerkProblem:
    v = rng.uniform(5.0, 15.0, n)
    return PiecewiseJerkProblem(
        n=n, step=0.1, x_init=(0.0, float(v[0]), 0.0), x_bounds=(np.zeros(n), np.full(n, 200.0)),
        dx_bounds=(np.zeros(n), np.full(n, 20.0)), ddx_bounds=(np.full(n, -4.0), np.full(n, 2.0)),
        dddx_bounds=(-4.0, 2.0), w_dddx=1.0, dx_ref=v, w_dx_ref=rng.uniform(0.5, 2.0, n),
        ddx_ref=np.zeros(n), w_ddx_ref=1.0, x_ref=np.cumsum(v) * 0.1, w_x_ref=0.01)


@pytest.mark.parametrize("seed", range(3))
def test_checked_solve_equals_the_checked_one(seed):
    prob = _problem(np.random.default_rng(seed))
    a = solve_piecewise_jerk(prob)
    b = solve_piecewise_jerk(prob, checked=True)
    assert a.ok and b.ok
    assert _same((a.x, a.dx, a.ddx, a.dddx), (b.x, b.dx, b.ddx, b.dddx)) and a.objective == b.objective
    # the objective from the folded cost terms is the cost written out
    x, dx, ddx = a.x, a.dx, a.ddx
    direct = (np.sum(prob.w_x_ref * (x - prob.x_ref) ** 2) + np.sum(prob.w_dx_ref * (dx - prob.dx_ref) ** 2)
              + np.sum(1.0 * ddx ** 2) + np.sum((np.diff(ddx) / 0.1) ** 2))
    assert objective_value(prob, x, dx, ddx) == pytest.approx(direct, rel=1e-9)


def test_unchecked_solve_still_reports_conflicts():
    n = 10
    prob = PiecewiseJerkProblem(n=n, step=0.1, x_init=(0.0, 1.0, 0.0), x_bounds=(np.ones(n), np.zeros(n)),
                                dx_bounds=(np.zeros(n), np.full(n, 5.0)),
                                ddx_bounds=(np.full(n, -3.0), np.full(n, 2.0)),
                                dddx_bounds=(-4.0, 2.0))
    sol = solve_piecewise_jerk(prob)
    assert not sol.ok and sol.status == "bound_conflict" and sol.conflicts


@pytest.mark.parametrize("seed", range(6))
def test_knot_weights_equal_reference(seed):
    rng = np.random.default_rng(seed)
    for K in (81, 1, 0):
        zone = rng.random(K) < 0.4
        td, md, tb, mb = (rng.uniform(-2.0, 2.0, K) for _ in range(4))
        if K > 3:
            td[2] = np.nan
        w = rng.uniform(0.0, 5.0, 6)
        ref, out = _both(speed_qp_build, "knot_weights", zone, td, md, tb, mb, w)
        assert _same(ref, out), K
    zone = np.array([True, False])
    prev = kernels.set_enabled(True)
    try:
        a, wa, wr, wp = speed_qp_build.knot_weights(zone, np.array([-1.0, -1.0]), np.array([1.0, 0.3]),
                                                    np.array([0.5, 0.5]), np.array([0.3, 1.0]),
                                                    np.array([2.0, 4.0, 1.0, 3.0, 0.1, 0.2]))
    finally:
        kernels.set_enabled(prev)
    assert a.tolist() == [-1.0, 0.5] and wa.tolist() == [2.0, 4.0]
    assert wr.tolist() == [1.0, 3.0] and wp.tolist() == [0.1, 0.2]
