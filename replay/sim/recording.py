"""The Rerun recording (``replay.rrd``) of a replay: the recorded world, what each driver did and
planned, time series that overlay the drivers, a summary, and an embedded side-by-side blueprint.

Plain data in: a `Drive`, the results table (docs/ARCHITECTURE.md), per planner driver the plan of
each tick (`planner.types.Trajectory` with `Diagnostics`, the engine's compact `PlanSnapshot`, or
None) and the metrics dict. Everything time-varying is sent in columns (`send_columns`), never row
by row, so a 13,700-tick x 3-driver replay is written in a few seconds.

Entity layout (``D`` is ``ehmpp``, ``baseline`` or ``logged``):

* ``/world/route/{centerline,lane_edges,lane_dividers}`` static; ``/world/obstacles`` oriented
  box outlines per obstacle snapshot; ``/world/signals`` a point per stop line coloured by state
  with a label, ``/world/signals/stop_lines`` the stop lines across the road.
* ``/D/ego/footprint`` per tick, ``/D/ego/trace`` (static: the whole driven path),
  ``/D/plan/path`` the planned path per plan tick.
* ``/D/sl/{lattice,dp_path,corridor,qp_path}``: the path stage in its own 2D space,
  ``/D/st/{obstacles,dp,qp}``: the speed stage in its own 2D space.
* ``/D/series/<name>`` scalar series (`SERIES`), ``/D/events`` text log (phase changes INFO,
  fallbacks WARN, collisions and red-light crossings ERROR).
* ``/summary/accel_histogram/D`` bar charts, ``/summary/comparison`` Markdown table.

Timelines: ``drive_time`` (duration, seconds from the log start) and ``tick`` (per-driver tick
index). World data has no tick of its own: each snapshot gets the first tick of the reference
driver (the first planner present) at or after its time, which is the tick whose planning
request first saw it (`Drive.obstacles_at` takes the latest snapshot at or before t). No
wall-clock timeline (`set_log_time_enabled(False)`), so two writes of the same inputs compare
equal with ``rerun rrd compare``.

Display conventions (geometry only; the series carry the table's values unchanged):

* Rerun's 2D view draws +y downwards (rerun-io/rerun#1387, open in 0.41). A map drawn that way is
  mirrored (left turns look like right turns), so every 2D entity is logged with its vertical
  coordinate negated: world ``(x, -y)``, SL ``(s - s_ego, -l)`` (left of travel is up), ST
  ``(t * ST_T_SCALE, -s)`` (further along is up).
* SL stations are relative to the ego's route station at that tick, so the SL space stays
  around the origin instead of sliding along a multi-kilometre route.
* ST time is stretched by `ST_T_SCALE` (10 units per second): the 2D view keeps a 1:1 aspect,
  and an 8 s horizon next to 100+ m of distance would otherwise be a sliver.
* The path DP lattice, DP path, corridor, ST regions and speed DP profile exist only for plans
  that are full `Trajectory` objects (engine option ``keep_plans="full"``). The engine's default
  compact `PlanSnapshot` carries the executed plan only: the recording then draws its path,
  its (s, l) in the SL space and its (t, s) in the ST space.
* ST region outlines go through every `ST_KNOT_STEP`-th knot and the last one.
* Oriented boxes are closed `LineStrips2D` outlines: `Boxes2D` in 0.41 has centres and half
  sizes but no rotation, and obstacles and the ego are rarely axis-aligned.

Columns are sent in chunks of at most `CHUNK_MAX_BYTES` / `CHUNK_MAX_ROWS` (see there).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import polars as pl
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from replay.atomic import atomic_path
from replay.logs.drive import Drive

APPLICATION_ID = "ehmpp"
DRIVER_ORDER = ("ehmpp", "baseline", "logged")
PLANNER_DRIVERS = ("ehmpp", "baseline")
DRIVER_COLORS: dict[str, tuple[int, int, int]] = {
    "ehmpp": (46, 160, 67),  # green
    "baseline": (255, 127, 14),  # orange
    "logged": (140, 140, 140),  # grey
    "oracle": (30, 30, 30),  # near black: the clairvoyant energy-optimal bound
}
OTHER_COLOR = (31, 119, 180)
DRIVER_TITLES = {"ehmpp": "EHMPP", "baseline": "Baseline", "logged": "Logged"}
# Ego footprint when the caller gives none: the default vehicle preset (bolt_2020) footprint.
DEFAULT_EGO_SIZE_M = (4.5, 1.8)
ST_T_SCALE = 10.0  # display units per second of plan time in the ST space
# ST region outlines go through every n-th knot (and the last): 0.5 s apart at the planner's
# 0.1 s knots, visually the same region at a fifth of the points (they were most of the file).
ST_KNOT_STEP = 5
PHASE_CODES = {"decelerate": -1.0, "cruise": 0.0, "accelerate": 1.0}
# Shared histogram bins when the metrics carry none (metrics.histogram's defaults).
HIST_EDGES = tuple(float(x) for x in np.round(np.arange(-5.0, 3.0 + 1e-9, 0.25), 10))

_STRIP_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE  # list<fixed_size_list<f32>[2]>


@dataclass(frozen=True)
class Series:
    """One scalar time series per driver: entity ``/D/series/<name>``."""

    name: str
    label: str
    unit: str


# Order = order of the time-series panels in the blueprint.
SERIES: tuple[Series, ...] = (
    Series("speed", "speed", "m/s"),
    Series("acceleration", "acceleration", "m/s²"),
    Series("jerk", "jerk", "m/s³"),
    Series("battery_power", "battery power", "kW"),
    Series("net_energy", "cumulative net battery energy", "Wh"),
    Series("regen_recovered", "cumulative regen recovered", "Wh"),
    Series("gap", "gap to lead", "m"),
    Series("phase", "motion phase (-1 decel, 0 cruise, +1 accel)", "code"),
    Series("cycle_ms", "planner cycle time", "ms"),
)
STAGE_SERIES = (("path_dp_ms", "path DP"), ("path_qp_ms", "path QP"),
                ("speed_dp_ms", "speed DP"), ("speed_qp_ms", "speed QP"))


def to_display(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, 2) float32 display coordinates of a 2D point set: ``(a, -b)`` (Rerun's 2D +y is down)."""
    return np.column_stack([np.asarray(a, np.float32), -np.asarray(b, np.float32)])


