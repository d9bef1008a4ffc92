"""Stress scenarios: small synthetic format-v1 logs that test a planner's safety, not its energy.

`make_scenario(kind, out, seed, overrides)` writes one log: a straight road (the ego lane,
3.5 m, centred on the route, and by default one free lane to its left), a posted limit of
72 km/h, 10 Hz ego and obstacle snapshots, and one stress situation whose parameters are drawn
from ``seed`` within the ranges of `RANGES` and the choices of `CHOICES`
(docs/stress_scenarios.md lists them). ``overrides`` set parameters to given values, also
outside the documented ranges (``ehmpp make-logs --param NAME=VALUE``), and may set the road's
`ROAD` parameters (free lane side, snapshot rate, posted limit) for any kind. The logged ego is a simple
careful driver (IDM car following in its lane toward the limit, anticipating objects predicted
to enter it);
it is there to give the replay its start state and a reference, not to be scored.

Kinds:

* ``hard-brake``: a lead in the ego lane, driving like the ego, brakes hard to a stop and stays there.
* ``cut-in``: a slower car in the left lane changes into the ego lane close ahead, then may brake.
* ``pedestrian``: a pedestrian steps out from the right kerb ahead and crosses, or stops in the
  ego lane for a while before going on.
* ``stalled``: a stopped car in the ego lane, perceived only from a distance ahead.
* ``parked``: cars parked at the right edge intruding into the ego lane.
* ``cyclist``: a slow cyclist near the right edge of the ego lane.

Wider kinds (10-25 m/s, free lane left, right or none, 10 or 20 Hz, other obstacle sizes):

* ``lead-brake``: a lead, possibly slower and longer (a truck), brakes hard to a stop or to a
  lower speed.
* ``cut-in-close``: a cut-in from either side at 3-8 m with up to 10 m/s less speed.
* ``cut-in-alongside``: a car beside the ego changes into its lane (a side-swipe unless the ego
  drops back in time).
* ``pedestrian-wide``: a pedestrian from either kerb, possibly inside the stopping distance.
* ``stalled-blocked``: a stalled car with traffic in the free lane (ids reused, objects
  appearing and disappearing, perception dropouts), or no free lane: the ego must stop.
* ``cyclist-overtaken``: a cyclist (on the side away from the free lane) while a car
  overtakes the ego in the free lane.

Every draw is reproducible: the same (kind, seed) gives a byte-identical file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from planner.errors import UserError
from replay.logs.writer import DriveLogWriter

DT = 0.1  # s, ego and obstacle snapshot period
LANE_W = 3.5  # m
LIMIT_MPS = 20.0  # 72 km/h
ROUTE_M = 1200.0
CAR_L, CAR_W = 4.6, 1.85
EGO_L, EGO_W = 4.5, 1.8  # the default vehicle's footprint (bolt_2020), for the logged driver
START_NS = 1_704_067_200_000_000_000  # 2024-01-01T00:00:00Z

# Parameter ranges per kind: name -> (low, high), drawn uniformly (integers where noted in the docs).
RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "hard-brake": {"v0_mps": (18.0, 20.0), "gap_m": (20.0, 40.0), "brake_at_s": (3.0, 8.0),
                   "decel_mps2": (6.0, 9.0), "duration_s": (30.0, 30.0)},
    "cut-in": {"v0_mps": (18.0, 20.0), "dv_mps": (1.0, 6.0), "cut_gap_m": (6.0, 20.0),
               "cut_at_s": (3.0, 7.0), "change_s": (1.5, 3.0), "brake_mps2": (0.0, 4.0),
               "brake_for_s": (0.0, 2.0), "duration_s": (30.0, 30.0)},
    "pedestrian": {"v0_mps": (18.0, 20.0), "appear_m": (35.0, 60.0), "appear_at_s": (3.0, 8.0),
                   "walk_mps": (1.0, 1.8), "stop_prob": (0.5, 0.5), "dwell_s": (1.0, 4.0),
                   "duration_s": (35.0, 35.0)},
    "stalled": {"v0_mps": (18.0, 20.0), "at_m": (250.0, 450.0), "offset_m": (-0.5, 0.5),
                "seen_m": (40.0, 80.0), "duration_s": (40.0, 40.0)},
    "parked": {"v0_mps": (18.0, 20.0), "first_m": (200.0, 350.0), "count": (1.0, 3.0),
               "spacing_m": (15.0, 60.0), "intrusion_m": (0.2, 0.9), "duration_s": (40.0, 40.0)},
    "cyclist": {"v0_mps": (18.0, 20.0), "ahead_m": (60.0, 140.0), "bike_mps": (3.0, 6.0),
                "offset_m": (-1.3, -0.7), "duration_s": (35.0, 35.0)},
    "lead-brake": {"v0_mps": (10.0, 25.0), "gap_m": (10.0, 50.0), "dv_mps": (0.0, 8.0),
                   "brake_at_s": (3.0, 10.0), "decel_mps2": (4.0, 10.0), "to_frac": (0.0, 0.6),
                   "duration_s": (30.0, 30.0)},
    "cut-in-close": {"v0_mps": (10.0, 25.0), "dv_mps": (0.0, 10.0), "cut_gap_m": (3.0, 8.0),
                     "cut_at_s": (3.0, 7.0), "change_s": (1.0, 3.0), "brake_mps2": (0.0, 6.0),
                     "brake_for_s": (0.0, 3.0), "duration_s": (30.0, 30.0)},
    "cut-in-alongside": {"v0_mps": (10.0, 25.0), "dv_mps": (-1.0, 3.0), "dx_m": (-2.0, 8.0),
                         "cut_at_s": (3.0, 7.0), "change_s": (2.0, 4.0), "duration_s": (30.0, 30.0)},
    "pedestrian-wide": {"v0_mps": (10.0, 25.0), "appear_m": (25.0, 70.0), "appear_at_s": (3.0, 8.0),
                        "walk_mps": (0.8, 2.5), "stop_prob": (0.5, 0.5), "dwell_s": (1.0, 4.0),
                        "duration_s": (35.0, 35.0)},
    "stalled-blocked": {"v0_mps": (10.0, 25.0), "at_m": (200.0, 400.0), "offset_m": (-0.5, 0.5),
                        "seen_m": (40.0, 90.0), "traffic_dv_mps": (-2.0, 4.0), "spacing_m": (12.0, 25.0),
                        "dropout": (0.0, 0.15), "duration_s": (50.0, 50.0)},
    "cyclist-overtaken": {"v0_mps": (10.0, 25.0), "ahead_m": (50.0, 120.0), "bike_mps": (3.0, 7.0),
                          "offset_m": (-1.3, -0.5), "car_dv_mps": (2.0, 8.0), "car_behind_m": (10.0, 60.0),
                          "duration_s": (35.0, 35.0)},
}
# Discrete parameters, one value each drawn with equal chance after the ranges. free_lane: the
# side of the one free lane (1 left, -1 right, 0 none); rate_hz: ego and obstacle snapshots.
_WIDE = {"free_lane": (1.0, -1.0, 0.0), "rate_hz": (10.0, 20.0)}
_TWO_LANES = {"free_lane": (1.0, -1.0), "rate_hz": (10.0, 20.0)}
CHOICES: dict[str, dict[str, tuple[float, ...]]] = {
    "lead-brake": {**_WIDE, "lead_length_m": (4.6, 8.0, 12.0)},
    "cut-in-close": dict(_TWO_LANES),
    "cut-in-alongside": dict(_TWO_LANES),
    "pedestrian-wide": {**_WIDE, "from_left": (0.0, 1.0)},
    "stalled-blocked": dict(_WIDE),
    "cyclist-overtaken": dict(_TWO_LANES),
}
KINDS = tuple(RANGES)
BASE_KINDS = tuple(k for k in KINDS if k not in CHOICES)  # one free lane left, 10 Hz, 72 km/h
WIDE_KINDS = tuple(k for k in KINDS if k in CHOICES)
# Road parameters every kind has (defaults here), settable per kind by CHOICES or overrides.
ROAD: dict[str, float] = {"free_lane": 1.0, "rate_hz": 10.0, "limit_mps": LIMIT_MPS}
# The wider kinds' posted limit is v0 rounded up (at least 10 m/s): their ego starts at it.
_LIMIT_FROM_V0 = {k for k in CHOICES}


@dataclass
class Actor:
    """One obstacle's track: per snapshot index its state, or None while it is not perceived."""

    id: str
    kind: str
    length: float
    width: float
    states: list[tuple[float, float, float, float] | None] = field(default_factory=list)  # x, y, yaw, v


