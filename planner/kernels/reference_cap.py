"""EHMPP's reference-speed cap (`planner.phases.reference_cap`): the minimum over the stop /
follow / yield constraints of the regen envelope speed (`planner.phases.envelope_speed`) at
many positions, for the speed DP's (columns x rows) grid and the speed QP's knots.

Per constraint ``i`` and time ``k`` the bound is ``bounds[i, k]`` (its s bound less its hard
gap, non-finite where the constraint is absent); the gap at position s is ``bound - s``, with s
``s_row[r]`` on the DP grid (every time, every row: output (K, R)) or ``s_col[k]`` along a
profile (one position per time: output (K, 1)). The envelope is

- energy aware: ``interp(gap + base_i, D1, V)`` where the gap is positive (``base_i`` = D1 at
  the constraint's final speed), the final speed where it is 0, 0 behind the bound;
- otherwise (the baseline): ``sqrt(vf_i^2 + 2 b max(gap, 0))`` where gap >= 0, else 0;

and non-finite gaps cap nothing. The reference is the numpy code of `planner.phases` (one pass
of about a dozen (K, R) array operations per constraint); the compiled loop computes each
element once with the same operations in the same order, and `interp_many` is numpy's
interpolation routine written out (its index search, its exact-knot and NaN rules; one call per
constraint for all its elements), so both give the same numbers bit for bit (tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.interp_many import interp_many

__all__ = ["envelope_cap", "envelope_cap_reference"]


def envelope_cap_reference(bounds: np.ndarray, vf0: np.ndarray, vf0sq: np.ndarray, base: np.ndarray,
                           s_row: np.ndarray, s_col: np.ndarray, per_time: bool, energy: bool, two_b: float,
                           d1t: np.ndarray, vtab: np.ndarray) -> np.ndarray:
    """The numpy definition: (K, R) caps (R = 1 with ``per_time``); inf where nothing caps.
    ``vf0`` = max(final speed, 0) per constraint, ``vf0sq`` its square (as the caller computes
    it), ``base`` = D1 at ``vf0``, ``two_b`` = 2 x the baseline's trigger deceleration."""
    from planner.interp1d import interp

    s = s_col[:, None] if per_time else np.broadcast_to(s_row, (bounds.shape[1], s_row.shape[0]))
    cap = np.full(s.shape, np.inf)
    for i in range(bounds.shape[0]):
        gap = bounds[i][:, None] - s
        g = np.where(np.isfinite(gap), gap, 1e9)
        if energy:
            env = np.where(g > 0, interp(np.maximum(g, 0.0) + base[i], d1t, vtab), vf0[i] * (g >= 0))
        else:
            env = np.where(g >= 0, np.sqrt(vf0sq[i] + two_b * np.maximum(g, 0.0)), 0.0)
        cap = np.minimum(cap, np.where(np.isfinite(gap), env, np.inf))
    return cap


@kernels.jit
def _envelope_cap_compiled(bounds, vf0, vf0sq, base, s_row, s_col, per_time, energy, two_b, d1t,  # pragma: no cover
                           vtab):
    n_reg, K = bounds.shape
    R = 1 if per_time else s_row.shape[0]
    cap = np.full((K, R), np.inf)
    gaps = np.empty(K * R)
    xs = np.empty(K * R)
    envs = np.empty(K * R)
    for i in range(n_reg):
        for k in range(K):
            b = bounds[i, k]
            for r in range(R):
                gap = b - (s_col[k] if per_time else s_row[r])
                gaps[k * R + r] = gap
                xs[k * R + r] = gap + base[i]
        if energy:  # numpy's interp of every element in one call (used where gap > 0)
            interp_many(xs, d1t, vtab, envs)
        for k in range(K):
            for r in range(R):
                gap = gaps[k * R + r]
                if not np.isfinite(gap):
                    continue
                if energy:
                    if gap > 0:
                        env = envs[k * R + r]
                    elif gap >= 0:
                        env = vf0[i]
                    else:
                        env = vf0[i] * 0.0
                else:
                    if gap >= 0:
                        env = np.sqrt(vf0sq[i] + two_b * max(gap, 0.0))
                    else:
                        env = 0.0
                if env < cap[k, r] or np.isnan(env):
                    cap[k, r] = env
    return cap


def envelope_cap(bounds: np.ndarray, vf0: np.ndarray, vf0sq: np.ndarray, base: np.ndarray, s_row: np.ndarray,
                 s_col: np.ndarray, per_time: bool, energy: bool, two_b: float, d1t: np.ndarray,
                 vtab: np.ndarray) -> np.ndarray:
    """(K, R) reference caps (compiled when `planner.kernels.enabled`, else the reference)."""
    args = (np.ascontiguousarray(bounds, dtype=np.float64), np.ascontiguousarray(vf0, dtype=np.float64),
            np.ascontiguousarray(vf0sq, dtype=np.float64), np.ascontiguousarray(base, dtype=np.float64),
            np.ascontiguousarray(s_row, dtype=np.float64),
            np.ascontiguousarray(s_col, dtype=np.float64), bool(per_time), bool(energy), float(two_b),
            np.ascontiguousarray(d1t, dtype=np.float64), np.ascontiguousarray(vtab, dtype=np.float64))
    if not kernels.enabled():
        return envelope_cap_reference(*args)
    return _envelope_cap_compiled(*args)
