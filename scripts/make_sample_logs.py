"""Generate the bundled sample drive logs (sample_logs/*.mcap) from the standard drive cycles.

Deterministic: a fixed epoch, seeded layout, rounded JSON values and ZSTD, so a rerun produces
byte-identical files. Usage::

    python scripts/make_sample_logs.py            # writes sample_logs/
    python scripts/make_sample_logs.py --out DIR  # somewhere else (the tests compare bytes)

Each log uses a drive cycle (data/drive_cycles/*.csv, 1 Hz) as the logged ego speed, resampled
to 10 Hz with a monotone cubic (PCHIP: smooth, never overshoots, so the speed stays >= 0 and
standstills stay exactly 0), integrated to distance and placed on the route centerline (l = 0,
yaw = route heading). Everything else is built around the trace so that the logged drive is
plausible: posted speed limits of a road class (85th-percentile rule, see "speed limits"), curve
radii the trace can drive, fixed-time signals that cycle
over the whole log and are red whenever the trace waits at them (and green where it passes), and
traffic it never touches.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from replay.logs.writer import DriveLogWriter  # noqa: E402
from replay.logs.spat_timing import spat_entry, time_to_change  # noqa: E402

EPOCH_NS = 1_704_067_200 * 10**9  # 2024-01-01T00:00:00Z
DT = 0.1  # ego and obstacle snapshots at 10 Hz
EGO_LENGTH, EGO_WIDTH = 4.5, 1.9  # conservative ego footprint (x, y is its centre)
FRONT = EGO_LENGTH / 2
A_LAT_MAX = 2.5  # m/s^2 at max(limit, logged speed) over each curve
YAW_ACC_MAX = 0.45  # rad/s^2 through a curve's clothoid at that speed (no yaw-rate steps)
STOP_LINE_GAP = 3.0  # m between the ego's front at standstill and the stop line
KMH = 1 / 3.6
VEHICLE = "bolt_2020"


# --- the logged trace --------------------------------------------------------------------------

@dataclass
class Trace:
    """Ego speed trace at 10 Hz: time (s), speed (m/s), acceleration (m/s^2), distance (m)."""

    t: np.ndarray
    v: np.ndarray
    a: np.ndarray
    s: np.ndarray

    def stops(self, min_s: float = 1.0) -> list[tuple[int, int]]:
        """Index ranges [i0, i1] of standstills (v == 0) that the trace departs from again."""
        still = self.v <= 1e-9
        out, i, n = [], 0, len(self.v)
        while i < n:
            if still[i]:
                j = i
                while j + 1 < n and still[j + 1]:
                    j += 1
                if j < n - 1 and (self.t[j] - self.t[i]) >= min_s:
                    out.append((i, j))
                i = j + 1
            else:
                i += 1
        return out


def load_trace(name: str) -> Trace:
    data = np.loadtxt(ROOT / "data" / "drive_cycles" / f"{name}.csv", delimiter=",", skiprows=1)
    t1, v1 = data[:, 0], data[:, 1]
    p = PchipInterpolator(t1, v1)
    t = np.round(np.arange(0.0, t1[-1] + 1e-9, DT), 1)
    v = np.clip(p(t), 0.0, None)
    v[np.abs(v) < 1e-9] = 0.0
    a = p.derivative()(t)
    a[v == 0.0] = 0.0
    s = p.antiderivative()(t)
    s = np.maximum.accumulate(s - s[0])
    return Trace(t=t, v=v, a=a, s=s)


# --- route geometry ----------------------------------------------------------------------------

@dataclass
class RouteGeom:
    """Centerline polyline with its analytic heading; Frenet <-> world for l offsets."""

    pts: np.ndarray
    heading: np.ndarray
    curv: np.ndarray  # curvature at each point (1/m)
    s: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.pts, axis=0).T))])

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def pose(self, s: np.ndarray, l: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World x, y, heading at arc length s and lateral offset l (left positive)."""
        s = np.asarray(s, dtype=float)
        x = np.interp(s, self.s, self.pts[:, 0])
        y = np.interp(s, self.s, self.pts[:, 1])
        h = np.interp(s, self.s, self.heading)
        l = np.asarray(l, dtype=float)
        return x - l * np.sin(h), y + l * np.cos(h), h

    def curvature_at(self, s: np.ndarray) -> np.ndarray:
        return np.interp(s, self.s, self.curv)


