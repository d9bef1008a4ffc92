"""The structured IPM backend ("pj_ipm", planner/kernels/pj_ipm.py) against PIQP, the reference.

On random and real planner problems: both solve or both fail; the IPM's objective is never above
PIQP's, at its default tolerance or at 1e-13 (PIQP's default stops up to ~1e-6 relative short);
the solution satisfies the dynamics, bounds and jerk limits; the returned multipliers satisfy the
KKT conditions (stationarity through the adjoint, complementarity, dual feasibility);
infeasible problems fail, and the fallback ladder takes the same rung with either backend.
"""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from planner import pj_backends
from planner.kernels import pj_ipm
from planner.piecewise_jerk import PiecewiseJerkProblem, backend_data, objective_value, solve_piecewise_jerk

REL_OBJ = 1e-8  # IPM objective above a PIQP solve at eps 1e-13, relative to max(1, |objective|)


def _residuals_ok(p: PiecewiseJerkProblem, x, dx, ddx, tol: float = 1e-7) -> None:
    h = p.step
    assert np.max(np.abs(dx[1:] - dx[:-1] - h / 2 * (ddx[:-1] + ddx[1:]))) < tol
    assert np.max(np.abs(x[1:] - x[:-1] - h * dx[:-1] - h * h / 3 * ddx[:-1] - h * h / 6 * ddx[1:])) < tol
    assert np.allclose([x[0], dx[0], ddx[0]], p.x_init, atol=1e-12)
    jerk = np.diff(ddx) / h
    assert np.all(jerk <= p.dddx_bounds[1] + tol / h) and np.all(jerk >= p.dddx_bounds[0] - tol / h)
    for v, (lo, hi) in ((x, p.x_bounds), (dx, p.dx_bounds), (ddx, p.ddx_bounds)):
        lo = np.broadcast_to(lo, v.shape)[1:]
        hi = np.broadcast_to(hi, v.shape)[1:]
        assert np.all(v[1:] <= hi + tol) and np.all(v[1:] >= lo - tol)


def _high_accuracy(p: PiecewiseJerkProblem) -> np.ndarray | None:
    """PIQP at eps_abs = eps_rel = 1e-13 on the same sparse form (a fresh solver)."""
    import piqp

    from planner.pj_backends.sparse_form import assemble

    data = _data(p)
    qp = assemble(data, True)
    P, A, G = qp.matrices(p.n)
    s = piqp.SparseSolver()
    s.settings.verbose = False
    s.settings.eps_abs = s.settings.eps_rel = 1e-13
    s.settings.max_iter = 500
    s.setup(P, qp.q, A, qp.b, G, None, qp.h, qp.lb, qp.ub)
    return np.array(s.result.x) * qp.d if s.solve() == piqp.PIQP_SOLVED else None


def _data(p: PiecewiseJerkProblem) -> pj_backends.PjData:
    return backend_data(p)[0]


def _speed_problem(v0, a0, v_ref, s_cap, cap_from, v_cap, w_acc, n=81) -> PiecewiseJerkProblem:
    s_hi = np.full(n, np.inf)
    s_hi[cap_from:] = s_cap
    v_hi = np.full(n, v_cap)
    v_hi[0] = max(v_cap, v0)
    return PiecewiseJerkProblem(
        n=n, step=0.1, x_init=(0.0, v0, a0), x_bounds=(np.zeros(n), s_hi), dx_bounds=(np.zeros(n), v_hi),
        ddx_bounds=(np.full(n, -6.0), np.full(n, 2.0)), dddx_bounds=(-4.0, 2.0), w_dddx=3.0,
        dx_ref=np.full(n, v_ref), w_dx_ref=100.0, ddx_ref=np.zeros(n), w_ddx_ref=w_acc,
        x_ref=np.minimum(s_hi, np.arange(n) * 0.1 * v_ref), w_x_ref=0.5)