@dataclass
class ScenarioLog:
    """What `make_scenario` wrote: the path, the kind, the seed and the drawn parameters."""

    path: Path
    kind: str
    seed: int
    params: dict[str, float]


@dataclass(frozen=True)
class Road:
    """The road of one log: the free lane's side (1 left, -1 right, 0 none), the snapshot
    period and the posted limit."""

    side: int = 1
    dt: float = DT
    limit: float = LIMIT_MPS

    @property
    def lanes(self) -> tuple[int, int]:
        """(lanes_left, lanes_right) of the route."""
        return (1 if self.side > 0 else 0), (1 if self.side < 0 else 0)


def draw(kind: str, seed: int, overrides: dict[str, float] | None = None) -> dict[str, float]:
    """The parameters of scenario ``kind`` for ``seed`` (uniform within `RANGES`, then one of
    each `CHOICES` entry), with ``overrides`` (name -> value, any value) set on top."""
    if kind not in RANGES:
        raise UserError("--scenario", f"unknown scenario {kind!r}; choose one of {', '.join(KINDS)}")
    rng = np.random.default_rng([int(seed), KINDS.index(kind)])
    out = {}
    for name, (lo, hi) in RANGES[kind].items():
        val = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
        out[name] = float(round(val)) if name == "count" else round(val, 3)
    for name, values in CHOICES.get(kind, {}).items():
        out[name] = float(values[int(rng.integers(len(values)))])
    for name, val in (overrides or {}).items():
        if name not in out and name not in ROAD:
            known = ", ".join(list(out) + [k for k in ROAD if k not in out])
            raise UserError("--param", f"scenario {kind!r} has no parameter {name!r}; it has {known}")
        if not (isinstance(val, (int, float)) and math.isfinite(val)):
            raise UserError("--param", f"{name} must be a finite number, got {val!r}")
        out[name] = float(val)
    return out


