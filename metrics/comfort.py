"""Comfort per driver: jerk and acceleration extremes.

``rms_jerk`` is time-weighted (step durations ``w``, see `metrics.energy.with_steps`);
``max_abs_jerk`` over all ticks. Tick 0 of each driver has jerk 0 by construction (no previous
acceleration) and is excluded. ``max_accel``/``max_decel`` are magnitudes in m/s^2.
"""

from __future__ import annotations

from typing import Any

import polars as pl

from metrics.energy import by_driver


def comfort(steps: pl.DataFrame) -> dict[str, dict[str, Any]]:
    """Per driver ``{max_abs_jerk, rms_jerk, max_accel, max_decel}``."""
    later = pl.col("tick") > 0
    j = pl.when(later).then(pl.col("jerk"))
    w = pl.when(later).then(pl.col("w")).otherwise(0.0)
    rows = by_driver(steps, [j.abs().max().alias("jmax"), (j * j * w).sum().alias("j2"),
                             w.sum().alias("wt"), pl.col("a").max().alias("amax"),
                             pl.col("a").min().alias("amin")])
    out = {}
    for r in rows:
        wt = r["wt"] or 0.0
        out[r["driver"]] = {
            "max_abs_jerk": r["jmax"],
            "rms_jerk": (r["j2"] / wt) ** 0.5 if wt > 0 else None,
            "max_accel": max(float(r["amax"]), 0.0) + 0.0 if r["amax"] is not None else None,
            "max_decel": max(-float(r["amin"]), 0.0) + 0.0 if r["amin"] is not None else None,
        }
    return out

