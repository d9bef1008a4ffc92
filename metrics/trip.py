"""One trip for every driver: each driver's rows up to a common destination on the route.

A closed-loop replay ends at the log's end (or the route's end), so drivers that cruise at
different speeds cover different distances in the same time, and trip times are not comparable.
Cropping every driver at the same destination station (where the recorded driver got to)
makes "trip time" the time to drive the same stretch, which is what a cruise-speed sweep compares.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from metrics.energy import driver_slices


def destination_station(table: pl.DataFrame, driver: str = "logged") -> float:
    """Route station ``s`` of ``driver``'s last row (the recorded driver's end by default)."""
    part = table.filter(pl.col("driver") == driver)
    if part.height == 0:
        raise ValueError(f"no rows of driver {driver!r}")
    return float(part.sort("tick")["s"][-1])


def crop_to_station(table: pl.DataFrame, s_dest: float, tol_m: float = 0.01
                    ) -> tuple[pl.DataFrame, dict[str, dict[str, Any]]]:
    """Each driver's rows up to and including its first row at ``s >= s_dest - tol_m``.

    ``table`` sorted by driver then tick (as the engines write it). Returns the cropped table and
    per driver ``{"completed": reached, "behind_m": s_dest - last s (0 if reached),
    "end_reason": "destination" | "not reached"}``; a driver that never reaches the station
    keeps all its rows."""
    s_all = table["s"].to_numpy()
    keep = np.zeros(table.height, dtype=bool)
    info: dict[str, dict[str, Any]] = {}
    for drv, sl in driver_slices(table):
        s = s_all[sl]
        hit = np.nonzero(s >= s_dest - tol_m)[0]
        n = int(hit[0]) + 1 if hit.size else s.size
        keep[sl.start:sl.start + n] = True
        reached = bool(hit.size)
        info[drv] = {"completed": reached,
                     "behind_m": 0.0 if reached else float(max(s_dest - s[-1], 0.0)) if s.size else float(s_dest),
                     "end_reason": "destination" if reached else "not reached"}
    return table.filter(pl.Series(keep)), info
