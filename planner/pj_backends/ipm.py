"""Backend ``"pj_ipm"``: the structured interior-point solver `planner.kernels.pj_ipm`.

It works in the problem's own variables (its Riccati Newton step needs no scaling): ``scale`` is
accepted for the common signature and ignored. Bounds at knot 0 are not passed on (the state
there is pinned and checked against them by the caller).
"""

from __future__ import annotations

import time

from planner.kernels import pj_ipm
from planner.pj_backends.data import BackendResult, PjData


def solve(data: PjData, scale: bool) -> BackendResult:
    """Solve ``data`` with the structured IPM."""
    t0 = time.perf_counter()
    n = data.n
    out = pj_ipm.solve(data.step, data.x_init, data.diag.reshape(3, n), data.lin.reshape(3, n), data.w_j * data.step ** 2,
                       data.lo, data.hi, data.jerk[0], data.jerk[1], const=data.const)
    z = out["z"].reshape(-1) if out["status"] == "solved" else None
    return BackendResult(z, str(out["status"]), int(out["iterations"]), 0.0, (time.perf_counter() - t0) * 1e3)
