"""Energy against trip time: non-dominated points and time matching, plain data in and out.

A cruise-speed sweep gives each planner a set of points (trip time, energy). Lower is better on
both axes, so a planner's trade-off curve is its non-dominated points (no other point of the same
planner is at most as long AND at most as costly), sorted by trip time; along it energy falls as
trip time grows. "EHMPP's energy at the baseline's trip time" is read off that curve by
piecewise-linear interpolation between the two points that bracket the time. Outside the curve's
time range there is no answer: the result is None with the reason, never an extrapolation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence


@dataclass(frozen=True)
class Matched:
    """An interpolated value, or None with ``reason`` (outside the curve, no curve)."""

    value: float | None
    reason: str | None = None


def non_dominated(times: Sequence[float], energies: Sequence[float]) -> list[int]:
    """Indices of the non-dominated points (minimising both), sorted by time then energy.

    A point is dominated when another is no worse on both axes and better on one; exact
    duplicates keep the first. Non-finite points are dropped."""
    pts = [(float(t), float(e), i) for i, (t, e) in enumerate(zip(times, energies))
           if math.isfinite(float(t)) and math.isfinite(float(e))]
    pts.sort()
    out: list[int] = []
    best_e = math.inf
    for t, e, i in pts:
        if e < best_e:  # sorted by time: only a strictly lower energy survives an earlier point
            out.append(i)
            best_e = e
    return out


def curve(times: Sequence[float], energies: Sequence[float]) -> tuple[list[float], list[float]]:
    """The non-dominated points as (times increasing, energies decreasing)."""
    idx = non_dominated(times, energies)
    return [float(times[i]) for i in idx], [float(energies[i]) for i in idx]


def interpolate(times: Sequence[float], energies: Sequence[float], t: float) -> Matched:
    """Energy at trip time ``t`` along the non-dominated curve of the points, piecewise linear.

    None with a reason when there is no point, when ``t`` is outside [first, last] time of the
    curve, or when ``t`` is not finite. Monotone: between two curve points the result lies
    between their energies."""
    if not math.isfinite(float(t)):
        return Matched(None, "the trip time to match is not a number")
    ts, es = curve(times, energies)
    if not ts:
        return Matched(None, "no completed run on this curve")
    t = float(t)
    if t < ts[0] or t > ts[-1]:
        return Matched(None, f"trip time {t:.1f} s is outside the curve's range "
                             f"{ts[0]:.1f}-{ts[-1]:.1f} s (not extrapolated)")
    for k in range(len(ts) - 1):
        t0, t1 = ts[k], ts[k + 1]
        if t0 <= t <= t1:
            w = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
            return Matched(es[k] + w * (es[k + 1] - es[k]))
    return Matched(es[-1])  # t == ts[0] == ts[-1]: a one-point curve


def saving_pct(value: float | None, reference: float | None) -> float | None:
    """(value - reference) / |reference| in percent (negative = less than the reference)."""
    if value is None or reference is None or not reference:
        return None
    return (float(value) - float(reference)) / abs(float(reference)) * 100.0
