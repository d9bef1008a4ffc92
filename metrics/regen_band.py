"""Where each driver's decelerations fall relative to the vehicle's regen band.

Deceleration time = the steps (see `metrics.energy.with_steps`) whose applied acceleration is
``a < -decel_threshold`` (default 0.05 m/s^2: with a threshold of 0, solver noise of order
1e-4 m/s^2 while cruising would count as "deceleration below the band" and swamp the paper's
statistic). Bands on the deceleration magnitude d = -a, with the vehicle's
``[regen_min_decel, regen_max_decel]`` (paper: [0.5, 3] m/s^2):

* ``below``:  d <  regen_min  (regen cannot engage: friction or coasting only)
* ``inside``: regen_min <= d <= regen_max (regen can absorb it)
* ``above``:  d >  regen_max  (friction brakes must help)

Shares are of deceleration time. ``braking_energy`` gives the share of the kinetic energy shed
per unit mass (``sum d v_mean w``, the paper's proxy restricted to decelerations) in each band.
"""

from __future__ import annotations

from typing import Any

import polars as pl

from metrics.energy import by_driver
from planner.vehicle import Vehicle

DECEL_THRESHOLD_MPS2 = 0.05


def regen_band(steps: pl.DataFrame, vehicle: Vehicle,
               decel_threshold: float = DECEL_THRESHOLD_MPS2) -> dict[str, dict[str, Any]]:
    """Per driver: ``{below, inside, above, decel_time_s, band, braking_energy: {...}}``."""
    lo, hi = vehicle.regen_min_decel_mps2, vehicle.regen_max_decel_mps2
    d = -pl.col("a")
    dec = d > decel_threshold
    bands = {"below": dec & (d < lo), "inside": dec & (d >= lo) & (d <= hi), "above": dec & (d > hi)}
    ke = d * pl.col("v_mean").clip(lower_bound=0.0) * pl.col("w")
    aggs = [pl.col("w").filter(dec).sum().alias("dec_t"), ke.filter(dec).sum().alias("dec_e")]
    for k, m in bands.items():
        aggs += [pl.col("w").filter(m).sum().alias(f"t_{k}"), ke.filter(m).sum().alias(f"e_{k}")]
    out: dict[str, dict[str, Any]] = {}
    for r in by_driver(steps, aggs):
        tt, ee = r["dec_t"] or 0.0, r["dec_e"] or 0.0
        res: dict[str, Any] = {k: ((r[f"t_{k}"] or 0.0) / tt if tt > 0 else None) for k in bands}
        res["decel_time_s"] = tt
        res["band_mps2"] = [lo, hi]
        res["decel_threshold_mps2"] = decel_threshold
        res["braking_energy"] = {k: ((r[f"e_{k}"] or 0.0) / ee if ee > 0 else None) for k in bands}
        out[r["driver"]] = res
    return out