def clothoid_radius(v: float, theta: float, ds: float, max_transition: float) -> float:
    """Smallest arc radius whose clothoids (curvature rate 1 / (R lc), lc = min(max_transition,
    0.3 R theta)) keep the logged yaw acceleration within YAW_ACC_MAX at speed ``v``: v^2 / (R lc)
    along the curve, and v (ds / (R lc)) / DT at the route's ``ds`` vertices, where the heading
    (interpolated linearly between vertices) changes its rate within one tick."""
    k_rate = min(YAW_ACC_MAX / max(v, 1.0) ** 2, YAW_ACC_MAX * DT / (max(v, 1.0) * ds))
    r = math.sqrt(1.0 / (0.3 * theta * k_rate))
    return r if 0.3 * r * theta <= max_transition else 1.0 / (max_transition * k_rate)


def build_route(length: float, vlim_at, rng: np.random.Generator, *, straight=(150.0, 400.0),
                angle_deg=(25.0, 80.0), r_min: float = 30.0, first_straight: float = 120.0,
                ds: float = 2.0, max_transition: float = 40.0) -> RouteGeom:
    """Straights and curves, heading kept within +-80 deg (x increases along the route, so it
    never crosses itself). A curve is a clothoid in (curvature ramping linearly from 0), a
    circular arc and a clothoid out, so curvature and the logged yaw rate are continuous. The
    arc radius satisfies v^2 / R <= A_LAT_MAX and v^2 / (R lc) <= YAW_ACC_MAX for the speed
    ``vlim_at`` gives over the whole curve."""
    elems: list[tuple[float, float, float]] = [(first_straight, 0.0, 0.0)]  # (length, k0, k1)
    s, heading = first_straight, 0.0
    while s < length:
        theta = math.radians(rng.uniform(*angle_deg))
        sign = -np.sign(heading) if abs(heading) > math.radians(15) else rng.choice([-1.0, 1.0])
        theta = min(theta, math.radians(80) - sign * heading)  # keep |heading| <= 80 deg
        r = r_min
        for _ in range(8):  # the limit over the curve depends on its length: iterate to a fixpoint
            lc = min(max_transition, 0.3 * r * theta)
            total = r * theta + lc  # heading theta = k * (arc + lc); length = arc + 2 lc
            v = float(np.max(vlim_at(np.linspace(s, s + total, 60))))
            r = max(r_min, v * v / A_LAT_MAX * 1.02, clothoid_radius(v, theta, ds, max_transition))
        lc = min(max_transition, 0.3 * r * theta)
        arc = r * theta - lc
        k = sign / r
        elems += [(lc, 0.0, k), (arc, k, k), (lc, k, 0.0)]
        heading += sign * theta
        s += arc + 2 * lc
        straight_len = rng.uniform(*straight)
        elems.append((straight_len, 0.0, 0.0))
        s += straight_len
    # Curvature is piecewise linear in s: heading is its exact integral; positions integrate
    # cos/sin(heading) on a 0.25 m grid (trapezoid), sampled every ds metres.
    bounds = np.concatenate([[0.0], np.cumsum([e[0] for e in elems])])
    fine = np.arange(0.0, bounds[-1], 0.25)
    idx = np.clip(np.searchsorted(bounds, fine, side="right") - 1, 0, len(elems) - 1)
    L = np.array([e[0] for e in elems])
    k0 = np.array([e[1] for e in elems])
    k1 = np.array([e[2] for e in elems])
    h_start = np.concatenate([[0.0], np.cumsum(0.5 * (k0 + k1) * L)])
    u = fine - bounds[idx]
    kappa = k0[idx] + (k1[idx] - k0[idx]) * u / L[idx]
    h = h_start[idx] + k0[idx] * u + 0.5 * (k1[idx] - k0[idx]) * u * u / L[idx]
    step = np.diff(fine)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(h[1:]) + np.cos(h[:-1])) * step)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(h[1:]) + np.sin(h[:-1])) * step)])
    every = int(round(ds / 0.25))
    sel = np.arange(0, len(fine), every)
    pts_a = np.round(np.stack([x[sel], y[sel]], axis=1), 4)  # 0.1 mm: keeps chord curvature clean
    return RouteGeom(pts=pts_a, heading=h[sel], curv=kappa[sel])


# --- speed limits ------------------------------------------------------------------------------
# Posted limits come from a road class, as a road authority sets them: the 85th-percentile rule
# (the limit at or just above the speed that 85 % of the moving time stays under), rounded up to
# the class's posted limit. So the limit is at or above what the recorded driver did except where
# it was speeding (the top 15 % of its moving time on a stretch at most), and not the recorded
# peak. Classes with their posted limits, all multiples of 10 km/h:

