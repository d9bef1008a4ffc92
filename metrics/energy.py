"""Energy integrals of each driver: the paper's proxy and the physical model.

Integration rule (shared by every time-weighted metric, see `with_steps`): step i runs from
row i to row i+1 of the same driver, lasts ``w = t[i+1] - t[i]`` and carries row i's applied
acceleration ``a`` and phase, and the mean speed ``v_mean`` of its two rows. The last row of a
driver has w = 0. In closed loop the acceleration is piecewise constant, so this is exact.

* Proxy (paper section V, eq. P ~ |a| |V|, E = integral P dt): ``sum |a| v_mean w`` in J/kg
  (m^2/s^2), total and per phase. Exact for a constant acceleration over each step.
* Physical: `planner.energy.trace_energy` on the driver's executed (t, v, grade), acceleration
  differentiated from v (the per-step mean rule), so kinetic energy telescopes and the planner
  cannot make its energy look better by reporting an acceleration it did not execute. It is the
  same model the planners use for their targets.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from planner.energy import trace_energy
from planner.vehicle import Vehicle


def with_steps(df: pl.DataFrame) -> pl.DataFrame:
    """Add step columns ``w`` (s) and ``v_mean`` (m/s); ``df`` sorted by driver then tick."""
    same = pl.col("driver").shift(-1) == pl.col("driver")
    return df.with_columns(
        w=pl.when(same).then(pl.col("t").shift(-1) - pl.col("t")).otherwise(0.0),
        v_mean=pl.when(same).then(0.5 * (pl.col("v") + pl.col("v").shift(-1))).otherwise(pl.col("v")),
    )


def proxy_energy(steps: pl.DataFrame) -> dict[str, dict[str, Any]]:
    """Per driver: ``{"total": J/kg, "by_phase": {phase: J/kg}}`` of the paper's proxy."""
    p = (pl.col("a").abs() * pl.col("v_mean").clip(lower_bound=0.0) * pl.col("w"))
    by = (steps.group_by("driver", "phase").agg(p.sum().alias("e"))
          .sort("driver", "phase"))
    out: dict[str, dict[str, Any]] = {}
    for drv, ph, e in by.iter_rows():
        d = out.setdefault(drv, {"total": 0.0, "by_phase": {}})
        d["by_phase"][ph] = float(e)
        d["total"] += float(e)
    return out


def driver_slices(df: pl.DataFrame) -> list[tuple[str, slice]]:
    """(driver, row slice) of each driver's contiguous block; ``df`` sorted by driver, tick."""
    counts = df.group_by("driver", maintain_order=True).agg(pl.len().alias("n"))
    out, start = [], 0
    for drv, n in counts.iter_rows():
        out.append((str(drv), slice(start, start + int(n))))
        start += int(n)
    return out


def physical_energy(df: pl.DataFrame, vehicle: Vehicle) -> dict[str, dict[str, float]]:
    """Per driver: `trace_energy` of the executed trace (kWh, Wh/km, distance); ``df`` sorted
    by driver then tick."""
    t_all, v_all, g_all = (df[c].to_numpy() for c in ("t", "v", "grade"))
    out: dict[str, dict[str, float]] = {}
    for drv, sl in driver_slices(df):
        e = trace_energy(t_all[sl], v_all[sl], None, g_all[sl], vehicle)
        out[drv] = {
            "net_kwh": e.net_kwh, "wh_per_km": e.wh_per_km, "traction_kwh": e.traction_kwh,
            "regen_kwh": e.regen_kwh, "friction_kwh": e.friction_kwh, "aux_kwh": e.aux_kwh,
            "regen_wheel_kwh": e.regen_wheel_kwh, "drag_kwh": e.drag_kwh,
            "rolling_kwh": e.rolling_kwh, "grade_kwh": e.grade_kwh, "inertia_kwh": e.inertia_kwh,
            "distance_m": e.distance_m, "duration_s": e.duration_s,
        }
    return out


def cumulative_energy(part: pl.DataFrame, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """(distance_m, cumulative net battery kWh) along one driver's trace, same rule as
    `physical_energy` (used by the figures)."""
    from planner.energy import power_split

    t = part["t"].to_numpy()
    v = part["v"].to_numpy()
    g = part["grade"].to_numpy()
    if t.size < 2:
        return np.zeros(t.size), np.zeros(t.size)
    dt = np.diff(t)
    vm = 0.5 * (v[1:] + v[:-1])
    split = power_split(vm, np.diff(v) / dt, 0.5 * (g[1:] + g[:-1]), vehicle)
    e = np.concatenate([[0.0], np.cumsum(split.battery_w * dt) / 3.6e6])
    d = np.concatenate([[0.0], np.cumsum(np.maximum(vm, 0) * dt)])
    return d, e
