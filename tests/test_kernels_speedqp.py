"""The speed QP stage's fused kernels against the code they replace, bit for bit:

- `planner.kernels.pj_direct` (check + cost fold + IPM in one call, `solve_piecewise_jerk`'s
  ``"pj_ipm"`` path with kernels on) against the unfused path (kernels off: `bound_conflicts`,
  the numpy cost fold, `PjData`, the backend registry), on random speed and path problems, with
  end-state terms, scalar weights, absent references, conflicting / NaN bounds, infeasible ones;
- `planner.kernels.speed_qp_caps.speed_caps` and `planner.kernels.speed_qp_valid.solution_check`
  against their numpy references (random inputs, NaN / inf, hand-computed values), the vehicle
  constants cache giving a fresh result for another vehicle;
- `planner.kernels.speed_qp_build.dp_profile`'s sorted-time walk against numpy's interp.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planner import kernels
from planner.kernels import pj_direct, speed_qp_build, speed_qp_caps, speed_qp_valid
from planner.piecewise_jerk import PiecewiseJerkProblem, solve_piecewise_jerk
from planner.vehicle import load_vehicle


def _same(a, b) -> bool:
    """Bitwise equality of nested results (arrays compared with NaN == NaN, dtypes equal)."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)


def _with_kernels(flag: bool, fn, *args, **kw):
    prev = kernels.set_enabled(flag)
    try:
        return fn(*args, **kw)
    finally:
        kernels.set_enabled(prev)


def _speed_problem(rng, n: int = 81) -> PiecewiseJerkProblem:
    v0 = float(rng.uniform(0.0, 20.0))
    v_ref = rng.uniform(0.0, 20.0, n)
    s_hi = np.full(n, 400.0)
    if rng.random() < 0.5:  # a stop ahead
        s_hi[rng.integers(10, n):] = float(rng.uniform(20.0, 150.0))
    w_ref = np.where(rng.random(n) < 0.3, 0.5, 2.0)
    return PiecewiseJerkProblem(
        n=n, step=0.1, x_init=(0.0, v0, float(rng.uniform(-1.0, 1.0))), x_bounds=(np.zeros(n), s_hi),
        dx_bounds=(np.zeros(n), np.maximum(rng.uniform(8.0, 25.0, n), v0 + 0.1)),
        ddx_bounds=(np.full(n, -6.0), rng.uniform(0.5, 2.0, n)), dddx_bounds=(-4.0, 2.0),
        w_dddx=float(rng.uniform(0.5, 5.0)), dx_ref=v_ref, w_dx_ref=w_ref, ddx_ref=rng.uniform(-1.0, 0.5, n),
        w_ddx_ref=rng.uniform(0.0, 3.0, n), x_ref=np.minimum(s_hi, np.cumsum(v_ref) * 0.1),
        w_x_ref=np.full(n, 0.01))


def _path_problem(rng, n: int = 60) -> PiecewiseJerkProblem:
    lo, hi = np.full(n, -2.0), np.full(n, 2.0)
    k = int(rng.integers(10, 40))
    lo[k:k + 10] = float(rng.uniform(-0.5, 1.0))
    lo[3] = -np.inf  # an absent bound
    return PiecewiseJerkProblem(
        n=n, step=1.0, x_init=(float(rng.uniform(-0.3, 0.3)), 0.0, 0.0), x_bounds=(lo, hi),
        dx_bounds=(np.full(n, -0.5), np.full(n, 0.5)), ddx_bounds=(np.full(n, -0.1), np.full(n, 0.1)),
        dddx_bounds=(-0.05, 0.05), w_x=1.0, w_dx=20.0, w_ddx=1000.0, w_dddx=5e4, x_ref=np.zeros(n),
        w_x_ref=100.0, end_state_ref=(float(rng.uniform(-1.0, 1.0)), 0.0, 0.0), w_end_state=(0.0, 50.0, 20.0))


def _solutions_same(a, b) -> bool:
    return (_same((a.x, a.dx, a.ddx, a.dddx), (b.x, b.dx, b.ddx, b.dddx)) and a.ok == b.ok
            and a.status == b.status and a.iterations == b.iterations and a.conflicts == b.conflicts
            and (a.objective == b.objective or (np.isnan(a.objective) and np.isnan(b.objective))))


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("make", [_speed_problem, _path_problem])
def test_fused_ipm_solve_equals_the_unfused_one(seed, make):
    p = make(np.random.default_rng(seed))
    fused = _with_kernels(True, solve_piecewise_jerk, p)
    plain = _with_kernels(False, solve_piecewise_jerk, p)
    assert fused.ok, fused.status
    assert _solutions_same(fused, plain)
    # the caller's checked flag skips only the check, not the answer
    assert _solutions_same(_with_kernels(True, solve_piecewise_jerk, p, checked=True), plain)