def _path_problem(l0, dl0, obstacle_l, obstacle_at, n=100, ds=0.5) -> PiecewiseJerkProblem:
    lo = np.full(n, -1.8)
    hi = np.full(n, 1.8)
    lo[obstacle_at:obstacle_at + 12] = obstacle_l
    lo[0], hi[0] = min(lo[0], l0), max(hi[0], l0)
    return PiecewiseJerkProblem(
        n=n, step=ds, x_init=(l0, dl0, 0.0), x_bounds=(lo, hi), dx_bounds=(np.full(n, -2.0), np.full(n, 2.0)),
        ddx_bounds=(np.full(n, -0.2), np.full(n, 0.2)), dddx_bounds=(-0.08, 0.08),
        w_x=ds, w_dx=20 * ds, w_ddx=1000 * ds, w_dddx=50000 * ds, x_ref=np.zeros(n), w_x_ref=100 * ds,
        end_state_ref=(0.0, 0.0, 0.0), w_end_state=(0.0, 10.0, 10.0))


def _check_against_piqp(p: PiecewiseJerkProblem) -> bool:
    """Both backends agree on solvability; when solved, the IPM's answer is feasible and as good
    as PIQP's at high accuracy. Returns whether it was solved."""
    a = solve_piecewise_jerk(p, solver="piqp")
    if not a.ok:  # as the fallback ladder does: PIQP sometimes fails the scaled problem only
        a = solve_piecewise_jerk(p, solver="piqp", scale=False)
    b = solve_piecewise_jerk(p, solver="pj_ipm")
    # PIQP can fail a degenerate problem the IPM solves (hypothesis found v0 = 1e-11 with a zero
    # reference speed: PIQP reached its iteration limit both scaled and unscaled): only a
    # problem PIQP solves must be solved by the IPM; whatever the IPM solves is checked below.
    if a.ok:
        assert b.ok, (a.status, b.status)
    if not b.ok:
        return False
    _residuals_ok(p, b.x, b.dx, b.ddx)
    assert b.objective == pytest.approx(objective_value(p, b.x, b.dx, b.ddx), rel=1e-12)
    if a.ok:
        scale = max(1.0, abs(a.objective))
        assert b.objective <= a.objective + 1e-9 * scale  # never worse than PIQP at its default tolerance
    zh = _high_accuracy(p)
    if zh is not None:
        n = p.n
        obj_h = objective_value(p, zh[:n], zh[n:2 * n], zh[2 * n:])
        # Never above it; below it only where PIQP stopped short (degenerate problems, e.g. the
        # reference speed equal to the cap): the IPM's point is feasible (checked above).
        assert b.objective <= obj_h + REL_OBJ * max(1.0, abs(obj_h))
    return True


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(v0=st.floats(0.0, 20.0), a0=st.floats(-2.0, 1.5), v_ref=st.floats(0.0, 22.0), s_cap=st.floats(3.0, 150.0),
       cap_from=st.integers(1, 80), v_cap=st.floats(2.0, 25.0), w_acc=st.floats(0.0, 50.0))
@example(v0=1e-11, a0=0.0, v_ref=0.0, s_cap=3.0, cap_from=1, v_cap=2.0, w_acc=0.0)  # PIQP fails it
def test_random_speed_problems_match_piqp(v0, a0, v_ref, s_cap, cap_from, v_cap, w_acc):
    _check_against_piqp(_speed_problem(v0, a0, v_ref, s_cap, cap_from, v_cap, w_acc))


@settings(max_examples=30, deadline=None)
@given(l0=st.floats(-1.5, 1.5), dl0=st.floats(-0.1, 0.1), obstacle_l=st.floats(-1.0, 1.2),
       obstacle_at=st.integers(10, 80))
def test_random_path_problems_match_piqp(l0, dl0, obstacle_l, obstacle_at):
    _check_against_piqp(_path_problem(l0, dl0, obstacle_l, obstacle_at))


