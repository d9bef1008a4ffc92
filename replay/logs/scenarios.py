"""Stress scenarios: small synthetic format-v1 logs that test a planner's safety, not its energy.

`make_scenario(kind, out, seed)` writes one log: a straight two-lane road (the ego lane, 3.5 m,
centred on the route, and one free lane to its left), a posted limit of 72 km/h, 10 Hz ego and
obstacle snapshots, and one stress situation whose parameters are drawn from ``seed`` within
the ranges of `SCENARIOS` (docs/stress_scenarios.md lists them). The logged ego is a simple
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
}
KINDS = tuple(RANGES)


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


def draw(kind: str, seed: int) -> dict[str, float]:
    """The parameters of scenario ``kind`` for ``seed`` (uniform within `RANGES`)."""
    if kind not in RANGES:
        raise UserError("--scenario", f"unknown scenario {kind!r}; choose one of {', '.join(KINDS)}")
    rng = np.random.default_rng([int(seed), KINDS.index(kind)])
    out = {}
    for name, (lo, hi) in RANGES[kind].items():
        val = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
        out[name] = float(round(val)) if name == "count" else round(val, 3)
    return out


def _times(duration: float) -> np.ndarray:
    return np.arange(int(round(duration / DT)) + 1) * DT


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


def _cut_in(p: dict[str, float], t: np.ndarray, x_free: np.ndarray) -> list[Actor]:
    vc = p["v0_mps"] - p["dv_mps"]
    t_c, t_lc = p["cut_at_s"], p["change_s"]
    # placed so that the bumper gap to a freely driving ego is cut_gap_m when the change starts
    x_c0 = float(np.interp(t_c, t, x_free)) + p["cut_gap_m"] + 0.5 * (EGO_L + CAR_L) - vc * t_c
    t_end = t_c + t_lc
    tb0, tb1 = t_end, t_end + p["brake_for_s"]
    b = p["brake_mps2"]
    # speed: vc, then braking at b during [tb0, tb1]
    vx = np.where(t < tb0, vc, np.maximum(vc - b * (np.minimum(t, tb1) - tb0), 0.0))
    x = x_c0 + np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * DT)])
    u = np.clip((t - t_c) / t_lc, 0.0, 1.0)
    y = LANE_W * 0.5 * (1.0 + np.cos(np.pi * u))  # LANE_W -> 0, smooth (cosine) lane change
    vy = np.where((t > t_c) & (t < t_end), -LANE_W * 0.5 * np.pi / t_lc * np.sin(np.pi * u), 0.0)
    car = Actor("cut-in", "vehicle", CAR_L, CAR_W)
    car.states = [(float(xi), float(yi), float(math.atan2(vyi, vxi)) if vxi > 0 else 0.0,
                   float(math.hypot(vxi, vyi))) for xi, yi, vxi, vyi in zip(x, y, vx, vy)]
    return [car]


def _pedestrian(p: dict[str, float], t: np.ndarray, stops: bool, x_free: np.ndarray) -> list[Actor]:
    w = p["walk_mps"]
    t_a = p["appear_at_s"]
    x_p = float(np.interp(t_a, t, x_free)) + 0.5 * EGO_L + p["appear_m"]  # ahead of a freely driving ego
    y0, y_stop, y_gone = -LANE_W / 2 - 0.8, -0.2, LANE_W * 1.5 + 1.0
    ped = Actor("pedestrian", "pedestrian", 0.5, 0.5)
    dwell = p["dwell_s"] if stops else 0.0
    t_reach = t_a + (y_stop - y0) / w
    for ti in t:
        if ti < t_a:
            ped.states.append(None)
            continue
        if ti < t_reach:
            y, v = y0 + w * (ti - t_a), w
        elif ti < t_reach + dwell:
            y, v = y_stop, 0.0
        else:
            y, v = y_stop + w * (ti - t_reach - dwell), w
        ped.states.append(None if y > y_gone else (float(x_p), float(y), math.pi / 2, float(v)))
    return [ped]


def _stalled(p: dict[str, float], t: np.ndarray, ego_x: Callable[[int], float]) -> list[Actor]:
    car = Actor("stalled", "vehicle", CAR_L, CAR_W)
    x_s = p["at_m"]
    seen = False
    for k in range(len(t)):
        seen = seen or x_s - ego_x(k) <= p["seen_m"]
        car.states.append((x_s, p["offset_m"], 0.0, 0.0) if seen else None)
    return [car]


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


def _in_lane_soon(state: tuple[float, float, float, float], w: float, horizon: float = 3.0) -> bool:
    """Whether an object now or within ``horizon`` s (constant velocity) overlaps the ego lane."""
    x, y, yaw, v = state
    ys = y + v * math.sin(yaw) * np.linspace(0.0, horizon, 7)
    return bool(np.any(np.abs(ys) < LANE_W / 2 + w / 2))


def _logged_ego(actors: list[Actor], t: np.ndarray, v0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        acc = 1.5 * (1 - (v[k] / LIMIT_MPS) ** 4 - (max(s_star, 0.0) / max(gap, 0.1)) ** 2)
        a[k] = min(max(acc, -8.0), 1.5)
        if k + 1 < n:
            v[k + 1] = max(v[k] + a[k] * DT, 0.0)
            x[k + 1] = x[k] + 0.5 * (v[k] + v[k + 1]) * DT
    return x, v, a


def make_scenario(kind: str, out: str | Path, seed: int) -> ScenarioLog:
    """Write scenario ``kind`` drawn with ``seed`` to the MCAP file ``out`` (atomically)."""
    p = draw(kind, seed)
    t = _times(p["duration_s"])
    x_free, v_free, _ = _logged_ego([], t, p["v0_mps"])
    if kind == "stalled":
        # the stalled car is perceived once the (careful) logged ego is within seen_m: two passes
        # (the IDM driver reacts only once it is seen, and then the car is seen from then on)
        actors = _stalled(p, t, lambda k: float(x_free[k]))
        x, v, a = _logged_ego(actors, t, p["v0_mps"])
        actors = _stalled(p, t, lambda k: float(x[k]))
    else:
        rng = np.random.default_rng([int(seed), KINDS.index(kind), 1])
        actors = {"hard-brake": lambda: _hard_brake(p, t, x_free, v_free),
                  "cut-in": lambda: _cut_in(p, t, x_free),
                  "pedestrian": lambda: _pedestrian(p, t, bool(rng.uniform() < p["stop_prob"]), x_free),
                  "parked": lambda: _parked(p, t),
                  "cyclist": lambda: _cyclist(p, t)}[kind]()
    x, v, a = _logged_ego(actors, t, p["v0_mps"])
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    with DriveLogWriter(path, description=f"stress scenario {kind} (seed {seed})", vehicle="bolt_2020",
                        start_ns=START_NS) as w:
        w.metadata.update({"scenario": kind, "scenario_seed": str(int(seed)),
                           "scenario_params": json.dumps(p, sort_keys=True)})
        w.write_route([[0.0, 0.0], [ROUTE_M, 0.0]], speed_limits=[{"s_m": 0.0, "limit_mps": LIMIT_MPS}],
                      lane_width_m=LANE_W, lanes_left=1, lanes_right=0)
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
