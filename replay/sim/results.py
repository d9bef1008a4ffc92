"""The results table of a replay (schema in docs/ARCHITECTURE.md) and how each column is measured.

An engine (closed or open loop, or the logged ego) produces a `DriverTrace`: the executed
``t, s, l, x, y, yaw, v, a`` of one driver plus what its planner reported. `driver_table` turns
a trace into rows of the table: grade from the route, jerk, the `planner.energy.power_split` of
the executed motion, and the interaction with the recorded world (gap, time to collision,
footprint collision, red-light crossing). The same measurement is applied to every driver, so
no planner can report its own numbers.

Geometry conventions: ``x, y`` of the ego and of obstacles are the centres of their footprints;
the ego footprint is ``vehicle.length_m x vehicle.width_m``. Gap and time to collision are
measured along the route (obstacles are projected onto the route once), collisions in the
world frame with an oriented-box separating-axis test.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import polars as pl

from planner.energy import power_split
from planner.errors import UserError
from planner.route import Route
from planner.types import Diagnostics, Phase
from planner.vehicle import Vehicle
from replay.logs.format import MAX_EGO_GAP_S
from replay.fast_construct import instance
from replay.logs.drive import Drive
from replay.sim.responsibility import entry_unavoidable
from replay.logs.route_geometry import project_path, project_windowed, route_heading  # noqa: F401 - re-exported
from planner.footprint import box_distance, boxes_overlap  # noqa: F401 - boxes_overlap re-exported

DRIVERS = ("ehmpp", "baseline", "logged")
TIMING_COLUMNS = ("cycle_ms", "path_dp_ms", "path_qp_ms", "speed_dp_ms", "speed_qp_ms")
# stage_ms keys of planner Diagnostics for each timing column (cycle_ms is measured by the engine)
STAGE_KEYS = {"path_dp_ms": "path_dp", "path_qp_ms": "path_qp", "speed_dp_ms": "speed_dp",
              "speed_qp_ms": "speed_qp"}

SCHEMA: dict[str, pl.DataType] = {
    "driver": pl.Utf8, "tick": pl.Int64, "t": pl.Float64,
    "s": pl.Float64, "l": pl.Float64, "x": pl.Float64, "y": pl.Float64, "yaw": pl.Float64,
    "v": pl.Float64, "a": pl.Float64, "jerk": pl.Float64, "grade": pl.Float64, "phase": pl.Utf8,
    "traction_w": pl.Float64, "regen_w": pl.Float64, "friction_w": pl.Float64,
    "aux_w": pl.Float64, "battery_w": pl.Float64,
    "gap_m": pl.Float64, "ttc_s": pl.Float64, "clearance_m": pl.Float64, "collision": pl.Boolean,
    "collision_at_fault": pl.Boolean, "red_violation": pl.Boolean,
    "fallback_rung": pl.Int64,
    "cycle_ms": pl.Float64, "path_dp_ms": pl.Float64, "path_qp_ms": pl.Float64,
    "speed_dp_ms": pl.Float64, "speed_qp_ms": pl.Float64,
}
COLUMNS = tuple(SCHEMA)

# |a| below this (m/s^2) is "cruise" when a phase is derived from the sign of a (logged driver).
PHASE_DEADBAND_MPS2 = 0.05


@dataclass
class DriverTrace:
    """What one driver did, tick by tick, before measurement (arrays of equal length n).

    ``a[k]`` is the acceleration applied over ``[t[k], t[k+1]]``. ``timings`` maps timing column
    names to arrays (NaN = not measured). ``completed``/``behind_m`` as in run.json.
    """

    driver: str
    t: np.ndarray
    s: np.ndarray
    l: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    a: np.ndarray
    phase: list[str]
    fallback_rung: np.ndarray
    timings: dict[str, np.ndarray] = field(default_factory=dict)
    completed: bool = True
    behind_m: float = 0.0
    end_reason: str = "log_end"  # route_end | log_end
    qp_solver: str | None = None  # the planner's QP backend (`planner.pj_backends`); None: none / not a planner

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass
class PlanSnapshot:
    """Compact copy of one plan (for the Rerun recording): arrays float32, times from ``t0``."""

    t0: float
    t: np.ndarray
    s: np.ndarray
    l: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    a: np.ndarray
    phase: str
    fallback_rung: int
    fallback_reason: str | None = None
    decisions: dict[str, str] = field(default_factory=dict)
    # float32 copy of the plan's Diagnostics (lattice, DP path, corridor, ST regions, DP/QP speed
    # profiles) on every `DETAIL_EVERY`-th tick and every fallback tick; None on the others.
    diagnostics: Diagnostics | None = None

    def __reduce__(self) -> tuple:
        # Pickled (to a plan spool, between processes) as one float32 buffer holding the eight
        # trajectory arrays and the diagnostics' arrays (`_pack_snapshot`): a pickled ndarray
        # costs several us each way, and a replay writes ~10^4 plans and reads them all back
        # for the recording. Same values, dtypes and shapes.
        packed = _pack_snapshot(self)
        if packed is not None:
            return packed
        # ragged or non-float32 arrays (a snapshot built by hand): field by field
        return (PlanSnapshot, (self.t0, *(getattr(self, name) for name in _SNAPSHOT_ROWS), self.phase,
                               self.fallback_rung, self.fallback_reason, self.decisions, self.diagnostics))


_SNAPSHOT_ROWS = ("t", "s", "l", "x", "y", "yaw", "v", "a")


_F32 = np.dtype(np.float32)


def _is_f32(arr: Any) -> bool:
    """A plain C-ordered float32 ndarray (what a buffer slice gives back exactly)."""
    return type(arr) is np.ndarray and arr.dtype is _F32 and arr.flags.c_contiguous


def _pack_diagnostics(diag: Any) -> tuple[dict[str, Any], list[tuple], list[tuple], list[np.ndarray]] | None:
    """(instance dict without its float32 arrays, [(field, shape)], [(region index, key, shape)]
    of the `Diagnostics.st_obstacles` regions' arrays, the arrays in that order), or None when
    ``diag`` holds an array of another kind (then it is pickled as it is)."""
    if type(diag) is not Diagnostics:
        return None
    state = dict(diag.__dict__)
    fields, regions_spec, arrays = [], [], []
    for name, val in state.items():
        if isinstance(val, np.ndarray):
            if not _is_f32(val):
                return None
            fields.append((name, val.shape))
            arrays.append(val)
    for name, _ in fields:
        state[name] = None
    regions = state.get("st_obstacles")
    if regions:
        if type(regions) is not list or any(type(r) is not dict for r in regions):
            return None
        stripped = []
        for i, region in enumerate(regions):
            region = dict(region)
            for key, val in region.items():
                if isinstance(val, np.ndarray):
                    if not _is_f32(val):
                        return None
                    regions_spec.append((i, key, val.shape))
                    arrays.append(val)
                    region[key] = None
            stripped.append(region)
        state["st_obstacles"] = stripped
    return state, fields, regions_spec, arrays


def _pack_snapshot(snap: PlanSnapshot) -> tuple | None:
    """`PlanSnapshot.__reduce__` with all arrays in one buffer, or None when its trajectory
    arrays are not float32 vectors of one length."""
    rows = [getattr(snap, name) for name in _SNAPSHOT_ROWS]
    shape = getattr(rows[0], "shape", None)
    # (any strides: the rows are copied into the buffer and come back C-ordered, same values)
    if shape is None or len(shape) != 1 or any(type(r) is not np.ndarray or r.dtype is not _F32 or r.shape != shape
                                               for r in rows):
        return None
    head = (snap.t0, rows[0].size, snap.phase, snap.fallback_rung, snap.fallback_reason, snap.decisions)
    packed = _pack_diagnostics(snap.diagnostics)
    if packed is None:
        return (_snapshot_from_buffer, (*head, bytearray(np.concatenate(rows)), snap.diagnostics))
    state, fields, regions_spec, arrays = packed
    buffer = bytearray(np.concatenate([*rows, *(a.reshape(-1) for a in arrays)]))
    return (_snapshot_from_buffer, (*head, buffer, None, state, fields, regions_spec))


def _snapshot_from_buffer(t0: float, n: int, phase: str, fallback_rung: int, fallback_reason: str | None,
                          decisions: dict[str, str], buffer: bytearray, diagnostics: Diagnostics | None,
                          diag_state: dict[str, Any] | None = None, fields: list[tuple] = (),
                          regions_spec: list[tuple] = ()) -> PlanSnapshot:
    """`_pack_snapshot`'s inverse: the arrays are (writable) views of the unpickled buffer;
    with ``diag_state`` the diagnostics are rebuilt as pickle would rebuild them (no __init__)."""
    flat = np.frombuffer(buffer, dtype=np.float32)
    if diag_state is not None:
        off = 8 * n
        for name, shape in fields:
            size = math.prod(shape)
            diag_state[name] = flat[off:off + size].reshape(shape)
            off += size
        for i, key, shape in regions_spec:
            size = math.prod(shape)
            diag_state["st_obstacles"][i][key] = flat[off:off + size].reshape(shape)
            off += size
        diagnostics = instance(Diagnostics, diag_state)
    return PlanSnapshot(t0, *flat[:8 * n].reshape(8, n), phase=phase, fallback_rung=fallback_rung,
                        fallback_reason=fallback_reason, decisions=decisions, diagnostics=diagnostics)


# Ticks between plans kept with their full diagnostics (the Rerun recording shows the latest).
# Every tick would cost ~6 KB x 27k plans for the default log; every 5th (0.5 s) is ~30 MB.
DETAIL_EVERY = 5


@dataclass
class ReplayResult:
    """Everything one replay produced, in memory.

    ``table``: the results table (`SCHEMA`). ``drivers``: per driver ``{completed, behind_m,
    end_reason, ticks}``. ``plans``: per planner the `PlanSnapshot` of every tick (or full
    `Trajectory` objects when the engine was asked to keep them). ``open_loop``: per tick and
    horizon plan-vs-log errors (open-loop mode only). ``timing_s``: wall-clock seconds per stage.
    """

    table: pl.DataFrame
    drivers: dict[str, dict[str, Any]]
    mode: str
    dt: float
    plans: dict[str, list[Any]] = field(default_factory=dict)
    open_loop: pl.DataFrame | None = None
    timing_s: dict[str, float] = field(default_factory=dict)
    oracle: dict[str, Any] | None = None  # `replay.sim.oracle.oracle_driver` info when asked for


def _f32(arr: Any) -> np.ndarray | None:
    """A new C-ordered float32 copy of ``arr`` (one copy: the conversion is the copy)."""
    return None if arr is None else np.array(arr, dtype=np.float32, order="C")


_DIAG_ARRAYS = ("lattice_s", "lattice_l", "dp_path_s", "dp_path_l", "corridor_s", "corridor_lo",
                "corridor_hi", "qp_path_s", "qp_path_l", "speed_dp_t", "speed_dp_s", "speed_qp_t",
                "speed_qp_s", "speed_limit")


def compact_diagnostics(diag: Diagnostics) -> Diagnostics:
    """float32 copy of what the recording draws (no solver internals, no stage timings: those
    are in the results table)."""
    arrays = {name: _f32(getattr(diag, name, None)) for name in _DIAG_ARRAYS}
    regions = [{k: (_f32(v) if isinstance(v, np.ndarray) else v) for k, v in r.items()}
               for r in (diag.st_obstacles or [])]
    return Diagnostics(phase=diag.phase, fallback_rung=diag.fallback_rung,
                       fallback_reason=diag.fallback_reason, st_obstacles=regions,
                       st_decisions=dict(diag.st_decisions or {}), targets=dict(diag.targets or {}),
                       **arrays)


def snapshot(traj: Any, t0: float, rung: int, *, detail: bool = False) -> PlanSnapshot:
    """Compact float32 copy of a `planner.types.Trajectory`; with ``detail`` also of its
    diagnostics (`compact_diagnostics`)."""
    diag = traj.diagnostics
    tt = np.asarray(traj.t, dtype=float)
    rows = (tt - tt[0], traj.s, traj.l, traj.x, traj.y, traj.yaw, traj.v, traj.a)
    try:  # one float32 conversion for the eight arrays (rows of one block), not eight
        block = np.array(rows, dtype=np.float32)
    except ValueError:  # ragged (a user's planner): one array each
        block = None
    arrays = list(block) if block is not None and block.ndim == 2 else [_f32(r) for r in rows]
    return PlanSnapshot(t0, *arrays, phase=phase_str(traj.phase), fallback_rung=int(rung),
                        fallback_reason=getattr(diag, "fallback_reason", None),
                        decisions=dict(getattr(diag, "st_decisions", {}) or {}),
                        diagnostics=compact_diagnostics(diag) if detail and diag is not None else None)


def phase_str(phase: Any) -> str:
    return phase.value if isinstance(phase, Phase) else str(phase)


def phase_from_accel(a: np.ndarray) -> list[str]:
    """Phase of each sample from the sign of a (dead band `PHASE_DEADBAND_MPS2`)."""
    out = np.full(a.shape, Phase.CRUISE.value, dtype=object)
    out[a > PHASE_DEADBAND_MPS2] = Phase.ACCELERATE.value
    out[a < -PHASE_DEADBAND_MPS2] = Phase.DECELERATE.value
    return list(out)


# ---------------------------------------------------------------------------------------------
# World interaction

GAP_RANGE_M = 250.0  # obstacles further than this (straight line) are not "ahead" for gap/TTC
# A contact with an object first seen less than this before it is not the ego's fault (the
# recorded world is not reactive: a recorded cut-in can appear on top of a replayed ego).
APPEARED_WITHIN_S = 1.0
# Missing from the snapshots for up to this long (a perception dropout), an object's history
# is still one track for the responsibility rule (`replay.sim.responsibility`).
MISSING_BRIDGE_S = 1.0


@dataclass
class ObstacleTrack:
    """All recorded obstacle rows as arrays, grouped by snapshot (built once per drive)."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    length: np.ndarray
    width: np.ndarray
    first_t: np.ndarray  # time the object's id was first seen
    starts: np.ndarray  # row offset of each snapshot (len = n_snapshots + 1)
    oid: np.ndarray | None = None  # integer code of each row's object id (None: not known)


def obstacle_track(drive: Drive) -> ObstacleTrack:
    """The obstacle rows of ``drive`` sorted by snapshot, with the row range of each snapshot."""
    obs = drive.obstacles
    times = np.asarray(drive.obstacle_times, float)
    if obs.height == 0 or times.size == 0:
        z = np.zeros(0)
        return ObstacleTrack(z, z, z, z, z, z, z, np.zeros(times.size + 1, np.int64))
    obs = obs.sort("t", maintain_order=True).with_columns(
        pl.col("t").min().over("id").alias("_first_t"), pl.col("id").rank("dense").alias("_oid"))
    snap = np.clip(np.searchsorted(times, obs["t"].to_numpy(), side="left"), 0, times.size - 1)
    col = lambda c: obs[c].to_numpy().astype(float)  # noqa: E731
    return ObstacleTrack(x=col("x"), y=col("y"), yaw=col("yaw"), v=col("v"), length=col("length"),
                         width=col("width"), first_t=col("_first_t"),
                         starts=np.searchsorted(snap, np.arange(times.size + 1), side="left"),
                         oid=obs["_oid"].to_numpy().astype(np.int64))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _entered_unavoidably(track: ObstacleTrack, r0: int, k0: int, snap: np.ndarray, t: np.ndarray,
                         x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray, vehicle: Vehicle) -> bool:
    """`replay.sim.responsibility.entry_unavoidable` for the object of row ``r0`` in contact at
    tick ``k0``: its rows on the ticks from its first perception to ``k0``."""
    ticks, rows = [], []
    for k in range(k0, -1, -1):
        if snap[k] < 0:
            break
        lo, hi = track.starts[snap[k]], track.starts[snap[k] + 1]
        r = np.flatnonzero(track.oid[lo:hi] == track.oid[r0])
        if r.size == 0:
            if t[ticks[-1]] - t[k] > MISSING_BRIDGE_S:  # gone for longer than a dropout
                break
            continue
        ticks.append(k)
        rows.append(lo + int(r[0]))
    ticks, rows = np.array(ticks[::-1]), np.array(rows[::-1])
    ok, _ = entry_unavoidable(x[ticks], y[ticks], yaw[ticks], v[ticks], track.x[rows], track.y[rows],
                              track.yaw[rows], track.v[rows], track.length[rows], track.width[rows],
                              vehicle.length_m, vehicle.width_m, vehicle.max_decel_mps2, t=t[ticks])
    return ok


def interaction(track: ObstacleTrack, obstacle_times: np.ndarray, route: Route, t: np.ndarray,
                s: np.ndarray, l: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                v: np.ndarray, vehicle: Vehicle
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per tick: gap to the nearest obstacle ahead in the ego's corridor (NaN if none), time to
    collision with it (NaN if not closing), whether the ego footprint overlaps any obstacle,
    whether one of the overlaps is the ego's fault, and the clearance: the least footprint-to-
    footprint distance to any obstacle within `GAP_RANGE_M`, in any direction (NaN if none).

    One geometry for all of them (`planner.footprint`): a contact is `boxes_overlap`, the
    clearance is `box_distance` (0 exactly on the ticks with a contact), and the gap is the
    footprint distance to the nearest obstacle ahead in the corridor, so it is never negative
    without a contact (during one it is the longitudinal overlap along the route, <= 0).

    At fault = the ego ran into the object: NOT (the object's centre is behind the ego's centre
    along the ego's heading, i.e. recorded traffic drove into the ego from behind) and NOT (the
    object was first seen less than `APPEARED_WITHIN_S` before, i.e. a recorded cut-in or spawn
    on top of a replayed ego that is not where the recorded ego was) and NOT (it entered the
    ego's strip inside the ego's stopping distance relative to it, or beside it:
    `replay.sim.responsibility`, a cut-in alongside or a pedestrian stepping out too close).

    Each tick meets the latest obstacle snapshot at or before its own time (the recorded world,
    not reactive). Obstacles within `GAP_RANGE_M` are projected onto the route in a window
    around the ego's own station (so a self-approaching route cannot confuse branches). An
    obstacle is in the corridor when its lateral extent along the route (from its yaw relative
    to the route) overlaps the ego's. TTC = gap / closing speed, with the obstacle's speed projected on the
    route direction.
    """
    n = t.size
    gap = np.full(n, np.nan)
    ttc = np.full(n, np.nan)
    coll = np.zeros(n, dtype=bool)
    fault = np.zeros(n, dtype=bool)
    clear = np.full(n, np.nan)
    if n == 0 or track.x.size == 0:
        return gap, ttc, coll, fault, clear
    snap = np.searchsorted(obstacle_times, t, side="right") - 1
    has = snap >= 0
    snap_c = np.clip(snap, 0, len(obstacle_times) - 1)
    lo = np.where(has, track.starts[snap_c], 0)
    cnt = np.where(has, track.starts[snap_c + 1], 0) - lo
    total = int(cnt.sum())
    if total == 0:
        return gap, ttc, coll, fault, clear
    tick = np.repeat(np.arange(n), cnt)
    row = np.repeat(lo, cnt) + (np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt))
    dist = np.hypot(track.x[row] - x[tick], track.y[row] - y[tick])
    near = dist < GAP_RANGE_M
    tick, row = tick[near], row[near]
    if tick.size == 0:
        return gap, ttc, coll, fault, clear
    L, W = vehicle.length_m, vehicle.width_m
    dist_pairs = box_distance(x[tick], y[tick], yaw[tick], L, W, track.x[row], track.y[row],
                              track.yaw[row], track.length[row], track.width[row])
    coll_pairs = dist_pairs <= 0.0
    np.logical_or.at(coll, tick, coll_pairs)
    clear_t = np.full(n, np.inf)
    np.minimum.at(clear_t, tick, dist_pairs)
    clear = np.where(np.isfinite(clear_t), clear_t, np.nan)
    ahead = ((track.x[row] - x[tick]) * np.cos(yaw[tick]) + (track.y[row] - y[tick]) * np.sin(yaw[tick])) >= 0
    seen = (t[tick] - track.first_t[row]) >= APPEARED_WITHIN_S
    np.logical_or.at(fault, tick, coll_pairs & ahead & seen)
    onset = coll & ~np.concatenate([[False], coll[:-1]])
    if track.oid is not None:
        for k0 in np.flatnonzero(onset & fault):
            hit = (tick == k0) & coll_pairs & ahead & seen
            fault[k0] = not all(_entered_unavoidably(track, row[j], k0, snap, t, x, y, yaw, v, vehicle)
                                for j in np.flatnonzero(hit))
    # a contact keeps the cause of its first tick (the car from behind ends up ahead of centre)
    run_id = np.cumsum(onset) - 1
    fault = coll & fault[np.flatnonzero(onset)][np.maximum(run_id, 0)] if onset.any() else fault
    so, lo_ = project_windowed(route, track.x[row], track.y[row], s[tick] - 30.0,
                               s[tick] + GAP_RANGE_M + 30.0)
    rel = _wrap(track.yaw[row] - route_heading(route, so))
    ds = so - s[tick]
    dl = lo_ - l[tick]
    c, sn = np.abs(np.cos(rel)), np.abs(np.sin(rel))
    half_long = 0.5 * (track.length[row] * c + track.width[row] * sn)
    half_lat = 0.5 * (track.length[row] * sn + track.width[row] * c)
    in_corr = (np.abs(dl) < W / 2 + half_lat) & (ds > 0)
    g = np.where(in_corr, np.where(coll_pairs, np.minimum(ds - L / 2 - half_long, 0.0), dist_pairs), np.inf)
    # nearest per tick: sort by (tick, gap) and take the first of each tick
    order = np.lexsort((g, tick))
    first = np.ones(order.size, dtype=bool)
    first[1:] = tick[order][1:] != tick[order][:-1]
    sel = order[first]
    sel = sel[np.isfinite(g[sel])]
    tk = tick[sel]
    gap[tk] = g[sel]
    closing = v[tk] - track.v[row[sel]] * np.cos(rel[sel])
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc[tk] = np.where(closing > 1e-6, np.maximum(g[sel], 0.0) / closing, np.nan)
    return gap, ttc, coll, fault, clear


def red_violations(drive: Drive, t: np.ndarray, s: np.ndarray, vehicle: Vehicle) -> np.ndarray:
    """True on the tick at which the ego's front (s + length/2) passes a stop line whose signal
    is red in the snapshot in force at that tick."""
    out = np.zeros(t.size, dtype=bool)
    sig = drive.signals
    if sig.height == 0 or t.size < 2:
        return out
    front = s + vehicle.length_m / 2
    for sid, s_m in sig.select("id", "s_m").unique().sort("id", "s_m").iter_rows():
        k = np.nonzero((front[:-1] < s_m) & (front[1:] >= s_m))[0] + 1
        for i in k:
            if t[i] - t[i - 1] > MAX_EGO_GAP_S:
                continue  # a jump across a hole in the log (--recover): no crossing was seen
            for sg in drive.signals_at(float(t[i])):
                if sg.id == sid and sg.state == "red" and abs(sg.s_m - s_m) < 1e-9:
                    out[i] = True
    return out


# ---------------------------------------------------------------------------------------------
# Building the table

def driver_table(trace: DriverTrace, drive: Drive, vehicle: Vehicle,
                 track: ObstacleTrack | None = None) -> pl.DataFrame:
    """Measure a `DriverTrace` into rows of the results table (`SCHEMA`)."""
    n = len(trace)
    t, v, a, s = trace.t, trace.v, trace.a, trace.s
    grade = drive.route.grade_at(s) if n else np.zeros(0)
    jerk = np.zeros(n)
    if n > 1:
        jerk[1:] = np.diff(a) / np.diff(t)
    split = power_split(v, a, grade, vehicle)
    track = obstacle_track(drive) if track is None else track
    gap, ttc, coll, fault, clear = interaction(track, np.asarray(drive.obstacle_times, float), drive.route, t, s, trace.l,
                                 trace.x, trace.y, trace.yaw, v, vehicle)
    red = red_violations(drive, t, s, vehicle)
    cols: dict[str, Any] = {
        "driver": [trace.driver] * n, "tick": np.arange(n, dtype=np.int64), "t": t,
        "s": s, "l": trace.l, "x": trace.x, "y": trace.y, "yaw": trace.yaw, "v": v, "a": a,
        "jerk": jerk, "grade": np.asarray(grade, float), "phase": list(trace.phase),
        "traction_w": split.traction_w, "regen_w": split.regen_w,
        "friction_w": split.friction_w, "aux_w": np.broadcast_to(split.aux_w, (n,)).copy(),
        "battery_w": split.battery_w, "gap_m": gap, "ttc_s": ttc, "clearance_m": clear, "collision": coll,
        "collision_at_fault": fault, "red_violation": red, "fallback_rung": np.asarray(trace.fallback_rung, np.int64),
    }
    for name in TIMING_COLUMNS:
        cols[name] = np.asarray(trace.timings.get(name, np.full(n, np.nan)), float)
    df = pl.DataFrame(cols, schema=SCHEMA)
    # NaN means "none" in the arrays above; the table uses null for it.
    return df.with_columns([pl.col(c).fill_nan(None) for c in ("gap_m", "ttc_s", "clearance_m", *TIMING_COLUMNS)])


def logged_trace(drive: Drive) -> DriverTrace:
    """The recorded ego as the driver ``logged``: its samples as they are, s/l by projecting the
    path onto the route, a from the log where present, else differentiated from v."""
    ego = drive.ego.sort("t")
    t = ego["t"].to_numpy().astype(float)
    v = ego["v"].to_numpy().astype(float)
    a_log = ego["a"].fill_null(np.nan).to_numpy().astype(float)
    # differentiated within each stretch between holes (--recover): never across one
    a_diff = np.zeros_like(v)
    cuts = np.concatenate([[0], np.flatnonzero(np.diff(t) > MAX_EGO_GAP_S) + 1, [t.size]])
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        if hi - lo > 1:
            a_diff[lo:hi] = np.gradient(v[lo:hi], t[lo:hi])
    a = np.where(np.isfinite(a_log), a_log, a_diff)
    x = ego["x"].to_numpy().astype(float)
    y = ego["y"].to_numpy().astype(float)
    s, l = project_path(drive.route, x, y)
    n = t.size
    return DriverTrace(driver="logged", t=t, s=s, l=l, x=x, y=y,
                       yaw=ego["yaw"].to_numpy().astype(float), v=v, a=a,
                       phase=phase_from_accel(a), fallback_rung=np.zeros(n, np.int64),
                       timings={}, completed=True, behind_m=0.0, end_reason="log_end")


def build_table(traces: list[DriverTrace], drive: Drive, vehicle: Vehicle,
                logged: DriverTrace | None = None,
                parts: Mapping[str, pl.DataFrame] | None = None) -> pl.DataFrame:
    """Results table of several drivers (rows ordered by driver as given, then tick).
    ``parts``: drivers' rows made already (`driver_table` of the same trace, drive and vehicle,
    e.g. in the process that replayed the driver), used as they are. ``logged`` is accepted for
    symmetry with the engines and unused."""
    parts = parts or {}
    track = obstacle_track(drive) if any(tr.driver not in parts for tr in traces) else None
    frames = [parts[tr.driver] if tr.driver in parts else driver_table(tr, drive, vehicle, track) for tr in traces]
    return pl.concat(frames, how="vertical") if frames else pl.DataFrame(schema=SCHEMA)


def plan_tick(planner: Any, request: Any, driver: str, k: int, timings: dict[str, np.ndarray],
              rung: np.ndarray, plans: list[Any], keep_plans: str) -> Any:
    """Plan tick ``k`` (shared by the closed- and open-loop engines): time the call, record the
    stage timings and fallback rung in row ``k``, keep the plan as ``keep_plans`` asks
    (compact snapshot, the full Trajectory or nothing), and return the Trajectory."""
    c0 = time.perf_counter()
    try:
        plan = planner.plan(request)
    except UserError:  # e.g. a user's planner that failed: already one line naming it
        raise
    except Exception as err:  # a planner crash is a bug: say where it happened
        raise RuntimeError(f"planner {driver!r} failed at tick {k} (t={request.t:.2f} s): {err!r}") from err
    timings["cycle_ms"][k] = (time.perf_counter() - c0) * 1e3
    diag = plan.diagnostics
    for col, key in STAGE_KEYS.items():
        if key in diag.stage_ms:
            timings[col][k] = float(diag.stage_ms[key])
    rung[k] = r = int(diag.fallback_rung)
    if keep_plans == "compact":
        plans.append(snapshot(plan, request.t, r, detail=k % DETAIL_EVERY == 0 or r > 0))
    elif keep_plans == "full":
        plans.append(plan)
    return plan