def test_fused_ipm_solve_variants_equal_the_unfused_one():
    rng = np.random.default_rng(7)
    p = _speed_problem(rng)
    n = p.n
    variants = {
        "no references": replace(p, x_ref=None, dx_ref=None, ddx_ref=None, w_dx=1.0),
        "scalar weights": replace(p, w_dx_ref=2.0, w_ddx_ref=0.5, w_x_ref=0.0),
        "all-zero weight": replace(p, w_ddx_ref=np.zeros(n)),
        "end state": replace(p, end_state_ref=(30.0, 5.0, 0.0), w_end_state=(1.0, 10.0, 0.0)),
        "list bounds": replace(p, dx_bounds=(0.0, 30.0)),
        "s conflict": replace(p, x_bounds=(np.full(n, 5.0), np.full(n, 1.0))),
        "nan bound": replace(p, ddx_bounds=(np.full(n, np.nan), p.ddx_bounds[1])),
        "initial state outside": replace(p, x_init=(0.0, 50.0, 0.0)),
        "jerk conflict": replace(p, dddx_bounds=(2.0, -2.0)),
        # a stop 1 m ahead at 15 m/s with the braking limited to 1 m/s^2: infeasible
        "infeasible": replace(p, x_init=(0.0, 15.0, 0.0), x_bounds=(np.zeros(n), np.full(n, 1.0)),
                              dx_bounds=(np.zeros(n), np.full(n, 20.0)), ddx_bounds=(np.full(n, -1.0), np.full(n, 2.0))),
    }
    for name, q in variants.items():
        fused = _with_kernels(True, solve_piecewise_jerk, q)
        plain = _with_kernels(False, solve_piecewise_jerk, q)
        assert _solutions_same(fused, plain), name
        if "conflict" in name or "nan" in name or "outside" in name:
            assert fused.status == "bound_conflict" and fused.conflicts, name
    assert not _with_kernels(True, solve_piecewise_jerk, variants["infeasible"]).ok


def test_fused_solve_hand_computed_optimum():
    """Tracking v = 10 from v0 = 10 with nothing else: the optimum is v = 10, a = 0, s = t v."""
    n = 11
    p = PiecewiseJerkProblem(n=n, step=0.1, x_init=(0.0, 10.0, 0.0), x_bounds=(np.zeros(n), np.full(n, 100.0)),
                             dx_bounds=(np.zeros(n), np.full(n, 20.0)), ddx_bounds=(np.full(n, -3.0), np.full(n, 2.0)),
                             dddx_bounds=(-4.0, 2.0), w_dddx=1.0, dx_ref=np.full(n, 10.0), w_dx_ref=1.0)
    sol = _with_kernels(True, solve_piecewise_jerk, p)
    assert sol.ok
    assert np.allclose(sol.dx, 10.0, atol=1e-6) and np.allclose(sol.ddx, 0.0, atol=1e-6)
    assert np.allclose(sol.x, np.arange(n), atol=1e-6)
    assert abs(sol.objective) < 1e-8  # every term zero at the optimum


def test_fused_solve_hands_a_stalled_ipm_to_the_backend(monkeypatch):
    """A numerics / max-iterations stop inside the fused call goes the unfused way (the backend,
    which retries with PIQP): the answer is the backend's."""
    from planner.kernels import pj_ipm
    from planner.pj_backends import ipm, piqp_direct

    p = _speed_problem(np.random.default_rng(3))
    real = pj_direct.solve_direct
    monkeypatch.setattr(pj_direct, "solve_direct", lambda *a: (pj_ipm.NUMERICAL, *real(*a)[1:]))
    real_ipm = pj_ipm.solve
    monkeypatch.setattr(ipm.pj_ipm, "solve", lambda *a, **k: {**real_ipm(*a, **k), "status": "numerics"})
    piqp_direct.clear_cache()
    fused = _with_kernels(True, solve_piecewise_jerk, p)
    piqp_direct.clear_cache()
    plain = _with_kernels(False, solve_piecewise_jerk, p)
    piqp_direct.clear_cache()
    assert fused.ok and _solutions_same(fused, plain)
    direct = solve_piecewise_jerk(p, solver="piqp")
    assert np.array_equal(fused.x, direct.x)  # PIQP's answer


def _caps_inputs(rng, K: int = 81, with_cap: bool = True):
    t = np.arange(K) * 0.1
    lim = rng.uniform(5.0, 20.0, K)
    v_raw = rng.uniform(4.0, 20.0, K)
    v_dp = rng.uniform(-1.0, 25.0, K)
    grade = rng.uniform(-0.08, 0.08, K)
    cap = rng.uniform(0.0, 15.0, K) if with_cap else None
    if K > 5:
        lim[4] = np.nan
        v_dp[5] = np.nan
        if cap is not None:
            cap[2] = np.inf
    return lim, v_raw, t, v_dp, grade, cap


