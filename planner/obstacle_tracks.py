"""Obstacle track history kept by a planner across cycles, for prediction beyond constant velocity.

A `PlanningRequest` carries only snapshots (position, heading, speed). `ObstacleTracker` keeps
each id's recent speeds and estimates its acceleration along its heading by a least-squares
slope over the last `window_s` seconds (at least `min_span_s` of history, else no estimate).
An id whose position jumps further than its speed explains (by over 10 m) is a new object (ids may be reused
across snapshots) and starts a new track.

Prediction (`travel`): an obstacle braking harder than ``brake_threshold_mps2`` is predicted to
keep braking at that rate until it stops; otherwise constant velocity. Accelerations are never
extrapolated: for a lead vehicle, assuming it speeds up would let the ego close in on the
strength of a guess, and a crossing object that slows is predicted to stop where it is, in the
way (the conservative side in both cases).
"""

from __future__ import annotations

from collections import deque
from typing import Sequence

import numpy as np

from planner.types import Obstacle


class ObstacleTracker:
    """Recent (t, v) samples per obstacle id; `update` returns the acceleration estimates."""

    def __init__(self, window_s: float = 0.2, min_span_s: float = 0.1, forget_s: float = 1.0,
                 max_decel_mps2: float = 12.0) -> None:
        self.window_s = window_s
        self.min_span_s = min_span_s
        self.forget_s = forget_s
        self.max_decel_mps2 = max_decel_mps2
        self._hist: dict[str, deque[tuple[float, float]]] = {}
        self._last_xy: dict[str, tuple[float, float, float]] = {}  # id -> (t, x, y) of its last sample
        # Latest time that added a sample: while any track is kept, the latest sample of all
        # (a track is only dropped once every later one is), so time went backwards iff t < it.
        self._t_top = float("-inf")

    def update(self, t: float, obstacles: Sequence[Obstacle]) -> dict[str, float]:
        """Record the snapshot at time ``t`` and return {id: acceleration along heading, m/s^2}
        for the obstacles with enough history (a time going backwards restarts every track)."""
        t = float(t)
        hist, last_xy, top = self._hist, self._last_xy, self._t_top
        if hist and (t < top if top == top else any(t < h[-1][0] for h in hist.values())):
            hist.clear()
            last_xy.clear()
        fresh = not hist
        cut = t - self.window_s - 1e-9
        min_span = self.min_span_s - 1e-9
        out: dict[str, float] = {}
        for o in obstacles:
            oid = o.id
            last = last_xy.get(oid)
            if last is not None and t > last[0]:
                dx, dy = o.x - last[1], o.y - last[2]
                jump = 10.0 + 2.0 * abs(float(o.v)) * (t - last[0])
                # hypot <= |dx| + |dy|: well inside the jump (every ordinary tick) needs no hypot
                if abs(dx) + abs(dy) >= 0.99 * jump and np.hypot(dx, dy) > jump:
                    hist.pop(oid, None)  # the id was reused by another object: a new track
            last_xy[oid] = (t, float(o.x), float(o.y))
            h = hist.get(oid)
            if h is None:
                h = hist[oid] = deque()
            elif h and abs(h[-1][0] - t) < 1e-9:
                h.pop()
            h.append((t, float(o.v)))
            while h and h[0][0] < cut:
                h.popleft()
            if len(h) >= 2 and h[-1][0] - h[0][0] >= min_span:
                out[oid] = max(slope(h), -self.max_decel_mps2)
        if obstacles and (fresh or top == top):
            self._t_top = t  # (NaN once a NaN time is kept: then the tracks are scanned instead)
        forget = t - self.forget_s
        for k in [k for k, h in hist.items() if h[-1][0] < forget]:
            del hist[k]
            last_xy.pop(k, None)
        return out


