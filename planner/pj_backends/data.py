"""What every piecewise-jerk QP backend receives and returns (one signature for all of them).

`planner.piecewise_jerk.solve_piecewise_jerk` checks the problem, folds its weights into the cost
``z' diag(diag) z + w_j sum (dz'')^2 + lin' z`` (z = [x, x', x''], block layout, no 1/2 factor)
and hands a `PjData` to the backend named by ``solver`` (`planner.pj_backends.backend`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PjData:
    """A checked piecewise-jerk QP (bounds consistent, initial state inside its knot-0 box to
    1e-9). ``lo``/``hi``: (3, n) bounds of x, x', x'' (+-inf for none); ``jerk``: (lo, hi) of
    (x''_{i+1} - x''_i) / step; ``w_j = w_dddx / step^2`` weighs (x''_{i+1} - x''_i)^2."""

    n: int
    step: float
    x_init: tuple[float, float, float]
    lo: np.ndarray
    hi: np.ndarray
    jerk: tuple[float, float]
    diag: np.ndarray  # (3n,)
    w_j: float
    lin: np.ndarray  # (3n,)
    const: float = 0.0  # the cost's constant term (the objective is the cost above plus this)


@dataclass
class BackendResult:
    """A backend's answer: ``z`` (3n, block layout, unscaled) or None when not solved; the
    solver's status name (``"solved"`` when z is the optimum); its iterations (-1 if unknown);
    the time (ms) spent assembling the backend's own form and inside the solver call."""

    z: np.ndarray | None
    status: str
    iterations: int
    setup_ms: float
    solve_ms: float