ROAD_CLASSES_KMH = {"residential": 30, "urban": 50, "arterial": 70, "rural": 90, "expressway": 100,
                    "motorway": 120, "fast motorway": 130}  # 130: e.g. France, Austria (WLTC is European)
SPEEDING_PERCENTILE = 85.0  # the limit covers this percentile of the moving speed on a stretch
MOVING_MPS = 1.0  # samples below this are standstills or creeping, not "what the driver did"


def road_class(v_kmh: float) -> str:
    """The slowest road class whose posted limit is at or above ``v_kmh`` (the fastest above all)."""
    for name, lim in ROAD_CLASSES_KMH.items():
        if lim >= v_kmh:
            return name
    return "fast motorway"


def limits_from_trace(trace: Trace, bounds: list[float], route_len: float) -> list[dict[str, float]]:
    """Piecewise-constant posted limits over [bounds[i], bounds[i+1]): the road class of each
    stretch from the 85th percentile of the trace's moving speed there (equal neighbours merged).
    Entries carry the class name (``road_class``) beside ``s_m`` and ``limit_mps``."""
    edges = sorted(set([0.0] + [b for b in bounds if 0 < b < route_len]))
    out: list[dict[str, float]] = []
    for i, s0 in enumerate(edges):
        s1 = edges[i + 1] if i + 1 < len(edges) else route_len + 1
        sel = (trace.s >= s0 - 1.0) & (trace.s < s1 + 1.0) & (trace.v >= MOVING_MPS)
        v85 = float(np.percentile(trace.v[sel], SPEEDING_PERCENTILE)) / KMH if sel.any() else 0.0
        cls = road_class(round(v85, 1))
        lim = ROAD_CLASSES_KMH[cls] * KMH
        if out and abs(out[-1]["limit_mps"] - lim) < 1e-9:
            continue
        out.append({"s_m": round(s0, 2), "limit_mps": lim, "road_class": cls})
    return out


def limit_fn(limits: list[dict[str, float]]):
    s_arr = np.array([e["s_m"] for e in limits])
    v_arr = np.array([e["limit_mps"] for e in limits])
    return lambda s: v_arr[np.clip(np.searchsorted(s_arr, np.asarray(s), side="right") - 1, 0, None)]


def curve_speed_fn(trace: Trace, vlim):
    """The speed a curve must be built for: the limit or, where the recorded driver was faster
    (speeding), the driver's speed, so its lateral acceleration stays within A_LAT_MAX too."""
    return lambda s: np.maximum(vlim(s), np.interp(np.asarray(s, float), trace.s, trace.v))


# --- signals -----------------------------------------------------------------------------------
# Fixed-time signals: each repeats green, yellow, red with its own cycle over the whole log, so a
# driver arriving at any time meets red with the signal's red share, not only the logged ego.
# Everything is on the 10 Hz snapshot grid (integer ticks of DT), so phases are exact.

YELLOW_REACTION_S = 1.0  # ITE kinematic change interval Y = t_pr + v / (2 a), v = approach limit
YELLOW_DECEL = 3.05  # m/s^2 (10 ft/s^2)
YELLOW_RANGE_S = (3.0, 8.0)  # Y rounded up to 0.5 s, clipped to this
CYCLE_RANGE_S = (60.0, 90.0)  # drawn cycle length
RED_SHARE_RANGE = (0.38, 0.52)  # drawn red share of the cycle
MAX_RED_SHARE = 0.55  # a red stretched over a long logged wait lengthens the cycle to keep this
MIN_GREEN_S = 15.0
GREEN_LEAD_S = 1.0  # the light turns green this long before the logged ego departs
YELLOW_STOP_DECEL = 3.0  # at the yellow onset before a logged stop, the ego can stop with <= this
PASS_MARGIN_S = 6.0  # the logged ego passes a no-stop signal >= this far inside its green
STATE_NAMES = np.array(["green", "yellow", "red"], dtype=object)


def ticks(seconds: float) -> int:
    return int(round(seconds / DT))


def yellow_ticks(v_approach: float) -> int:
    """ITE yellow change interval for the approach speed limit, rounded up to 0.5 s."""
    y = YELLOW_REACTION_S + v_approach / (2 * YELLOW_DECEL)
    y = min(max(math.ceil(y * 2 - 1e-9) / 2, YELLOW_RANGE_S[0]), YELLOW_RANGE_S[1])
    return ticks(y)


