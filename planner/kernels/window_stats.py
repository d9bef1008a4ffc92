"""NaN-aware minimum / maximum of a time series over a window around each of a few centres,
for the speed DP's obstacle bounds (`planner.speed_dp`: a region's s bounds on the coarse DP
columns, taken over the fine knots around each column time).

``out[k] = min (or max) of arr[c - half .. c + half]`` with ``c = clip(centres[k], 0, T - 1)``,
ignoring NaN and the part of the window outside the series; NaN where the window holds no
number. The reference pads, builds the (K, 2 half + 1) window view and reduces it (about ten
numpy calls, ~40 us); the compiled loop visits the same elements. Minimum and maximum are exact,
so both give the same numbers bit for bit (tests/test_kernels.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels

__all__ = ["window_stats", "window_stats_reference"]


def window_stats_reference(arr: np.ndarray, centres: np.ndarray, half: int, take_max: bool) -> np.ndarray:
    """The numpy definition: (K,) window minima (``take_max`` False) or maxima."""
    T = len(arr)
    pad = np.concatenate([np.full(half, np.nan), arr, np.full(half, np.nan)])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    sel = win[np.clip(centres, 0, T - 1)]
    with np.errstate(all="ignore"):
        allnan = np.all(np.isnan(sel), axis=1)
        fill = -np.inf if take_max else np.inf
        vals = np.where(np.isnan(sel), fill, sel)
        out = np.max(vals, axis=1) if take_max else np.min(vals, axis=1)
    return np.where(allnan, np.nan, out)


@kernels.jit
def _window_stats_compiled(arr, centres, half, take_max):  # pragma: no cover - compiled
    T = arr.shape[0]
    out = np.empty(centres.shape[0])
    for k in range(centres.shape[0]):
        c = min(max(centres[k], 0), T - 1)
        best = np.nan
        found = False
        for j in range(max(c - half, 0), min(c + half, T - 1) + 1):
            x = arr[j]
            if np.isnan(x):
                continue
            if not found:
                best = x
                found = True
            elif (x > best) if take_max else (x < best):
                best = x
        out[k] = best
    return out


def window_stats(arr: np.ndarray, centres: np.ndarray, half: int, take_max: bool = False) -> np.ndarray:
    """Window minima (or maxima with ``take_max``) of ``arr`` around ``centres`` (compiled when
    `planner.kernels.enabled`, else the reference)."""
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    centres = np.ascontiguousarray(centres, dtype=np.int64)
    if not kernels.enabled():
        return window_stats_reference(arr, centres, int(half), bool(take_max))
    return _window_stats_compiled(arr, centres, int(half), bool(take_max))
