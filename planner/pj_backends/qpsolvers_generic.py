"""Backend for any other solver name: the sparse form through ``qpsolvers.solve_problem``."""

from __future__ import annotations

import time

import numpy as np

from planner.pj_backends.data import BackendResult, PjData
from planner.pj_backends.sparse_form import assemble


def available() -> list[str]:
    """The QP solvers qpsolvers finds installed."""
    import qpsolvers

    return list(qpsolvers.available_solvers)


def solve(data: PjData, scale: bool, solver: str) -> BackendResult:
    """Solve ``data`` with qpsolvers' ``solver`` (raises on a solver-level error)."""
    from qpsolvers import Problem, solve_problem

    t0 = time.perf_counter()
    qp = assemble(data, scale)
    P, A, G = qp.matrices(data.n)
    t1 = time.perf_counter()
    sol = solve_problem(Problem(P, qp.q, G, qp.h, A, qp.b, qp.lb, qp.ub), solver=solver)
    info = (sol.extras or {}).get("info")
    iterations = int(getattr(info, "iter", -1)) if info is not None else -1
    if info is not None and hasattr(info, "status"):
        status = str(getattr(info.status, "name", info.status)).removeprefix("PIQP_").lower()
    else:
        status = "solved" if sol.found else "not_solved"
    z = None
    if sol.found and sol.x is not None:
        z = np.asarray(sol.x, dtype=float) * qp.d
    return BackendResult(z, status, iterations, (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3)
