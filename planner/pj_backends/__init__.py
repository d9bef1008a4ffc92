"""Backends of the piecewise-jerk QP, qpsolvers' shape: one module per backend, one signature
(``solve(data: PjData, scale: bool) -> BackendResult``, `planner.pj_backends.data`), one registry.

- ``"pj_ipm"`` (`ipm`, the default, `DEFAULT`): the structured interior-point solver of
  `planner.kernels.pj_ipm` (Riccati Newton steps, numba), about 4x less time per QP than PIQP
  on the planner's QPs and nearer the optimum (README, "The QP solver").
- ``"piqp"`` (`piqp_direct`): PIQP's sparse API with a cached solver per problem shape (the
  default until issue 14's last pass; the independent solver the IPM is tested against).
- any other name qpsolvers knows (`qpsolvers_generic`): the sparse form through
  ``qpsolvers.solve_problem``.
"""

from __future__ import annotations

from typing import Callable

from planner.pj_backends import ipm, piqp_direct, qpsolvers_generic
from planner.pj_backends.data import BackendResult, PjData

__all__ = ["DEFAULT", "BackendResult", "PjData", "backend", "names"]

DEFAULT = "pj_ipm"

Backend = Callable[[PjData, bool], BackendResult]

_REGISTRY: dict[str, Backend] = {"piqp": piqp_direct.solve, "pj_ipm": ipm.solve}


def backend(name: str) -> Backend:
    """The solve function of backend ``name`` (a registered one, else qpsolvers' ``name``)."""
    fn = _REGISTRY.get(name)
    if fn is not None:
        return fn
    return lambda data, scale: qpsolvers_generic.solve(data, scale, name)


def names() -> list[str]:
    """Every usable backend name: the registered ones and whatever qpsolvers finds installed."""
    return sorted(set(_REGISTRY) | set(qpsolvers_generic.available()))
