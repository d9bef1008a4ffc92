"""Safety and progress per driver.

* ``collisions``: number of collision *events* the ego caused (runs of consecutive ticks with
  ``collision`` true whose first tick has ``collision_at_fault``: the ego ran into something it
  had seen for at least 1 s, see `replay.sim.results.interaction`). ``contacts_by_recorded_traffic``:
  the other events (recorded traffic drove into the replayed ego from behind, a recorded
  cut-in appeared on top of it, or the object entered the ego's strip closer than the ego could
  stop or beside it, `replay.sim.responsibility`: the replayed world is not reactive). ``collision_events`` =
  both; ``collision_ticks`` counts all overlapping ticks. One footprint geometry for all the
  numbers below (`planner.footprint`, through `replay.sim.results.interaction`): ``min_gap_m``:
  smallest footprint distance to the obstacle ahead in the ego's corridor (null if there never
  was one; negative only during a contact); ``min_clearance_m``: smallest footprint-to-footprint
  distance to any obstacle in any direction (null if none); ``min_ttc_s``: smallest time to
  collision while closing (null if never closing); ``near_misses``: ticks moving faster than
  `MOVING_MPS` with TTC below `NEAR_MISS_TTC_S` or clearance below `NEAR_MISS_CLEARANCE_M`;
  ``emergency_brakes``: emergency-braking events (runs of ticks on the planner's EMERGENCY rung,
  `planner.types.FallbackRung`). ``red_violations``: stop-line crossings on red.
* progress: ``distance_m`` = integral of v dt (the same rule as the energy), ``duration_s`` =
  last minus first tick time (minus the steps across holes in the data, `metrics.gaps`), ``mean_speed_mps``, ``route_progress_m`` = s travelled along the
  route, ``completed``/``behind_m``/``end_reason`` from run.json.
"""

from __future__ import annotations

from typing import Any

import polars as pl

from metrics.energy import by_driver
from metrics.gaps import AFTER_GAP
from planner.types import FallbackRung

NEAR_MISS_TTC_S = 1.0  # the usual TTC criticality threshold
NEAR_MISS_CLEARANCE_M = 0.3
MOVING_MPS = 0.5


def safety(df: pl.DataFrame) -> dict[str, dict[str, Any]]:
    """Per driver safety numbers (see module docstring); ``df`` sorted by driver then tick."""
    c = pl.col("collision")
    # a run starts where collision turns on, or on a driver's first tick (df sorted by driver, tick)
    start = c & ((pl.col("tick") == 0) | ~c.shift(1, fill_value=False))
    fault_start = start & pl.col("collision_at_fault")
    if "clearance_m" not in df.columns:  # a results table saved before the column existed
        df = df.with_columns(pl.lit(None, pl.Float64).alias("clearance_m"))
    near = ((pl.col("v") > MOVING_MPS) & ((pl.col("ttc_s") < NEAR_MISS_TTC_S)
                                          | (pl.col("clearance_m") < NEAR_MISS_CLEARANCE_M))).fill_null(False)
    emerg = pl.col("fallback_rung") == int(FallbackRung.EMERGENCY)
    emerg_start = emerg & ((pl.col("tick") == 0) | ~emerg.shift(1, fill_value=False))
    rows = by_driver(df, [start.sum().alias("events"), fault_start.sum().alias("fault"),
                          c.sum().alias("ticks"), pl.col("gap_m").min().alias("gap"),
                          pl.col("clearance_m").min().alias("clear"), near.sum().alias("near"),
                          emerg_start.sum().alias("emerg"),
                          pl.col("ttc_s").min().alias("ttc"), pl.col("red_violation").sum().alias("red")])
    return {r["driver"]: {"collisions": int(r["fault"]),
                          "contacts_by_recorded_traffic": int(r["events"]) - int(r["fault"]),
                          "collision_events": int(r["events"]), "collision_ticks": int(r["ticks"]),
                          "min_gap_m": r["gap"], "min_clearance_m": r["clear"], "min_ttc_s": r["ttc"],
                          "near_misses": int(r["near"]), "emergency_brakes": int(r["emerg"]),
                          "red_violations": int(r["red"])}
            for r in rows}


def progress(steps: pl.DataFrame, run_info: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per driver progress numbers (see module docstring)."""
    aggs = [(pl.col("v_mean").clip(lower_bound=0.0) * pl.col("w")).sum().alias("dist"),
            (pl.col("t").max() - pl.col("t").min()).alias("dur"),
            (pl.col("s").last() - pl.col("s").first()).alias("ds")]
    if AFTER_GAP in steps.columns:  # what a step across a hole in the data spans is not counted
        across = pl.col(AFTER_GAP)
        aggs += [pl.col("t").diff().filter(across).sum().alias("dur_gap"),
                 pl.col("s").diff().filter(across).sum().alias("ds_gap")]
    rows = by_driver(steps, aggs)
    info = run_info.get("drivers", {})
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        d = info.get(r["driver"], {})
        dur = float(r["dur"]) - float(r.get("dur_gap") or 0.0)
        ds = float(r["ds"]) - float(r.get("ds_gap") or 0.0)
        out[r["driver"]] = {
            "distance_m": float(r["dist"]), "duration_s": dur,
            "mean_speed_mps": float(r["dist"]) / dur if dur > 0 else None,
            "route_progress_m": ds,
            "completed": bool(d.get("completed", True)), "behind_m": float(d.get("behind_m", 0.0)),
            "end_reason": d.get("end_reason"),
        }
    return out
