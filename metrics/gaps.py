"""Holes in the recorded data (a log salvaged with ``--recover`` can miss minutes in the middle)
kept out of every metric, the same way for every driver.

A hole is a gap ``(g0, g1)`` between two ego samples longer than the log format allows
(run.json ``data.gaps_s``, `replay.logs.coverage`). What it means for each driver:

* ``logged``: nothing is known between its samples at g0 and g1; its table jumps across.
* the planners (and the oracle): their simulated motion is continuous, but the recorded world
  they meet is missing: between snapshots a replay holds the latest one, so inside a hole they
  drive against a stale world (a red light that never turns, a lead car frozen where it was last
  seen). What they do there is not evidence about the planner.

So, for every driver: rows strictly inside a hole are dropped; a step (row i to the next row of
the same driver) that overlaps a hole carries no time, distance or energy; and what a row
measures about its arriving step is not counted when that step overlaps a hole: jerk, a
red-light crossing, the onset of a contact (a contact whose first tick comes right after a hole
began unseen; the whole contact is dropped). Energy is integrated piece by piece between holes.
What was left out is returned per driver (`exclude_gaps`) and stated in metrics.json
``data.excluded`` and the report. A log without holes takes none of these paths.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any, Callable

import numpy as np
import polars as pl

from planner.energy import EnergySummary

EXCLUDED_RULE = ("nothing across a hole in the data is counted, for any driver: rows inside it are dropped "
                 "(the planners drive on there against the last recorded world, which is stale), steps "
                 "overlapping it carry no time, distance or energy, and jerk, red-light crossings and the "
                 "onset of contacts are not counted on the first row after it")
AFTER_GAP = "_after_gap"  # row flag: the step arriving at this row overlapped a hole
EPS_S = 1e-6  # tick times and sample times of one instant may differ by rounding


def gap_intervals(run_info: dict[str, Any]) -> np.ndarray:
    """(k, 2) array of the holes ``[g0, g1]`` (s) in run.json's ``data.gaps_s`` (empty if none)."""
    gaps = ((run_info or {}).get("data") or {}).get("gaps_s") or []
    return np.asarray([[float(a), float(b)] for a, b in gaps], float).reshape(-1, 2)


