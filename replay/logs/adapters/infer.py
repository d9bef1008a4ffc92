"""Inferring what a third-party log lacks: the route (from the logged ego path), speed limits
(from the logged speeds) and stops (from the logged standstills).

Plain numpy in, plain data out (route records in the format-v1 /route shape, stop lists), so
the rules can be tested on hand-made paths. The rules are described in docs/third_party_logs.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STANDSTILL_MPS = 0.3  # below this the logged ego counts as standing
MIN_STOP_S = 3.0  # a standstill this long (or longer) is a stop the driver was made to make
# Stop line distance ahead of the logged ego position where it stood: the logged pose is the
# vehicle centre or the rear axle (ROS base_link); 4 m puts the line just ahead of the front
# bumper of a 4.5 m car in either case (front at 2.25 m from the centre, about 3.6 m from the
# rear axle).
STOP_LINE_AHEAD_M = 4.0
ROUTE_SPACING_M = 1.0
SMOOTH_WINDOW_M = 5.0  # moving-average window along the path (removes pose noise, keeps curves)
GATE_M = 0.5  # consecutive path points closer than this are merged (standstill jitter)
EXTEND_AHEAD_M = 200.0  # straight continuation past the last logged pose (planning horizon)
EXTEND_BEHIND_M = 10.0  # straight lead-in before the first logged pose
LIMIT_SEGMENT_M = 500.0
LIMIT_PERCENTILE = 95.0
LIMIT_STEP_KMH = 10.0
LIMIT_MIN_KMH = 30.0


@dataclass(frozen=True)
class InferredStop:
    """A standstill of the logged ego long enough to be a stop.

    ``t_stop``/``t_depart`` are the first and last standing sample times (``t_depart`` is None when
    the ego still stands at the end of the log); ``s_m`` is the stop line (route arc length).
    """

    t_stop: float
    t_depart: float | None
    s_ego_m: float
    s_m: float

    @property
    def duration_s(self) -> float | None:
        """Standing time, s (None if the log ends standing)."""
        return None if self.t_depart is None else self.t_depart - self.t_stop


def _gated_path(x: np.ndarray, y: np.ndarray, gate_m: float) -> np.ndarray:
    """Keep a pose only once it is at least ``gate_m`` from the last kept one (drops jitter)."""
    kept = [0]
    lx, ly = x[0], y[0]
    for i in range(1, len(x)):  # sequential by nature; a few thousand moving samples at most
        if math.hypot(x[i] - lx, y[i] - ly) >= gate_m:
            kept.append(i)
            lx, ly = x[i], y[i]
    return np.column_stack([x[kept], y[kept]])


def _resample(pts: np.ndarray, spacing: float) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    n = max(int(math.ceil(s[-1] / spacing)), 1)
    si = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(si, s, pts[:, 0]), np.interp(si, s, pts[:, 1])])


def _smooth(pts: np.ndarray, window_pts: int) -> np.ndarray:
    """Centered moving average with shrinking windows at the ends (the end points stay put)."""
    n = len(pts)
    half = window_pts // 2
    if half < 1 or n < 3:
        return pts
    c = np.vstack([np.zeros((1, 2)), np.cumsum(pts, axis=0)])
    i = np.arange(n)
    h = np.minimum(np.minimum(i, n - 1 - i), half)  # symmetric windows keep the ends fixed
    return (c[i + h + 1] - c[i - h]) / (2 * h + 1)[:, None]


def route_centerline_from_path(x: np.ndarray, y: np.ndarray, yaw0: float = 0.0,
                               spacing_m: float = ROUTE_SPACING_M) -> np.ndarray:
    """Centerline (N, 2) from the logged ego positions: jitter-gated, resampled, smoothed,
    extended straight by ``EXTEND_BEHIND_M`` before and ``EXTEND_AHEAD_M`` past the ends.

    Standstill segments collapse to one point (gating), so jitter while standing adds no
    wiggles. A path shorter than 2 m becomes a straight line along ``yaw0`` from the first pose.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    pts = _gated_path(x, y, GATE_M)
    if len(pts) < 5:  # fewer than 5 points 0.5 m apart: the ego moved less than ~2 m
        d = np.array([math.cos(yaw0), math.sin(yaw0)])
        p0 = np.array([x[0], y[0]])
        n = int(EXTEND_AHEAD_M / spacing_m)
        return p0 + np.outer(np.arange(-int(EXTEND_BEHIND_M / spacing_m), n + 1) * spacing_m, d)
    pts = _resample(pts, spacing_m)
    pts = _smooth(pts, int(round(SMOOTH_WINDOW_M / spacing_m)) | 1)
    pts = _resample(pts, spacing_m)

    def ext(p_end: np.ndarray, p_prev: np.ndarray, length: float) -> np.ndarray:
        d = p_end - p_prev
        d = d / max(np.hypot(*d), 1e-9)
        steps = np.arange(1, int(length / spacing_m) + 1) * spacing_m
        return p_end + np.outer(steps, d)

    k = min(len(pts) - 1, 3)  # direction over the last few metres
    ahead = ext(pts[-1], pts[-1 - k], EXTEND_AHEAD_M)
    behind = ext(pts[0], pts[k], EXTEND_BEHIND_M)[::-1]
    return np.vstack([behind, pts, ahead])


