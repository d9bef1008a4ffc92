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

from planner.end_state import end_kinetic_kwh, normalised_net_kwh
from planner.energy import power_split, trace_energy
from planner.vehicle import Vehicle
from metrics.gaps import AFTER_GAP, pieces, summed


def with_steps(df: pl.DataFrame) -> pl.DataFrame:
    """Add the integer driver key ``_d`` (0, 1, ... in order of appearance) and the step
    columns ``w`` (s) and ``v_mean`` (m/s). ``df`` must be sorted by driver then tick (each
    driver one contiguous block, as the engines write it). Grouping on ``_d`` instead of the
    driver string keeps a million-row table well inside a second. Idempotent."""
    if "_d" in df.columns:
        return df
    runs = df["driver"].rle()
    lens = runs.struct.field("len").to_numpy()
    key = pl.Series("_d", np.repeat(np.arange(lens.size, dtype=np.int32), lens))
    same = pl.col("_d").shift(-1) == pl.col("_d")
    if AFTER_GAP in df.columns:  # a step across a hole in the data carries nothing (metrics.gaps)
        same = same & ~pl.col(AFTER_GAP).shift(-1, fill_value=False)
    return df.with_columns(key).with_columns(
        w=pl.when(same).then(pl.col("t").shift(-1) - pl.col("t")).otherwise(0.0),
        v_mean=pl.when(same).then(0.5 * (pl.col("v") + pl.col("v").shift(-1))).otherwise(pl.col("v")),
    )


def by_driver(steps: pl.DataFrame, aggs: list[pl.Expr]) -> list[dict[str, Any]]:
    """One row dict per driver (in table order, with ``driver``) of ``aggs`` over its rows.

    Each driver is a contiguous block, so its aggregates are a plain ``select`` over a zero-copy
    slice: several times faster than a ``group_by`` with filtered aggregations."""
    steps = with_steps(steps)
    out = []
    for drv, sl in driver_slices(steps):
        part = steps.slice(sl.start, sl.stop - sl.start)
        row = part.select(aggs).row(0, named=True) if aggs else {}
        row["driver"] = drv
        out.append(row)
    return out


PHASES = ("accelerate", "cruise", "decelerate")


def proxy_energy(steps: pl.DataFrame) -> dict[str, dict[str, Any]]:
    """Per driver: ``{"total": J/kg, "by_phase": {phase: J/kg}}`` of the paper's proxy."""
    p = (pl.col("a").abs() * pl.col("v_mean").clip(lower_bound=0.0) * pl.col("w"))
    aggs = [p.sum().alias("total")] + [p.filter(pl.col("phase") == ph).sum().alias(ph) for ph in PHASES]
    out: dict[str, dict[str, Any]] = {}
    for r in by_driver(steps, aggs):
        by = {ph: float(r[ph]) for ph in PHASES if r[ph]}
        other = float(r["total"]) - sum(by.values())
        if abs(other) > 1e-9 * max(1.0, abs(float(r["total"]))):
            by["other"] = other
        out[r["driver"]] = {"total": float(r["total"]), "by_phase": by}
    return out


def driver_slices(df: pl.DataFrame) -> list[tuple[str, slice]]:
    """(driver, row slice) of each driver's contiguous block; ``df`` sorted by driver, tick."""
    runs = df["driver"].rle()
    out, start = [], 0
    for n, drv in zip(runs.struct.field("len").to_list(), runs.struct.field("value").to_list()):
        out.append((str(drv), slice(start, start + int(n))))
        start += int(n)
    return out


def physical_energy(df: pl.DataFrame, vehicle: Vehicle) -> dict[str, dict[str, float]]:
    """Per driver: `trace_energy` of the executed trace (kWh, Wh/km, distance); ``df`` sorted
    by driver then tick."""
    out: dict[str, dict[str, float]] = {}
    for drv, sl in driver_slices(df):
        e = piecewise_trace(df, sl, lambda t, v, g: trace_energy(t, v, None, g, vehicle))
        out[drv] = {
            "net_kwh": e.net_kwh, "wh_per_km": e.wh_per_km, "traction_kwh": e.traction_kwh,
            "regen_kwh": e.regen_kwh, "friction_kwh": e.friction_kwh, "aux_kwh": e.aux_kwh,
            "regen_wheel_kwh": e.regen_wheel_kwh, "drag_kwh": e.drag_kwh,
            "rolling_kwh": e.rolling_kwh, "grade_kwh": e.grade_kwh, "inertia_kwh": e.inertia_kwh,
            "battery_loss_kwh": e.battery_loss_kwh, "wheel_traction_kwh": e.wheel_traction_kwh,
            "distance_m": e.distance_m, "duration_s": e.duration_s,
        }
    return out


def piecewise_trace(df: pl.DataFrame, sl: slice, energy: Any) -> Any:
    """``energy(t, v, grade)`` (an `EnergySummary`) of one driver's rows ``sl``, integrated
    piece by piece between the holes in the data (`metrics.gaps`) and summed."""
    t, v, g = (df[c].to_numpy()[sl] for c in ("t", "v", "grade"))
    after = df[AFTER_GAP].to_numpy()[sl] if AFTER_GAP in df.columns else None
    return summed([energy(t[p], v[p], g[p]) for p in pieces(after, t.size)],
                  lambda: energy(t[:1], v[:1], g[:1]))