@dataclass
class SignalPlan:
    """A fixed-time signal: green ``green`` ticks, yellow ``yellow``, red for the rest of
    ``cycle``; a green phase starts at tick ``offset`` (mod ``cycle``). ``wait`` is the logged
    standstill (first, last tick) at its line, or None where the logged ego passes on green."""

    id: str
    s_m: float
    cycle: int
    green: int
    yellow: int
    offset: int
    wait: tuple[int, int] | None = None

    @property
    def red(self) -> int:
        return self.cycle - self.green - self.yellow

    def codes(self, k: np.ndarray) -> np.ndarray:
        """State at ticks ``k``: 0 green, 1 yellow, 2 red."""
        ph = np.mod(np.asarray(k) - self.offset, self.cycle)
        return (ph >= self.green).astype(np.int8) + (ph >= self.green + self.yellow)

    def states(self, k: np.ndarray) -> np.ndarray:
        return STATE_NAMES[self.codes(k)]


def crossing_tick(trace: Trace, s_line: float) -> int | None:
    """First tick at which the logged ego's front is past ``s_line`` (None: never)."""
    past = np.nonzero(trace.s + FRONT > s_line)[0]
    return int(past[0]) if len(past) else None


def draw_cycle(rng: np.random.Generator) -> tuple[int, int]:
    """(cycle, red) in ticks, whole seconds."""
    c = round(rng.uniform(*CYCLE_RANGE_S))
    return ticks(c), ticks(round(c * rng.uniform(*RED_SHARE_RANGE)))