def road_of(kind: str, p: dict[str, float]) -> Road:
    """The `Road` of drawn parameters ``p`` (`ROAD` defaults where ``p`` does not set them)."""
    side = int(round(p.get("free_lane", ROAD["free_lane"])))
    rate = p.get("rate_hz", ROAD["rate_hz"])
    if side not in (-1, 0, 1) or not 1.0 <= rate <= 100.0:
        raise UserError("--param", f"free_lane must be 1, -1 or 0 and rate_hz 1-100, got {side}, {rate:g}")
    limit = p.get("limit_mps", max(10.0, math.ceil(p["v0_mps"])) if kind in _LIMIT_FROM_V0 else ROAD["limit_mps"])
    if limit <= 0:
        raise UserError("--param", f"limit_mps must be > 0, got {limit:g}")
    return Road(side=side, dt=(DT if rate == 10.0 else 1.0 / rate), limit=float(limit))


def _times(duration: float, dt: float = DT) -> np.ndarray:
    return np.arange(int(round(duration / dt)) + 1) * dt


def _const(x: np.ndarray, y: float, yaw: float, v: np.ndarray) -> list:
    return [(float(xi), float(y), float(yaw), float(vi)) for xi, vi in zip(x, v)]


def _braking(v0: float, t: np.ndarray, t_b: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Distance and speed of a car at v0 that brakes at b from t_b to a stop (exact per time)."""
    tau = np.clip(t - t_b, 0.0, v0 / b)
    x = v0 * np.minimum(t, t_b) + v0 * tau - 0.5 * b * tau * tau
    v = np.where(t < t_b, v0, np.maximum(v0 - b * (t - t_b), 0.0))
    return x, v


def _hard_brake(p: dict[str, float], t: np.ndarray, x_free: np.ndarray, v_free: np.ndarray) -> list[Actor]:
    """The lead drives like a free ego, gap_m ahead of it, until brake_at_s; then brakes."""
    t_b = p["brake_at_s"]
    x_b, v_b = float(np.interp(t_b, t, x_free)), float(np.interp(t_b, t, v_free))
    xb, vb = _braking(v_b, t - t_b, 0.0, p["decel_mps2"])
    x = np.where(t < t_b, x_free, x_b + xb)
    v = np.where(t < t_b, v_free, vb)
    lead = Actor("lead", "vehicle", CAR_L, CAR_W)
    lead.states = _const(x + p["gap_m"] + 0.5 * (EGO_L + CAR_L), 0.0, 0.0, v)
    return [lead]


def _lead_brake(p: dict[str, float], t: np.ndarray) -> list[Actor]:
    """A lead gap_m ahead at the start, dv_mps slower than the ego, lead_length_m long, brakes
    at decel_mps2 from brake_at_s down to to_frac of its speed (0: to a stop) and holds it."""
    length = p.get("lead_length_m", CAR_L)
    width = CAR_W if length <= CAR_L else (2.3 if length <= 8.0 else 2.5)
    v_l = max(p["v0_mps"] - p["dv_mps"], 2.0)
    t_b, b = p["brake_at_s"], p["decel_mps2"]
    v_end = v_l * min(max(p["to_frac"], 0.0), 1.0)
    tau = np.clip(t - t_b, 0.0, (v_l - v_end) / b)
    x_brake = v_l * tau - 0.5 * b * tau * tau
    x = v_l * np.minimum(t, t_b) + x_brake + v_end * np.maximum(t - t_b - (v_l - v_end) / b, 0.0)
    v = v_l - b * tau
    lead = Actor("lead", "vehicle", length, width)
    lead.states = _const(x + p["gap_m"] + 0.5 * (EGO_L + length), 0.0, 0.0, v)
    return [lead]


def _cut_in(p: dict[str, float], t: np.ndarray, x_free: np.ndarray, road: Road = Road()) -> list[Actor]:
    vc = p["v0_mps"] - p["dv_mps"]
    t_c, t_lc = p["cut_at_s"], p["change_s"]
    side = road.side if road.side else 1
    # placed so that the bumper gap to a freely driving ego is cut_gap_m when the change starts
    x_c0 = float(np.interp(t_c, t, x_free)) + p["cut_gap_m"] + 0.5 * (EGO_L + CAR_L) - vc * t_c
    t_end = t_c + t_lc
    tb0, tb1 = t_end, t_end + p.get("brake_for_s", 0.0)
    b = p.get("brake_mps2", 0.0)
    # speed: vc, then braking at b during [tb0, tb1]
    vx = np.where(t < tb0, vc, np.maximum(vc - b * (np.minimum(t, tb1) - tb0), 0.0))
    x = x_c0 + np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * road.dt)])
    u = np.clip((t - t_c) / t_lc, 0.0, 1.0)
    y = side * LANE_W * 0.5 * (1.0 + np.cos(np.pi * u))  # the free lane -> 0, smooth (cosine) lane change
    vy = np.where((t > t_c) & (t < t_end), -side * LANE_W * 0.5 * np.pi / t_lc * np.sin(np.pi * u), 0.0)
    car = Actor("cut-in", "vehicle", CAR_L, CAR_W)
    car.states = [(float(xi), float(yi), float(math.atan2(vyi, vxi)) if vxi > 0 else 0.0,
                   float(math.hypot(vxi, vyi))) for xi, yi, vxi, vyi in zip(x, y, vx, vy)]
    return [car]


def _cut_in_alongside(p: dict[str, float], t: np.ndarray, x_free: np.ndarray, road: Road) -> list[Actor]:
    """A car in the free lane, its centre dx_m ahead of a freely driving ego's centre (negative:
    behind) when it starts changing into the ego lane: a cut-in with a negative bumper gap."""
    q = dict(p, cut_gap_m=p["dx_m"] - 0.5 * (EGO_L + CAR_L), brake_mps2=0.0, brake_for_s=0.0)
    return _cut_in(q, t, x_free, road)


def _pedestrian(p: dict[str, float], t: np.ndarray, stops: bool, x_free: np.ndarray,
                road: Road = Road()) -> list[Actor]:
    """A pedestrian stepping out from the right kerb (``from_left``: the left one) 0.8 m outside
    the road, crossing, perhaps stopping 0.2 m off the ego lane's centre on its side."""
    w = p["walk_mps"]
    t_a = p["appear_at_s"]
    x_p = float(np.interp(t_a, t, x_free)) + 0.5 * EGO_L + p["appear_m"]  # ahead of a freely driving ego
    left, right = road.lanes
    edge_r, edge_l = -LANE_W * (0.5 + right), LANE_W * (0.5 + left)
    sgn = -1.0 if p.get("from_left", 0.0) >= 0.5 else 1.0  # direction of walking in y
    y0 = edge_r - 0.8 if sgn > 0 else edge_l + 0.8
    y_stop = -0.2 * sgn
    ped = Actor("pedestrian", "pedestrian", 0.5, 0.5)
    dwell = p["dwell_s"] if stops else 0.0
    t_reach = t_a + abs(y_stop - y0) / w
    for ti in t:
        if ti < t_a:
            ped.states.append(None)
            continue
        if ti < t_reach:
            y, v = y0 + sgn * w * (ti - t_a), w
        elif ti < t_reach + dwell:
            y, v = y_stop, 0.0
        else:
            y, v = y_stop + sgn * w * (ti - t_reach - dwell), w
        gone = y > edge_l + 1.0 if sgn > 0 else y < edge_r - 1.0
        ped.states.append(None if gone else (float(x_p), float(y), sgn * math.pi / 2, float(v)))
    return [ped]


