"""SPaT timing of fixed-time signals: the seconds from each moment to the next state change, as
the optional ``min_end_s`` / ``likely_end_s`` of a `/signals` snapshot (format v1) give them.

Used by the log writers that know a signal's whole timeline (`scripts/make_sample_logs.py`,
`replay.logs.variants`): for a fixed-time cycle the earliest and the likely end coincide.
"""

from __future__ import annotations

import numpy as np


def time_to_change(states: np.ndarray, dt: float) -> np.ndarray:
    """``states`` (signals, grid points) on a uniform time grid of step ``dt``: for each signal
    and grid point, the seconds until the signal's state next differs from the one it has there
    (NaN where it does not change within the grid)."""
    states = np.asarray(states)
    n = states.shape[1]
    out = np.full(states.shape, np.nan)
    idx = np.arange(n)
    for j in range(states.shape[0]):
        change = np.flatnonzero(states[j, 1:] != states[j, :-1]) + 1  # first index of each new state
        k = np.searchsorted(change, idx, side="right")
        ok = k < change.size
        out[j, ok] = (change[k[ok]] - idx[ok]) * dt
    return out


def spat_entry(entry: dict, remaining_s: float) -> dict:
    """``entry`` (a snapshot's signal dict) with ``min_end_s = likely_end_s = remaining_s``
    rounded to 0.1 s (a fixed-time cycle: the end is certain); unchanged when it is NaN."""
    if np.isfinite(remaining_s):
        val = round(float(remaining_s), 1)
        entry["min_end_s"] = val
        entry["likely_end_s"] = val
    return entry
