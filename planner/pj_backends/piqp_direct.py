"""Backend ``"piqp"``: PIQP's sparse API called directly, one cached solver per problem shape.

qpsolvers would build a Problem, check it and set a new solver up on every call. Here one
`piqp.SparseSolver` is kept per (n, step, scale) (finite jerk bounds only): A and G (dynamics,
jerk rows) are constant for that key and the Hessian's sparsity pattern is fixed, so later calls
only `update` P's values and the vectors, which skips PIQP's symbolic setup. Same settings as
qpsolvers' PIQP call (defaults), same problem data and form (G z <= h, no lower h). One cache
per process; not thread safe (as the Planner). Set ``REUSE = False`` to set a fresh solver up on
every call.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from planner.pj_backends.data import BackendResult, PjData
from planner.pj_backends.sparse_form import assemble

REUSE = True
# Skip P in the update when its values equal the cached solver's (about 3 solves in 4). PIQP's
# update costs ~66 us with P and ~9 us without (81 knots), but the solution then differs from an
# update that passes the same P again by ~1e-10 (PIQP redoes its Hessian-dependent set-up only
# when P is passed), and a closed-loop replay amplifies that: over the whole urban_udds log the
# plans drift apart by up to 0.77 m / 0.3 m/s (first beyond 1e-6 after 255-280 s). So it is off:
# with it off the planners give bit for bit what they gave before it existed (issue 14's notes).
SKIP_SAME_P = False
_CACHE: dict[tuple[int, float, bool], tuple[object, sp.csc_matrix]] = {}
_CACHE_MAX = 64


def clear_cache() -> None:
    """Forget the cached PIQP solvers (see `planner.piecewise_jerk.clear_solver_cache`)."""
    _CACHE.clear()


def solve(data: PjData, scale: bool) -> BackendResult:
    """Solve ``data`` with PIQP (raises on a solver-level error; the caller catches it)."""
    import piqp

    t0 = time.perf_counter()
    n, step = data.n, data.step
    qp = assemble(data, scale)
    t1 = time.perf_counter()
    # PIQP zeroes the G rows of an infinite h at setup (and keeps them zero on later updates), and
    # reusing such a solver was measured to drift from a fresh set-up (1e-8, +-1 iteration): an
    # unbounded jerk block (never used by the planners) always gets a fresh solver, not cached.
    reuse = REUSE and bool(np.isfinite(qp.h[0]) and np.isfinite(qp.h[-1]))
    key = (n, step, bool(scale))
    entry = _CACHE.get(key) if reuse else None
    try:
        if entry is None:
            P, A, G = qp.matrices(n)
            solver = piqp.SparseSolver()
            solver.settings.verbose = False
            solver.setup(P, qp.q, A, qp.b, G, None, qp.h, qp.lb, qp.ub)
            if reuse:
                if len(_CACHE) >= _CACHE_MAX:
                    _CACHE.pop(next(iter(_CACHE)))
                _CACHE[key] = (solver, P)
        else:
            solver, P = entry
            if SKIP_SAME_P and np.array_equal(P.data, qp.p_data):
                # The Hessian is unchanged in most cycles (same phase weights): PIQP's update of P
                # costs ~7x the update of the vectors, and passing the same values changes nothing.
                solver.update(c=qp.q, b=qp.b, h_u=qp.h, x_l=qp.lb, x_u=qp.ub)
            else:
                P.data[:] = qp.p_data  # same pattern as at setup: only the values change
                solver.update(P=P, c=qp.q, b=qp.b, h_u=qp.h, x_l=qp.lb, x_u=qp.ub)
        status = solver.solve()
    except Exception:
        _CACHE.clear()  # a solver in an unknown state is never reused
        raise
    res = solver.result
    name = str(getattr(status, "name", status)).removeprefix("PIQP_").lower()
    iters = int(getattr(res.info, "iter", -1))
    z = np.array(res.x, dtype=float) * qp.d if status == piqp.PIQP_SOLVED else None
    return BackendResult(z, name, iters, (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3)