# ---------------------------------------------------------------------------------------------
# Public API

def recording_id_for(log_path: str | Path, options: Mapping[str, Any]) -> str:
    """A stable recording id (UUID5) for a replay of ``log_path`` with ``options``.

    Derived from the log's content hash (SHA-256; its name alone if the file cannot be read)
    and the options as canonical JSON, so the same log and options always give the same id.
    """
    p = Path(log_path)
    h = hashlib.sha256()
    try:
        with p.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        content = h.hexdigest()
    except OSError:
        content = "unreadable"
    key = json.dumps({"name": p.name, "content": content, "options": dict(options)},
                     sort_keys=True, default=str, separators=(",", ":"))
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "ehmpp-replay:" + key))


def write_recording(path: str | Path, drive: Drive, table: Any,
                    plans: Mapping[str, Sequence[Any]] | Any = None,
                    metrics: Mapping[str, Any] | None = None, *, recording_id: str | None = None,
                    plan_stride: int = 1, ego_size: tuple[float, float] | None = None) -> Path:
    """Write the Rerun recording of a replay to ``path`` atomically; returns ``path``.

    ``table``: the results table (one row per tick per driver). ``plans[driver][i]``: the plan of
    that driver's i-th tick (rows sorted by tick); a `Trajectory` (all stages drawn), a compact
    `PlanSnapshot` (path and speed profile only) or None; a list shorter than the driver's ticks
    means no plan for the last ticks (the engine stops planning on arrival). ``metrics``: the
    metrics.json dict (comparison table and histograms), optional. ``plan_stride``: draw the
    plans of every n-th tick only (the series and footprints are always every tick).
    ``ego_size``: (length, width) of the ego footprint in metres (default: `ego_size_for`).

    Also accepts the replay engine's call form ``write_recording(path, drive, result, metrics)``
    with a `ReplayResult` (anything with ``.table`` and ``.plans``) in place of ``table``.
    """
    if not isinstance(table, pl.DataFrame) and hasattr(table, "table"):
        # jobs.replay_job's form: (path, drive, result, metrics), so the third slot holds the metrics
        return write_replay_recording(path, drive, table, metrics if metrics is not None else plans,
                                      recording_id=recording_id, plan_stride=plan_stride,
                                      ego_size=ego_size)
    if plan_stride < 1:
        raise ValueError(f"plan_stride must be >= 1, got {plan_stride}")
    plans = plans or {}
    path = Path(path)
    parts = _split_drivers(table)
    for name, seq in plans.items():
        n = parts[name].height if name in parts else 0
        if seq is not None and len(seq) > n:
            raise ValueError(f"plans[{name!r}] has {len(seq)} entries for {n} ticks in the table")
    if recording_id is None:
        recording_id = recording_id_for(drive.path, {
            "ticks": {d: p.height for d, p in parts.items()},
            "window": [float(table["t"].min()), float(table["t"].max())] if table.height else None,
            "plan_stride": plan_stride})
    size = ego_size or ego_size_for(metrics)
    drivers = list(parts)
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        try:
            rec.save(tmp, default_blueprint=build_blueprint(drivers))
            rr.set_log_time_enabled(False, recording=rec)
            rr.set_log_tick_enabled(False, recording=rec)
            rec.send_recording_name(drive.name)
            rec.send_recording_start_time_nanos(int(drive.start_time_ns))
            _log_world(rec, drive, _reference_grid(parts))
            for name, part in parts.items():
                seq = plans.get(name) or []
                _log_driver(rec, name, part, size, _fallback_reasons(part, seq))
                if seq:
                    _log_plans(rec, name, part, seq, plan_stride)
            _log_summary(rec, parts, metrics)
            rec.flush()
        finally:
            rec.disconnect()  # finishes the file (footer) before atomic_path renames or removes it
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp made it private; a recording is for sharing
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def ego_size_for(metrics: Mapping[str, Any] | None) -> tuple[float, float]:
    """(length, width) of the ego: the preset named by metrics.json's ``vehicle`` when it is one,
    else the default preset's (`DEFAULT_EGO_SIZE_M`)."""
    name = (metrics or {}).get("vehicle") if isinstance(metrics, Mapping) else None
    if isinstance(name, str):
        from planner.vehicle import PRESETS  # planner is below replay: allowed
        veh = PRESETS.get(name)
        if veh is not None:
            return float(veh.length_m), float(veh.width_m)
    return DEFAULT_EGO_SIZE_M


def write_replay_recording(path: str | Path, drive: Drive, result: Any,
                           metrics: Mapping[str, Any] | None = None, **kwargs: Any) -> Path:
    """`write_recording` for a `replay.sim.results.ReplayResult` (its ``.table`` and ``.plans``)."""
    return write_recording(path, drive, result.table, getattr(result, "plans", None) or {},
                           metrics, **kwargs)


# ---------------------------------------------------------------------------------------------
# Blueprint

def build_blueprint(drivers: Sequence[str]) -> rrb.Blueprint:
    """Side by side: one column per planner (world + its SL and ST spaces), time series below
    overlaying every driver; a second tab with the summary and the event logs."""
    planners = [d for d in drivers if d in PLANNER_DRIVERS] or [d for d in drivers][:1]
    reference = [d for d in drivers if d not in planners]  # e.g. logged: drawn in every world view

    def column(d: str) -> rrb.Vertical:
        world = ["/world/**", f"/{d}/ego/**", f"/{d}/plan/**"] + [f"/{r}/ego/**" for r in reference]
        views: list[Any] = [rrb.Spatial2DView(origin="/", contents=world,
                                              name=f"{DRIVER_TITLES.get(d, d)}: world (y up)")]
        if d in PLANNER_DRIVERS:
            views.append(rrb.Horizontal(
                rrb.Spatial2DView(origin=f"/{d}/sl", name=f"{DRIVER_TITLES[d]}: path SL (s from ego, l up)",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[-10.0, 120.0], y_range=[-12.0, 12.0])),
                rrb.Spatial2DView(origin=f"/{d}/st", name=f"{DRIVER_TITLES[d]}: speed ST (x = t x {ST_T_SCALE:g}, s up)",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[-5.0, 85.0], y_range=[-250.0, 10.0]))))
        return rrb.Vertical(*views, row_shares=[3, 2][:len(views)], name=DRIVER_TITLES.get(d, d))

    def series_view(s: Series) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin="/", contents=[f"/{d}/series/{s.name}" for d in drivers],
                                  name=f"{s.label} [{s.unit}]")

    compare = rrb.Vertical(
        rrb.Horizontal(*[column(d) for d in planners]),
        rrb.Grid(*[series_view(s) for s in SERIES]),
        row_shares=[3, 2], name="Compare")
    stages = rrb.TimeSeriesView(origin="/", contents=[f"/{d}/series/stage_ms/**" for d in planners],
                                name="planner stage times [ms]")
    summary = rrb.Vertical(
        rrb.Horizontal(*[rrb.BarChartView(origin=f"/summary/accel_histogram/{d}",
                                          name=f"{DRIVER_TITLES.get(d, d)}: acceleration histogram (% of time)")
                         for d in drivers]),
        rrb.Horizontal(rrb.TextDocumentView(origin="/summary/comparison", name="comparison"),
                       *[rrb.TextLogView(origin=f"/{d}/events", name=f"{DRIVER_TITLES.get(d, d)}: events")
                         for d in drivers], stages),
        name="Summary")
    return rrb.Blueprint(rrb.Tabs(compare, summary), rrb.TimePanel(timeline="drive_time"),
                         collapse_panels=False)


