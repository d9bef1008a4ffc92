"""Generic piecewise-jerk QP shared by the path QP (x = l over s) and the speed QP (x = s over t).

Variables are ``[x_0..x_{n-1}, x'_0..x'_{n-1}, x''_0..x''_{n-1}]`` (3n, block layout). The jerk
is constant between knots, so consecutive knots are linked by

    x'(i+1) = x'(i) + step/2 (x''(i) + x''(i+1))
    x(i+1)  = x(i) + step x'(i) + step^2/3 x''(i) + step^2/6 x''(i+1)

and the jerk ``(x''(i+1) - x''(i)) / step`` is bounded by ``dddx_bounds``. Three equalities pin the
initial state. The cost (a plain sum over knots, as Apollo's; callers that want integrals fold
the knot spacing into the weights) is

    sum_i  w_x x_i^2 + w_dx x'_i^2 + w_ddx x''_i^2
         + w_x_ref,i (x_i - x_ref,i)^2 + w_dx_ref,i (x'_i - dx_ref,i)^2 + w_ddx_ref,i (x''_i - ddx_ref,i)^2
    + sum_{i<n-1} w_dddx ((x''_{i+1} - x''_i) / step)^2
    + sum_k w_end,k (x^{(k)}_{n-1} - end_ref,k)^2

The matrices are assembled vectorised from index arrays; the constant equality/jerk structure is
cached per ``(n, step)``. Variables are scaled per block (x, 10 x', 100 x'', as Apollo) inside
the solver; the answer is unscaled before it is returned.

Backend: ``solver="piqp"`` (the default) calls PIQP's sparse API directly with one cached solver
per (n, step, scale) updated in place (see `_solve_piqp_direct`); any other name goes through
qpsolvers' ``solve_problem`` as before.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
from qpsolvers import Problem, solve_problem

__all__ = [
    "PiecewiseJerkProblem",
    "PiecewiseJerkSolution",
    "bound_conflicts",
    "objective_value",
    "solve_piecewise_jerk",
]

# Initial-state tolerance for bound_conflicts: an x0 this far outside its bound is a conflict.
_INIT_TOL = 1e-9


@dataclass
class PiecewiseJerkProblem:
    """A piecewise-jerk QP. Bounds are arrays of shape (n,) (use +-np.inf for "unbounded")."""

    n: int  # knots
    step: float  # uniform knot spacing (ds for paths, dt for speed)
    x_init: tuple[float, float, float]  # x0, x0', x0'' (pinned by equalities)
    x_bounds: tuple[np.ndarray, np.ndarray]  # lo, hi, shape (n,)
    dx_bounds: tuple[np.ndarray, np.ndarray]
    ddx_bounds: tuple[np.ndarray, np.ndarray]
    dddx_bounds: tuple[float, float]  # jerk lo, hi (per unit step^3), constant
    w_x: float = 0.0
    w_dx: float = 0.0
    w_ddx: float = 0.0
    w_dddx: float = 0.0
    x_ref: np.ndarray | None = None
    w_x_ref: float | np.ndarray = 0.0  # sum w (x - x_ref)^2
    dx_ref: np.ndarray | None = None
    w_dx_ref: float | np.ndarray = 0.0
    ddx_ref: np.ndarray | None = None
    w_ddx_ref: float | np.ndarray = 0.0
    end_state_ref: tuple[float, float, float] | None = None
    w_end_state: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class PiecewiseJerkSolution:
    """Result of :func:`solve_piecewise_jerk`. When ``ok`` is False the arrays are NaN.

    ``status`` is ``"solved"``, a solver status (``"primal_infeasible"``, ``"max_iter_reached"``,
    ...), ``"bound_conflict"`` (not solved: see ``conflicts``) or ``"error: ..."``.
    ``solve_ms`` is the solver call, ``setup_ms`` the matrix assembly before it.
    """

    x: np.ndarray
    dx: np.ndarray
    ddx: np.ndarray
    dddx: np.ndarray  # n-1 entries: (x''(i+1) - x''(i)) / step
    ok: bool
    status: str
    iterations: int
    objective: float
    solve_ms: float
    setup_ms: float
    conflicts: list[str] = field(default_factory=list)


def _as_knots(v: np.ndarray | float, n: int) -> np.ndarray:
    """``v`` as a float array of shape (n,) (a read-only broadcast view unless it already is one)."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (n,):
        return v  # the common case: no broadcast_to round trip
    return np.broadcast_to(np.asarray(v, dtype=float), (n,))