def end_state(df: pl.DataFrame, energy: dict[str, dict[str, float]],
              vehicle: Vehicle) -> dict[str, dict[str, float | None]]:
    """Per driver the end-state normalisation (`planner.end_state`) of its `physical_energy`:
    ``end_speed_mps`` (last row), ``end_kinetic_kwh``, ``net_kwh_normalised`` (net minus what the
    final kinetic energy would return through regen) and ``wh_per_km_normalised``."""
    v_all = df["v"].to_numpy()
    out: dict[str, dict[str, float | None]] = {}
    for drv, sl in driver_slices(df):
        v_end = float(v_all[sl.stop - 1]) if sl.stop > sl.start else 0.0
        e = energy[drv]
        net_n = normalised_net_kwh(e["net_kwh"], v_end, vehicle)
        dist = e["distance_m"]
        out[drv] = {"end_speed_mps": v_end, "end_kinetic_kwh": end_kinetic_kwh(v_end, vehicle),
                    "net_kwh_normalised": net_n,
                    "wh_per_km_normalised": net_n * 1e6 / dist if dist > 0 else None}
    return out


def same_distance(df: pl.DataFrame, vehicle: Vehicle) -> dict[str, Any]:
    """Net battery energy and time of every driver over the distance they all covered (the
    paper's Fig. 7 compares "same distance"): ``{distance_m, net_kwh: {d: kWh}, time_s: {d: s},
    speed_mps: {d: m/s}, net_kwh_normalised: {d: kWh}}``, the last one net minus what the
    kinetic energy at that point would return through regen (`planner.end_state`). Removes the
    bias of drivers that stop at different places or end at different speeds."""
    t_all, v_all, g_all = (df[c].to_numpy() for c in ("t", "v", "grade"))
    after = df[AFTER_GAP].to_numpy() if AFTER_GAP in df.columns else np.zeros(df.height, bool)
    curves = {}
    for drv, sl in driver_slices(df):
        keep = ~after[sl][1:]
        d, e = cumulative_energy_arrays(t_all[sl], v_all[sl], g_all[sl], vehicle, keep)
        # time along the trace without the steps across holes
        tt = t_all[sl]
        tk = tt - tt[0] if tt.size else tt
        if keep.size and not keep.all():
            tk = tk - np.concatenate([[0.0], np.cumsum(np.diff(tt) * ~keep)])
        curves[drv] = (d, e, tk)
    ends = [c[0][-1] for c in curves.values() if c[0].size and c[0][-1] > 0]
    if not ends:
        return {"distance_m": None, "net_kwh": {}, "time_s": {}, "speed_mps": {}, "net_kwh_normalised": {}}
    dist = float(min(ends))
    out: dict[str, Any] = {"distance_m": dist, "net_kwh": {}, "time_s": {}, "speed_mps": {},
                           "net_kwh_normalised": {}}
    for drv, sl in driver_slices(df):
        d, e, t = curves[drv]
        if not d.size:
            for k in ("net_kwh", "time_s", "speed_mps", "net_kwh_normalised"):
                out[k][drv] = None
            continue
        # first index reaching ``dist`` (d is non-decreasing), linear inside that step
        net = float(np.interp(dist, d, e))
        i = int(np.searchsorted(d, dist, side="left"))
        v = float(v_all[sl][min(i, t.size - 1)])
        out["net_kwh"][drv] = net
        out["time_s"][drv] = float(t[min(i, t.size - 1)])
        out["speed_mps"][drv] = v
        out["net_kwh_normalised"][drv] = normalised_net_kwh(net, v, vehicle)
    return out


def cumulative_energy(part: pl.DataFrame, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """(distance_m, cumulative net battery kWh) along one driver's trace, same rule as
    `physical_energy` (used by the figures)."""
    keep = ~part[AFTER_GAP].to_numpy()[1:] if AFTER_GAP in part.columns else None
    return cumulative_energy_arrays(part["t"].to_numpy(), part["v"].to_numpy(),
                                    part["grade"].to_numpy(), vehicle, keep)


def cumulative_energy_arrays(t: np.ndarray, v: np.ndarray, g: np.ndarray,
                             vehicle: Vehicle, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """`cumulative_energy` on arrays; ``keep`` (one per step, default all) leaves the steps
    across holes in the data out (they add neither energy nor distance)."""
    if t.size < 2:
        return np.zeros(t.size), np.zeros(t.size)
    step = np.diff(t)
    dt = step if keep is None else step * keep
    vm = 0.5 * (v[1:] + v[:-1])
    split = power_split(vm, np.diff(v) / step, 0.5 * (g[1:] + g[:-1]), vehicle)
    e = np.concatenate([[0.0], np.cumsum(split.battery_w * dt) / 3.6e6])
    d = np.concatenate([[0.0], np.cumsum(np.maximum(vm, 0) * dt)])
    return d, e
