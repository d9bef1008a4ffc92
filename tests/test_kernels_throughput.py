"""Issue 14's throughput changes against their references: the same numbers as before.

- `planner.obstacle_tracks.slope` (plain float loops) against `slope_reference` (numpy): bit for bit.
- `planner.clearance.pass_speed_caps` (near test for all obstacles at once) against the
  one-obstacle-at-a-time loop it replaced, written out here: bit for bit.
- the speed DP's acceleration-target tables, evaluated per grid speed (and at v0) in one call and
  gathered, against the targets evaluated on the (steps, speeds) grid and on [v0]: bit for bit.
- the PIQP update that skips an unchanged Hessian (optional, off by default) against a solver set
  up afresh and against qpsolvers' PIQP route: the same solution (1e-8), KKT residuals and
  bounds satisfied.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np
import pytest
from qpsolvers import Problem, solve_problem

from planner.clearance import ClearanceConfig, pass_speed_caps, reach_caps_back
from planner.footprint import box_distance
from planner.piecewise_jerk import objective_value
from planner.obstacle_tracks import ObstacleTracker, slope, slope_reference
from planner.types import Obstacle


def test_track_slope_equals_the_numpy_reference_bit_for_bit():
    rng = np.random.default_rng(14)
    for _ in range(3000):
        n = int(rng.integers(2, 8))
        t0 = float(rng.uniform(0.0, 5000.0))
        ts = t0 + 0.1 * np.arange(n) + rng.uniform(-2e-3, 2e-3, n)
        vs = rng.uniform(0.0, 35.0, n)
        samples = deque(zip(ts.tolist(), vs.tolist()))
        assert slope(samples) == slope_reference(samples)


def test_tracker_estimates_a_hand_computed_deceleration():
    tr = ObstacleTracker()
    out = {}
    for k in range(4):  # 15 m/s braking at 3 m/s^2, sampled at 10 Hz
        out = tr.update(0.1 * k, [Obstacle("lead", "vehicle", 10.0 * k, 0.0, 0.0, 15.0 - 0.3 * k, 4.5, 1.8)])
    assert out["lead"] == pytest.approx(-3.0, abs=1e-9)


def _caps_one_at_a_time(d, x, y, yaw, obstacles, ego_length, ego_width, cfg, v_ego, reach_m=4.0):
    """`pass_speed_caps` as it was before issue 14 (one obstacle at a time)."""
    if not obstacles or len(d) < 2:
        return None
    cap = np.full(len(d), np.inf)
    for o in obstacles:
        near = np.hypot(x - o.x, y - o.y) < 0.5 * (ego_length + np.hypot(o.length, o.width)) + reach_m
        if not np.any(near):
            continue
        idx = np.flatnonzero(near)
        c = box_distance(x[idx], y[idx], yaw[idx], ego_length, ego_width, o.x, o.y, o.yaw, o.length, o.width)
        np.minimum.at(cap, idx, cfg.pass_speed(c, static=True))
    return reach_caps_back(cap, d, cfg, v_ego)  # unchanged by the vectorisation: shared


def test_pass_speed_caps_equals_the_one_obstacle_at_a_time_loop():
    rng = np.random.default_rng(7)
    cfg = ClearanceConfig()
    d = np.arange(0.0, 120.0, 1.0)
    bend = 0.002 * d * d
    x, y = d.copy(), bend
    yaw = np.arctan(0.004 * d)
    hits = 0
    for _ in range(200):
        obs = [Obstacle(f"o{k}", "static", float(rng.uniform(-10, 130)), float(rng.uniform(-6, 35)),
                        float(rng.uniform(-np.pi, np.pi)), 0.0, float(rng.uniform(0.5, 5.0)), float(rng.uniform(0.5, 2.0)))
               for k in range(int(rng.integers(0, 25)))]
        v = float(rng.uniform(0, 20))
        got = pass_speed_caps(d, x, y, yaw, obs, 4.7, 1.8, cfg, v)
        ref = _caps_one_at_a_time(d, x, y, yaw, obs, 4.7, 1.8, cfg, v)
        if ref is None:
            assert got is None
            continue
        hits += 1
        assert got is not None and np.array_equal(got, ref)
    assert hits > 20  # the comparison saw caps, not only empty roads


def test_speed_dp_accel_tables_equal_the_grid_evaluation():
    """`build_dp_problem` evaluates the phase acceleration targets once per grid speed; on the
    (steps, speeds) grid of predecessor speeds they are the same numbers."""
    from planner.config import ehmpp_config
    from planner.phases import PhaseDecision, accel_targets
    from planner.speed_dp import vi_tab_for
    from planner.types import Phase
    from planner.vehicle import load_vehicle

    veh, cfg = load_vehicle(), ehmpp_config()
    vg = np.arange(40) * 0.5
    da = np.arange(-4, 3)
    vi = vi_tab_for(da, len(vg))
    for ph in (Phase.ACCELERATE, Phase.CRUISE, Phase.DECELERATE):
        dec = PhaseDecision(ph, "test", 3.0)
        for grade in (-0.04, 0.0, 0.03):
            a1, m1 = accel_targets(dec, vg, np.full(len(vg), 12.0), np.full(len(vg), grade), veh, cfg, v_final=3.0)
            spd = vg[vi]
            a2, m2 = accel_targets(dec, spd, np.full(spd.shape, 12.0), np.full(spd.shape, grade), veh, cfg, v_final=3.0)
            assert np.array_equal(a1[vi], a2) and np.array_equal(m1[vi], m2)
            # ... and the first step's target at v0, evaluated with the grid speeds in one call
            v0 = 7.3
            a3, m3 = accel_targets(dec, np.append(vg, v0), np.full(len(vg) + 1, 12.0), np.full(len(vg) + 1, grade),
                                   veh, cfg, v_final=3.0)
            a4, m4 = accel_targets(dec, np.array([v0]), np.array([12.0]), np.array([grade]), veh, cfg, v_final=3.0)
            assert a3[-1] == a4[0] and m3[-1] == m4[0] and np.array_equal(a3[:-1], a1)


def _speed_problem(rng: np.random.Generator, n: int = 81) -> "PiecewiseJerkProblem":  # noqa: F821
    from planner.piecewise_jerk import PiecewiseJerkProblem

    s_hi = np.full(n, float(rng.uniform(15.0, 80.0)))
    s_hi[int(rng.integers(30, n)):] = np.inf
    return PiecewiseJerkProblem(
        n=n, step=0.1, x_init=(0.0, float(rng.uniform(0.0, 14.0)), float(rng.uniform(-1.0, 1.0))),
        x_bounds=(np.zeros(n), s_hi), dx_bounds=(np.zeros(n), np.full(n, 16.0)),
        ddx_bounds=(np.full(n, -6.0), np.full(n, 2.0)), dddx_bounds=(-4.0, 2.0), w_dddx=3.0,
        dx_ref=np.full(n, float(rng.uniform(8.0, 16.0))), w_dx_ref=100.0, ddx_ref=np.zeros(n), w_ddx_ref=1.0)


def _kkt_ok(p, sol, tol: float = 1e-6) -> None:
    """Dynamics, initial state, jerk and box bounds hold at the solution."""
    h = p.step
    x, dx, ddx = sol.x, sol.dx, sol.ddx
    assert np.max(np.abs(dx[1:] - dx[:-1] - h / 2 * (ddx[:-1] + ddx[1:]))) < tol
    assert np.max(np.abs(x[1:] - x[:-1] - h * dx[:-1] - h * h / 3 * ddx[:-1] - h * h / 6 * ddx[1:]))< tol
    assert np.allclose([x[0], dx[0], ddx[0]], p.x_init, atol=tol)
    jerk = np.diff(ddx) / h
    assert np.all(jerk <= p.dddx_bounds[1] + tol / h) and np.all(jerk >= p.dddx_bounds[0] - tol / h)
    for v, (lo, hi) in ((x, p.x_bounds), (dx, p.dx_bounds), (ddx, p.ddx_bounds)):
        assert np.all(v <= np.asarray(hi) + tol) and np.all(v >= np.asarray(lo) - tol)


def _qpsolvers_solution(p) -> np.ndarray:
    """The same QP assembled independently (dense, unscaled) and solved through qpsolvers."""
    import scipy.sparse as sp

    n, h = p.n, p.step
    N = 3 * n
    X, D, A_ = np.arange(n), n + np.arange(n), 2 * n + np.arange(n)
    P = np.zeros((N, N))
    q = np.zeros(N)
    P[D, D] += 2 * p.w_dx_ref
    q[D] -= 2 * p.w_dx_ref * p.dx_ref
    P[A_, A_] += 2 * p.w_ddx_ref
    q[A_] -= 2 * p.w_ddx_ref * p.ddx_ref
    J = np.zeros((n - 1, N))
    J[np.arange(n - 1), A_[1:]], J[np.arange(n - 1), A_[:-1]] = 1.0, -1.0
    P += 2 * p.w_dddx / h ** 2 * J.T @ J
    E = np.zeros((2 * (n - 1) + 3, N))
    r = np.arange(n - 1)
    E[r, D[1:]], E[r, D[:-1]], E[r, A_[:-1]], E[r, A_[1:]] = 1, -1, -h / 2, -h / 2
    rp = n - 1 + r
    E[rp, X[1:]], E[rp, X[:-1]], E[rp, D[:-1]], E[rp, A_[:-1]], E[rp, A_[1:]] = 1, -1, -h, -h * h / 3, -h * h / 6
    E[2 * (n - 1), 0], E[2 * (n - 1) + 1, n], E[2 * (n - 1) + 2, 2 * n] = 1, 1, 1
    b = np.zeros(len(E))
    b[-3:] = p.x_init
    G = np.vstack([J, -J])
    hv = np.concatenate([np.full(n - 1, p.dddx_bounds[1] * h), np.full(n - 1, -p.dddx_bounds[0] * h)])
    lb = np.concatenate([p.x_bounds[0], p.dx_bounds[0], p.ddx_bounds[0]])
    ub = np.concatenate([p.x_bounds[1], p.dx_bounds[1], p.ddx_bounds[1]])
    sol = solve_problem(Problem(sp.csc_matrix(P), q, sp.csc_matrix(G), hv, sp.csc_matrix(E), b, lb, ub),
                        solver="piqp")
    assert sol.found
    return np.asarray(sol.x)


def test_unchanged_hessian_update_equals_fresh_setup_and_qpsolvers(monkeypatch):
    """A run of speed problems with one Hessian (only bounds, initial state and reference speed
    change: the cached solver's update skips P) gives what a freshly set-up PIQP gives and what
    the same QP assembled independently gives through qpsolvers, and satisfies the constraints."""
    from planner import piecewise_jerk as pj
    from planner.pj_backends import piqp_direct

    rng = np.random.default_rng(21)
    monkeypatch.setattr(piqp_direct, "SKIP_SAME_P", True)  # exercise the update without P
    pj.clear_solver_cache()
    solved = 0
    for i in range(20):
        p = _speed_problem(rng)
        monkeypatch.setattr(piqp_direct, "REUSE", True)
        a = pj.solve_piecewise_jerk(p)
        monkeypatch.setattr(piqp_direct, "REUSE", False)
        b = pj.solve_piecewise_jerk(p)
        assert a.ok == b.ok, i
        if not a.ok:
            continue
        solved += 1
        for u, w in ((a.x, b.x), (a.dx, b.dx), (a.ddx, b.ddx)):
            np.testing.assert_allclose(u, w, atol=1e-8)
        _kkt_ok(p, a)
        # The optimum is flat to solver tolerance along some directions (both solutions differ by
        # ~1e-4 m/s at most): compare the objective values, and the speeds loosely.
        z = _qpsolvers_solution(p)
        n = p.n
        obj_z = objective_value(p, z[:n], z[n:2 * n], z[2 * n:])
        assert abs(a.objective - obj_z) <= 1e-6 * max(1.0, abs(obj_z)), i
        np.testing.assert_allclose(a.dx, z[n:2 * n], atol=1e-3)
    assert solved >= 15


def test_skipping_the_hessian_update_is_what_the_flag_says(monkeypatch):
    """With the skip off, the cached solver is updated with P every time; both give the same
    solution to 1e-8 over a run where P alternates between two values."""
    from planner import piecewise_jerk as pj
    from planner.pj_backends import piqp_direct

    rng = np.random.default_rng(5)
    probs = [_speed_problem(rng) for _ in range(12)]
    probs = [dataclasses.replace(p, w_dddx=3.0 if k % 3 else 5.0) for k, p in enumerate(probs)]
    out = {}
    for skip in (True, False):
        monkeypatch.setattr(piqp_direct, "SKIP_SAME_P", skip)
        pj.clear_solver_cache()
        out[skip] = [pj.solve_piecewise_jerk(p) for p in probs]
    for a, b in zip(out[True], out[False]):
        assert a.ok == b.ok
        if a.ok:
            np.testing.assert_allclose(a.x, b.x, atol=1e-8)
            np.testing.assert_allclose(a.dx, b.dx, atol=1e-8)
