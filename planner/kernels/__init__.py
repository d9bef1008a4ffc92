"""Compiled kernels for the planner's hot loops, each beside its plain-numpy reference.

Every kernel module holds the loops of one step (most hold one), each in two versions with one
signature: ``*_reference`` (numpy, the definition; tests compare against it) and the same loop
written element by element and compiled with numba (`jit`). The planner calls the module's
dispatcher, which runs the compiled version when kernels are enabled and the reference
otherwise. One module is a solver, not a
loop beside a reference: `pj_ipm` (the structured interior-point QP solver behind
``qp_solver = "pj_ipm"``) is always compiled; its reference is PIQP (tests/test_pj_ipm.py).

Kernels are on by default. ``EHMPP_KERNELS=0`` in the environment, or `set_enabled(False)`,
switches every dispatcher to the numpy reference (benchmarks time both in one run; tests compare
them). numba is imported on the first kernel call, not when the planner is imported, so a CLI
command that never plans does not pay for it; compiled code is cached on disk (``cache=True``),
so only the first process after an install compiles. Kernels use numpy's error model: a float
division by zero gives inf or NaN, as in the references, never an exception.
"""

from __future__ import annotations

import os
from typing import Any, Callable

__all__ = ["enabled", "jit", "set_enabled"]

_ENABLED = os.environ.get("EHMPP_KERNELS", "1").strip() not in ("0", "false", "no", "off")


def enabled() -> bool:
    """Whether the dispatchers run the compiled kernels (else the numpy references)."""
    return _ENABLED


def set_enabled(flag: bool) -> bool:
    """Switch the compiled kernels on or off for this process; returns the previous setting."""
    global _ENABLED
    previous, _ENABLED = _ENABLED, bool(flag)
    return previous


class _LazyJit:
    """A Python function compiled with ``numba.njit(cache=True)`` on its first call."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.py_func = fn
        self._compiled: Callable[..., Any] | None = None
        self.__doc__ = fn.__doc__
        self.__name__ = fn.__name__

    def compiled(self) -> Callable[..., Any]:
        """The numba dispatcher (compiled, or loaded from the cache, on the first request)."""
        if self._compiled is None:
            import numba  # deferred: importing numba costs ~0.5 s of CLI start-up

            # A kernel may call another kernel (e.g. `interp_at`): numba only calls its own
            # dispatchers, so each such global of the calling module is bound to the callee's
            # dispatcher before the caller compiles (and stays bound: only compiled code uses it).
            scope = self.py_func.__globals__
            for name in self.py_func.__code__.co_names:
                callee = scope.get(name)
                if isinstance(callee, _LazyJit):
                    scope[name] = callee.compiled()
            # error_model="numpy": a float division by zero gives inf / NaN as in the numpy
            # references, instead of numba's default ZeroDivisionError (which would crash a
            # planning cycle where the reference degrades to NaN and the fallback ladder acts).
            self._compiled = numba.njit(cache=True, nogil=True, error_model="numpy")(self.py_func)
        return self._compiled

    def __call__(self, *args: Any) -> Any:
        return (self._compiled or self.compiled())(*args)


def jit(fn: Callable[..., Any]) -> _LazyJit:
    """Decorator: compile ``fn`` with numba (no-python mode, on-disk cache) on its first call."""
    return _LazyJit(fn)