@pytest.mark.parametrize("seed", range(10))
def test_speed_caps_equal_reference(seed):
    rng = np.random.default_rng(seed)
    veh = load_vehicle()
    for K, with_cap in ((81, True), (81, False), (1, True), (2, False)):
        lim, v_raw, t, v_dp, grade, cap = _caps_inputs(rng, K, with_cap)
        for add, cruise, v0, a0 in ((0.0, False, 8.0, 0.0), (1.0, True, 25.0, 1.5), (0.0, True, 0.0, -0.5)):
            args = (lim, v_raw, add, cruise, v0, a0, t, 0.1, 1.25, -4.0, cap, veh.max_decel_mps2, v_dp, grade,
                    veh, 2.0, veh.max_decel_mps2)
            ref = speed_qp_caps.speed_caps_reference(*args)
            out = _with_kernels(True, speed_qp_caps.speed_caps, *args)
            assert _same(tuple(ref), tuple(out)), (K, with_cap, add, cruise)
    # an over-speed lifts the limit (v0 25 m/s under a 10 m/s limit)
    lim = np.full(81, 10.0)
    out = _with_kernels(True, speed_qp_caps.speed_caps, lim, lim, 0.0, False, 25.0, 0.0, np.arange(81) * 0.1, 0.1,
                        1.25, -4.0, None, 8.0, lim, np.zeros(81), veh, 2.0, 1.5)
    assert out.lifted and out.lim0 == 10.0 and out.v_hi[0] == 25.0 + 0.02  # the slowdown + 0.02


def test_speed_caps_hand_computed():
    """Limit 10 m/s, v0 = 5 at rest acceleration, a clearance cap of 3 m/s from knot 20 on with
    full braking at 8 m/s^2: v_hi = 10 before, max(3, max(5 - 8 (t - 0.1), 0) + 0.02) after;
    a_lo = -1.5; no lift."""
    veh = load_vehicle()
    K = 41
    t = np.arange(K) * 0.1
    lim = np.full(K, 10.0)
    cap = np.where(np.arange(K) >= 20, 3.0, np.inf)
    out = _with_kernels(True, speed_qp_caps.speed_caps, lim, lim, 0.0, False, 5.0, 0.0, t, 0.1, 1.25, -4.0, cap,
                        8.0, np.full(K, 5.0), np.zeros(K), veh, 2.0, 1.5)
    assert not out.lifted
    assert out.v_hi[:20].tolist() == [10.0] * 20 and out.v_hi[20:].tolist() == [3.0] * 21
    assert out.v_limit.tolist() == out.v_hi.tolist() and out.a_lo.tolist() == [-1.5] * K
    # the traction cap at 5 m/s is the planning limit 2 m/s^2 for this car
    assert out.a_hi.tolist() == [2.0] * K


def test_speed_caps_vehicle_cache_gives_a_fresh_result():
    rng = np.random.default_rng(1)
    lim, v_raw, t, v_dp, grade, cap = _caps_inputs(rng)
    a = load_vehicle()
    b = replace(a, motor_power_w=a.motor_power_w * 0.3, mass_kg=a.mass_kg * 1.4)
    for veh in (a, b, a):
        args = (lim, v_raw, 0.0, False, 10.0, 0.0, t, 0.1, 1.25, -4.0, cap, 8.0, np.abs(v_dp) + 5.0, grade, veh, 5.0, 8.0)
        assert _same(tuple(speed_qp_caps.speed_caps_reference(*args)),
                     tuple(_with_kernels(True, speed_qp_caps.speed_caps, *args)))
    out_a = _with_kernels(True, speed_qp_caps.speed_caps, *args[:14], a, 5.0, 8.0)
    out_b = _with_kernels(True, speed_qp_caps.speed_caps, *args[:14], b, 5.0, 8.0)
    assert not np.array_equal(out_a.a_hi, out_b.a_hi)  # the weaker, heavier car accelerates less