def project_to_polyline(centerline: np.ndarray, x: np.ndarray, y: np.ndarray,
                        window_m: float = 30.0) -> np.ndarray:
    """Arc length of the projections of points that move forward along a polyline.

    Each point is projected onto the segments within ``window_m`` of the previous point's arc
    length (so a route that comes back near itself is not confused), vectorised per chunk.
    """
    pts = np.asarray(centerline, dtype=float)
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    s_nodes = np.concatenate([[0.0], np.cumsum(seg_len)])
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    out = np.empty(len(x))
    s_prev = None
    for i in range(len(x)):
        if s_prev is None:
            cand = np.arange(len(seg))
        else:
            lo = np.searchsorted(s_nodes, s_prev - window_m, side="right") - 1
            hi = np.searchsorted(s_nodes, s_prev + window_m, side="left")
            cand = np.arange(max(lo, 0), min(hi + 1, len(seg)))
        a = pts[cand]
        d = seg[cand]
        L2 = np.maximum(seg_len[cand] ** 2, 1e-12)
        u = np.clip(((x[i] - a[:, 0]) * d[:, 0] + (y[i] - a[:, 1]) * d[:, 1]) / L2, 0.0, 1.0)
        px = a[:, 0] + u * d[:, 0]
        py = a[:, 1] + u * d[:, 1]
        j = int(np.argmin((px - x[i]) ** 2 + (py - y[i]) ** 2))
        out[i] = s_nodes[cand[j]] + u[j] * seg_len[cand[j]]
        s_prev = out[i]
    return out


