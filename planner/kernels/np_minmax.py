"""numpy's element-wise ``maximum`` / ``minimum`` of two scalars, for kernels to call.

Python's ``max`` / ``min`` (and numba's) drop a NaN in one order and keep it in the other;
numpy's propagate a NaN from either side. Kernels that must reproduce numpy bit for bit call
these instead (a NaN ``a`` is returned as it is; a NaN ``b`` loses every comparison, so ``b``
is returned). Of two zeros the first is returned (numpy may give the other sign: an equal
value).
"""

from __future__ import annotations

from planner import kernels

__all__ = ["np_maximum", "np_minimum"]


@kernels.jit
def np_maximum(a, b):  # pragma: no cover - compiled
    """``np.maximum(a, b)`` of two floats."""
    return a if (a >= b or a != a) else b


@kernels.jit
def np_minimum(a, b):  # pragma: no cover - compiled
    """``np.minimum(a, b)`` of two floats."""
    return a if (a <= b or a != a) else b