def _planner_problems(limit: int = 120) -> list[PiecewiseJerkProblem]:
    """The QPs the two planners pose on frames of the urban_udds sample log (recorded)."""
    from pathlib import Path

    import planner.fallback as fallback
    import planner.path_qp as path_qp
    from planner.pipeline import make_planner
    from planner.types import EgoState, PlanningRequest
    from planner.vehicle import load_vehicle
    from replay.logs.reader import read_drive
    from replay.sim.results import project_path

    drive = read_drive(Path(__file__).resolve().parent.parent / "sample_logs" / "urban_udds.mcap")
    ego = drive.ego
    t = ego["t"].to_numpy()
    x, y, yaw, v = (ego[c].to_numpy() for c in ("x", "y", "yaw", "v"))
    a = np.nan_to_num(ego["a"].to_numpy())
    s_hint, _ = project_path(drive.route, x, y)
    probs: list[PiecewiseJerkProblem] = []
    real = fallback.solve_piecewise_jerk

    def record(problem, **kw):
        probs.append(problem)
        return real(problem, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(fallback, "solve_piecewise_jerk", record)
    mp.setattr(path_qp, "solve_piecewise_jerk", record)
    try:
        for name in ("ehmpp", "baseline"):
            planner = make_planner(name, load_vehicle())
            for i in np.linspace(0, len(t) - 1, limit // 2).astype(int):
                planner.plan(PlanningRequest(EgoState(float(x[i]), float(y[i]), float(yaw[i]), float(v[i]), float(a[i])),
                                             drive.route, drive.obstacles_at(float(t[i])), drive.signals_at(float(t[i])),
                                             float(t[i]), float(s_hint[i])))
    finally:
        mp.undo()
    return probs


def test_real_planner_problems_match_piqp():
    probs = _planner_problems()
    assert len(probs) >= 100
    solved = sum(_check_against_piqp(p) for p in probs)
    assert solved >= 0.9 * len(probs)


def test_kkt_conditions_from_the_returned_multipliers():
    """Stationarity (reduced gradient through the adjoint), complementarity, dual feasibility."""
    p = _speed_problem(12.0, 0.5, 15.0, 40.0, 50, 14.0, 1.0)
    d = _data(p)
    n = p.n
    out = pj_ipm.solve(d.step, np.array(d.x_init), d.diag.reshape(3, n), d.lin.reshape(3, n), d.w_j * d.step ** 2,
                       d.lo, d.hi, d.jerk[0], d.jerk[1])
    assert out["status"] == "solved"
    z, j = out["z"], out["j"]
    lam_lo, lam_hi, lam_jlo, lam_jhi = out["lam_lo"], out["lam_hi"], out["lam_jlo"], out["lam_jhi"]
    for lam in (lam_lo, lam_hi, lam_jlo, lam_jhi):
        assert np.all(lam >= 0)
    assert np.max(lam_hi[0]) > 1.0  # the s cap is active: the test is not vacuous
    # Complementarity: a multiplier is zero unless its bound is active.
    fin = np.isfinite(d.lo)
    assert np.max(np.where(fin, lam_lo * np.abs(z - np.where(fin, d.lo, 0.0)), 0.0)) < 1e-6
    fin = np.isfinite(d.hi)
    assert np.max(np.where(fin, lam_hi * np.abs(np.where(fin, d.hi, 0.0) - z), 0.0)) < 1e-6
    assert np.max(lam_jlo * np.abs(j - d.jerk[0])) < 1e-6 and np.max(lam_jhi * np.abs(d.jerk[1] - j)) < 1e-6
    # Stationarity: gradient of the Lagrangian w.r.t. each jerk through the dynamics vanishes.
    h = p.step
    A = np.array([[1, h, h * h / 2], [0, 1, h], [0, 0, 1]])
    B = np.array([h ** 3 / 6, h * h / 2, h])
    gz = 2 * d.diag.reshape(3, n) * z + d.lin.reshape(3, n) - lam_lo + lam_hi
    pvec = gz[:, -1].copy()
    scale = np.abs(gz).max()
    for i in range(n - 2, -1, -1):
        g = 2 * d.w_j * h * h * j[i] - lam_jlo[i] + lam_jhi[i] + B @ pvec
        assert abs(g) < 1e-6 * (1 + scale), i
        pvec = gz[:, i] + A.T @ pvec
    # The jerks are the knots' acceleration differences.
    np.testing.assert_allclose(j, np.diff(z[2]) / h, atol=1e-9)


def test_infeasible_problems_fail_like_piqp():
    """A stop 5 m ahead at 20 m/s cannot be met with 6 m/s^2: both backends report not solved."""
    n = 81
    s_hi = np.full(n, 5.0)
    p = PiecewiseJerkProblem(
        n=n, step=0.1, x_init=(0.0, 20.0, 0.0), x_bounds=(np.zeros(n), s_hi), dx_bounds=(np.zeros(n), np.full(n, 25.0)),
        ddx_bounds=(np.full(n, -6.0), np.full(n, 2.0)), dddx_bounds=(-4.0, 2.0), w_dddx=3.0,
        dx_ref=np.full(n, 20.0), w_dx_ref=100.0)
    a = solve_piecewise_jerk(p, solver="piqp")
    b = solve_piecewise_jerk(p, solver="pj_ipm")
    assert not a.ok and not b.ok
    assert b.status in ("primal_infeasible", "max_iter_reached", "numerics")
    assert np.all(np.isnan(b.x))
    # Jerk bounds that exclude each other's interior (lo > hi) are caught before solving.
    c = solve_piecewise_jerk(dataclasses.replace(p, dddx_bounds=(1.0, -1.0)), solver="pj_ipm")
    assert c.status == "bound_conflict"


def test_fallback_ladder_takes_the_same_rung():
    """Nominal, relaxed and closed-form stop rungs: the same with either backend."""
    from planner.fallback import solve_with_fallback
    from planner.speed_qp import SpeedQpSetup
    from planner.vehicle import load_vehicle

    veh = load_vehicle()
    n = 81
    t = np.arange(n) * 0.1

    def builder(s_cap: float, v0: float):
        def build(relax: int) -> SpeedQpSetup:
            cap = s_cap + (20.0 if relax else 0.0)
            p = PiecewiseJerkProblem(
                n=n, step=0.1, x_init=(0.0, v0, 0.0), x_bounds=(np.zeros(n), np.full(n, cap)),
                dx_bounds=(np.zeros(n), np.full(n, 25.0)), ddx_bounds=(np.full(n, -6.0), np.full(n, 2.0)),
                dddx_bounds=(-4.0, 2.0), w_dddx=3.0, dx_ref=np.full(n, v0), w_dx_ref=100.0)
            return SpeedQpSetup(p, t, np.zeros(n), np.zeros(n), np.full(n, 25.0))
        return build

    for s_cap, v0, rung in ((200.0, 10.0, 0), (24.0, 17.0, 1), (3.0, 20.0, 2)):
        out = {}
        for solver in ("piqp", "pj_ipm"):
            o, _ = solve_with_fallback(builder(s_cap, v0), v0, 0.0, veh, solver)
            out[solver] = o
        assert int(out["piqp"].rung) == rung and int(out["pj_ipm"].rung) == rung, (s_cap, v0)
        np.testing.assert_allclose(out["piqp"].s, out["pj_ipm"].s, atol=5e-3)


def test_deterministic():
    p = _speed_problem(8.0, 0.0, 14.0, 30.0, 20, 15.0, 2.0)
    a = solve_piecewise_jerk(p, solver="pj_ipm")
    b = solve_piecewise_jerk(p, solver="pj_ipm")
    assert a.ok and pickle.dumps((a.x, a.dx, a.ddx, a.iterations)) == pickle.dumps((b.x, b.dx, b.ddx, b.iterations))


def test_registry_and_config_accept_the_backend(tmp_path):
    from planner.config import load_config

    assert {"piqp", "pj_ipm"} <= set(pj_backends.names())
    f = tmp_path / "c.toml"
    f.write_text('qp_solver = "pj_ipm"\n')
    assert load_config(f).qp_solver == "pj_ipm"


def test_planner_with_the_ipm_matches_piqp_on_a_red_light():
    """A planning cycle with qp_solver = pj_ipm: the same rung and decisions as PIQP's, the
    trajectory within 1 cm / 1 cm/s (the flat directions of the speed QP's optimum)."""
    from planner.config import default_config
    from planner.pipeline import make_planner
    from planner.route import Route
    from planner.types import EgoState, PlanningRequest, Signal
    from planner.vehicle import load_vehicle

    route = Route(centerline=np.column_stack([np.linspace(0, 1000, 101), np.zeros(101)]), lanes_left=1,
                  speed_limit_mps=np.array([15.0]))
    req = PlanningRequest(EgoState(50.0, 0.0, 0.0, 12.0, 0.0), route, [], [Signal("tl", 110.0, "red")], 0.0, 50.0)
    outs = {}
    for solver in ("piqp", "pj_ipm"):
        cfg = dataclasses.replace(default_config("ehmpp"), qp_solver=solver)
        outs[solver] = make_planner("ehmpp", load_vehicle(), cfg).plan(req)
    a, b = outs["piqp"], outs["pj_ipm"]
    assert a.diagnostics.fallback_rung == b.diagnostics.fallback_rung
    assert a.diagnostics.st_decisions == b.diagnostics.st_decisions
    assert np.max(np.abs(a.s - b.s)) < 1e-2 and np.max(np.abs(a.v - b.v)) < 1e-2
    assert b.v[-1] < 0.5  # stops for the red light


@pytest.mark.parametrize("stalled", ["numerics", "max_iter_reached"])
def test_a_stalled_ipm_hands_the_problem_to_piqp(monkeypatch, stalled):
    """Where the IPM stops without an answer for a reason other than infeasibility, the backend
    returns PIQP's answer to the same problem (the urban log had 4 such speed QPs, each a relaxed
    fallback without this); an infeasible verdict is returned as it is, without PIQP."""
    from planner.pj_backends import ipm, piqp_direct

    p = _speed_problem(12.0, 0.3, 14.0, 60.0, 40, 15.0, 1.0)
    data = _data(p)
    real = pj_ipm.solve
    piqp_calls = []
    orig_piqp = piqp_direct.solve

    def counting_piqp(d, scale):
        piqp_calls.append(scale)
        return orig_piqp(d, scale)

    monkeypatch.setattr(ipm.piqp_direct, "solve", counting_piqp)
    monkeypatch.setattr(ipm.pj_ipm, "solve", lambda *a, **k: {**real(*a, **k), "status": stalled})
    piqp_direct.clear_cache()  # a fresh PIQP set-up for both (a reused one differs by ~1e-10)
    res = ipm.solve(data, True)
    piqp_direct.clear_cache()
    ref = orig_piqp(data, True)
    assert piqp_calls == [True] and res.status == "solved"
    assert np.array_equal(res.z, ref.z)
    # the planner-level solve accepts it and the solution satisfies the problem's constraints
    sol = solve_piecewise_jerk(p, solver="pj_ipm")
    assert sol.ok
    _residuals_ok(p, sol.x, sol.dx, sol.ddx)

    monkeypatch.setattr(ipm.pj_ipm, "solve", lambda *a, **k: {**real(*a, **k), "status": "primal_infeasible"})
    piqp_calls.clear()
    res = ipm.solve(data, True)
    assert res.status == "primal_infeasible" and res.z is None and piqp_calls == []