def _bounds_pair(pair: tuple[np.ndarray, np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray]:
    return _as_knots(pair[0], n), _as_knots(pair[1], n)


def _consistent_fast(problem: PiecewiseJerkProblem) -> bool:
    """True if every bound pair is ordered and the initial state is inside (the common case)."""
    n = problem.n
    for pair, x0 in zip((problem.x_bounds, problem.dx_bounds, problem.ddx_bounds), problem.x_init):
        lo, hi = _bounds_pair(pair, n)
        if not ((lo <= hi).all() and lo[0] - _INIT_TOL <= x0 <= hi[0] + _INIT_TOL):  # NaN fails too
            return False
    jlo, jhi = problem.dddx_bounds
    return bool(jlo <= jhi)


def bound_conflicts(problem: PiecewiseJerkProblem) -> list[str]:
    """Every inconsistency in the problem's bounds, as human-readable strings.

    Reports each knot where a lower bound exceeds its upper bound (``"x[12]: lo 1.2 > hi 0.8"``),
    a jerk interval with lo > hi, NaN bounds, and an initial state (x0, x0', x0'') outside the
    knot-0 bounds. An empty list means the bounds are consistent (which does not by itself
    guarantee feasibility: the dynamics may still be unable to stay inside them).
    """
    out: list[str] = []
    n = problem.n
    if _consistent_fast(problem):
        return out
    names = ("x", "dx", "ddx")
    pairs = (problem.x_bounds, problem.dx_bounds, problem.ddx_bounds)
    for name, pair, x0 in zip(names, pairs, problem.x_init):
        lo, hi = _bounds_pair(pair, n)
        nan = np.flatnonzero(np.isnan(lo) | np.isnan(hi))
        out.extend(f"{name}[{i}]: NaN bound" for i in nan)
        bad = np.flatnonzero(lo > hi)
        out.extend(f"{name}[{i}]: lo {lo[i]:.6g} > hi {hi[i]:.6g}" for i in bad)
        if not np.isfinite(x0):
            out.append(f"{name} initial value {x0} is not finite")
        elif x0 < lo[0] - _INIT_TOL or x0 > hi[0] + _INIT_TOL:
            out.append(f"{name} initial value {x0:.6g} outside [{lo[0]:.6g}, {hi[0]:.6g}]")
    jlo, jhi = problem.dddx_bounds
    if np.isnan(jlo) or np.isnan(jhi):
        out.append("dddx: NaN bound")
    elif jlo > jhi:
        out.append(f"dddx: lo {jlo:.6g} > hi {jhi:.6g}")
    return out


@lru_cache(maxsize=64)
def _structure(n: int, step: float) -> dict[str, np.ndarray]:
    """Constant sparsity + values of the equality (dynamics + init) and jerk matrices, and the
    Hessian's index pattern, for ``n`` knots at spacing ``step``. Arrays are read-only."""
    i = np.arange(n - 1)
    ix, idx, iddx = i, n + i, 2 * n + i  # columns of x_i, x'_i, x''_i
    # Velocity rows r = i: x'_{i+1} - x'_i - step/2 x''_i - step/2 x''_{i+1} = 0
    # Position rows r = n-1+i: x_{i+1} - x_i - step x'_i - step^2/3 x''_i - step^2/6 x''_{i+1} = 0
    rv = i
    rp = n - 1 + i
    rows = [rv, rv, rv, rv, rp, rp, rp, rp, rp]
    cols = [idx + 1, idx, iddx, iddx + 1, ix + 1, ix, idx, iddx, iddx + 1]
    vals = [1.0, -1.0, -step / 2, -step / 2, 1.0, -1.0, -step, -step * step / 3, -step * step / 6]
    r_init = 2 * (n - 1) + np.arange(3)
    a_rows = np.concatenate([np.concatenate(rows), r_init])
    a_cols = np.concatenate([np.concatenate(cols), np.array([0, n, 2 * n])])
    a_vals = np.concatenate([np.concatenate([np.full(n - 1, v) for v in vals]), np.ones(3)])
    A = sp.csc_matrix((a_vals, (a_rows, a_cols)), shape=(2 * (n - 1) + 3, 3 * n))
    A.sort_indices()
    # Jerk rows: +(x''_{i+1} - x''_i) <= hi*step  and  -(x''_{i+1} - x''_i) <= -lo*step
    g_rows = np.concatenate([i, i, n - 1 + i, n - 1 + i])
    g_cols = np.concatenate([iddx + 1, iddx, iddx + 1, iddx])
    g_vals = np.concatenate([np.ones(n - 1), -np.ones(n - 1), -np.ones(n - 1), np.ones(n - 1)])
    G = sp.csc_matrix((g_vals, (g_rows, g_cols)), shape=(2 * (n - 1), 3 * n))
    G.sort_indices()
    # Hessian pattern: full diagonal + symmetric x'' off-diagonal (jerk) entries.
    d = np.arange(3 * n)
    p_rows = np.concatenate([d, iddx, iddx + 1])
    p_cols = np.concatenate([d, iddx + 1, iddx])
    # CSC order of those entries (column-major, rows ascending), so P is built without a COO sort.
    p_perm = np.lexsort((p_rows, p_cols))
    p_indptr = np.concatenate([[0], np.cumsum(np.bincount(p_cols, minlength=3 * n))])
    out = {
        "p_perm": p_perm, "p_indices": p_rows[p_perm], "p_indptr": p_indptr,
        "A_data": A.data, "A_indices": A.indices, "A_indptr": A.indptr,
        "A_col": np.repeat(np.arange(3 * n), np.diff(A.indptr)),
        "G_data": G.data, "G_indices": G.indices, "G_indptr": G.indptr,
        "G_col": np.repeat(np.arange(3 * n), np.diff(G.indptr)),
        "p_rows": p_rows, "p_cols": p_cols,
    }
    return out  # shared across calls: never mutated


# Solver variables are y = z / d: Apollo's {1, 10, 100} scaling (x, 10 x', 100 x''). Measured on
# 100/200-knot path and 41/81-knot speed problems: PIQP's own Ruiz equilibration makes variable
# scaling nearly neutral (8-14 iterations for every choice tried: none, bound magnitudes, Apollo's);
# Apollo's factors were as fast as any and keep the solver's absolute tolerance meaningful for the
# small l' / l'' of paths.
_SCALE = (1.0, 0.1, 0.01)


def _weights(w: float | np.ndarray, n: int) -> np.ndarray:
    return _as_knots(w, n)


def _cost_terms(problem: PiecewiseJerkProblem) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Diagonal (3n,), jerk coupling weight, linear term (3n,) and constant of the cost
    ``z' diag z + w_j sum (dz'')^2 + lin' z + const`` (no 1/2 factor)."""
    n = problem.n
    diag = np.empty(3 * n)
    lin = np.zeros(3 * n)
    const = 0.0
    diag[:n] = problem.w_x
    diag[n:2 * n] = problem.w_dx
    diag[2 * n:] = problem.w_ddx
    for k, (ref, w) in enumerate(((problem.x_ref, problem.w_x_ref), (problem.dx_ref, problem.w_dx_ref),
                                  (problem.ddx_ref, problem.w_ddx_ref))):
        wv = _weights(w, n)
        if ref is None or not np.any(wv):
            continue
        r = _as_knots(ref, n)
        diag[k * n:(k + 1) * n] += wv
        lin[k * n:(k + 1) * n] -= 2.0 * wv * r
        const += float(np.sum(wv * r * r))
    if problem.end_state_ref is not None:
        for k in range(3):
            w = float(problem.w_end_state[k])
            if w:
                r = float(problem.end_state_ref[k])
                diag[k * n + n - 1] += w
                lin[k * n + n - 1] -= 2.0 * w * r
                const += w * r * r
    w_j = float(problem.w_dddx) / (problem.step * problem.step)
    return diag, np.float64(w_j), lin, const  # type: ignore[return-value]


def objective_value(problem: PiecewiseJerkProblem, x: np.ndarray, dx: np.ndarray, ddx: np.ndarray) -> float:
    """The problem's cost (as written in the module docstring, constants included) at a point."""
    diag, w_j, lin, const = _cost_terms(problem)
    z = np.concatenate([x, dx, ddx])
    return float(z @ (diag * z) + w_j * np.sum(np.diff(ddx) ** 2) + lin @ z + const)


def _nan_solution(n: int, ok: bool, status: str, iterations: int, solve_ms: float, setup_ms: float,
                  conflicts: list[str] | None = None) -> PiecewiseJerkSolution:
    nan = np.full(n, np.nan)
    return PiecewiseJerkSolution(nan, nan.copy(), nan.copy(), np.full(max(n - 1, 0), np.nan), ok, status,
                                 iterations, float("nan"), solve_ms, setup_ms, conflicts or [])


# Direct PIQP fast path (solver="piqp"). qpsolvers stays the generic path for every other backend;
# for PIQP it would build a Problem, check it and set a new solver up on every call. Here one
# `piqp.SparseSolver` is kept per (n, step, scale) (finite jerk bounds only): A and G (dynamics,
# jerk rows) are constant for that key and the Hessian's sparsity pattern is fixed, so later calls only `update` P's values and
# the vectors, which skips PIQP's symbolic setup. Same settings as qpsolvers' PIQP call (defaults),
# same problem data and form (G z <= h, no lower h). One cache per process; not thread safe (as the
# Planner). Set _PIQP_REUSE = False to set a fresh solver up on every call.
_PIQP_REUSE = True
# Skip P in the update when its values equal the cached solver's (about 3 solves in 4). PIQP's
# update costs ~66 us with P and ~9 us without (81 knots), but the solution then differs from an
# update that passes the same P again by ~1e-10 (PIQP redoes its Hessian-dependent set-up only
# when P is passed), and a closed-loop replay amplifies that: over the whole urban_udds log the
# plans drift apart by up to 0.77 m / 0.3 m/s (first beyond 1e-6 after 255-280 s). So it is off:
# with it off the planners give bit for bit what they gave before it existed (issue 14's notes).
_PIQP_SKIP_SAME_P = False
_PIQP_CACHE: dict[tuple[int, float, bool], tuple[object, sp.csc_matrix]] = {}
_PIQP_CACHE_MAX = 64


def clear_solver_cache() -> None:
    """Forget the cached PIQP solvers. A reused solver's result differs from a fresh set-up's in
    the last digits (~1e-14), so a replay starts from an empty cache: its numbers then do not
    depend on what else ran in the same process before (batch workers run many replays)."""
    _PIQP_CACHE.clear()


def _solve_piqp_direct(n: int, step: float, scale: bool, d: np.ndarray, st: dict[str, np.ndarray],
                       p_data: np.ndarray, q: np.ndarray, b: np.ndarray, h: np.ndarray, lb: np.ndarray,
                       ub: np.ndarray) -> tuple[np.ndarray | None, str, int]:
    """Solve with PIQP's sparse API directly: (x or None, status name, iterations)."""
    import piqp

    # PIQP zeroes the G rows of an infinite h at setup (and keeps them zero on later updates), and
    # reusing such a solver was measured to drift from a fresh set-up (1e-8, +-1 iteration): an
    # unbounded jerk block (never used by the planners) always gets a fresh solver, not cached.
    reuse = _PIQP_REUSE and bool(np.isfinite(h[0]) and np.isfinite(h[-1]))
    key = (n, step, scale)
    entry = _PIQP_CACHE.get(key) if reuse else None
    if entry is None:
        P = sp.csc_matrix((p_data.copy(), st["p_indices"].copy(), st["p_indptr"].copy()), shape=(3 * n, 3 * n))
        A = sp.csc_matrix((st["A_data"] * d[st["A_col"]], st["A_indices"].copy(), st["A_indptr"].copy()),
                          shape=(2 * (n - 1) + 3, 3 * n))
        G = sp.csc_matrix((st["G_data"] * d[st["G_col"]], st["G_indices"].copy(), st["G_indptr"].copy()),
                          shape=(2 * (n - 1), 3 * n))
        solver = piqp.SparseSolver()
        solver.settings.verbose = False
        solver.setup(P, q, A, b, G, None, h, lb, ub)
        if reuse:
            if len(_PIQP_CACHE) >= _PIQP_CACHE_MAX:
                _PIQP_CACHE.pop(next(iter(_PIQP_CACHE)))
            _PIQP_CACHE[key] = (solver, P)
    else:
        solver, P = entry
        if _PIQP_SKIP_SAME_P and np.array_equal(P.data, p_data):
            # The Hessian is unchanged in most cycles (same phase weights): PIQP's update of P
            # costs ~7x the update of the vectors, and passing the same values changes nothing.
            solver.update(c=q, b=b, h_u=h, x_l=lb, x_u=ub)
        else:
            P.data[:] = p_data  # same pattern as at setup: only the values change
            solver.update(P=P, c=q, b=b, h_u=h, x_l=lb, x_u=ub)
    status = solver.solve()
    res = solver.result
    name = str(getattr(status, "name", status)).removeprefix("PIQP_").lower()
    iters = int(getattr(res.info, "iter", -1))
    if status != piqp.PIQP_SOLVED:
        return None, name, iters
    return np.array(res.x, dtype=float), name, iters


def solve_piecewise_jerk(problem: PiecewiseJerkProblem, *, solver: str = "piqp",
                         scale: bool = True) -> PiecewiseJerkSolution:
    """Solve a piecewise-jerk QP. Never raises for a bad or infeasible problem: returns ok=False.

    If :func:`bound_conflicts` finds anything the QP is not attempted (status ``"bound_conflict"``,
    the list in ``conflicts``). ``scale`` turns the per-block variable scaling on/off. ``solver`` is
    ``"piqp"`` (direct PIQP fast path) or any other qpsolvers backend name; iterations are reported
    for PIQP (-1 for others).
    """
    t0 = time.perf_counter()
    n = int(problem.n)
    step = float(problem.step)
    if n < 2 or not np.isfinite(step) or step <= 0:
        return _nan_solution(max(n, 0), False, f"error: need n >= 2 and step > 0 (n={n}, step={step})",
                             0, 0.0, (time.perf_counter() - t0) * 1e3)
    conflicts = bound_conflicts(problem)
    if conflicts:
        return _nan_solution(n, False, "bound_conflict", 0, 0.0, (time.perf_counter() - t0) * 1e3, conflicts)

    st = _structure(n, step)
    xlo, xhi = _bounds_pair(problem.x_bounds, n)
    dlo, dhi = _bounds_pair(problem.dx_bounds, n)
    alo, ahi = _bounds_pair(problem.ddx_bounds, n)
    x0, dx0, ddx0 = (float(v) for v in problem.x_init)
    sc = _SCALE if scale else (1.0, 1.0, 1.0)
    d = np.repeat(np.asarray(sc), n)  # z = d * y, y is what the solver sees

    diag, w_j, lin, const = _cost_terms(problem)
    # 1/2 y' P y + q' y with P = 2 D H D, q = D lin.
    dd = d[2 * n:]
    jdiag = np.zeros(n)
    jdiag[:-1] += w_j
    jdiag[1:] += w_j
    pdiag = 2.0 * d * d * diag
    pdiag[2 * n:] += 2.0 * dd * dd * jdiag
    off = -2.0 * w_j * dd[:-1] * dd[1:]
    p_data = np.concatenate([pdiag, off, off])[st["p_perm"]]
    q = d * lin
    b = np.zeros(2 * (n - 1) + 3)
    b[-3:] = (x0, dx0, ddx0)
    jlo, jhi = (float(v) for v in problem.dddx_bounds)
    h = np.concatenate([np.full(n - 1, jhi * step), np.full(n - 1, -jlo * step)])
    lb = np.concatenate([xlo, dlo, alo]) / d
    ub = np.concatenate([xhi, dhi, ahi]) / d
    # The pinned initial state must lie inside the knot-0 box exactly (it may sit within _INIT_TOL).
    for k, v in enumerate((x0, dx0, ddx0)):
        lb[k * n] = min(lb[k * n], v / sc[k])
        ub[k * n] = max(ub[k * n], v / sc[k])
    if not np.isfinite(jhi):
        h[: n - 1] = np.inf
    if not np.isfinite(jlo):
        h[n - 1:] = np.inf
    t1 = time.perf_counter()
    setup_ms = (t1 - t0) * 1e3
    if solver == "piqp":
        try:
            x_sol, status, iterations = _solve_piqp_direct(n, step, bool(scale), d, st, p_data, q, b, h, lb, ub)
        except Exception as exc:  # solver-level failure must not crash a planning cycle
            _PIQP_CACHE.clear()  # a solver in an unknown state is never reused
            return _nan_solution(n, False, f"error: {type(exc).__name__}: {exc}", 0,
                                 (time.perf_counter() - t1) * 1e3, setup_ms)
        found = status == "solved"
    else:
        P = sp.csc_matrix((p_data, st["p_indices"].copy(), st["p_indptr"].copy()), shape=(3 * n, 3 * n))
        # Index arrays are copied: the cached structure must never be touched by scipy/solvers.
        A = sp.csc_matrix((st["A_data"] * d[st["A_col"]], st["A_indices"].copy(), st["A_indptr"].copy()),
                          shape=(2 * (n - 1) + 3, 3 * n))
        G = sp.csc_matrix((st["G_data"] * d[st["G_col"]], st["G_indices"].copy(), st["G_indptr"].copy()),
                          shape=(2 * (n - 1), 3 * n))
        try:
            sol = solve_problem(Problem(P, q, G, h, A, b, lb, ub), solver=solver)
        except Exception as exc:  # solver-level failure must not crash a planning cycle
            return _nan_solution(n, False, f"error: {type(exc).__name__}: {exc}", 0,
                                 (time.perf_counter() - t1) * 1e3, setup_ms)
        info = (sol.extras or {}).get("info")
        iterations = int(getattr(info, "iter", -1)) if info is not None else -1
        if info is not None and hasattr(info, "status"):
            status = str(getattr(info.status, "name", info.status)).removeprefix("PIQP_").lower()
        else:
            status = "solved" if sol.found else "not_solved"
        found, x_sol = bool(sol.found), sol.x
    solve_ms = (time.perf_counter() - t1) * 1e3
    if not found or x_sol is None or not np.all(np.isfinite(x_sol)):
        if status == "solved":
            status = "not_solved"
        return _nan_solution(n, False, status, iterations, solve_ms, setup_ms)
    z = np.asarray(x_sol, dtype=float) * d
    x, dx, ddx = z[:n].copy(), z[n:2 * n].copy(), z[2 * n:].copy()
    obj = float(z @ (diag * z) + w_j * np.sum(np.diff(ddx) ** 2) + lin @ z + const)
    return PiecewiseJerkSolution(x, dx, ddx, np.diff(ddx) / step, True, "solved", iterations, obj,
                                 solve_ms, setup_ms)