def project_track(centerline: np.ndarray, x: np.ndarray, y: np.ndarray,
                  step_m: float = 0.25, refine_segments: int = 8) -> np.ndarray:
    """:func:`project_to_polyline` for a dense track (every sample projected exactly).

    The samples that moved at least ``step_m`` since the last such one are projected with the
    windowed search; their arc lengths, interpolated in sample index, are only a guess for the
    others, which are then projected exactly onto the ``refine_segments`` segments around the
    guess (vectorised). Standing samples thus get their own arc length, not an interpolation.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(x) == 0:
        return np.zeros(0)
    keep = [0]
    for i in range(1, len(x)):
        if math.hypot(x[i] - x[keep[-1]], y[i] - y[keep[-1]]) >= step_m:
            keep.append(i)
    if keep[-1] != len(x) - 1:
        keep.append(len(x) - 1)
    s_keep = project_to_polyline(centerline, x[keep], y[keep])
    guess = np.interp(np.arange(len(x)), np.asarray(keep), s_keep)
    pts = np.asarray(centerline, dtype=float)
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    s_nodes = np.concatenate([[0.0], np.cumsum(seg_len)])
    first = np.searchsorted(s_nodes, guess, side="right") - 1 - refine_segments // 2
    first = np.clip(first, 0, max(len(seg) - refine_segments, 0))
    cand = np.minimum(first[:, None] + np.arange(refine_segments)[None, :], len(seg) - 1)
    a = pts[cand]
    d = seg[cand]
    L2 = np.maximum(seg_len[cand] ** 2, 1e-12)
    u = np.clip(((x[:, None] - a[..., 0]) * d[..., 0] + (y[:, None] - a[..., 1]) * d[..., 1]) / L2, 0, 1)
    dist2 = (a[..., 0] + u * d[..., 0] - x[:, None]) ** 2 + (a[..., 1] + u * d[..., 1] - y[:, None]) ** 2
    j = np.argmin(dist2, axis=1)
    rows = np.arange(len(x))
    return s_nodes[cand[rows, j]] + u[rows, j] * seg_len[cand[rows, j]]


def infer_speed_limits(s_ego: np.ndarray, v: np.ndarray, route_length_m: float,
                       segment_m: float = LIMIT_SEGMENT_M) -> list[dict[str, float]]:
    """Speed limits (format-v1 ``speed_limits`` entries) from the logged speeds.

    Rule: per ``segment_m`` of route, the 95th percentile of the moving (v >= 0.3 m/s) logged
    speeds, rounded up to the next multiple of 10 km/h, at least 30 km/h. A segment without
    moving samples takes its predecessor's limit (the first one 30 km/h); adjacent equal limits
    are merged. The limit of the last driven segment continues to the route end.
    """
    s_ego = np.asarray(s_ego, dtype=float)
    v = np.asarray(v, dtype=float)
    moving = np.isfinite(v) & (v >= STANDSTILL_MPS)
    n_seg = max(int(math.ceil(max(float(np.max(s_ego, initial=0.0)), 1.0) / segment_m)), 1)
    limits: list[dict[str, float]] = []
    prev = LIMIT_MIN_KMH
    for k in range(n_seg):
        sel = moving & (s_ego >= k * segment_m) & (s_ego < (k + 1) * segment_m)
        if k == n_seg - 1:
            sel |= moving & (s_ego >= (k + 1) * segment_m)
        if sel.any():
            p = float(np.percentile(v[sel], LIMIT_PERCENTILE)) * 3.6
            kmh = max(LIMIT_MIN_KMH, math.ceil(p / LIMIT_STEP_KMH - 1e-9) * LIMIT_STEP_KMH)
        else:
            kmh = prev
        if not limits or kmh != prev:
            limits.append({"s_m": float(k * segment_m), "limit_mps": kmh / 3.6})
        prev = kmh
    limits = [e for e in limits if e["s_m"] < route_length_m] or limits[:1]
    limits[0]["s_m"] = 0.0
    return limits


def standstills(t: np.ndarray, v: np.ndarray, min_s: float = MIN_STOP_S,
                v_stop: float = STANDSTILL_MPS) -> list[tuple[int, int]]:
    """Index ranges [i, j] (inclusive) of runs with ``v < v_stop`` lasting at least ``min_s``.

    A run's duration is ``t[j] - t[i]``; a run that reaches the last sample counts if it lasts
    ``min_s`` up to the end of the log.
    """
    t = np.asarray(t, dtype=float)
    still = np.asarray(v, dtype=float) < v_stop
    if not still.any():
        return []
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return [(int(i), int(j)) for i, j in zip(starts, ends) if t[j] - t[i] >= min_s - 1e-9]


def infer_stops(t: np.ndarray, v: np.ndarray, s_ego: np.ndarray,
                min_s: float = MIN_STOP_S, ahead_m: float = STOP_LINE_AHEAD_M) -> list[InferredStop]:
    """Stops from the logged standstills: a stop line ``ahead_m`` past where the ego stood.

    The departure time is the last standing sample; a standstill that lasts to the end of the log
    has no departure. The ego's arc length while standing is the median over the run (robust to
    jitter).
    """
    t = np.asarray(t, dtype=float)
    s_ego = np.asarray(s_ego, dtype=float)
    stops = []
    for i, j in standstills(t, v, min_s):
        s_stand = float(np.median(s_ego[i:j + 1]))
        depart = None if j == len(t) - 1 else float(t[j])
        stops.append(InferredStop(t_stop=float(t[i]), t_depart=depart, s_ego_m=s_stand,
                                  s_m=s_stand + ahead_m))
    return stops


def stop_signal_snapshots(stops: list[InferredStop], t0: float
                          ) -> list[tuple[float, list[dict[str, object]]]]:
    """Signal snapshots (time, [{id, s_m, state}]) for inferred stops.

    Each stop line is red from the log start ``t0`` until the logged departure, then green: a
    planner that reaches the line before the recorded driver left it must stop there, one that
    arrives later finds it green. (A planner cannot reach line k before it passed line k-1, which
    is red until the departure from k-1, so in effect line k is red from the previous departure.)
    A stop without departure stays red. A snapshot is emitted at ``t0`` and at every departure.
    """
    if not stops:
        return []
    ids = [f"inferred_stop_{k + 1}" for k in range(len(stops))]
    times = [t0] + [st.t_depart for st in stops if st.t_depart is not None]
    snaps = []
    for tk in times:
        states = []
        for sid, st in zip(ids, stops):
            green = st.t_depart is not None and tk >= st.t_depart
            states.append({"id": sid, "s_m": float(st.s_m), "state": "green" if green else "red"})
        snaps.append((float(tk), states))
    return snaps