class ObstacleMemory:
    """Perception dropouts: an obstacle missing from a snapshot is kept for ``hold_s`` after it
    was last seen, moved on along its heading by `travel` from its last speed and acceleration
    estimate (a static one stays where it was). A stalled car that drops out of one snapshot
    must not release the brakes for a cycle; an object that is really gone costs at most
    ``hold_s`` of caution. ``hold_s`` 0 = off (every snapshot taken as complete)."""

    def __init__(self, hold_s: float = 0.5) -> None:
        self.hold_s = hold_s
        self._last: dict[str, tuple[float, Obstacle, float]] = {}  # id -> (t seen, obstacle, accel)

    def fill(self, t: float, obstacles: Sequence[Obstacle], accel: dict[str, float],
             brake_threshold_mps2: float) -> tuple[list[Obstacle], dict[str, float]]:
        """``obstacles`` plus the held ones, and ``accel`` with the held ones' last estimates."""
        t = float(t)
        if any(t < seen for seen, _, _ in self._last.values()):
            self._last.clear()  # time went backwards: a new replay
        for o in obstacles:
            self._last[o.id] = (t, o, accel.get(o.id, 0.0))
        if self.hold_s <= 0.0:
            self._last = {k: v for k, v in self._last.items() if v[0] == t}
            return list(obstacles), accel
        here = {o.id for o in obstacles}
        out, acc = list(obstacles), dict(accel)
        for k, (seen, o, a) in list(self._last.items()):
            if k in here:
                continue
            if t - seen > self.hold_s + 1e-9:
                del self._last[k]
                continue
            dt = np.array([t - seen])
            d = float(travel(o.v, a, dt, brake_threshold_mps2)[0])
            v = float(speed_at(o.v, a, dt, brake_threshold_mps2)[0])
            out.append(Obstacle(o.id, o.kind, o.x + d * np.cos(o.yaw), o.y + d * np.sin(o.yaw), o.yaw, v,
                                o.length, o.width))
            acc[k] = a
        return out, acc


def slope(samples: deque[tuple[float, float]]) -> float:
    """Least-squares slope dv/dt of a few (t, v) samples. Plain float loops: a track holds 2-3
    samples, where numpy's per-call overhead was most of a cycle's tracking time with 20
    obstacles. The sums run in index order, as numpy's for fewer than 8 elements (the same
    float operations, so the same result bit for bit; tests/test_kernels.py compares)."""
    n = len(samples)
    t_sum = v_sum = 0.0
    for t, v in samples:
        t_sum += t
        v_sum += v
    t_mean, v_mean = t_sum / n, v_sum / n
    num = den = 0.0
    for t, v in samples:
        tc = t - t_mean
        num += tc * (v - v_mean)
        den += tc * tc
    return num / max(den, 1e-12)


def slope_reference(samples: deque[tuple[float, float]]) -> float:
    """The numpy version of `slope` (the reference the tests compare it with)."""
    ts = np.array([p[0] for p in samples])
    vs = np.array([p[1] for p in samples])
    tc = ts - ts.mean()
    return float((tc * (vs - vs.mean())).sum() / max((tc * tc).sum(), 1e-12))


def travel(v: float, a: float, t: np.ndarray, brake_threshold_mps2: float) -> np.ndarray:
    """Distance along its heading an obstacle at speed ``v`` covers by times ``t``: braking at
    ``a`` to a stop when ``a <= -brake_threshold_mps2``, else constant speed."""
    t = np.asarray(t, float)
    if a > -brake_threshold_mps2 or v <= 0.0:
        return v * t
    tau = np.minimum(t, v / -a)
    return v * tau + 0.5 * a * tau * tau


def speed_at(v: float, a: float, t: np.ndarray, brake_threshold_mps2: float) -> np.ndarray:
    """The speed that goes with `travel` at times ``t``."""
    t = np.asarray(t, float)
    if a > -brake_threshold_mps2 or v <= 0.0:
        return np.full(t.shape, v)
    return np.maximum(v + a * t, 0.0)
