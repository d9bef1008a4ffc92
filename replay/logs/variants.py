"""Scenario variants of a drive log: the same recorded drive in a world that differs in what
decides a planner's energy and time: signal timing, a lead vehicle, parked cars.

`make_variants(source, out_dir, n, seed)` writes ``n`` format-v1 logs ``<source>_vNNN.mcap``.
Each keeps the source's route and logged ego track unchanged and varies, with its own random
stream (``seed``, index), so variant ``i`` is the same file whatever ``n`` is:

* **signals**: each signal's recorded timeline is stretched in time by a factor in
  `CYCLE_SCALE` (cycle, green, yellow and red all scale) and, where the logged ego passes without
  waiting, shifted by a random offset within one cycle. A signal the logged ego waits at keeps
  its green onset at the logged departure (only its cycle length varies). Every draw is
  accepted only if the light is green while the logged ego's front crosses the line
  (`CROSS_GREEN_S` around it), so the recorded driver never runs a red or a yellow; signals
  whose period cannot be measured (fewer than two green onsets) are kept as recorded.
* **lead vehicle**: moving vehicles in the ego's lane ahead are removed (probability
  `P_DROP_LEAD`); where the source has none, one may be added (`P_ADD_LEAD`): the ego's own
  trace ``tau`` seconds ahead plus a gap, so the recorded ego can never reach it, present only
  away from lines that are not green and in runs of at least `LEAD_MIN_RUN_S`.
* **parked cars**: parked vehicles of the source are removed each with `P_DROP_PARKED`; new
  ones are placed at the right road edge on stretches with a limit up to `PARKED_MAX_LIMIT`
  (m/s), intruding up to `PARKED_INTRUSION_M` into the lane but always at least
  `PARKED_CLEARANCE_M` from the logged ego's footprint, away from stop lines.

The metadata record says what was varied (``variant_of``, ``variant_seed``, ``variant_index``,
``varied`` in words and ``variant_details`` as JSON); ``ehmpp info`` prints it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from planner.errors import UserError
from planner.vehicle import load_vehicle
from replay.logs.drive import Drive
from replay.logs.reader import read_drive
from replay.logs.route_geometry import project_path, project_windowed
from replay.logs.writer import DriveLogWriter
from replay.logs.spat_timing import spat_entry, time_to_change

DT = 0.1  # s, grid of the written signal and obstacle snapshots where the source has none
CYCLE_SCALE = (0.8, 1.25)
SPAT_LOOKAHEAD_S = 300.0  # the next state change of a signal is looked for this far past the log's end
CROSS_GREEN_S = (1.5, 0.5)  # green from this long before to this long after the logged crossing
MAX_TRIES = 200
P_DROP_LEAD = 0.5
P_ADD_LEAD = 0.5
LEAD_TAU_S = (1.5, 3.5)
LEAD_GAP_M = (8.0, 15.0)  # bumper gap added to the time headway, m
LEAD_LENGTH_M, LEAD_WIDTH_M = 4.6, 1.85
LEAD_MIN_RUN_S = 15.0
LEAD_APPEAR_GAP_M = 25.0
LEAD_SIGNAL_ZONE_M = (60.0, 5.0)  # no lead this far before / past a line that is not green
P_DROP_PARKED = 0.3
PARKED_PER_KM = (0.0, 3.0)
PARKED_MAX_LIMIT = 50 / 3.6 + 0.5
PARKED_LENGTH_M, PARKED_WIDTH_M = 4.5, 1.8
PARKED_INTRUSION_M = (0.2, 0.6)
PARKED_CLEARANCE_M = 0.3
PARKED_SIGNAL_GAP_M = 40.0
PARKED_SPACING_M = 20.0
NEAR_EGO_M = 300.0  # obstacles are located on the route within this of the logged ego
MOVING_MPS = 1.0  # median speed above this: a moving object; below 0.1: parked


@dataclass
class Variant:
    """One written variant: its path and what was varied (the metadata record's contents)."""

    path: Path
    index: int
    seed: int
    varied: str
    details: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# The logged ego along the route

@dataclass
class EgoTrack:
    """The logged ego's time, station (front and centre), lateral offset and speed."""

    t: np.ndarray
    s: np.ndarray
    l: np.ndarray
    v: np.ndarray
    half_length: float
    half_width: float

    def crossing(self, s_line: float) -> float | None:
        """Time the ego's front first passes ``s_line`` (None: never)."""
        past = np.nonzero(self.s + self.half_length > s_line)[0]
        return float(self.t[past[0]]) if past.size else None

    def waits_before(self, s_line: float, t_cross: float) -> tuple[float, float] | None:
        """(first, last) time of a standstill within 30 m before ``s_line`` ending before the
        crossing: the ego waited at this line."""
        front = self.s + self.half_length
        still = (self.v < 0.1) & (front < s_line) & (front > s_line - 30.0) & (self.t < t_cross)
        if not still.any():
            return None
        idx = np.nonzero(still)[0]
        return float(self.t[idx[0]]), float(self.t[idx[-1]])


def ego_track(drive: Drive) -> EgoTrack:
    """The logged ego projected on the route (vehicle size from the log's metadata)."""
    ego = drive.ego.sort("t")
    s, l = project_path(drive.route, ego["x"].to_numpy(), ego["y"].to_numpy())
    try:
        veh = load_vehicle(drive.metadata.get("vehicle"))
    except UserError:
        veh = load_vehicle(None)
    return EgoTrack(ego["t"].to_numpy(), s, l, ego["v"].to_numpy(), veh.length_m / 2, veh.width_m / 2)


# ---------------------------------------------------------------------------------------------
# Signals

@dataclass
class SignalTimeline:
    """One signal's recorded states: state ``states[i]`` from ``t[i]`` on."""

    id: str
    s_m: float
    t: np.ndarray
    states: np.ndarray

    def period(self) -> float | None:
        """Median time between green onsets (None with fewer than two)."""
        onsets = self.green_onsets()
        return float(np.median(np.diff(onsets))) if onsets.size >= 2 else None

    def green_onsets(self) -> np.ndarray:
        g = self.states == "green"
        start = g & ~np.concatenate([[False], g[:-1]])
        start[0] = False  # the first snapshot is not an onset (it may have been green before)
        return self.t[start]

    def at(self, u: np.ndarray, period: float | None) -> np.ndarray:
        """States at original times ``u``, folded into the recorded span by whole periods."""
        u = np.asarray(u, float)
        if period is not None:
            lo, hi = float(self.t[0]), float(self.t[-1])
            span = max(hi - lo, period)
            u = np.where(u < lo, u + np.ceil((lo - u) / period) * period, u)
            u = np.where(u > hi, u - np.ceil((u - hi) / period) * period, u)
            u = np.clip(u, lo, lo + span)
        i = np.clip(np.searchsorted(self.t, u, side="right") - 1, 0, self.t.size - 1)
        return self.states[i]


def signal_timelines(drive: Drive) -> list[SignalTimeline]:
    """Per signal id its recorded state changes (snapshots in time order)."""
    sig = drive.signals
    if sig.height == 0:
        return []
    out = []
    for (sid,), part in sig.sort("t", maintain_order=True).group_by(["id"], maintain_order=True):
        t = part["t"].to_numpy()
        states = part["state"].to_numpy().astype(object)
        out.append(SignalTimeline(str(sid), float(part["s_m"][0]), t, states))
    return out


def _green_around(state_fn, t_cross: float) -> bool:
    probe = np.arange(t_cross - CROSS_GREEN_S[0], t_cross + CROSS_GREEN_S[1] + 1e-9, 0.05)
    return bool(np.all(state_fn(probe) == "green"))


def vary_signal(sig: SignalTimeline, ego: EgoTrack, rng: np.random.Generator):
    """(state function of drive time, description) for one signal."""
    period = sig.period()
    keep = lambda t: sig.at(t, None)  # noqa: E731
    if period is None:
        return keep, {"id": sig.id, "kept": "period not measurable"}
    t_cross = ego.crossing(sig.s_m)
    wait = ego.waits_before(sig.s_m, t_cross) if t_cross is not None else None
    onsets = sig.green_onsets()
    if wait is not None:
        before = onsets[onsets <= (t_cross if t_cross is not None else np.inf)]
        anchor = float(before[-1]) if before.size else float(onsets[0])
    else:
        anchor = t_cross if t_cross is not None else float(sig.t[0])
    for _ in range(MAX_TRIES):
        k = float(rng.uniform(*CYCLE_SCALE))
        shift = 0.0 if wait is not None else float(rng.uniform(0.0, period * k))

        def fn(t, k=k, shift=shift):
            return sig.at(anchor + (np.asarray(t, float) - shift - anchor) / k, period)
        if t_cross is None or _green_around(fn, t_cross):
            return fn, {"id": sig.id, "cycle_s": round(period * k, 1), "recorded_cycle_s": round(period, 1),
                        "scale": round(k, 3), "offset_s": round(shift, 1),
                        "logged_ego": "waits" if wait is not None else ("passes" if t_cross is not None else "never reaches")}
    return keep, {"id": sig.id, "kept": "no timing found that keeps the logged crossing green"}


def signal_snapshots(timelines: list[SignalTimeline], fns: list, t0: float, t1: float
                     ) -> list[tuple[float, list[dict[str, Any]]]]:
    """(t, all signals) at ``t0`` and wherever a state changes, on the `DT` grid, each signal with
    its SPaT timing (`replay.logs.spat_timing`: seconds to its next change under the varied
    timing, looked up to `SPAT_LOOKAHEAD_S` past the log's end)."""
    if not timelines:
        return []
    n = int(math.floor((t1 - t0) / DT + 1e-9)) + 1
    grid = t0 + DT * np.arange(n + int(round(SPAT_LOOKAHEAD_S / DT)))
    states = np.stack([fn(grid) for fn in fns])
    left = time_to_change(states, DT)
    states, grid = states[:, :n], grid[:n]
    change = np.concatenate([[True], np.any(states[:, 1:] != states[:, :-1], axis=0)])
    return [(float(grid[i]), [spat_entry({"id": s.id, "s_m": s.s_m, "state": str(states[j, i])}, left[j, i])
                              for j, s in enumerate(timelines)]) for i in np.nonzero(change)[0]]


# ---------------------------------------------------------------------------------------------
# Obstacles

def classify_obstacles(drive: Drive, ego: EgoTrack) -> tuple[set[str], set[str]]:
    """(lead vehicle ids, parked vehicle ids) of the source: moving vehicles in the ego's lane
    ahead of it for most of their presence; vehicles that never move."""
    obs = drive.obstacles
    if obs.height == 0:
        return set(), set()
    s, l, s_ego = _project_near_ego(drive, ego, obs)
    half_lane = drive.route.lane_width_m / 2
    frame = obs.select("id", "kind", "v").with_columns(
        ahead_in_lane=pl.Series((np.abs(l) < half_lane) & (s > s_ego)))
    agg = frame.group_by("id").agg(pl.col("kind").first(), pl.col("v").median().alias("v_med"),
                                   pl.col("ahead_in_lane").mean().alias("in_lane"))
    lead, parked = set(), set()
    for r in agg.iter_rows(named=True):
        if r["kind"] != "vehicle":
            continue
        if r["v_med"] > MOVING_MPS and r["in_lane"] > 0.5:
            lead.add(str(r["id"]))
        elif r["v_med"] < 0.1:
            parked.add(str(r["id"]))
    return lead, parked


def _project_near_ego(drive: Drive, ego: EgoTrack, obs: pl.DataFrame
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Route (s, l) of obstacle rows, searched within `NEAR_EGO_M` of the logged ego's station
    at each row's time (a global search is slow on long routes and can pick a far branch), and
    that ego station."""
    s_ego = np.interp(obs["t"].to_numpy(), ego.t, ego.s)
    s, l = project_windowed(drive.route, obs["x"].to_numpy(), obs["y"].to_numpy(),
                            s_ego - NEAR_EGO_M, s_ego + NEAR_EGO_M)
    return s, l, s_ego


def _route_pose(drive: Drive, s: np.ndarray, l: np.ndarray | float = 0.0):
    route = drive.route
    pts = route.centerline
    x = np.interp(s, route.s, pts[:, 0])
    y = np.interp(s, route.s, pts[:, 1])
    seg = np.diff(pts, axis=0)
    idx = np.clip(np.searchsorted(route.s, s, side="right") - 1, 0, len(seg) - 1)
    h = np.arctan2(seg[idx, 1], seg[idx, 0])
    l = np.asarray(l, float)
    return x - l * np.sin(h), y + l * np.cos(h), h


def synthetic_lead(drive: Drive, ego: EgoTrack, fns: list, timelines: list[SignalTimeline],
                   times: np.ndarray, rng: np.random.Generator) -> tuple[dict[float, dict], dict[str, Any]]:
    """A lead vehicle following the ego's own trace ahead; (time -> object, description)."""
    tau = float(rng.uniform(*LEAD_TAU_S))
    gap = float(rng.uniform(*LEAD_GAP_M))
    d0 = gap + ego.half_length + LEAD_LENGTH_M / 2
    s_lead = np.interp(times + tau, ego.t, ego.s) + d0
    v_lead = np.interp(times + tau, ego.t, ego.v)
    s_ego = np.interp(times, ego.t, ego.s)
    ok = s_lead < drive.route.length_m - LEAD_LENGTH_M
    for sig, fn in zip(timelines, fns):
        near = (s_lead > sig.s_m - LEAD_SIGNAL_ZONE_M[0]) & (s_lead < sig.s_m + LEAD_SIGNAL_ZONE_M[1])
        ok &= ~(near & (fn(times) != "green"))
    bumper = s_lead - s_ego - d0 + gap  # >= gap by construction
    present = np.zeros(times.size, bool)
    i, n = 0, times.size
    while i < n:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and ok[j + 1]:
            j += 1
        a = i
        while a <= j and bumper[a] < LEAD_APPEAR_GAP_M:
            a += 1
        if a <= j and times[j] - times[a] >= LEAD_MIN_RUN_S:
            present[a:j + 1] = True
        i = j + 1
    x, y, h = _route_pose(drive, s_lead)
    objs = {float(times[k]): {"id": "variant-lead", "kind": "vehicle", "x": float(x[k]), "y": float(y[k]),
                              "yaw": float(h[k]), "v": float(v_lead[k]), "length": LEAD_LENGTH_M,
                              "width": LEAD_WIDTH_M} for k in np.nonzero(present)[0]}
    share = float(present.mean()) if present.size else 0.0
    return objs, {"headway_s": round(tau, 2), "gap_m": round(gap, 1), "present_share": round(share, 3)}


def parked_cars(drive: Drive, ego: EgoTrack, timelines: list[SignalTimeline], existing: list[float],
                rng: np.random.Generator) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """New parked vehicles at the right road edge; (objects, descriptions)."""
    route = drive.route
    s_lo, s_hi = float(ego.s.min()) + 30.0, float(ego.s.max()) - 10.0
    if s_hi <= s_lo:
        return [], []
    km = (s_hi - s_lo) / 1e3
    count = int(rng.poisson(rng.uniform(*PARKED_PER_KM) * km))
    lines = np.array([s.s_m for s in timelines])
    taken = list(existing)
    objs, desc = [], []
    for n in range(count):
        for _ in range(MAX_TRIES):
            s = float(rng.uniform(s_lo, s_hi))
            if float(route.speed_limit_at(s)) > PARKED_MAX_LIMIT:
                continue
            if lines.size and np.min(np.abs(lines - s)) < PARKED_SIGNAL_GAP_M:
                continue
            if taken and min(abs(s - q) for q in taken) < PARKED_SPACING_M:
                continue
            intr = float(rng.uniform(*PARKED_INTRUSION_M))
            edge = route.right_bound_m + intr  # inner (left) edge of the parked car
            near = np.abs(ego.s - s) < PARKED_LENGTH_M / 2 + ego.half_length + 1.0
            if near.any():  # keep clear of the logged ego's right side
                edge = min(edge, float(np.min(ego.l[near])) - ego.half_width - PARKED_CLEARANCE_M)
            l = edge - PARKED_WIDTH_M / 2
            x, y, h = _route_pose(drive, np.array([s]), l)
            objs.append({"id": f"variant-parked-{n + 1}", "kind": "vehicle", "x": float(x[0]),
                         "y": float(y[0]), "yaw": float(h[0]), "v": 0.0, "length": PARKED_LENGTH_M,
                         "width": PARKED_WIDTH_M})
            desc.append({"s_m": round(s, 1), "intrudes_m": round(route.right_bound_m - (l - PARKED_WIDTH_M / 2) - PARKED_WIDTH_M, 2)})
            taken.append(s)
            break
    return objs, desc


# ---------------------------------------------------------------------------------------------
# One variant

def _obstacle_snapshots(drive: Drive) -> list[tuple[float, list[dict[str, Any]]]]:
    if drive.obstacle_times.size == 0:
        return []
    obs = drive.obstacles.sort("t", maintain_order=True)
    groups: dict[float, list[dict[str, Any]]] = {float(t): [] for t in drive.obstacle_times}
    for r in obs.iter_rows(named=True):
        groups.setdefault(float(r["t"]), []).append(
            {k: r[k] for k in ("id", "kind", "x", "y", "yaw", "v", "length", "width")})
    return sorted(groups.items())


def write_variant(drive: Drive, target: Path, index: int, seed: int, source_name: str) -> Variant:
    """Write variant ``index`` (random stream ``(seed, index)``) of ``drive`` to ``target``."""
    rng = np.random.default_rng([seed, index])
    ego = ego_track(drive)
    t0, t1 = float(ego.t[0]), float(ego.t[-1])
    timelines = signal_timelines(drive)
    varied_sigs = [vary_signal(sig, ego, rng) for sig in timelines]
    fns = [f for f, _ in varied_sigs]
    lead_ids, parked_ids = classify_obstacles(drive, ego)
    details: dict[str, Any] = {"signals": [d for _, d in varied_sigs]}
    drop: set[str] = set()
    lead_objs: dict[float, dict] = {}
    if lead_ids:
        removed = bool(rng.random() < P_DROP_LEAD)
        details["lead_vehicle"] = {"source": sorted(lead_ids), "action": "removed" if removed else "kept"}
        if removed:
            drop |= lead_ids
    else:
        snaps = drive.obstacle_times if drive.obstacle_times.size else ego.t
        if rng.random() < P_ADD_LEAD:
            lead_objs, info = synthetic_lead(drive, ego, fns, timelines, np.asarray(snaps, float), rng)
            details["lead_vehicle"] = dict(info, action="added" if lead_objs else "none (no room)")
        else:
            details["lead_vehicle"] = {"action": "none"}
    removed_parked = sorted(p for p in parked_ids if rng.random() < P_DROP_PARKED)
    drop |= set(removed_parked)
    kept_parked_s = []
    obs = drive.obstacles
    if parked_ids:
        keep = obs.filter(pl.col("id").is_in(sorted(parked_ids - set(removed_parked))))
        if keep.height:
            ps, _, _ = _project_near_ego(drive, ego, keep)
            kept_parked_s = sorted(set(np.round(ps, 0).tolist()))
    new_parked, parked_desc = parked_cars(drive, ego, timelines, kept_parked_s, rng)
    details["parked_cars"] = {"source": len(parked_ids), "removed": removed_parked, "added": parked_desc}
    sig_changed = sum(1 for d in details["signals"] if "kept" not in d)
    scales = [d["scale"] for d in details["signals"] if "scale" in d]
    words = [f"signals: {sig_changed} of {len(timelines)} re-timed" +
             (f" (cycle x{min(scales):.2f}..x{max(scales):.2f})" if scales else ""),
             f"lead vehicle: {details['lead_vehicle']['action']}",
             f"parked cars: -{len(removed_parked)} +{len(new_parked)}"]
    varied = "; ".join(words)
    snaps = _obstacle_snapshots(drive)
    if not snaps and (lead_objs or new_parked):
        snaps = [(float(t), []) for t in ego.t]
    ego_rows = drive.ego.sort("t")
    with DriveLogWriter(target, description=f"variant {index} of {source_name} (seed {seed})",
                        vehicle=drive.metadata.get("vehicle"), start_ns=int(drive.start_time_ns)) as w:
        w.metadata.update({"variant_of": source_name, "variant_seed": str(seed), "variant_index": str(index),
                           "varied": varied, "variant_details": json.dumps(details, sort_keys=True)})
        r = drive.route
        w.write_route(r.centerline.tolist(), lane_width_m=r.lane_width_m, lanes_left=r.lanes_left,
                      lanes_right=r.lanes_right,
                      speed_limits=[{"s_m": float(a), "limit_mps": float(b)}
                                    for a, b in zip(r.speed_limit_s, r.speed_limit_mps)],
                      grade=[{"s_m": float(a), "grade": float(b)} for a, b in zip(r.grade_s, r.grade)])
        events: list[tuple[float, int, Any]] = []
        for row in ego_rows.iter_rows(named=True):
            events.append((float(row["t"]), 0, row))
        for t, objs in snaps:
            objs = [o for o in objs if o["id"] not in drop] + new_parked
            if t in lead_objs:
                objs.append(lead_objs[t])
            events.append((t, 1, objs))
        for t, sigs in signal_snapshots(timelines, fns, t0, t1):
            events.append((t, 2, sigs))
        for t, kind, payload in sorted(events, key=lambda e: (e[0], e[1])):
            if kind == 0:
                a = payload["a"]
                w.write_ego(t, payload["x"], payload["y"], payload["yaw"], payload["v"],
                            a if a is not None and math.isfinite(a) else None)
            elif kind == 1:
                w.write_obstacles(t, payload)
            else:
                w.write_signals(t, payload)
    return Variant(target, index, seed, varied, details)


def variant_paths(source: str | Path, out_dir: str | Path, n: int) -> list[Path]:
    """Where `make_variants` writes: ``out_dir/<source stem>_vNNN.mcap`` for NNN in 0..n-1."""
    width = max(3, len(str(n - 1)))
    return [Path(out_dir) / f"{Path(source).stem}_v{i:0{width}d}.mcap" for i in range(n)]


def make_variants(source: str | Path, out_dir: str | Path, n: int, seed: int) -> list[Variant]:
    """Write ``n`` variants of ``source`` into ``out_dir`` (`variant_paths`), each atomically."""
    if n < 1:
        raise UserError("--variants", f"must be >= 1, got {n}")
    source = Path(source)
    drive = read_drive(source)
    if drive.ego.height < 2:
        raise UserError(source, "the ego track has fewer than 2 samples")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    return [write_variant(drive, path, i, seed, source.name)
            for i, path in enumerate(variant_paths(source, out_dir, n))]
