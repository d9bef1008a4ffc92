"""``interp``: numpy's 1-D linear interpolation (np.interp) without its Python wrapper.

np.interp checks for complex inputs and converts them before calling its C routine; the
planner calls it ~50 times a cycle on real arrays and scalars, where that wrapper costs more
than the interpolation (0.8 -> 0.35 us for a scalar). The C routine is the same one, so results
are bit-identical. Falls back to np.interp where numpy keeps it elsewhere.
"""

from __future__ import annotations

import numpy as np

try:
    from numpy._core.multiarray import interp
except ImportError:  # pragma: no cover - other numpy layouts
    interp = np.interp

__all__ = ["interp"]
