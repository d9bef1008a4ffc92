"""Piecewise-jerk QP: constraint residuals, hand-known optima, an independent KKT solve, conflicts."""

from __future__ import annotations

import numpy as np
import pytest

from planner.piecewise_jerk import (
    PiecewiseJerkProblem,
    bound_conflicts,
    objective_value,
    solve_piecewise_jerk,
)

TOL = 1e-6


def _box(n: int, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    return np.full(n, lo), np.full(n, hi)


def _path_problem(n: int = 120, step: float = 1.0) -> PiecewiseJerkProblem:
    """A path-like problem whose corridor forces a swerve: x >= 0.8 on knots 40..60."""
    xlo, xhi = _box(n, -1.5, 1.5)
    xlo[40:61] = 0.8
    return PiecewiseJerkProblem(
        n=n, step=step, x_init=(0.1, 0.0, 0.0), x_bounds=(xlo, xhi), dx_bounds=_box(n, -0.5, 0.5),
        ddx_bounds=_box(n, -0.05, 0.05), dddx_bounds=(-0.01, 0.01),
        w_x=1.0, w_dx=20.0, w_ddx=1000.0, w_dddx=50000.0, x_ref=np.zeros(n), w_x_ref=100.0)


def _speed_problem(n: int = 81, dt: float = 0.1) -> PiecewiseJerkProblem:
    """A speed-like problem: cruise at 13 m/s requested, s capped at 20 m (a stop ahead)."""
    return PiecewiseJerkProblem(
        n=n, step=dt, x_init=(0.0, 10.0, 0.0), x_bounds=_box(n, 0.0, 20.0), dx_bounds=_box(n, 0.0, 15.0),
        ddx_bounds=_box(n, -6.0, 2.0), dddx_bounds=(-8.0, 4.0), w_ddx=1.0, w_dddx=3.0,
        dx_ref=np.full(n, 13.0), w_dx_ref=100.0)


def _residuals(p: PiecewiseJerkProblem, x: np.ndarray, dx: np.ndarray, ddx: np.ndarray) -> dict[str, float]:
    h = p.step
    vel = dx[1:] - dx[:-1] - h / 2 * (ddx[:-1] + ddx[1:])
    pos = x[1:] - x[:-1] - h * dx[:-1] - h * h / 3 * ddx[:-1] - h * h / 6 * ddx[1:]
    jerk = np.diff(ddx) / h
    out = {
        "vel": np.max(np.abs(vel)), "pos": np.max(np.abs(pos)),
        "init": np.max(np.abs(np.array([x[0], dx[0], ddx[0]]) - np.array(p.x_init))),
        "jerk": max(np.max(jerk - p.dddx_bounds[1]), np.max(p.dddx_bounds[0] - jerk), 0.0) * h,
    }
    for name, v, (lo, hi) in (("x", x, p.x_bounds), ("dx", dx, p.dx_bounds), ("ddx", ddx, p.ddx_bounds)):
        out[name] = max(np.max(v - hi), np.max(lo - v), 0.0)
    return {k: float(v) for k, v in out.items()}


@pytest.mark.parametrize("make", [_path_problem, _speed_problem])
@pytest.mark.parametrize("scale", [True, False])
def test_solution_satisfies_bounds_and_dynamics(make, scale):
    p = make()
    sol = solve_piecewise_jerk(p, scale=scale)
    assert sol.ok and sol.status == "solved"
    assert sol.iterations > 0
    assert sol.dddx.shape == (p.n - 1,)
    res = _residuals(p, sol.x, sol.dx, sol.ddx)
    assert all(v < TOL for v in res.values()), res
    assert sol.objective == pytest.approx(objective_value(p, sol.x, sol.dx, sol.ddx), rel=1e-9)
    np.testing.assert_allclose(sol.dddx, np.diff(sol.ddx) / p.step)


def test_corridor_is_actually_active():
    """The swerve problem must press against the x >= 0.8 bound (otherwise the test is vacuous)."""
    p = _path_problem()
    sol = solve_piecewise_jerk(p)
    assert np.min(sol.x[40:61]) == pytest.approx(0.8, abs=1e-5)
    assert abs(sol.x[-1]) < 0.2  # comes back toward the reference after the obstacle


def test_scaling_does_not_change_the_answer():
    p = _speed_problem()
    a = solve_piecewise_jerk(p, scale=True)
    b = solve_piecewise_jerk(p, scale=False)
    np.testing.assert_allclose(a.x, b.x, atol=1e-4)
    np.testing.assert_allclose(a.dx, b.dx, atol=1e-4)
    assert a.objective == pytest.approx(b.objective, rel=1e-6)


def test_feasible_reference_is_reproduced_exactly():
    """Reference costs only, the references being a piecewise-jerk trajectory from x_init: the
    optimum is the reference itself at zero cost."""
    n, h = 50, 0.5
    rng = np.random.default_rng(3)
    jerk = rng.uniform(-0.02, 0.02, n - 1)
    x, dx, ddx = np.zeros(n), np.zeros(n), np.zeros(n)
    x[0], dx[0], ddx[0] = 0.3, 0.1, -0.02
    for i in range(n - 1):  # exact constant-jerk integration
        ddx[i + 1] = ddx[i] + jerk[i] * h
        dx[i + 1] = dx[i] + h * ddx[i] + h * h / 2 * jerk[i]
        x[i + 1] = x[i] + h * dx[i] + h * h / 2 * ddx[i] + h ** 3 / 6 * jerk[i]
    p = PiecewiseJerkProblem(n=n, step=h, x_init=(x[0], dx[0], ddx[0]), x_bounds=_box(n, -50, 50),
                             dx_bounds=_box(n, -10, 10), ddx_bounds=_box(n, -5, 5), dddx_bounds=(-1.0, 1.0),
                             x_ref=x, w_x_ref=1.0, dx_ref=dx, w_dx_ref=1.0, ddx_ref=ddx, w_ddx_ref=1.0)
    sol = solve_piecewise_jerk(p)
    assert sol.ok
    np.testing.assert_allclose(sol.x, x, atol=1e-5)
    np.testing.assert_allclose(sol.dx, dx, atol=1e-5)
    np.testing.assert_allclose(sol.ddx, ddx, atol=1e-5)
    assert sol.objective == pytest.approx(0.0, abs=1e-8)


def test_bound_active_hand_optimum():
    """x_ref = 5 but x <= 1 and we start at rest at 1: staying at 1 is optimal, cost n * 16."""
    n = 30
    p = PiecewiseJerkProblem(n=n, step=1.0, x_init=(1.0, 0.0, 0.0), x_bounds=_box(n, -10, 1.0),
                             dx_bounds=_box(n, -3, 3), ddx_bounds=_box(n, -1, 1), dddx_bounds=(-1, 1),
                             w_dx=1.0, w_ddx=1.0, x_ref=np.full(n, 5.0), w_x_ref=1.0)
    sol = solve_piecewise_jerk(p)
    assert sol.ok
    np.testing.assert_allclose(sol.x, 1.0, atol=1e-6)
    np.testing.assert_allclose(sol.dx, 0.0, atol=1e-6)
    assert sol.objective == pytest.approx(16.0 * n, rel=1e-6)


def test_matches_independent_equality_constrained_kkt_solve():
    """With no active inequality, the QP optimum equals a dense KKT solve of a cost written
    independently (loops) from the docstring: checks the Hessian incl. the w_dddx / step^2 terms."""
    n, h = 25, 0.4
    w_x, w_dx, w_ddx, w_dddx = 0.5, 2.0, 3.0, 7.0
    w_ref = np.linspace(1.0, 2.0, n)
    x_ref = np.sin(np.arange(n) * 0.3)
    dx_ref, w_dx_ref = np.full(n, 0.2), 0.7
    end_ref, w_end = (0.5, 0.0, 0.0), (4.0, 1.0, 2.0)
    x0 = (0.1, -0.2, 0.05)
    big = 1e3
    p = PiecewiseJerkProblem(n=n, step=h, x_init=x0, x_bounds=_box(n, -big, big), dx_bounds=_box(n, -big, big),
                             ddx_bounds=_box(n, -big, big), dddx_bounds=(-big, big), w_x=w_x, w_dx=w_dx,
                             w_ddx=w_ddx, w_dddx=w_dddx, x_ref=x_ref, w_x_ref=w_ref, dx_ref=dx_ref,
                             w_dx_ref=w_dx_ref, end_state_ref=end_ref, w_end_state=w_end)
    m = 3 * n
    H = np.zeros((m, m))  # cost = z' H z + c' z + const
    c = np.zeros(m)
    for i in range(n):
        H[i, i] += w_x + w_ref[i]
        c[i] += -2 * w_ref[i] * x_ref[i]
        H[n + i, n + i] += w_dx + w_dx_ref
        c[n + i] += -2 * w_dx_ref * dx_ref[i]
        H[2 * n + i, 2 * n + i] += w_ddx
    for i in range(n - 1):
        a, b = 2 * n + i, 2 * n + i + 1
        k = w_dddx / h ** 2
        H[a, a] += k
        H[b, b] += k
        H[a, b] -= k
        H[b, a] -= k
    for k in range(3):
        j = k * n + n - 1
        H[j, j] += w_end[k]
        c[j] += -2 * w_end[k] * end_ref[k]
    rows = []
    for i in range(n - 1):
        r = np.zeros(m)
        r[n + i + 1], r[n + i], r[2 * n + i], r[2 * n + i + 1] = 1, -1, -h / 2, -h / 2
        rows.append(r)
        r = np.zeros(m)
        r[i + 1], r[i], r[n + i], r[2 * n + i], r[2 * n + i + 1] = 1, -1, -h, -h * h / 3, -h * h / 6
        rows.append(r)
    rhs = [0.0] * (2 * (n - 1))
    for k in range(3):
        r = np.zeros(m)
        r[k * n] = 1
        rows.append(r)
        rhs.append(x0[k])
    A = np.array(rows)
    K = np.block([[2 * H, A.T], [A, np.zeros((A.shape[0], A.shape[0]))]])
    z = np.linalg.solve(K, np.concatenate([-c, rhs]))[:m]
    sol = solve_piecewise_jerk(p)
    assert sol.ok
    np.testing.assert_allclose(np.concatenate([sol.x, sol.dx, sol.ddx]), z, atol=1e-5)


def test_bound_conflicts_reports_lo_above_hi_with_index():
    p = _path_problem()
    lo, hi = p.x_bounds
    hi = hi.copy()
    hi[57] = 0.5  # below the lower bound 0.8 there
    p.x_bounds = (lo, hi)
    conflicts = bound_conflicts(p)
    assert conflicts == ["x[57]: lo 0.8 > hi 0.5"]
    sol = solve_piecewise_jerk(p)
    assert not sol.ok and sol.status == "bound_conflict" and sol.conflicts == conflicts
    assert np.all(np.isnan(sol.x))


def test_bound_conflicts_reports_initial_state_outside_bounds():
    p = _speed_problem()
    p.x_init = (0.0, 10.0, 3.0)  # a0 above a_max = 2 (planning.md failure mode 1)
    conflicts = bound_conflicts(p)
    assert len(conflicts) == 1 and conflicts[0].startswith("ddx initial value 3")
    assert not solve_piecewise_jerk(p).ok


def test_bound_conflicts_jerk_and_consistent_problem():
    p = _speed_problem()
    assert bound_conflicts(p) == []
    p.dddx_bounds = (1.0, -1.0)
    assert bound_conflicts(p) == ["dddx: lo 1 > hi -1"]


def test_infeasible_problem_returns_not_ok_without_exception():
    """Consistent bounds, but 5 m/s with |a| <= 0.1 cannot stop inside x <= 1: infeasible."""
    n = 40
    p = PiecewiseJerkProblem(n=n, step=0.1, x_init=(0.0, 5.0, 0.0), x_bounds=_box(n, -1.0, 1.0),
                             dx_bounds=_box(n, -10, 10), ddx_bounds=_box(n, -0.1, 0.1), dddx_bounds=(-1, 1),
                             w_ddx=1.0)
    assert bound_conflicts(p) == []
    sol = solve_piecewise_jerk(p)
    assert not sol.ok
    assert sol.status != "solved"
    assert np.all(np.isnan(sol.x))


def test_degenerate_input_is_reported_not_raised():
    p = _speed_problem(n=1)
    sol = solve_piecewise_jerk(p)
    assert not sol.ok and sol.status.startswith("error")


def test_nan_bounds_and_state_are_conflicts():
    p = _speed_problem()
    p.x_init = (0.0, float("nan"), 0.0)
    assert bound_conflicts(p) == ["dx initial value nan is not finite"]
    p = _speed_problem()
    lo, hi = p.x_bounds
    lo = lo.copy()
    lo[5] = np.nan
    p.x_bounds = (lo, hi)
    assert bound_conflicts(p) == ["x[5]: NaN bound"]
    assert solve_piecewise_jerk(p).status == "bound_conflict"


def test_cached_piqp_solver_equals_a_fresh_setup(monkeypatch):
    """The direct PIQP path reuses one solver per (n, step) and only updates its data; a run of
    differently bounded problems (infinite x / x' bounds, an unbounded jerk side) must give what
    a solver set up from scratch gives, status and iterations included."""
    import dataclasses

    from planner import piecewise_jerk as pj
    from planner.pj_backends import piqp_direct

    rng = np.random.default_rng(3)
    base = [_speed_problem(), _path_problem()]
    for i in range(24):
        p = base[i % 2]
        lo, hi = (np.array(a, float) for a in p.x_bounds)
        dlo, dhi = (np.array(a, float) for a in p.dx_bounds)
        if i % 3 == 1:
            hi[rng.integers(5, p.n - 1, 8)] = np.inf
        if i % 4 == 2:
            dhi[p.n // 2:] = np.inf
        jb = (p.dddx_bounds[0], np.inf) if i % 5 == 4 else p.dddx_bounds
        q = dataclasses.replace(p, x_bounds=(lo, hi), dx_bounds=(dlo, dhi), dddx_bounds=jb,
                                w_x_ref=float(rng.uniform(0.5, 2.0)))
        monkeypatch.setattr(piqp_direct, "REUSE", True)
        a = pj.solve_piecewise_jerk(q)
        monkeypatch.setattr(piqp_direct, "REUSE", False)
        b = pj.solve_piecewise_jerk(q)
        assert (a.ok, a.status, a.iterations) == (b.ok, b.status, b.iterations), i
        if a.ok:
            for u, w in ((a.x, b.x), (a.dx, b.dx), (a.ddx, b.ddx)):
                np.testing.assert_allclose(u, w, atol=1e-8)