def _stalled(p: dict[str, float], t: np.ndarray, ego_x: Callable[[int], float]) -> list[Actor]:
    car = Actor("stalled", "vehicle", CAR_L, CAR_W)
    x_s = p["at_m"]
    seen = False
    for k in range(len(t)):
        seen = seen or x_s - ego_x(k) <= p["seen_m"]
        car.states.append((x_s, p["offset_m"], 0.0, 0.0) if seen else None)
    return [car]


def _traffic(p: dict[str, float], t: np.ndarray, road: Road, ego_x: Callable[[int], float]) -> list[Actor]:
    """A stream of cars in the free lane at v0 + traffic_dv_mps, spacing_m bumper to bumper,
    perceived only from 60 m behind to 120 m ahead of the logged ego. Ids are reused: a pool
    just big enough for the cars in view at once, recycled as cars leave it (the format allows
    it: ids are unique within a snapshot)."""
    if road.side == 0:
        return []
    vt = max(p["v0_mps"] + p["traffic_dv_mps"], 3.0)
    pitch = p["spacing_m"] + CAR_L
    n_pool = int(math.ceil(180.0 / pitch)) + 1
    x_end = float(t[-1]) * (vt + 30.0) + 200.0
    n_cars = int(x_end / pitch) + 2
    actors = []
    for i in range(n_cars):
        car = Actor(f"car-{i % n_pool}", "vehicle", CAR_L, CAR_W)
        x0 = 120.0 - i * pitch  # the first car starts 120 m ahead of the start
        for k, tk in enumerate(t):
            x = x0 + vt * float(tk)
            car.states.append((x, road.side * LANE_W, 0.0, vt) if -60.0 <= x - ego_x(k) <= 120.0 else None)
        if any(st is not None for st in car.states):
            actors.append(car)
    return actors


