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

Backends (`planner.pj_backends`, one module each, one signature, one registry): ``"pj_ipm"``
(the default) is the structured interior-point solver (`planner.kernels.pj_ipm`: Riccati Newton
steps, compiled); ``solver="piqp"`` calls PIQP's sparse API directly with one cached solver per
(n, step, scale) updated in place, on the sparse form of `planner.pj_backends.sparse_form`
(vectorised assembly, per-block variable scaling x, 10 x', 100 x'' as Apollo); any other name
goes through qpsolvers' ``solve_problem``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from planner import kernels, pj_backends
from planner.kernels import pj_cost, pj_direct, pj_ipm
from planner.pj_backends import ipm, piqp_direct
from planner.pj_backends.data import PjData

__all__ = [
    "PiecewiseJerkProblem",
    "PiecewiseJerkSolution",
    "backend_data",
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


def _weights(w: float | np.ndarray, n: int) -> np.ndarray:
    return _as_knots(w, n)


def _cost_terms(problem: PiecewiseJerkProblem) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Diagonal (3n,), jerk coupling weight, linear term (3n,) and constant of the cost
    ``z' diag z + w_j sum (dz'')^2 + lin' z + const`` (no 1/2 factor)."""
    n = problem.n
    refs_w = ((problem.x_ref, problem.w_x_ref), (problem.dx_ref, problem.w_dx_ref),
              (problem.ddx_ref, problem.w_ddx_ref))
    args = []
    for ref, w in refs_w:
        wv = _weights(w, n)
        args += [wv if ref is None else _as_knots(ref, n), wv]
    diag, lin, const = pj_cost.cost_terms(np.array([problem.w_x, problem.w_dx, problem.w_ddx], float), *args,
                                          np.array([ref is not None for ref, _ in refs_w]))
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


def clear_solver_cache() -> None:
    """Forget the cached PIQP solvers. A reused solver's result differs from a fresh set-up's in
    the last digits (~1e-14), so a replay starts from an empty cache: its numbers then do not
    depend on what else ran in the same process before (batch workers run many replays)."""
    piqp_direct.clear_cache()


def backend_data(problem: PiecewiseJerkProblem) -> tuple[PjData, float]:
    """What a backend receives for ``problem`` (bounds as (3, n), the cost folded into diag / w_j
    / lin), and the cost's constant term. The problem is assumed checked (`bound_conflicts`)."""
    n = int(problem.n)
    xlo, xhi = _bounds_pair(problem.x_bounds, n)
    dlo, dhi = _bounds_pair(problem.dx_bounds, n)
    alo, ahi = _bounds_pair(problem.ddx_bounds, n)
    x_init = (float(problem.x_init[0]), float(problem.x_init[1]), float(problem.x_init[2]))
    diag, w_j, lin, const = _cost_terms(problem)
    jlo, jhi = (float(v) for v in problem.dddx_bounds)
    data = PjData(n, float(problem.step), x_init, np.array([xlo, dlo, alo]), np.array([xhi, dhi, ahi]),
                  (jlo, jhi), diag, float(w_j), lin, float(const))
    return data, const


def solve_piecewise_jerk(problem: PiecewiseJerkProblem, *, solver: str = pj_backends.DEFAULT,
                         scale: bool = True, checked: bool = False) -> PiecewiseJerkSolution:
    """Solve a piecewise-jerk QP. Never raises for a bad or infeasible problem: returns ok=False.

    If :func:`bound_conflicts` finds anything the QP is not attempted (status ``"bound_conflict"``,
    the list in ``conflicts``). ``scale`` turns the per-block variable scaling on/off (sparse
    backends). ``solver`` is a `planner.pj_backends` name: ``"pj_ipm"`` (structured IPM, the
    default), ``"piqp"`` (direct PIQP fast path) or any other qpsolvers backend name; iterations
    are reported for PIQP and pj_ipm (-1 for others). ``checked=True``: the caller has just found
    no `bound_conflicts` in this very problem, so the check is not repeated.
    """
    t0 = time.perf_counter()
    n = int(problem.n)
    step = float(problem.step)
    if n < 2 or not np.isfinite(step) or step <= 0:
        return _nan_solution(max(n, 0), False, f"error: need n >= 2 and step > 0 (n={n}, step={step})",
                             0, 0.0, (time.perf_counter() - t0) * 1e3)
    if solver == "pj_ipm" and kernels.enabled():
        return _solve_ipm_fused(problem, n, step, scale, checked, t0)
    conflicts = [] if checked else bound_conflicts(problem)
    if conflicts:
        return _nan_solution(n, False, "bound_conflict", 0, 0.0, (time.perf_counter() - t0) * 1e3, conflicts)

    return _solve_via_backend(problem, n, step, solver, scale, t0)


def _solve_via_backend(problem: PiecewiseJerkProblem, n: int, step: float, solver: str, scale: bool,
                       t0: float) -> PiecewiseJerkSolution:
    """The checked ``problem`` through the `planner.pj_backends` registry (`PjData`)."""
    data, const = backend_data(problem)
    diag, w_j, lin = data.diag, data.w_j, data.lin
    t1 = time.perf_counter()
    try:
        res = pj_backends.backend(solver)(data, bool(scale))
    except Exception as exc:  # solver-level failure must not crash a planning cycle
        return _nan_solution(n, False, f"error: {type(exc).__name__}: {exc}", 0,
                             (time.perf_counter() - t1) * 1e3, (t1 - t0) * 1e3)
    setup_ms = (t1 - t0) * 1e3 + res.setup_ms
    z = res.z
    status = res.status
    if z is None or status != "solved" or not np.isfinite(z).all():
        if status == "solved":
            status = "not_solved"
        return _nan_solution(n, False, status, res.iterations, res.solve_ms, setup_ms)
    return _solution(z, n, step, diag, w_j, lin, const, res.iterations, res.solve_ms, setup_ms)


def _solution(z: np.ndarray, n: int, step: float, diag: np.ndarray, w_j: float, lin: np.ndarray, const: float,
              iterations: int, solve_ms: float, setup_ms: float, copy: bool = True) -> PiecewiseJerkSolution:
    """The solved `PiecewiseJerkSolution` of the (finite) optimum ``z`` and its objective
    (``copy``: x, x', x'' copied out of z, which a backend may reuse)."""
    x, dx, ddx = z[:n], z[n:2 * n], z[2 * n:]
    if copy:
        x, dx, ddx = x.copy(), dx.copy(), ddx.copy()
    dddx = ddx[1:] - ddx[:-1]  # np.diff's own arithmetic
    obj = float(z @ (diag * z) + w_j * (dddx ** 2).sum() + lin @ z + const)
    return PiecewiseJerkSolution(x, dx, ddx, dddx / step, True, "solved", iterations, obj, solve_ms, setup_ms)


def _knots64(v: np.ndarray | float, n: int) -> np.ndarray:
    """``v`` as a contiguous float64 array of shape (n,) (itself when it already is one)."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (n,) and v.flags.c_contiguous:
        return v
    return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (n,)))


def _solve_ipm_fused(problem: PiecewiseJerkProblem, n: int, step: float, scale: bool, checked: bool,
                     t0: float) -> PiecewiseJerkSolution:
    """The ``"pj_ipm"`` backend's answer in one compiled call (`planner.kernels.pj_direct`):
    the same check, cost fold, solver loop and objective as `bound_conflicts` +
    `_solve_via_backend`, bit for bit. Where the IPM stops on numerics or iterations the
    problem goes the unfused way (`planner.pj_backends.ipm` retries it with PIQP)."""
    p = problem
    k = _knots64
    (xlo, xhi), (dlo, dhi), (alo, ahi) = p.x_bounds, p.dx_bounds, p.ddx_bounds
    w0, w1, w2 = k(p.w_x_ref, n), k(p.w_dx_ref, n), k(p.w_ddx_ref, n)
    refs = (w0 if p.x_ref is None else k(p.x_ref, n), w0, w1 if p.dx_ref is None else k(p.dx_ref, n), w1,
            w2 if p.ddx_ref is None else k(p.ddx_ref, n), w2)
    end = p.end_state_ref
    we = p.w_end_state
    w_j = float(p.w_dddx) / (step * step)
    x0 = p.x_init
    t1 = time.perf_counter()
    code, iterations, buf, const = pj_direct.solve_direct(
        step, (float(x0[0]), float(x0[1]), float(x0[2])), (k(xlo, n), k(xhi, n), k(dlo, n), k(dhi, n), k(alo, n),
                                                           k(ahi, n)),
        (float(p.dddx_bounds[0]), float(p.dddx_bounds[1])), (float(p.w_x), float(p.w_dx), float(p.w_ddx)), refs,
        (p.x_ref is not None, p.dx_ref is not None, p.ddx_ref is not None),
        None if end is None else (float(end[0]), float(end[1]), float(end[2])),
        (float(we[0]), float(we[1]), float(we[2])), w_j * step ** 2, not checked, _INIT_TOL)
    t2 = time.perf_counter()
    solve_ms, setup_ms = (t2 - t1) * 1e3, (t1 - t0) * 1e3
    if code == pj_direct.CHECK_FAILED:
        return _nan_solution(n, False, "bound_conflict", 0, 0.0, (t2 - t0) * 1e3, bound_conflicts(p))
    status = pj_ipm.STATUS_NAMES[code] if code < len(pj_ipm.STATUS_NAMES) else "not_solved"
    if status in ipm.RETRY_WITH_PIQP:
        return _solve_via_backend(p, n, step, "pj_ipm", scale, t0)
    if code != pj_ipm.SOLVED:
        return _nan_solution(n, False, status, int(iterations), solve_ms, setup_ms)
    # (buf is this call's own: the solution's arrays are views of it, not copies)
    return _solution(buf[0], n, step, buf[1], w_j, buf[2], float(const), int(iterations), solve_ms, setup_ms,
                     copy=False)
