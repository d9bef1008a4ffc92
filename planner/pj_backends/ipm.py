"""Backend ``"pj_ipm"``: the structured interior-point solver `planner.kernels.pj_ipm`, with PIQP
behind it for the problems it cannot finish.

It works in the problem's own variables (its Riccati Newton step needs no scaling): ``scale`` is
accepted for the common signature and ignored. Bounds at knot 0 are not passed on (the state
there is pinned and checked against them by the caller).

When the IPM stops without an answer for a reason other than infeasibility (``"numerics"``: its
step stalls; ``"max_iter_reached"``), the same problem goes to PIQP (`piqp_direct`) and PIQP's
answer is returned. On the bundled urban_udds log (EHMPP) this happens in 6 of >10,000 speed QPs; in 4
of them PIQP solves it; without the retry 3 cycles fell back to the relaxed rung, with it none. An
infeasible verdict is not retried: the fallback ladder acts on it.
"""

from __future__ import annotations

import time

from planner.kernels import pj_ipm
from planner.pj_backends import piqp_direct
from planner.pj_backends.data import BackendResult, PjData

RETRY_WITH_PIQP = ("numerics", "max_iter_reached")


def solve(data: PjData, scale: bool) -> BackendResult:
    """Solve ``data`` with the structured IPM (PIQP where it stops on numerics or iterations)."""
    t0 = time.perf_counter()
    n = data.n
    out = pj_ipm.solve(data.step, data.x_init, data.diag.reshape(3, n), data.lin.reshape(3, n), data.w_j * data.step ** 2,
                       data.lo, data.hi, data.jerk[0], data.jerk[1], const=data.const)
    status, iterations = str(out["status"]), int(out["iterations"])
    ipm_ms = (time.perf_counter() - t0) * 1e3
    if status in RETRY_WITH_PIQP:
        alt = piqp_direct.solve(data, scale)
        return BackendResult(alt.z, alt.status, iterations + max(alt.iterations, 0), alt.setup_ms,
                             ipm_ms + alt.solve_ms)
    z = out["z"].reshape(-1) if status == "solved" else None
    return BackendResult(z, status, iterations, 0.0, ipm_ms)