def inside(t: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """Per time: strictly inside one of the holes."""
    t = np.asarray(t, float)
    if not gaps.size:
        return np.zeros(t.shape, bool)
    return ((t[:, None] > gaps[None, :, 0] + EPS_S) & (t[:, None] < gaps[None, :, 1] - EPS_S)).any(axis=1)


def overlaps(t0: np.ndarray, t1: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """Per step ``[t0, t1]``: overlaps the inside of one of the holes."""
    t0, t1 = np.asarray(t0, float), np.asarray(t1, float)
    if not gaps.size:
        return np.zeros(t0.shape, bool)
    return ((t0[:, None] < gaps[None, :, 1] - EPS_S) & (t1[:, None] > gaps[None, :, 0] + EPS_S)).any(axis=1)


def arriving_overlaps(t: np.ndarray, first: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """Per row of a table sorted by driver then tick: the step from the previous row of the same
    driver (``first`` marks each driver's first row, which has none) overlaps a hole."""
    out = np.zeros(t.size, bool)
    if t.size > 1:
        out[1:] = overlaps(t[:-1], t[1:], gaps)
    return out & ~first


def _first_rows(drivers: pl.Series) -> np.ndarray:
    d = drivers.to_numpy()
    first = np.ones(d.size, bool)
    first[1:] = d[1:] != d[:-1]
    return first


def exclude_gaps(df: pl.DataFrame, gaps: np.ndarray,
                 energy: Callable[[np.ndarray, np.ndarray, np.ndarray], EnergySummary]
                 ) -> tuple[pl.DataFrame, dict[str, dict[str, Any]]]:
    """``df`` (sorted by driver then tick) without what straddles a hole, and per driver what
    was left out. The returned table drops the rows inside holes, has the `AFTER_GAP` column,
    null jerk and no red-light crossing on `AFTER_GAP` rows, and no contact whose onset row is
    one. ``energy(t, v, grade)`` integrates one piece (the caller's vehicle and rule).

    Per driver: ``time_s``, ``distance_m``, ``net_kwh`` (null for ``logged``: nothing was
    recorded there; the planners' simulated energy otherwise), ``route_progress_m`` (along the
    route across the holes), ``rows`` dropped, and the ``collision_events`` and
    ``red_violations`` not counted."""
    t = df["t"].to_numpy()
    first = _first_rows(df["driver"])
    arrive = arriving_overlaps(t, first, gaps)
    drop = inside(t, gaps)
    coll = df["collision"].to_numpy().astype(bool)
    onset = coll & (first | ~np.concatenate([[False], coll[:-1]]))
    run_id = np.cumsum(onset) - 1
    dropped_run = np.zeros(int(onset.sum()), bool)
    # a contact is dropped when its onset falls inside a hole or right after one
    dropped_run[run_id[onset & (arrive | drop)]] = True
    coll_drop = coll & dropped_run[np.maximum(run_id, 0)] if onset.any() else np.zeros_like(coll)
    red = df["red_violation"].to_numpy().astype(bool)
    red_drop = red & (arrive | drop)
    excluded = _excluded(df, t, first, drop, onset & coll_drop, red_drop, gaps, energy)
    kept = df.with_columns(
        pl.Series(AFTER_GAP, arrive),
        pl.when(pl.Series(arrive)).then(None).otherwise(pl.col("jerk")).alias("jerk"),
        pl.Series("red_violation", red & ~red_drop),
        pl.Series("collision", coll & ~coll_drop),
        pl.Series("collision_at_fault", df["collision_at_fault"].to_numpy().astype(bool) & ~coll_drop),
    ).filter(~pl.Series(drop))
    # after dropping rows inside a hole, the step arriving at the first row after it straddles it
    t2 = kept["t"].to_numpy()
    kept = kept.with_columns(pl.Series(AFTER_GAP, arriving_overlaps(t2, _first_rows(kept["driver"]), gaps)))
    return kept, excluded


def _excluded(df: pl.DataFrame, t: np.ndarray, first: np.ndarray, drop: np.ndarray,
              coll_onsets: np.ndarray, red_drop: np.ndarray, gaps: np.ndarray,
              energy: Callable[[np.ndarray, np.ndarray, np.ndarray], EnergySummary]) -> dict[str, dict[str, Any]]:
    v, s, g = (df[c].to_numpy() for c in ("v", "s", "grade"))
    drivers = df["driver"].to_numpy()
    starts = np.flatnonzero(first)
    bounds = np.append(starts, t.size)
    out: dict[str, dict[str, Any]] = {}
    for a, b in zip(bounds[:-1], bounds[1:]):
        drv = str(drivers[a])
        tt, vv, ss, gg = t[a:b], v[a:b], s[a:b], g[a:b]
        step = overlaps(tt[:-1], tt[1:], gaps) if b - a > 1 else np.zeros(0, bool)
        dt = np.diff(tt)
        net = None
        if drv != "logged" and step.any():
            pieces = runs_of(step)
            net = float(sum(energy(tt[i:j + 1], vv[i:j + 1], gg[i:j + 1]).net_kwh for i, j in pieces))
        out[drv] = {
            "rows": int(drop[a:b].sum()), "time_s": float(dt[step].sum()),
            "distance_m": float((np.maximum(0.5 * (vv[1:] + vv[:-1]), 0.0) * dt)[step].sum())
            if drv != "logged" else None,
            "route_progress_m": float(np.diff(ss)[step].sum()), "net_kwh": net,
            "collision_events": int(coll_onsets[a:b].sum()), "red_violations": int(red_drop[a:b].sum()),
        }
    return out


def runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """[(i, j), ...]: the maximal runs ``mask[i:j]`` all true (half-open)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def pieces(after_gap: np.ndarray | None, n: int) -> list[slice]:
    """Row slices of one driver's block of ``n`` rows between the holes (a new piece starts at
    each `AFTER_GAP` row); pieces of one row carry no step and are left out."""
    if after_gap is None or not np.any(after_gap):
        return [slice(0, n)]
    cuts = np.concatenate([[0], np.flatnonzero(after_gap), [n]])
    return [slice(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:]) if b - a > 1]


def summed(parts: list[EnergySummary], empty: Callable[[], EnergySummary]) -> EnergySummary:
    """One `EnergySummary` of several pieces: every quantity added, Wh/km recomputed."""
    if len(parts) == 1:
        return parts[0]
    if not parts:
        return empty()
    total = {f.name: float(sum(getattr(p, f.name) for p in parts)) for f in fields(EnergySummary)}
    total["wh_per_km"] = total["net_kwh"] * 1e6 / total["distance_m"] if total["distance_m"] > 0 else float("nan")
    return EnergySummary(**total)


def excluded_lines(data: dict[str, Any] | None) -> list[str]:
    """The report's sentence on what the holes took out of each driver's numbers (empty when
    nothing was)."""
    ex = (data or {}).get("excluded") or {}
    if not ex:
        return []
    parts = []
    for drv, e in ex.items():
        bits = [f"{e['time_s']:.1f} s"]
        if e.get("distance_m") is not None:
            bits.append(f"{e['distance_m']:.0f} m")
        else:
            bits.append(f"{e['route_progress_m']:.0f} m along the route")
        if e.get("net_kwh") is not None:
            bits.append(f"{e['net_kwh'] * 1e3:.0f} Wh")
        n_ev = e.get("collision_events", 0) + e.get("red_violations", 0)
        if n_ev:
            bits.append(f"{e['collision_events']} contacts, {e['red_violations']} red crossings")
        parts.append(f"{drv} {', '.join(bits)}")
    return ["EXCLUDED ACROSS GAPS (every driver, same time; planners meet a stale recorded world "
            "there): " + "; ".join(parts)]