def _parked(p: dict[str, float], t: np.ndarray) -> list[Actor]:
    out = []
    for i in range(int(p["count"])):
        x = p["first_m"] + i * (p["spacing_m"] + CAR_L)
        y = -LANE_W / 2 - CAR_W / 2 + p["intrusion_m"]
        car = Actor(f"parked-{i}", "static", CAR_L, CAR_W)
        car.states = [(x, y, 0.0, 0.0)] * len(t)
        out.append(car)
    return out


def _cyclist(p: dict[str, float], t: np.ndarray) -> list[Actor]:
    bike = Actor("cyclist", "cyclist", 1.8, 0.6)
    x = 0.5 * (EGO_L + 1.8) + p["ahead_m"] + p["bike_mps"] * t
    bike.states = _const(x, p["offset_m"], 0.0, np.full(len(t), p["bike_mps"]))
    return [bike]


def _overtaker(p: dict[str, float], t: np.ndarray, x_free: np.ndarray, road: Road) -> list[Actor]:
    """A car in the free lane, car_dv_mps faster than the ego, whose centre is car_behind_m
    behind a freely driving ego's when that ego would come up to the cyclist (so the free lane
    is taken just when the ego wants it)."""
    v0, vb = p["v0_mps"], p["bike_mps"]
    t_r = min(p["ahead_m"] / max(v0 - vb, 1.0), float(t[-1]))
    vc = v0 + p["car_dv_mps"]
    x = float(np.interp(t_r, t, x_free)) - p["car_behind_m"] + vc * (t - t_r)
    car = Actor("overtaker", "vehicle", CAR_L, CAR_W)
    car.states = _const(x, road.side * LANE_W, 0.0, np.full(len(t), vc))
    return [car]