def stop_signal(trace: Trace, grp: list[tuple[int, int]], vlim, rng: np.random.Generator) -> SignalPlan:
    """The signal the logged ego waits at over the standstills ``grp``: its whole wait lies in
    one red phase (the red is stretched where the wait is longer than the drawn red), the light
    turns green ``GREEN_LEAD_S`` before the departure, and at the yellow onset the ego could stop
    with <= YELLOW_STOP_DECEL (it did stop, so it must not have been surprised)."""
    i_stop, i_dep = grp[0][0], grp[-1][1]
    line = round(float(trace.s[grp[-1][0]]) + FRONT + STOP_LINE_GAP, 2)
    cycle, red = draw_cycle(rng)
    yellow = yellow_ticks(float(vlim(max(line - 20.0, 0.0))))
    g0 = max(i_stop + (i_dep - i_stop) // 2, i_dep - ticks(GREEN_LEAD_S))
    r0 = min(i_stop, g0 - red)

    def surprised(k: int) -> bool:  # k = yellow onset; before the log: the ego stood still
        if k < 0:
            return False
        d = line - (trace.s[k] + FRONT)
        return trace.v[k] ** 2 > 2 * YELLOW_STOP_DECEL * max(d, 1e-6)

    while surprised(r0 - yellow):
        r0 -= 1
    red = g0 - r0
    cycle = max(cycle, ticks(math.ceil(red * DT / MAX_RED_SHARE)), red + yellow + ticks(MIN_GREEN_S))
    green = cycle - red - yellow
    k_cross = crossing_tick(trace, line)
    assert k_cross is not None and k_cross - g0 <= green - ticks(PASS_MARGIN_S), "departure past green"
    return SignalPlan("", line, cycle, green, yellow, g0 % cycle, wait=(i_stop, i_dep))


def pass_signals(trace: Trace, geom: RouteGeom, vlim, taken: list[float], rng: np.random.Generator, *,
                 spacing: float = 650.0, clearance: float = 250.0, v_max_kmh: float = 70.0,
                 v_pass_min: float = 5.0) -> list[SignalPlan]:
    """Signals on long urban and arterial stretches (limit <= ``v_max_kmh``) that the logged ego passes on
    green: one per ``spacing`` m of stretch, >= ``clearance`` m from other lines, on straight
    road, where the ego passes at >= ``v_pass_min``; the green phase is placed so that the
    ego's front crosses >= PASS_MARGIN_S inside it."""
    bounds = sorted(taken) + [float(trace.s[-1])]
    out: list[SignalPlan] = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        n = int((b - a) // spacing)
        for j in range(1, n + 1):
            target = a + (b - a) * j / (n + 1)
            for delta in sorted(np.arange(-100.0, 100.1, 5.0), key=abs):
                s = round(float(target + delta), 2)
                if min(s - a, b - s) < clearance or any(abs(s - p.s_m) < clearance for p in out):
                    continue
                near = np.linspace(s - 100.0, s + 100.0, 41)
                if np.max(vlim(np.clip(near, 0, None))) > v_max_kmh * KMH + 1e-9:
                    continue
                if np.any(geom.curvature_at(np.linspace(s - 30.0, s + 30.0, 25)) != 0.0):
                    continue
                k_cross = crossing_tick(trace, s)
                if k_cross is None or trace.v[k_cross] < v_pass_min:
                    continue
                cycle, red = draw_cycle(rng)
                yellow = yellow_ticks(float(vlim(s - 20.0)))
                green = cycle - red - yellow
                m = ticks(PASS_MARGIN_S)
                u = int(rng.integers(m, green - m + 1))  # ticks from green onset to the crossing
                out.append(SignalPlan("", s, cycle, green, yellow, (k_cross - u) % cycle))
                break
    return out


def plan_signals(trace: Trace, geom: RouteGeom, vlim, rng: np.random.Generator, *,
                 merge_m: float = 15.0, extra: bool = True) -> list[SignalPlan]:
    """A signal at every standstill (standstills closer than ``merge_m`` share one: the trace
    creeps up to the line) and, with ``extra``, signals the logged ego passes on green; ids
    ``sig-01``... in route order."""
    groups: list[list[tuple[int, int]]] = []
    for i0, i1 in trace.stops():
        if groups and trace.s[i0] - trace.s[groups[-1][-1][1]] < merge_m:
            groups[-1].append((i0, i1))
        else:
            groups.append([(i0, i1)])
    plans = [stop_signal(trace, grp, vlim, rng) for grp in groups]
    if extra:
        plans += pass_signals(trace, geom, vlim, [p.s_m for p in plans], rng)
    plans.sort(key=lambda p: p.s_m)
    for n, p in enumerate(plans, 1):
        p.id = f"sig-{n:02d}"
    return plans


def signal_snapshots(plans: list[SignalPlan], n: int) -> list[tuple[int, list[dict]]]:
    """Snapshots (tick, all signals) at tick 0 and at every tick where any signal changes, each
    signal with its SPaT timing (`replay.logs.spat_timing`: seconds to its next change, from the
    fixed-time cycle, also past the log's end)."""
    k = np.arange(n + max(p.cycle for p in plans) + 1)  # one more cycle: every next change is known
    codes = np.stack([p.codes(k) for p in plans])
    left = time_to_change(codes, DT)
    codes = codes[:, :n]
    change = np.concatenate([[True], np.any(codes[:, 1:] != codes[:, :-1], axis=0)])
    return [(int(i), [spat_entry({"id": p.id, "s_m": p.s_m, "state": str(STATE_NAMES[codes[j, i]])}, left[j, i])
                      for j, p in enumerate(plans)]) for i in np.nonzero(change)[0]]


# --- obstacles ---------------------------------------------------------------------------------

@dataclass
class Track:
    """One obstacle over snapshot indices k0..k0+len-1 (positions from s, l along the route)."""

    id: str
    kind: str
    length: float
    width: float
    k0: int
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray


def make_track(geom: RouteGeom, oid: str, kind: str, length: float, width: float, k0: int,
               s: np.ndarray, l: np.ndarray, *, static: bool = False) -> Track:
    """World track from (s, l) samples at DT; speed and yaw from the motion itself, so they are
    consistent with the positions (heading of the route where the object stands still)."""
    x, y, h = geom.pose(s, l)
    if static or len(s) < 2:
        v = np.zeros_like(x)
        yaw = h
    else:
        vx, vy = np.gradient(x, DT), np.gradient(y, DT)
        v = np.hypot(vx, vy)
        yaw = np.where(v > 0.05, np.arctan2(vy, vx), h)
    return Track(oid, kind, length, width, k0, x, y, yaw, v)


def lead_tracks(trace: Trace, geom: RouteGeom, signals: list[SignalPlan], *, tau: float = 2.5,
                t_range=(0.0, 700.0), min_gap: float = 12.0, appear_gap: float = 25.0,
                min_len_s: float = 15.0) -> list[Track]:
    """A lead vehicle: the ego's own trace ``tau`` s ahead, present only where the bumper gap stays
    >= ``min_gap`` (and is >= ``appear_gap`` where it appears: a replayed ego that pulls away
    faster than the logged one from a stop should not find it popping up on top of it) and it is
    never near a line that is not green, in runs of at least ``min_len_s``."""
    shift = int(round(tau / DT))
    n = len(trace.t)
    k = np.arange(n - shift)
    s_lead = trace.s[k + shift]
    gap = s_lead - trace.s[k] - 4.5
    ok = (gap >= min_gap) & (trace.t[k] >= t_range[0]) & (trace.t[k] <= t_range[1])
    front = s_lead + 2.25
    for p in signals:
        # Never present while its front is within 30 m of a line that is not green (so it never
        # crosses a line on yellow or red, nor approaches one without stopping).
        near = (front > p.s_m - 30.0) & (front < p.s_m + 30.0)
        ok &= ~((p.codes(k) != 0) & near)
    runs, i = [], 0
    while i < len(ok):
        if ok[i]:
            j = i
            while j + 1 < len(ok) and ok[j + 1]:
                j += 1
            i0, i1 = i + 5, j - 5  # a margin inside the run
            while i0 < i1 and gap[i0] < appear_gap:
                i0 += 1
            if (i1 - i0) * DT >= min_len_s:
                runs.append((i0, i1))
            i = j + 1
        else:
            i += 1
    tracks = []
    for m, (i0, i1) in enumerate(runs, 1):
        idx = np.arange(i0, i1 + 1)
        tr = make_track(geom, f"lead-{m}", "vehicle", 4.5, 1.8, i0, trace.s[idx + shift], np.zeros(len(idx)))
        tr.v = trace.v[idx + shift].copy()  # exact speed along the centerline
        f = trace.s[idx + shift] + 2.25
        for p in signals:  # it crosses stop lines on green only
            c = np.nonzero((f[:-1] <= p.s_m) & (f[1:] > p.s_m))[0] + 1
            assert not p.codes(idx[c]).any(), f"{tr.id} crosses {p.s_m} off green"
        tracks.append(tr)
    return tracks


def parked_cars(trace: Trace, geom: RouteGeom, signals: list[SignalPlan], rng: np.random.Generator,
                *, n_groups: int, lane_width: float, v_max: float = 13.9) -> list[Track]:
    """Parked cars partly in the lane at its right edge: left edge at l = -1.3 m, so the ego at
    l = 0 (half width 0.95 m) clears them by 0.35 m. Only on straights where the logged speed is
    moderate, away from stop lines."""
    car_w, car_l = 1.8, 4.6
    left_edge = -1.3
    l_c = left_edge - car_w / 2
    assert -EGO_WIDTH / 2 - left_edge >= 0.3 and left_edge > -lane_width / 2
    ks = geom.curvature_at
    stop_lines = np.array([p.s_m for p in signals] or [-1e9])
    placed: list[float] = []
    cands = np.arange(200.0, min(geom.length, trace.s[-1]) - 100.0, 10.0)
    rng.shuffle(cands)
    tracks: list[Track] = []
    for s0 in cands:
        if len(placed) >= n_groups:
            break
        span = np.linspace(s0 - 40, s0 + 60, 60)
        if np.any(ks(span) != 0.0):
            continue
        near = (trace.s > s0 - 40) & (trace.s < s0 + 60)
        if not near.any() or trace.v[near].max() > v_max or trace.v[near].max() < 4.0:
            continue
        if np.min(np.abs(stop_lines - s0)) < 60.0:
            continue
        if placed and min(abs(p - s0) for p in placed) < 200.0:
            continue
        placed.append(float(s0))
    for g, s0 in enumerate(sorted(placed), 1):
        count = 1 + int(rng.integers(0, 2))
        for c in range(count):
            sc = s0 + c * (car_l + 2.0)
            tracks.append(make_track(geom, f"parked-{g}-{c + 1}", "static", car_l,
                                     car_w, 0, np.full(len(trace.t), sc), np.full(len(trace.t), l_c),
                                     static=True))
    return tracks


def highway_traffic(trace: Trace, geom: RouteGeom, lane_width: float) -> list[Track]:
    """A slow truck in the ego lane that moves to the left lane before the ego reaches it, and
    faster cars passing in the left lane (kept clear of the truck)."""
    n = len(trace.t)
    tracks: list[Track] = []
    # Truck: from t=60 s, 90 m ahead (bumper to bumper), 19 m/s; lane change to the left lane when
    # the gap falls to 60 m, over 6 s; gone once 80 m behind the ego or after 300 s.
    k0 = int(60 / DT)
    v_t, L_t, W_t = 19.0, 12.0, 2.5
    s_t = trace.s[k0] + FRONT + 90.0 + L_t / 2 + v_t * DT * np.arange(n - k0)
    gap = s_t - L_t / 2 - (trace.s[k0:] + FRONT)
    ks = np.nonzero(gap <= 60.0)[0]
    kc = int(ks[0]) if len(ks) else n - k0
    l_t = np.zeros(n - k0)
    dur = int(6.0 / DT)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(dur) / (dur - 1))
    l_t[kc:kc + dur] = lane_width * ramp[: max(0, min(dur, n - k0 - kc))]
    l_t[kc + dur:] = lane_width
    behind = np.nonzero((s_t + L_t / 2) < trace.s[k0:] - FRONT - 80.0)[0]
    k_end = min(int(behind[0]) if len(behind) else n - k0, int(300 / DT))
    truck = make_track(geom, "truck-1", "vehicle", L_t, W_t, k0, s_t[:k_end], l_t[:k_end])
    tracks.append(truck)
    truck_left = {k0 + i: s_t[i] for i in range(k_end) if l_t[i] > 0.5}
    # Faster cars in the left lane: every 45 s, 29-31 m/s, from 60 m behind to 250 m ahead.
    m = 0
    for t_start in np.arange(20.0, trace.t[-1] - 40.0, 45.0):
        k1 = int(round(t_start / DT))
        v_c = 29.0 + (m % 3)
        s_c = trace.s[k1] - 60.0 + v_c * DT * np.arange(n - k1)
        ahead = np.nonzero(s_c > trace.s[k1:] + 250.0)[0]
        k_len = int(ahead[0]) if len(ahead) else n - k1
        clash = any(abs(s_c[i] - truck_left[k1 + i]) < 30.0 for i in range(k_len) if (k1 + i) in truck_left)
        if clash or k_len < 20:
            continue
        m += 1
        tracks.append(make_track(geom, f"car-{m}", "vehicle", 4.7, 1.9, k1, s_c[:k_len],
                                 np.full(k_len, lane_width)))
    return tracks


# --- writing -----------------------------------------------------------------------------------

def r(x: float, nd: int) -> float:
    v = round(float(x), nd)
    return 0.0 if v == 0 else v  # no "-0.0" in the JSON


def write_log(path: Path, *, description: str, trace: Trace, geom: RouteGeom,
              limits: list[dict], lane_width: float, lanes_left: int, lanes_right: int,
              grade: list[dict] | None, signals: list[SignalPlan], tracks: list[Track]) -> None:
    x, y, h = geom.pose(trace.s)
    sig_snaps = dict(signal_snapshots(signals, len(trace.t))) if signals else {}
    by_k: dict[int, list[tuple[Track, int]]] = {}
    for tr in tracks:
        for i in range(len(tr.x)):
            by_k.setdefault(tr.k0 + i, []).append((tr, i))
    with DriveLogWriter(path, description=description, vehicle=VEHICLE, start_ns=EPOCH_NS) as w:
        w.write_route([[float(p[0]), float(p[1])] for p in geom.pts], speed_limits=limits,
                      lane_width_m=lane_width, lanes_left=lanes_left, lanes_right=lanes_right,
                      grade=grade)
        for k in range(len(trace.t)):
            t_ns = EPOCH_NS + k * 100_000_000
            if k in sig_snaps:
                w.write_signals(None, sig_snaps[k], t_ns=t_ns)
            w.write_ego(None, r(x[k], 3), r(y[k], 3), r(h[k], 5), r(trace.v[k], 4), r(trace.a[k], 4), t_ns=t_ns)
            objs = [{"id": tr.id, "kind": tr.kind, "x": r(tr.x[i], 3), "y": r(tr.y[i], 3),
                     "yaw": r(tr.yaw[i], 5), "v": r(tr.v[i], 3), "length": tr.length, "width": tr.width}
                    for tr, i in by_k.get(k, [])]
            w.write_obstacles(None, objs, t_ns=t_ns)


def stop_bounds(trace: Trace) -> list[float]:
    """Speed-limit segment boundaries at the standstills (one limit per micro-trip)."""
    return [float(trace.s[i0]) for i0, _ in trace.stops()]


def make_urban(out: Path) -> None:
    rng = np.random.default_rng(20240101)
    trace = load_trace("udds")
    length = float(trace.s[-1]) + 300.0
    limits = limits_from_trace(trace, stop_bounds(trace), length)
    geom = build_route(length, curve_speed_fn(trace, limit_fn(limits)), rng, straight=(120.0, 350.0),
                       angle_deg=(30.0, 80.0))
    signals = plan_signals(trace, geom, limit_fn(limits), np.random.default_rng(20240201))
    tracks = parked_cars(trace, geom, signals, rng, n_groups=8, lane_width=3.5)
    tracks += lead_tracks(trace, geom, signals)
    write_log(out / "urban_udds.mcap", description="UDDS city drive: curves, fixed-time signals "
              "(red at every logged stop, more passed on green), parked cars narrowing the lane, "
              "a lead vehicle for part of the drive",
              trace=trace, geom=geom, limits=limits, lane_width=3.5, lanes_left=0, lanes_right=0,
              grade=None, signals=signals, tracks=tracks)


def make_highway(out: Path) -> None:
    rng = np.random.default_rng(20240102)
    trace = load_trace("hwfet")
    length = float(trace.s[-1]) + 400.0
    limits = limits_from_trace(trace, [], length)  # one road (an expressway) end to end
    geom = build_route(length, curve_speed_fn(trace, limit_fn(limits)), rng, straight=(600.0, 1500.0),
                       angle_deg=(8.0, 25.0), r_min=400.0)
    lane = 3.7
    tracks = highway_traffic(trace, geom, lane)
    write_log(out / "highway_hwfet.mcap", description="HWFET highway drive on two lanes: a slow truck "
              "ahead in the ego lane, faster cars in the left lane",
              trace=trace, geom=geom, limits=limits, lane_width=lane, lanes_left=1, lanes_right=0,
              grade=None, signals=[], tracks=tracks)


def make_aggressive(out: Path) -> None:
    rng = np.random.default_rng(20240103)
    trace = load_trace("us06")
    length = float(trace.s[-1]) + 300.0
    limits = limits_from_trace(trace, stop_bounds(trace), length)
    geom = build_route(length, curve_speed_fn(trace, limit_fn(limits)), rng, straight=(200.0, 600.0),
                       angle_deg=(15.0, 60.0))
    write_log(out / "aggressive_us06.mcap", description="US06 aggressive drive: hard accelerations "
              "and stops at fixed-time signals", trace=trace, geom=geom, limits=limits, lane_width=3.5,
              lanes_left=0, lanes_right=0, grade=None, tracks=[],
              signals=plan_signals(trace, geom, limit_fn(limits), np.random.default_rng(20240203)))


def grade_profile(length: float) -> list[dict[str, float]]:
    """Climbs and descents of 4-8 % with 80 m transitions between flat stretches."""
    pattern = [0.0, 0.05, 0.0, -0.06, 0.0, 0.08, 0.03, -0.04, -0.07, 0.0, 0.06, 0.0, -0.05, 0.04, -0.08, 0.0]
    hold, ramp = 700.0, 80.0
    out = [{"s_m": 0.0, "grade": 0.0}]
    s, i = 200.0, 0
    while s + ramp < length:
        g = pattern[i % len(pattern)]
        out.append({"s_m": round(s, 1), "grade": out[-1]["grade"]})
        out.append({"s_m": round(s + ramp, 1), "grade": g})
        s += ramp + hold
        i += 1
    # drop duplicates of s (keep strictly increasing) and redundant points
    clean: list[dict[str, float]] = []
    for e in out:
        if clean and e["s_m"] <= clean[-1]["s_m"]:
            continue
        clean.append(e)
    return clean


def make_hilly(out: Path) -> None:
    rng = np.random.default_rng(20240104)
    trace = load_trace("wltc_class3b")
    length = float(trace.s[-1]) + 300.0
    limits = limits_from_trace(trace, stop_bounds(trace), length)
    geom = build_route(length, curve_speed_fn(trace, limit_fn(limits)), rng, straight=(250.0, 700.0),
                       angle_deg=(15.0, 60.0))
    write_log(out / "hilly_wltc.mcap", description="WLTC class 3b on a hilly route (grades of 4-8 %), "
              "fixed-time signals (red at the stops)", trace=trace, geom=geom, limits=limits, lane_width=3.5,
              lanes_left=0, lanes_right=0, grade=grade_profile(geom.length),
              signals=plan_signals(trace, geom, limit_fn(limits), np.random.default_rng(20240204)),
              tracks=[])


MAKERS = {"urban_udds": make_urban, "highway_hwfet": make_highway,
          "aggressive_us06": make_aggressive, "hilly_wltc": make_hilly}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "sample_logs", help="output folder")
    ap.add_argument("names", nargs="*", help=f"logs to make: {', '.join(MAKERS)} (default all)")
    args = ap.parse_args(argv)
    unknown = [n for n in args.names if n not in MAKERS]
    if unknown:
        ap.error(f"unknown log name(s): {', '.join(unknown)}")
    for name in args.names or list(MAKERS):
        MAKERS[name](args.out)
        print(f"wrote {args.out / (name + '.mcap')}")


if __name__ == "__main__":
    main()