# ---------------------------------------------------------------------------------------------
# Column helpers

def _split_drivers(table: pl.DataFrame) -> dict[str, pl.DataFrame]:
    """The table's rows per driver (sorted by tick), in DRIVER_ORDER then by name."""
    present = table["driver"].unique().to_list() if table.height else []
    order = [d for d in DRIVER_ORDER if d in present] + sorted(d for d in present if d not in DRIVER_ORDER)
    return {d: table.filter(pl.col("driver") == d).sort("tick") for d in order}


def _indexes(t: np.ndarray, tick: np.ndarray | None) -> list[rr.TimeColumn]:
    idx = [rr.TimeColumn("drive_time", duration=np.asarray(t, np.float64))]
    if tick is not None:
        idx.append(rr.TimeColumn("tick", sequence=np.asarray(tick, np.int64)))
    return idx


def _strips_array(strips: np.ndarray) -> pa.Array:
    """A LineStrip2D arrow array from an (n, k, 2) array of equal-length strips."""
    strips = np.asarray(strips, np.float32)
    if strips.ndim != 3 or strips.shape[-1] != 2:
        raise ValueError(f"expected (n, k, 2) strips, got shape {strips.shape}")
    lens = np.full(strips.shape[0], strips.shape[1], np.int32)
    return _flat_strips(strips[..., 0].reshape(-1), strips[..., 1].reshape(-1), lens)


def _box_outlines(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, length: np.ndarray,
                  width: np.ndarray) -> np.ndarray:
    """(n, 5, 2) closed outlines of oriented boxes (centre, yaw, length along yaw, width),
    in display coordinates."""
    c, s = np.cos(yaw), np.sin(yaw)
    hl, hw = np.asarray(length, float) / 2, np.asarray(width, float) / 2
    ux = np.array([1, -1, -1, 1, 1], float)
    uy = np.array([1, 1, -1, -1, 1], float)
    lx = hl[:, None] * ux[None, :]
    ly = hw[:, None] * uy[None, :]
    px = x[:, None] + lx * c[:, None] - ly * s[:, None]
    py = y[:, None] + lx * s[:, None] + ly * c[:, None]
    return np.stack([px, -py], axis=-1).astype(np.float32)


# Rows per chunk: the viewer compacts chunks up to ~384 KiB or 4096 rows ("live" profile of
# `rerun rrd optimize`); whole-column chunks of 13,700 plans (~9 MB) are far past that, and
# `rerun rrd verify` time grows with rows x values per chunk (minutes for such a file).
CHUNK_MAX_BYTES = 384 * 1024
CHUNK_MAX_ROWS = 4096


def _slice(v: Any, i0: int, i1: int) -> Any:
    if isinstance(v, pa.Array):
        return v.slice(i0, i1 - i0)
    return v[i0:i1]