@pytest.mark.parametrize("seed", range(8))
def test_solution_check_equals_reference(seed):
    rng = np.random.default_rng(seed)
    for K in (81, 1, 0):
        x = np.sort(rng.uniform(0.0, 50.0, K))
        dx = rng.uniform(-0.02, 15.0, K)
        lo, hi = x - rng.uniform(-0.1, 1.0, K), x + rng.uniform(-0.1, 1.0, K)
        for mod in range(5):
            xx, dd, ll = x.copy(), dx.copy(), lo.copy()
            if K and mod == 1:
                xx[K // 2] = np.nan
            if K and mod == 2:
                dd[-1] = np.inf
            if K and mod == 3:
                ll[0] = np.nan  # a NaN bound compares false: not a violation
            if mod == 4:
                dd = np.abs(dd)
            args = (xx, dd, ll, hi, 0.05, -0.011)
            ref = speed_qp_valid.solution_check_reference(*args)
            assert _with_kernels(True, speed_qp_valid.solution_check, *args) == ref, (K, mod)
    # hand-computed codes
    x = np.array([0.0, 1.0, 2.0])
    ok = (x, np.ones(3), x - 1.0, x + 1.0, 0.05, -0.011)
    assert _with_kernels(True, speed_qp_valid.solution_check, *ok) == speed_qp_valid.VALID
    assert _with_kernels(True, speed_qp_valid.solution_check, x, np.array([1.0, -0.02, 1.0]), x - 1, x + 1, 0.05,
                         -0.011) == speed_qp_valid.NEGATIVE_SPEED
    assert _with_kernels(True, speed_qp_valid.solution_check, x, np.ones(3), x - 1, x - 0.06, 0.05,
                         -0.011) == speed_qp_valid.OUTSIDE_S_BOUNDS
    assert _with_kernels(True, speed_qp_valid.solution_check, x, np.ones(3), x - 1, x - 0.04, 0.05,
                         -0.011) == speed_qp_valid.VALID
    assert _with_kernels(True, speed_qp_valid.solution_check, np.array([0.0, np.nan, 1.0]), np.array([-5.0, 1, 1]),
                         x - 1, x + 1, 0.05, -0.011) == speed_qp_valid.NON_FINITE
    # scalar bounds: the numpy path broadcasts them
    assert speed_qp_valid.solution_check(x, np.ones(3), 0.0, 1.5, 0.05, -0.011) == speed_qp_valid.OUTSIDE_S_BOUNDS


@pytest.mark.parametrize("seed", range(8))
def test_dp_profile_walk_equals_numpy_interp(seed):
    """Uneven DP times, query times with repeats, before / after the DP's span, on a knot: the
    walk's index is the bisection's, so the numbers are numpy's."""
    rng = np.random.default_rng(seed)
    dp_t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 2.0, 12))])
    dp_s = np.concatenate([[0.0], np.cumsum(rng.uniform(0.0, 20.0, 12))])
    t = np.sort(np.concatenate([rng.uniform(-0.5, dp_t[-1] + 1.0, 70), dp_t[[2, 5]], dp_t[[5]], [dp_t[-1]]]))
    ref = speed_qp_build.dp_profile_reference(t, dp_t, dp_s, 7.0)
    out = _with_kernels(True, speed_qp_build.dp_profile, t, dp_t, dp_s, 7.0)
    assert _same(ref, out)
    assert np.array_equal(out[0], np.interp(t, dp_t, dp_s))
    # unsorted query times: the bisection per knot (same numbers)
    t2 = rng.permutation(t)
    assert _same(speed_qp_build.dp_profile_reference(t2, dp_t, dp_s, 7.0),
                 _with_kernels(True, speed_qp_build.dp_profile, t2, dp_t, dp_s, 7.0))


@pytest.mark.parametrize("seed", range(6))
def test_knot_targets_equal_the_two_references(seed):
    """`knot_targets` = `knot_weights` + `progress_reference` (random, NaN, one knot, none)."""
    rng = np.random.default_rng(seed)
    for K in (81, 1, 0):
        zone = rng.random(K) < 0.4
        td, md, tb, mb = (rng.uniform(-2.0, 2.0, K) for _ in range(4))
        s_hi, v_tar = rng.uniform(0.0, 100.0, K), rng.uniform(0.0, 20.0, K)
        if K > 3:
            td[2], v_tar[1], s_hi[3] = np.nan, np.inf, np.nan
        w = rng.uniform(0.0, 5.0, 6)
        ref = (*speed_qp_build.knot_weights_reference(zone, td, md, tb, mb, w),
               speed_qp_build.progress_reference_reference(s_hi, v_tar, 0.1))
        out = _with_kernels(True, speed_qp_build.knot_targets, zone, td, md, tb, mb, w, s_hi, v_tar, 0.1)
        assert _same(tuple(ref), tuple(out)), K
    # hand-computed: knot 0 in the zone, knot 1 not; s_ref = min(s_hi, 0.1 x [0, v0])
    out = _with_kernels(True, speed_qp_build.knot_targets, np.array([True, False]), np.array([-1.0, -1.0]),
                        np.array([1.0, 1.0]), np.array([0.5, 0.5]), np.array([1.0, 0.0]),
                        np.array([2.0, 3.0, 4.0, 5.0, 6.0, 7.0]), np.array([10.0, 0.5]), np.array([10.0, 8.0]), 0.1)
    assert [x.tolist() for x in out] == [[-1.0, 0.5], [2.0, 0.0], [4.0, 5.0], [6.0, 7.0], [0.0, 0.5]]