def _drop(actors: list[Actor], prob: float, rng: np.random.Generator) -> None:
    """Perception dropouts: each perceived snapshot of each actor missing with ``prob``."""
    if prob <= 0.0:
        return
    for act in actors:
        miss = rng.uniform(size=len(act.states)) < prob
        act.states = [None if m else st for st, m in zip(act.states, miss)]


def _in_lane_soon(state: tuple[float, float, float, float], w: float, horizon: float = 3.0) -> bool:
    """Whether an object now or within ``horizon`` s (constant velocity) overlaps the ego lane."""
    x, y, yaw, v = state
    ys = y + v * math.sin(yaw) * np.linspace(0.0, horizon, 7)
    return bool(np.any(np.abs(ys) < LANE_W / 2 + w / 2))


def _logged_ego(actors: list[Actor], t: np.ndarray, v0: float,
                road: Road = Road()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A careful recorded driver starting at ``v0``: IDM toward the limit (T = 1.5 s, s0 = 4 m,
    a = 1.5, b = 3 m/s^2) on the nearest object ahead that is in its lane or predicted to enter
    it within 3 s, braking up to 8 m/s^2. With no actors: the free drive other actors are
    placed against (both planners also drive toward the limit)."""
    n = len(t)
    x, v, a = np.zeros(n), np.zeros(n), np.zeros(n)
    v[0] = v0
    for k in range(n):
        gap, v_lead = math.inf, v0
        for act in actors:
            st = act.states[k]
            if st is None or st[0] <= x[k] or not _in_lane_soon(st, act.width):
                continue
            g = st[0] - x[k] - 0.5 * (EGO_L + act.length)
            if g < gap:
                gap, v_lead = g, st[3] * math.cos(st[2])
        s_star = 4.0 + v[k] * 1.5 + v[k] * (v[k] - v_lead) / (2 * math.sqrt(1.5 * 3.0))
        acc = 1.5 * (1 - (v[k] / road.limit) ** 4 - (max(s_star, 0.0) / max(gap, 0.1)) ** 2)
        a[k] = min(max(acc, -8.0), 1.5)
        if k + 1 < n:
            v[k + 1] = max(v[k] + a[k] * road.dt, 0.0)
            x[k + 1] = x[k] + 0.5 * (v[k] + v[k + 1]) * road.dt
    return x, v, a


def _perceived_from_logged_ego(make: Callable[[Callable[[int], float]], list[Actor]], t: np.ndarray,
                               x_free: np.ndarray, v0: float, road: Road) -> list[Actor]:
    """Actors perceived relative to the logged ego, which reacts to them: two passes (placed
    against the free drive, the logged ego driven among them, placed again against it)."""
    actors = make(lambda k: float(x_free[k]))
    x, _, _ = _logged_ego(actors, t, v0, road)
    return make(lambda k: float(x[k]))


def make_scenario(kind: str, out: str | Path, seed: int,
                  overrides: dict[str, float] | None = None) -> ScenarioLog:
    """Write scenario ``kind`` drawn with ``seed`` (and ``overrides``, `draw`) to the MCAP file
    ``out`` (atomically)."""
    p = draw(kind, seed, overrides)
    road = road_of(kind, p)
    t = _times(p["duration_s"], road.dt)
    v0 = p["v0_mps"]
    x_free, v_free, _ = _logged_ego([], t, v0, road)
    rng = np.random.default_rng([int(seed), KINDS.index(kind), 1])
    if kind == "stalled":
        # the stalled car is perceived once the (careful) logged ego is within seen_m: two passes
        # (the IDM driver reacts only once it is seen, and then the car is seen from then on)
        actors = _perceived_from_logged_ego(lambda ex: _stalled(p, t, ex), t, x_free, v0, road)
    elif kind == "stalled-blocked":
        actors = _perceived_from_logged_ego(lambda ex: _stalled(p, t, ex) + _traffic(p, t, road, ex),
                                            t, x_free, v0, road)
    else:
        actors = {"hard-brake": lambda: _hard_brake(p, t, x_free, v_free),
                  "cut-in": lambda: _cut_in(p, t, x_free, road),
                  "pedestrian": lambda: _pedestrian(p, t, bool(rng.uniform() < p["stop_prob"]), x_free, road),
                  "parked": lambda: _parked(p, t),
                  "cyclist": lambda: _cyclist(p, t),
                  "lead-brake": lambda: _lead_brake(p, t),
                  "cut-in-close": lambda: _cut_in(p, t, x_free, road),
                  "cut-in-alongside": lambda: _cut_in_alongside(p, t, x_free, road),
                  "pedestrian-wide": lambda: _pedestrian(p, t, bool(rng.uniform() < p["stop_prob"]),
                                                         x_free, road),
                  "cyclist-overtaken": lambda: (_cyclist(dict(p, offset_m=p["offset_m"] * road.side), t)
                                                 + _overtaker(p, t, x_free, road))}[kind]()
    x, v, a = _logged_ego(actors, t, v0, road)
    _drop(actors, p.get("dropout", 0.0), rng)
    lanes_left, lanes_right = road.lanes
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    with DriveLogWriter(path, description=f"stress scenario {kind} (seed {seed})", vehicle="bolt_2020",
                        start_ns=START_NS) as w:
        w.metadata.update({"scenario": kind, "scenario_seed": str(int(seed)),
                           "scenario_params": json.dumps(p, sort_keys=True)})
        w.write_route([[0.0, 0.0], [ROUTE_M, 0.0]], speed_limits=[{"s_m": 0.0, "limit_mps": road.limit}],
                      lane_width_m=LANE_W, lanes_left=lanes_left, lanes_right=lanes_right)
        for k, tk in enumerate(t):
            w.write_ego(float(tk), x=float(x[k]), y=0.0, yaw=0.0, v=float(v[k]), a=float(a[k]))
            objs = [{"id": act.id, "kind": act.kind, "x": st[0], "y": st[1], "yaw": st[2], "v": st[3],
                     "length": act.length, "width": act.width}
                    for act in actors if (st := act.states[k]) is not None]
            w.write_obstacles(float(tk), objs)
    return ScenarioLog(path, kind, int(seed), p)


def scenario_path(out_dir: str | Path, kind: str, seed: int) -> Path:
    """Where `ehmpp make-logs --scenario` writes ``kind`` with ``seed``: OUT/<kind>_sNNN.mcap."""
    return Path(out_dir) / f"{kind}_s{int(seed):03d}.mcap"


def describe_ranges(kind: str) -> str:
    """The parameter ranges of ``kind`` as one line (for --help and the docs)."""
    return ", ".join(f"{k} {lo:g}" + (f"-{hi:g}" if hi > lo else "") for k, (lo, hi) in RANGES[kind].items())


def params_of(meta: dict[str, str]) -> dict[str, Any] | None:
    """The scenario parameters recorded in a log's metadata (None if it is no stress scenario)."""
    if "scenario" not in meta:
        return None
    return {"scenario": meta["scenario"], "seed": meta.get("scenario_seed"),
            "params": json.loads(meta.get("scenario_params") or "{}")}