def _send(rec: rr.RecordingStream, entity: str, archetype: Any, t: np.ndarray, tick: np.ndarray | None,
          counts: Sequence[int] | np.ndarray | None = None, value_bytes: float = 8.0, **cols: Any) -> None:
    """``send_columns`` of ``archetype.columns(**cols)`` over rows (times ``t``, ``tick``), row k
    holding ``counts[k]`` instances (default 1), in chunks of at most `CHUNK_MAX_BYTES` (about
    ``value_bytes`` per instance) and `CHUNK_MAX_ROWS` rows. Columns are sliced zero-copy."""
    n = len(t)
    if n == 0:
        return
    counts = np.ones(n, np.int64) if counts is None else np.asarray(counts, np.int64)
    starts = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=starts[1:])
    row_bytes = max(1.0, value_bytes * float(starts[-1]) / n)
    step = int(np.clip(CHUNK_MAX_BYTES // row_bytes, 1, CHUNK_MAX_ROWS))
    for r0 in range(0, n, step):
        r1 = min(n, r0 + step)
        i0, i1 = int(starts[r0]), int(starts[r1])
        part = archetype.columns(**{k: _slice(v, i0, i1) for k, v in cols.items()})
        rec.send_columns(entity, indexes=_indexes(t[r0:r1], None if tick is None else tick[r0:r1]),
                         columns=part.partition(counts[r0:r1]))


def _strip_bytes(strips: pa.Array) -> float:
    """Average bytes of one strip of a LineStrip2D array."""
    return 8.0 * len(strips.flatten()) / max(1, len(strips))


def _flat_strips(a: np.ndarray, b: np.ndarray, lens: np.ndarray) -> pa.Array:
    """A LineStrip2D arrow array from flat display coordinates and the length of each strip."""
    xy = np.empty(2 * a.size, np.float32)
    xy[0::2] = a
    xy[1::2] = b
    offsets = np.zeros(lens.size + 1, np.int32)
    np.cumsum(lens, out=offsets[1:])
    inner = pa.FixedSizeListArray.from_arrays(pa.array(xy, pa.float32()), type=_STRIP_TYPE.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets), inner, type=_STRIP_TYPE)


@dataclass
class _Rows:
    """Rows of a partitioned geometry column, collected cheaply per tick and converted in bulk.

    Each row holds items (strips, or one point set); an item is two raw 1-D arrays ``(a, b)``
    with an offset ``off`` subtracted from ``a``. At send time, all items are concatenated once
    and turned into display coordinates ``((a - off) * scale, -b)``; non-finite points are
    dropped (an item may end up empty, the row keeps its item count).
    """

    scale: float = 1.0
    rows: list[int] = field(default_factory=list)
    counts: list[int] = field(default_factory=list)
    a: list[np.ndarray] = field(default_factory=list)
    b: list[np.ndarray] = field(default_factory=list)
    off: list[float] = field(default_factory=list)
    rep: list[int] = field(default_factory=list)  # each a value stands for rep consecutive b values
    labels: list[str] = field(default_factory=list)
    colors: list[tuple[int, int, int]] = field(default_factory=list)

    def add(self, row: int, items: Sequence[tuple[Any, Any]], off: float = 0.0,
            labels: Sequence[str] | None = None,
            colors: Sequence[tuple[int, int, int]] | None = None, rep: int = 1) -> None:
        self.rows.append(row)
        self.counts.append(len(items))
        for a, b in items:
            self.a.append(a)
            self.b.append(b)
            self.off.append(off)
            self.rep.append(rep)
        if labels is not None:
            self.labels.extend(labels)
        if colors is not None:
            self.colors.extend(colors)

    def _display(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, item lengths) of all items in display coordinates, non-finite points dropped."""
        if not self.a:
            z = np.zeros(0, np.float32)
            return z, z, np.zeros(0, np.int32)
        a_lens = np.fromiter((len(v) for v in self.a), dtype=np.int64, count=len(self.a))
        a = np.concatenate(self.a).astype(np.float64, copy=False)
        b = np.concatenate(self.b).astype(np.float64, copy=False)
        reps = np.asarray(self.rep, np.int64)
        if (reps != 1).any():
            a = np.repeat(a, np.repeat(reps, a_lens))
        lens = a_lens * reps
        x = (a - np.repeat(np.asarray(self.off, np.float64), lens)) * self.scale
        y = -b
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.all():
            item = np.repeat(np.arange(lens.size), lens)
            lens = np.bincount(item[ok], minlength=lens.size)
            x, y = x[ok], y[ok]
        return x.astype(np.float32), y.astype(np.float32), lens.astype(np.int32)

    def send_strips(self, rec: rr.RecordingStream, entity: str, t: np.ndarray, tick: np.ndarray) -> None:
        if not self.rows:
            return
        rows = np.asarray(self.rows)
        x, y, lens = self._display()
        kw: dict[str, Any] = {"strips": _flat_strips(x, y, lens)}
        if self.labels:
            kw["labels"] = self.labels
        if self.colors:
            kw["colors"] = np.asarray(self.colors, np.uint8)
        _send(rec, entity, rr.LineStrips2D, t[rows], tick[rows], self.counts,
              _strip_bytes(kw["strips"]), **kw)

    def send_points(self, rec: rr.RecordingStream, entity: str, t: np.ndarray, tick: np.ndarray) -> None:
        """One point set per row (the row's items are merged)."""
        if not self.rows:
            return
        rows = np.asarray(self.rows)
        x, y, lens = self._display()
        item_row = np.repeat(np.arange(len(self.counts)), self.counts)
        per_row = np.bincount(item_row, weights=lens, minlength=len(self.counts)).astype(np.int64)
        _send(rec, entity, rr.Points2D, t[rows], tick[rows], per_row, 8.0,
              positions=np.column_stack([x, y]))


def _style(rec: rr.RecordingStream, entity: str, color: tuple[int, int, int], radius: float,
           points: bool = False) -> None:
    """Static colour and radius of a time-varying geometry entity."""
    arche = rr.Points2D.from_fields(colors=[color], radii=[radius]) if points else \
        rr.LineStrips2D.from_fields(colors=[color], radii=[radius])
    rec.log(entity, arche, static=True)


# ---------------------------------------------------------------------------------------------
# World

KIND_COLORS = {"vehicle": (31, 119, 180), "pedestrian": (214, 39, 40), "cyclist": (148, 103, 189),
               "static": (127, 127, 127)}
STATE_COLORS = {"red": (220, 30, 30), "yellow": (240, 200, 0), "green": (40, 180, 40)}


def _reference_grid(parts: Mapping[str, pl.DataFrame]) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, tick) of the driver whose ticks world snapshots are mapped to."""
    for d in [*PLANNER_DRIVERS, *parts]:
        if d in parts and parts[d].height:
            return parts[d]["t"].to_numpy(), parts[d]["tick"].to_numpy()
    return None


def _world_ticks(times: np.ndarray, grid: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray | None:
    if grid is None:
        return None
    gt, gk = grid
    i = np.clip(np.searchsorted(gt, times - 1e-9, side="left"), 0, len(gk) - 1)
    return gk[i]


def _route_frame(drive: Drive) -> tuple[np.ndarray, np.ndarray]:
    """Centerline points and unit left normals."""
    pts = drive.route.centerline
    tan = np.gradient(pts, axis=0)
    norm = np.hypot(tan[:, 0], tan[:, 1])
    tan = tan / np.where(norm > 0, norm, 1.0)[:, None]
    return pts, np.column_stack([-tan[:, 1], tan[:, 0]])


def _point_on_route(drive: Drive, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(xy, left normal) at arc lengths ``s``."""
    route = drive.route
    pts = route.centerline
    x = np.interp(s, route.s, pts[:, 0])
    y = np.interp(s, route.s, pts[:, 1])
    seg = np.diff(pts, axis=0)
    k = np.clip(np.searchsorted(route.s, s, side="right") - 1, 0, len(seg) - 1)
    h = np.arctan2(seg[k, 1], seg[k, 0])
    return np.column_stack([x, y]), np.column_stack([-np.sin(h), np.cos(h)])


def _log_world(rec: rr.RecordingStream, drive: Drive, grid: tuple[np.ndarray, np.ndarray] | None) -> None:
    route = drive.route
    pts, nrm = _route_frame(drive)
    rec.log("/world/route/centerline",
            rr.LineStrips2D([to_display(pts[:, 0], pts[:, 1])], colors=[(90, 90, 90)], radii=[0.1],
                            labels=["route"]), static=True)
    edges = [to_display(*(pts + off * nrm).T) for off in (route.left_bound_m, route.right_bound_m)]
    rec.log("/world/route/lane_edges", rr.LineStrips2D(edges, colors=[(40, 40, 40)], radii=[0.15]),
            static=True)
    w = route.lane_width_m
    offs = [w * (k + 0.5) for k in range(-route.lanes_right, route.lanes_left)]
    offs = [o for o in offs if abs(o) > 1e-9 and route.right_bound_m < o < route.left_bound_m]
    if offs:
        rec.log("/world/route/lane_dividers",
                rr.LineStrips2D([to_display(*(pts + o * nrm).T) for o in offs], colors=[(170, 170, 170)],
                                radii=[0.07]), static=True)
    _log_obstacles(rec, drive, grid)
    _log_signals(rec, drive, grid)


def _by_snapshot(frame: pl.DataFrame, times: np.ndarray) -> tuple[pl.DataFrame, np.ndarray]:
    """``frame`` sorted by time and the number of its rows in each snapshot of ``times``."""
    frame = frame.sort("t", maintain_order=True)
    snap = np.clip(np.searchsorted(times, frame["t"].to_numpy().astype(float) - 1e-9, side="left"),
                   0, times.size - 1)
    return frame, np.bincount(snap, minlength=times.size)


def _log_obstacles(rec: rr.RecordingStream, drive: Drive, grid: tuple[np.ndarray, np.ndarray] | None) -> None:
    times = np.asarray(drive.obstacle_times, float)
    if times.size == 0:
        return
    obs, counts = _by_snapshot(drive.obstacles, times)
    outlines = _box_outlines(obs["x"].to_numpy(), obs["y"].to_numpy(), obs["yaw"].to_numpy(),
                             obs["length"].to_numpy(), obs["width"].to_numpy())
    kinds = obs["kind"].to_list()
    colors = np.asarray([KIND_COLORS.get(k, (31, 119, 180)) for k in kinds], np.uint8).reshape(-1, 3)
    labels = [f"{i} ({k}, {v:.1f} m/s)" for i, k, v in zip(obs["id"].to_list(), kinds, obs["v"].to_list())]
    _style(rec, "/world/obstacles", (31, 119, 180), 0.12)
    _send(rec, "/world/obstacles", rr.LineStrips2D, times, _world_ticks(times, grid), counts, 60.0,
          strips=_strips_array(outlines), colors=colors, labels=labels)


def _log_signals(rec: rr.RecordingStream, drive: Drive, grid: tuple[np.ndarray, np.ndarray] | None) -> None:
    times = np.asarray(drive.signal_times, float)
    if times.size == 0:
        return
    sig, counts = _by_snapshot(drive.signals, times)
    s_m = sig["s_m"].to_numpy().astype(float)
    xy, nrm = _point_on_route(drive, s_m)
    states = sig["state"].to_list()
    colors = np.asarray([STATE_COLORS.get(str(s), (128, 128, 128)) for s in states], np.uint8).reshape(-1, 3)
    labels = [f"{i}: {s}" for i, s in zip(sig["id"].to_list(), states)]
    ticks = _world_ticks(times, grid)
    rec.log("/world/signals", rr.Points2D.from_fields(radii=[0.8]), static=True)
    _send(rec, "/world/signals", rr.Points2D, times, ticks, counts, 24.0,
          positions=to_display(xy[:, 0], xy[:, 1]), colors=colors, labels=labels)
    route = drive.route
    a = xy + route.left_bound_m * nrm
    b = xy + route.right_bound_m * nrm
    lines = np.stack([to_display(a[:, 0], a[:, 1]), to_display(b[:, 0], b[:, 1])], axis=1)
    rec.log("/world/signals/stop_lines", rr.LineStrips2D.from_fields(radii=[0.3]), static=True)
    _send(rec, "/world/signals/stop_lines", rr.LineStrips2D, times, ticks, counts, 20.0,
          strips=_strips_array(lines), colors=colors)


# ---------------------------------------------------------------------------------------------
# Per driver: ego, series, events

def _np(part: pl.DataFrame, col: str) -> np.ndarray:
    """A float column as numpy with nulls as NaN (absent column: all NaN)."""
    if col not in part.columns:
        return np.full(part.height, np.nan)
    return part[col].cast(pl.Float64).fill_null(np.nan).to_numpy()


def series_values(part: pl.DataFrame) -> dict[str, np.ndarray]:
    """The series of one driver's rows (sorted by tick), NaN where the table has null.

    Cumulative energies integrate the table's power columns over each step, ``battery_w[k]``
    held over ``[t[k], t[k+1]]`` (the acceleration of row k is applied over that step), so
    row 0 is 0. metrics.json's net energy comes from `trace_energy` on (t, v) and can differ
    from the last value here by the difference of the two quadratures.
    """
    t = _np(part, "t")
    w = np.diff(t, append=t[-1] if t.size else 0.0)
    battery = np.nan_to_num(_np(part, "battery_w"))
    regen = np.nan_to_num(_np(part, "regen_w"))
    cum = lambda p: np.concatenate([[0.0], np.cumsum(p * w)[:-1]]) / 3600.0 if t.size else p  # noqa: E731
    phase = part["phase"].to_list() if "phase" in part.columns else [None] * part.height
    return {
        "speed": _np(part, "v"), "acceleration": _np(part, "a"), "jerk": _np(part, "jerk"),
        "battery_power": _np(part, "battery_w") / 1e3, "net_energy": cum(battery),
        "regen_recovered": cum(regen), "gap": _np(part, "gap_m"),
        "phase": np.asarray([PHASE_CODES.get(str(p), np.nan) for p in phase], float),
        "cycle_ms": _np(part, "cycle_ms"),
        **{f"stage_ms/{c.removesuffix('_ms')}": _np(part, c) for c, _ in STAGE_SERIES},
    }


def _log_driver(rec: rr.RecordingStream, d: str, part: pl.DataFrame, size: tuple[float, float],
                reasons: Mapping[int, str]) -> None:
    if part.height == 0:
        return
    color = DRIVER_COLORS.get(d, OTHER_COLOR)
    title = DRIVER_TITLES.get(d, d)
    t = _np(part, "t")
    tick = part["tick"].to_numpy()
    x, y, yaw = _np(part, "x"), _np(part, "y"), _np(part, "yaw")
    # ego footprint per tick, whole trace static
    n = part.height
    fp = _box_outlines(x, y, yaw, np.full(n, size[0]), np.full(n, size[1]))
    _style(rec, f"/{d}/ego/footprint", color, 0.12)
    _send(rec, f"/{d}/ego/footprint", rr.LineStrips2D, t, tick, None, 40.0, strips=_strips_array(fp))
    ok = np.isfinite(x) & np.isfinite(y)
    rec.log(f"/{d}/ego/trace", rr.LineStrips2D([to_display(x[ok], y[ok])], colors=[color], radii=[0.08],
                                                labels=[f"{title} trace"]), static=True)
    # series: only rows with a value (gap is null with no lead; timings are null for logged)
    vals = series_values(part)
    units = {s.name: s for s in SERIES}
    for key, arr in vals.items():
        m = np.isfinite(arr)
        if not m.any():
            continue
        if key in units:
            name = f"{title} {units[key].label} [{units[key].unit}]"
        else:
            name = f"{title} {dict(STAGE_SERIES)[key.split('/')[1] + '_ms']} [ms]"
        rec.log(f"/{d}/series/{key}", rr.SeriesLines(colors=[color], names=[name], widths=[1.5]), static=True)
        _send(rec, f"/{d}/series/{key}", rr.Scalars, t[m], tick[m], None, 8.0, scalars=arr[m])
    rows, text, level = _events(part, reasons)
    if rows:
        r = np.asarray(rows)
        _send(rec, f"/{d}/events", rr.TextLog, t[r], tick[r], None, 64.0, text=text, level=level)


def _events(part: pl.DataFrame, reasons: Mapping[int, str]) -> tuple[list[int], list[str], list[str]]:
    """(row, text, level) of the notable ticks of one driver, in row order."""
    ev: list[tuple[int, int, str, str]] = []
    phase = part["phase"].to_list() if "phase" in part.columns else []
    prev = None
    for i, p in enumerate(phase):
        if p != prev:
            ev.append((i, 0, f"phase: {prev} -> {p}" if prev is not None else f"phase: {p}", "INFO"))
            prev = p
    if "fallback_rung" in part.columns:
        rung = part["fallback_rung"].fill_null(0).to_numpy()
        names = {1: "relaxed QP bounds", 2: "fallback stop"}
        for i in np.nonzero(rung > 0)[0]:
            why = reasons.get(int(i))
            ev.append((int(i), 1, f"fallback rung {int(rung[i])} ({names.get(int(rung[i]), '?')})"
                       + (f": {why}" if why else ""), "WARN"))
    for col, msg in (("collision", "collision: ego footprint overlaps an obstacle"),
                     ("red_violation", "red-light violation: crossed a red stop line")):
        if col in part.columns:
            flag = part[col].fill_null(False).to_numpy()
            start = np.nonzero(flag & ~np.concatenate([[False], flag[:-1]]))[0]
            ev.extend((int(i), 2, msg, "ERROR") for i in start)
    ev.sort(key=lambda e: (e[0], e[1]))
    return [e[0] for e in ev], [e[2] for e in ev], [e[3] for e in ev]


# ---------------------------------------------------------------------------------------------
# Plans

def _fallback_reasons(part: pl.DataFrame, plans: Sequence[Any]) -> dict[int, str]:
    """Row -> fallback reason of the plans of the ticks whose fallback rung is above nominal."""
    if "fallback_rung" not in part.columns or not plans:
        return {}
    out: dict[int, str] = {}
    for i in np.nonzero(part["fallback_rung"].fill_null(0).to_numpy() > 0)[0]:
        plan = plans[i] if i < len(plans) else None
        if plan is None:
            continue
        diag = getattr(plan, "diagnostics", None)
        why = getattr(diag, "fallback_reason", None) if diag is not None else getattr(plan, "fallback_reason", None)
        if why:
            out[int(i)] = str(why)
    return out


def _get(obj: Any, name: str) -> Any:
    """Attribute ``name`` of ``obj`` (None if absent); empty arrays become empty strips."""
    return getattr(obj, name, None)


# Plans are drawn this many ticks at a time, so the arrays collected for one send stay bounded
# however long the replay (the plans themselves may stream from disk: `replay.sim.plan_spool`).
PLAN_WINDOW = CHUNK_MAX_ROWS


def _log_plans(rec: rr.RecordingStream, d: str, part: pl.DataFrame, plans: Sequence[Any], stride: int) -> None:
    """Planned path, SL and ST stages of every ``stride``-th tick and of every fallback tick,
    `PLAN_WINDOW` ticks at a time."""
    styled: set[str] = set()
    for i0 in range(0, len(plans), PLAN_WINDOW):
        _log_plan_window(rec, d, part, plans, stride, i0, min(len(plans), i0 + PLAN_WINDOW), styled)


def _log_plan_window(rec: rr.RecordingStream, d: str, part: pl.DataFrame, plans: Sequence[Any],
                     stride: int, i0: int, i1: int, styled: set[str]) -> None:
    """`_log_plans` for the plans of ticks ``i0 .. i1 - 1``; the static style of an entity is
    logged once (``styled``: entities already styled).

    The loop only collects references to the plans' arrays; all arithmetic happens in bulk in
    `_Rows` (per-plan numpy calls dominated the write time otherwise).
    """
    color = DRIVER_COLORS.get(d, OTHER_COLOR)
    t = _np(part, "t")
    tick = part["tick"].to_numpy()
    s_ego = _np(part, "s")
    rung = part["fallback_rung"].fill_null(0).to_numpy() if "fallback_rung" in part.columns else None
    path, lattice, dp_path, corridor, qp_path = _Rows(), _Rows(), _Rows(), _Rows(), _Rows()
    st_dp, st_qp = _Rows(scale=ST_T_SCALE), _Rows(scale=ST_T_SCALE)
    st_rows: list[int] = []
    regions: list[list[Mapping[str, Any]]] = []
    every = (path, lattice, dp_path, corridor, qp_path, st_dp, st_qp)
    has_diag = False
    for i in range(i0, i1):
        plan = plans[i]
        if i % stride and not (rung is not None and rung[i] > 0):
            continue
        if plan is None:  # no plan this tick: clear what the previous one drew
            for rows in every:
                rows.add(i, [])
            st_rows.append(i)
            regions.append([])
            continue
        diag = getattr(plan, "diagnostics", None)
        has_diag = has_diag or diag is not None
        s0 = float(s_ego[i])
        px, py = _get(plan, "x"), _get(plan, "y")
        path.add(i, [(px, py)] if px is not None and py is not None else [])
        if diag is not None:
            lat_s, lat_l = _get(diag, "lattice_s"), _get(diag, "lattice_l")
            # a stage this plan did not run (e.g. the path DP on a reused path) is an empty row,
            # so the view never shows an older plan's lattice as this one's
            if lat_s is not None and lat_l is not None and np.ndim(lat_l) == 2 and len(lat_l) == len(lat_s):
                lattice.add(i, [(lat_s, np.reshape(lat_l, -1))], off=s0, rep=np.shape(lat_l)[1])
            else:
                lattice.add(i, [])
            ds, dl = _get(diag, "dp_path_s"), _get(diag, "dp_path_l")
            dp_path.add(i, [(ds, dl)] if ds is not None and dl is not None else [], off=s0)
            cs, lo, hi = _get(diag, "corridor_s"), _get(diag, "corridor_lo"), _get(diag, "corridor_hi")
            corridor.add(i, [(cs, lo), (cs, hi)] if cs is not None and lo is not None and hi is not None else [],
                         off=s0)
            st_rows.append(i)
            regions.append(list(getattr(diag, "st_obstacles", None) or []))
            dt_, dss = _get(diag, "speed_dp_t"), _get(diag, "speed_dp_s")
            st_dp.add(i, [(dt_, dss)] if dt_ is not None and dss is not None else [])
        # SL: the QP path from the diagnostics, else the trajectory's own (s, l)
        qs, ql = (_get(diag, "qp_path_s"), _get(diag, "qp_path_l")) if diag is not None else (None, None)
        if qs is None or ql is None:
            qs, ql = _get(plan, "s"), _get(plan, "l")
        if qs is not None and ql is not None:
            qp_path.add(i, [(qs, ql)], off=s0)
        # ST: speed QP profile (t from the planning time, s along the path from the ego); a
        # compact snapshot has no diagnostics: its own t and s relative to its first knot
        qt, qss = (_get(diag, "speed_qp_t"), _get(diag, "speed_qp_s")) if diag is not None else (None, None)
        if qt is None or qss is None:
            pt, ps = _get(plan, "t"), _get(plan, "s")
            if pt is not None and ps is not None:
                pt, ps = np.asarray(pt, float), np.asarray(ps, float)
                qt, qss = pt - pt[0], ps - ps[0]
        if qt is not None and qss is not None:
            st_qp.add(i, [(qt, qss)])
    light = tuple(int(c + (255 - c) * 0.5) for c in color)
    for ent, rows, col, rad in ((f"/{d}/plan/path", path, color, 0.25),
                                (f"/{d}/sl/dp_path", dp_path, light, 0.06),
                                (f"/{d}/sl/corridor", corridor, (90, 90, 90), 0.05),
                                (f"/{d}/sl/qp_path", qp_path, color, 0.08),
                                (f"/{d}/st/dp", st_dp, light, 0.4),
                                (f"/{d}/st/qp", st_qp, color, 0.6)):
        if rows.a:  # entities no plan ever drew are left out (e.g. SL stages of snapshots)
            if ent not in styled:
                _style(rec, ent, col, rad)
                styled.add(ent)
            rows.send_strips(rec, ent, t, tick)
    if lattice.a:
        if f"/{d}/sl/lattice" not in styled:
            _style(rec, f"/{d}/sl/lattice", (150, 150, 150), 0.06, points=True)
            styled.add(f"/{d}/sl/lattice")
        lattice.send_points(rec, f"/{d}/sl/lattice", t, tick)
    if has_diag:
        if f"/{d}/st/obstacles" not in styled:
            rec.log(f"/{d}/st/obstacles", rr.LineStrips2D.from_fields(radii=[0.4]), static=True)
            styled.add(f"/{d}/st/obstacles")
        _send_st_regions(rec, f"/{d}/st/obstacles", st_rows, regions, t, tick)


_GREY = (120, 120, 120)
DECISION_COLORS = {"stop": (214, 39, 40), "follow": (31, 119, 180), "yield": (255, 187, 120),
                   "overtake": (148, 103, 189), "ignore": (180, 180, 180)}


def st_polygons(t: np.ndarray, lo: np.ndarray, hi: np.ndarray, lens: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed outlines of ST regions given flat knots: region i has ``lens[i]`` knots
    ``(t, s_lo, s_hi)``. Returns flat (t, s, lengths) of outlines ``lo forward, hi backward,
    back to the first lo`` (2n + 1 points each), vectorised over all regions."""
    lens = np.asarray(lens, np.int64)
    start = np.concatenate([[0], np.cumsum(lens)[:-1]]) if lens.size else lens
    plen = np.where(lens > 0, 2 * lens + 1, 0)
    total = int(plen.sum())
    reg = np.repeat(np.arange(lens.size), plen)
    k = np.arange(total) - np.repeat(np.concatenate([[0], np.cumsum(plen)[:-1]]) if plen.size else plen, plen)
    n = lens[reg]
    o = start[reg]
    fwd = k < n
    back = (k >= n) & (k < 2 * n)
    src = np.where(fwd, o + k, np.where(back, o + 2 * n - 1 - k, o))
    return t[src], np.where(back, hi[src], lo[src]), plen


def _send_st_regions(rec: rr.RecordingStream, entity: str, rows: list[int],
                     regions: list[list[Mapping[str, Any]]], t: np.ndarray, tick: np.ndarray) -> None:
    """ST obstacle regions of each plan as closed outlines labelled ``id: decision``."""
    ts, los, his, labels, colors, counts = [], [], [], [], [], []
    for regs in regions:
        counts.append(len(regs))
        for r in regs:
            rt, lo, hi = r.get("t", ()), r.get("s_lo", ()), r.get("s_hi", ())
            if not (isinstance(rt, np.ndarray) and isinstance(lo, np.ndarray) and isinstance(hi, np.ndarray)
                    and rt.ndim == 1 and rt.shape == lo.shape == hi.shape):
                rt = np.ravel(np.asarray(rt, float))
                lo = np.broadcast_to(np.asarray(lo, float), rt.shape)
                hi = np.broadcast_to(np.asarray(hi, float), rt.shape)
            ts.append(rt)
            los.append(lo)
            his.append(hi)
            dec = str(r.get("decision", ""))
            labels.append(f"{r.get('id', '?')}: {dec}")
            colors.append(DECISION_COLORS.get(dec, _GREY))
    if ts:
        lens = np.fromiter((a.size for a in ts), dtype=np.int64, count=len(ts))
        kt, klo, khi = np.concatenate(ts), np.concatenate(los), np.concatenate(his)
        if ST_KNOT_STEP > 1:  # outline through every n-th knot and the last one
            reg = np.repeat(np.arange(lens.size), lens)
            k = np.arange(kt.size) - np.repeat(np.cumsum(lens) - lens, lens)
            keep = (k % ST_KNOT_STEP == 0) | (k == lens[reg] - 1)
            kt, klo, khi = kt[keep], klo[keep], khi[keep]
            lens = np.bincount(reg[keep], minlength=lens.size)
        pt, ps, plen = st_polygons(kt, klo, khi, lens)
    else:
        pt = ps = np.zeros(0)
        plen = np.zeros(0, np.int64)
    x, y = pt * ST_T_SCALE, -ps
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.all():  # e.g. an unbounded s_hi: drop those knots
        item = np.repeat(np.arange(plen.size), plen)
        plen = np.bincount(item[ok], minlength=plen.size)
        x, y = x[ok], y[ok]
    strips_arr = _flat_strips(x.astype(np.float32), y.astype(np.float32), np.asarray(plen, np.int32))
    r = np.asarray(rows)
    _send(rec, entity, rr.LineStrips2D, t[r], tick[r], counts, _strip_bytes(strips_arr) + 16.0,
          strips=strips_arr, labels=labels, colors=np.asarray(colors, np.uint8).reshape(-1, 3))


# ---------------------------------------------------------------------------------------------
# Summary

def _log_summary(rec: rr.RecordingStream, parts: Mapping[str, pl.DataFrame],
                 metrics: Mapping[str, Any] | None) -> None:
    for d, part in parts.items():
        edges, shares = accel_shares(d, part, metrics)
        centers = 0.5 * (edges[1:] + edges[:-1])
        rec.log(f"/summary/accel_histogram/{d}",
                rr.BarChart(shares * 100.0, abscissa=centers, color=DRIVER_COLORS.get(d, OTHER_COLOR),
                            widths=np.diff(edges) * 0.9), static=True)
    rec.log("/summary/comparison", rr.TextDocument(comparison_markdown(parts, metrics),
                                                   media_type=rr.MediaType.MARKDOWN), static=True)


def accel_shares(d: str, part: pl.DataFrame, metrics: Mapping[str, Any] | None) -> tuple[np.ndarray, np.ndarray]:
    """(edges, share of time per bin) of one driver: metrics.json's histogram when present (the
    numbers of the report), else the table's rows weighted by their step duration."""
    h = ((metrics or {}).get("drivers", {}) or {}).get(d, {}).get("accel_histogram") if metrics else None
    if h and h.get("edges") and h.get("shares") is not None:
        return np.asarray(h["edges"], float), np.asarray(h["shares"], float)
    edges = np.asarray(HIST_EDGES)
    t, a = _np(part, "t"), _np(part, "a")
    w = np.diff(t, append=t[-1]) if t.size else t
    m = np.isfinite(a)
    hist, _ = np.histogram(a[m], bins=edges, weights=w[m])
    tot = hist.sum()
    return edges, hist / tot if tot > 0 else hist


def comparison_markdown(parts: Mapping[str, pl.DataFrame], metrics: Mapping[str, Any] | None) -> str:
    """The comparison table as Markdown: metrics.report's table when the metrics are given (the
    same numbers as report.md), plus a few figures computed from the results table."""
    lines = ["# EHMPP vs baseline", ""]
    if metrics and metrics.get("drivers"):
        try:  # lazy: replay imports metrics only for the output step (docs/ARCHITECTURE.md)
            from metrics.report import comparison_rows, markdown_table
            header, rows = comparison_rows(dict(metrics))
            lines += ["From metrics.json:", "", markdown_table(header, rows), ""]
        except Exception as err:  # noqa: BLE001 - a metrics shape we cannot tabulate still shows raw
            lines += [f"(metrics table unavailable: {err})", "", "```json",
                      json.dumps(metrics.get("drivers"), indent=1, default=str)[:20000], "```", ""]
    header = ["from the results table", *parts]
    rows = []
    stats = {d: _table_stats(p) for d, p in parts.items()}
    for key, label, fmt in (("ticks", "ticks", "{:.0f}"), ("duration_s", "duration (s)", "{:.1f}"),
                            ("distance_m", "distance (m)", "{:.1f}"),
                            ("net_wh", "net battery energy, sum of battery_w dt (Wh)", "{:.1f}"),
                            ("regen_wh", "regen recovered (Wh)", "{:.1f}"),
                            ("max_abs_jerk", "max abs jerk (m/s³)", "{:.2f}"),
                            ("min_gap_m", "min gap (m)", "{:.1f}"),
                            ("collision_ticks", "collision ticks", "{:.0f}"),
                            ("red_violations", "red-light violations", "{:.0f}"),
                            ("fallback_ticks", "fallback ticks", "{:.0f}"),
                            ("cycle_ms_max", "max cycle time (ms)", "{:.1f}")):
        rows.append([label, *(_fmt(fmt, stats[d].get(key)) for d in parts)])
    lines += ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _fmt(fmt: str, v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def _table_stats(part: pl.DataFrame) -> dict[str, float | None]:
    if part.height == 0:
        return {"ticks": 0}
    vals = series_values(part)
    t, s = _np(part, "t"), _np(part, "s")

    def mx(a: np.ndarray, f=np.nanmax) -> float | None:
        return float(f(a)) if np.isfinite(a).any() else None

    def count(col: str) -> float | None:
        return float(part[col].fill_null(False).sum()) if col in part.columns else None

    return {
        "ticks": float(part.height), "duration_s": float(t[-1] - t[0]),
        "distance_m": float(s[-1] - s[0]) if np.isfinite(s[[0, -1]]).all() else None,
        "net_wh": float(vals["net_energy"][-1]), "regen_wh": float(vals["regen_recovered"][-1]),
        "max_abs_jerk": mx(np.abs(vals["jerk"])), "min_gap_m": mx(vals["gap"], np.nanmin),
        "collision_ticks": count("collision"), "red_violations": count("red_violation"),
        "fallback_ticks": float((part["fallback_rung"].fill_null(0) > 0).sum()) if "fallback_rung" in part.columns else None,
        "cycle_ms_max": mx(vals["cycle_ms"]),
    }


