"""The Rerun recording (``replay.rrd``) of a replay: the recorded world, what each driver did and
planned, time series that overlay the drivers, a summary, and an embedded layout built for a person
reading it (`replay.sim.recording_blueprint`).

Plain data in: a `Drive`, the results table (docs/ARCHITECTURE.md), per planner driver the plan of
each tick (`planner.types.Trajectory` with `Diagnostics`, the engine's compact `PlanSnapshot`, or
None) and the metrics dict. Everything time-varying is sent in columns (`send_columns`), never row
by row, so a 13,700-tick x 3-driver replay is written in a few seconds.

Entity layout (``D`` is ``ehmpp``, ``baseline`` or ``logged``), one function per group:

* world (`replay.sim.recording_world`): ``/world/route/**`` static, ``/world/obstacles`` box
  outlines per snapshot, ``/world/signals`` stop lines coloured by state; per driver
  ``/D/follow`` (the ego's pose, the origin of its ego-following world view), ``/D/ahead``
  (labels of what is within the planning horizon ahead), ``/overview/D`` (a dot on the route map).
* ``/D/ego/footprint`` per tick, ``/D/ego/trace`` (static: the whole driven path),
  ``/D/plan/path`` the planned path per plan tick (`_log_driver`, `_log_plans`).
* ``/D/sl/{lattice,dp_path,corridor,qp_path}``: the path stage in its own 2D space,
  ``/D/st/{obstacles,dp,qp}``: the speed stage in its own 2D space (`_log_plans`).
* ``/D/series/<name>`` scalar series (`SERIES`, named by driver, coloured per driver),
  ``/D/series/stage_ms/<stage>`` stage times, ``/D/events`` text log (phase changes INFO,
  fallbacks WARN, collisions and red-light crossings ERROR).
* ``/guides/**`` and ``/D/follow/ruler``: reading aids (regen band, SL/ST axes, distance marks;
  `replay.sim.recording_guides`).
* ``/summary/accel_histogram/D`` bar charts, ``/summary/comparison`` Markdown table.

Timelines: ``drive_time`` (duration, seconds from the log start) and ``tick`` (per-driver tick
index). World data is mapped onto the reference driver's ticks (`replay.sim.recording_world`). No
wall-clock timeline (`set_log_time_enabled(False)`), so two writes of the same inputs compare
equal with ``rerun rrd compare``.

Display conventions (geometry only; the series carry the table's values unchanged):

* Rerun's 2D view draws +y downwards (rerun-io/rerun#1387, open in 0.41). A map drawn that way is
  mirrored (left turns look like right turns), so every 2D entity is logged with its vertical
  coordinate negated: world ``(x, -y)``, SL ``(s - s_ego, -l * SL_L_SCALE)`` (left of travel is
  up), ST ``(t * ST_T_SCALE, -s)`` (further along is up).
* SL stations are relative to the ego's route station at that tick, so the SL space stays
  around the origin instead of sliding along a multi-kilometre route; lateral offsets are
  stretched by `SL_L_SCALE` (the 2D view keeps a 1:1 aspect and a 0.5 m lattice step beside
  100 m of path would be a hair).
* ST time is stretched by `ST_T_SCALE`, so an 8 s, 160 m ST view is square.
* The path DP lattice, DP path, corridor, ST regions and speed DP profile exist only for plans
  that carry `Diagnostics`. A compact `PlanSnapshot` without them carries the executed plan only:
  the recording then draws its path, its (s, l) in the SL space and its (t, s) in the ST space.
* ST region outlines go through every `ST_KNOT_STEP`-th knot and the last one.
* Oriented boxes are closed `LineStrips2D` outlines: `Boxes2D` in 0.41 has centres and half
  sizes but no rotation, and obstacles and the ego are rarely axis-aligned.
* A static colour shadows per-row colours in Rerun, so entities coloured per instance (obstacles,
  signals, labels) log only their radius and draw order statically.

Columns are sent in chunks of at most ``CHUNK_MAX_BYTES`` / ``CHUNK_MAX_ROWS``
(`replay.sim.recording_columns`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import uuid
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import polars as pl
import rerun as rr

from replay.atomic import atomic_path
from replay.logs.drive import Drive
from replay.sim.recording_blueprint import build_blueprint
from replay.sim.recording_columns import (CHUNK_MAX_ROWS, Rows, box_outlines, flat_strips, float_column, send_chunked,
                                          strip_bytes, strips_array, style, to_display)
from replay.sim.recording_guides import log_guides
from replay.sim.recording_style import (APPLICATION_ID, DECISION_COLORS, DRIVER_COLORS, DRIVER_ORDER,
                                        DRIVER_TITLES, OTHER_COLOR, SL_L_SCALE, ST_T_SCALE, STAGE_COLORS,
                                        STAGE_SERIES)
from replay.sim.recording_world import (ORDER_EGO, ORDER_ROAD, index_world, log_ahead_labels, log_follow_frame,
                                        log_overview_marker, log_world, reference_grid)

# Ego footprint when the caller gives none: the default vehicle preset (bolt_2020) footprint.
DEFAULT_EGO_SIZE_M = (4.5, 1.8)
# ST region outlines go through every n-th knot (and the last): 0.5 s apart at the planner's
# 0.1 s knots, visually the same region at a fifth of the points (they were most of the file).
ST_KNOT_STEP = 5
PHASE_CODES = {"decelerate": -1.0, "cruise": 0.0, "accelerate": 1.0}
# Shared histogram bins when the metrics carry none (metrics.histogram's defaults).
HIST_EDGES = tuple(float(x) for x in np.round(np.arange(-5.0, 3.0 + 1e-9, 0.25), 10))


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
                    plan_stride: int = 1, ego_size: tuple[float, float] | None = None,
                    regen_band: tuple[float, float] | None = None) -> Path:
    """Write the Rerun recording of a replay to ``path`` atomically; returns ``path``.

    ``table``: the results table (one row per tick per driver). ``plans[driver][i]``: the plan of
    that driver's i-th tick (rows sorted by tick); a `Trajectory` (all stages drawn), a compact
    `PlanSnapshot` (path and speed profile only) or None; a list shorter than the driver's ticks
    means no plan for the last ticks (the engine stops planning on arrival). ``metrics``: the
    metrics.json dict (comparison table and histograms), optional. ``plan_stride``: draw the
    plans of every n-th tick only (the series and footprints are always every tick).
    ``ego_size``: (length, width) of the ego footprint in metres (default: `ego_size_for`).
    ``regen_band``: (lowest, highest) deceleration in m/s² the motor regenerates in, shaded on
    the acceleration plot (default: `regen_band_for`).

    Also accepts the replay engine's call form ``write_recording(path, drive, result, metrics)``
    with a `ReplayResult` (anything with ``.table`` and ``.plans``) in place of ``table``.
    """
    if not isinstance(table, pl.DataFrame) and hasattr(table, "table"):
        # jobs.replay_job's form: (path, drive, result, metrics), so the third slot holds the metrics
        return write_replay_recording(path, drive, table, metrics if metrics is not None else plans,
                                      recording_id=recording_id, plan_stride=plan_stride,
                                      ego_size=ego_size, regen_band=regen_band)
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
    band = regen_band or regen_band_for(metrics)
    drivers = list(parts)
    with atomic_path(path) as tmp:
        # no time-based batching: flushes at timer ticks interleave with send_columns differently
        # from run to run (and so the file); everything logged row-wise goes out at rec.flush()
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id,
                                 batcher_config=rr.ChunkBatcherConfig.NEVER())
        try:
            rec.save(tmp, default_blueprint=build_blueprint(drivers))
            rr.set_log_time_enabled(False, recording=rec)
            rr.set_log_tick_enabled(False, recording=rec)
            rec.send_recording_name(drive.name)
            rec.send_recording_start_time_nanos(int(drive.start_time_ns))
            world = index_world(drive)
            log_world(rec, drive, world, reference_grid(parts))
            log_guides(rec, drive, drivers, _drive_window(table), band)
            for name, part in parts.items():
                seq = plans.get(name) or []
                _log_driver(rec, name, part, size, _fallback_reasons(part, seq))
                log_follow_frame(rec, name, part)
                log_overview_marker(rec, name, part)
                log_ahead_labels(rec, name, part, drive, world)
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


def _preset_of(metrics: Mapping[str, Any] | None) -> Any:
    """The vehicle preset named by metrics.json's ``vehicle``, or None."""
    name = (metrics or {}).get("vehicle") if isinstance(metrics, Mapping) else None
    if not isinstance(name, str):
        return None
    from planner.vehicle import PRESETS  # planner is below replay: allowed
    return PRESETS.get(name)


def ego_size_for(metrics: Mapping[str, Any] | None) -> tuple[float, float]:
    """(length, width) of the ego: the preset named by metrics.json's ``vehicle`` when it is one,
    else the default preset's (`DEFAULT_EGO_SIZE_M`)."""
    veh = _preset_of(metrics)
    return (float(veh.length_m), float(veh.width_m)) if veh is not None else DEFAULT_EGO_SIZE_M


def regen_band_for(metrics: Mapping[str, Any] | None) -> tuple[float, float]:
    """(lowest, highest) regenerating deceleration (m/s²) of the preset named by metrics.json's
    ``vehicle``, else the default preset's."""
    from planner.vehicle import DEFAULT_PRESET, PRESETS
    veh = _preset_of(metrics) or PRESETS[DEFAULT_PRESET]
    return float(veh.regen_min_decel_mps2), float(veh.regen_max_decel_mps2)


def _drive_window(table: pl.DataFrame) -> tuple[float, float]:
    """(first, last) drive time of the table, (0, 0) when empty."""
    if table.height == 0:
        return 0.0, 0.0
    return float(table["t"].min()), float(table["t"].max())


def write_replay_recording(path: str | Path, drive: Drive, result: Any,
                           metrics: Mapping[str, Any] | None = None, **kwargs: Any) -> Path:
    """`write_recording` for a `replay.sim.results.ReplayResult` (its ``.table`` and ``.plans``)."""
    return write_recording(path, drive, result.table, getattr(result, "plans", None) or {},
                           metrics, **kwargs)


# ---------------------------------------------------------------------------------------------
# Column helpers

def _split_drivers(table: pl.DataFrame) -> dict[str, pl.DataFrame]:
    """The table's rows per driver (sorted by tick), in DRIVER_ORDER then by name. A driver whose
    rows are one block already sorted by tick (as `build_table` writes them) is a zero-copy
    slice of the table, so the recording does not hold a second copy of a long replay's table."""
    present = table["driver"].unique().to_list() if table.height else []
    order = [d for d in DRIVER_ORDER if d in present] + sorted(d for d in present if d not in DRIVER_ORDER)
    drv = table["driver"]
    parts = {}
    for d in order:
        rows = np.flatnonzero((drv == d).to_numpy())
        part = table.slice(int(rows[0]), rows.size) if rows[-1] - rows[0] + 1 == rows.size else None
        parts[d] = part if part is not None and part["tick"].is_sorted() else \
            table.filter(pl.col("driver") == d).sort("tick")
    return parts


# ---------------------------------------------------------------------------------------------
# Per driver: ego, series, events

def series_values(part: pl.DataFrame) -> dict[str, np.ndarray]:
    """The series of one driver's rows (sorted by tick), NaN where the table has null.

    Cumulative energies integrate the table's power columns over each step, ``battery_w[k]``
    held over ``[t[k], t[k+1]]`` (the acceleration of row k is applied over that step), so
    row 0 is 0. metrics.json's net energy comes from `trace_energy` on (t, v) and can differ
    from the last value here by the difference of the two quadratures.
    """
    t = float_column(part, "t")
    w = np.diff(t, append=t[-1] if t.size else 0.0)
    battery = np.nan_to_num(float_column(part, "battery_w"))
    regen = np.nan_to_num(float_column(part, "regen_w"))
    cum = lambda p: np.concatenate([[0.0], np.cumsum(p * w)[:-1]]) / 3600.0 if t.size else p  # noqa: E731
    phase = part["phase"].to_list() if "phase" in part.columns else [None] * part.height
    return {
        "speed": float_column(part, "v"), "acceleration": float_column(part, "a"), "jerk": float_column(part, "jerk"),
        "battery_power": float_column(part, "battery_w") / 1e3, "net_energy": cum(battery),
        "regen_recovered": cum(regen), "gap": float_column(part, "gap_m"),
        "phase": np.asarray([PHASE_CODES.get(str(p), np.nan) for p in phase], float),
        "cycle_ms": float_column(part, "cycle_ms"),
        **{f"stage_ms/{c.removesuffix('_ms')}": float_column(part, c) for c, _ in STAGE_SERIES},
    }


def _log_driver(rec: rr.RecordingStream, d: str, part: pl.DataFrame, size: tuple[float, float],
                reasons: Mapping[int, str]) -> None:
    if part.height == 0:
        return
    color = DRIVER_COLORS.get(d, OTHER_COLOR)
    title = DRIVER_TITLES.get(d, d)
    t = float_column(part, "t")
    tick = part["tick"].to_numpy()
    x, y, yaw = float_column(part, "x"), float_column(part, "y"), float_column(part, "yaw")
    # ego footprint per tick (on top of the world), whole trace static (below it)
    n = part.height
    fp = box_outlines(x, y, yaw, np.full(n, size[0]), np.full(n, size[1]))
    style(rec, f"/{d}/ego/footprint", color, 0.2, draw_order=ORDER_EGO)
    send_chunked(rec, f"/{d}/ego/footprint", rr.LineStrips2D, t, tick, None, 40.0, strips=strips_array(fp))
    ok = np.isfinite(x) & np.isfinite(y)
    rec.log(f"/{d}/ego/trace", rr.LineStrips2D([to_display(x[ok], y[ok])], colors=[color], radii=[0.08],
                                                draw_order=ORDER_ROAD + 1.0), static=True)
    # series: only rows with a value (gap is null with no lead; timings are null for logged).
    # Plots name a series by its driver only: the plot's title names the quantity.
    for key, arr in series_values(part).items():
        m = np.isfinite(arr)
        if not m.any():
            continue
        stage = key.split("/")[1] if key.startswith("stage_ms/") else None
        name = f"{title} {dict(STAGE_SERIES)[stage + '_ms']}" if stage else title
        line = STAGE_COLORS.get(stage, color) if stage else color
        rec.log(f"/{d}/series/{key}", rr.SeriesLines(colors=[line], names=[name], widths=[1.5]), static=True)
        send_chunked(rec, f"/{d}/series/{key}", rr.Scalars, t[m], tick[m], None, 8.0, scalars=arr[m])
    rows, text, level = _events(part, reasons)
    if rows:
        r = np.asarray(rows)
        send_chunked(rec, f"/{d}/events", rr.TextLog, t[r], tick[r], None, 64.0, text=text, level=level)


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
        names = {1: "relaxed QP bounds", 2: "fallback stop", 3: "emergency braking"}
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
    `Rows` (per-plan numpy calls dominated the write time otherwise).
    """
    color = DRIVER_COLORS.get(d, OTHER_COLOR)
    t = float_column(part, "t")
    tick = part["tick"].to_numpy()
    s_ego = float_column(part, "s")
    rung = part["fallback_rung"].fill_null(0).to_numpy() if "fallback_rung" in part.columns else None
    path = Rows()
    lattice, dp_path, corridor, qp_path = (Rows(b_scale=SL_L_SCALE) for _ in range(4))
    st_dp, st_qp = Rows(scale=ST_T_SCALE), Rows(scale=ST_T_SCALE)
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
    # world path in metres; SL/ST lines in UI points (their spaces are stretched, see the module)
    for ent, rows, col, rad in ((f"/{d}/plan/path", path, color, 0.3),
                                (f"/{d}/sl/dp_path", dp_path, light, -1.5),
                                (f"/{d}/sl/corridor", corridor, (90, 90, 90), -1.0),
                                (f"/{d}/sl/qp_path", qp_path, color, -2.0),
                                (f"/{d}/st/dp", st_dp, light, -1.5),
                                (f"/{d}/st/qp", st_qp, color, -2.5)):
        if rows.a:  # entities no plan ever drew are left out (e.g. SL stages of snapshots)
            if ent not in styled:
                style(rec, ent, col, rad, draw_order=ORDER_EGO - 1.0)
                styled.add(ent)
            rows.send_strips(rec, ent, t, tick)
    if lattice.a:
        if f"/{d}/sl/lattice" not in styled:
            style(rec, f"/{d}/sl/lattice", (150, 150, 150), -1.5, points=True)
            styled.add(f"/{d}/sl/lattice")
        lattice.send_points(rec, f"/{d}/sl/lattice", t, tick)
    if has_diag:
        if f"/{d}/st/obstacles" not in styled:
            rec.log(f"/{d}/st/obstacles", rr.LineStrips2D.from_fields(radii=[-1.5], show_labels=True), static=True)
            styled.add(f"/{d}/st/obstacles")
        _send_st_regions(rec, f"/{d}/st/obstacles", st_rows, regions, t, tick)


_GREY = (120, 120, 120)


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
    strips_arr = flat_strips(x.astype(np.float32), y.astype(np.float32), np.asarray(plen, np.int32))
    r = np.asarray(rows)
    send_chunked(rec, entity, rr.LineStrips2D, t[r], tick[r], counts, strip_bytes(strips_arr) + 16.0,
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
    t, a = float_column(part, "t"), float_column(part, "a")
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
    t, s = float_column(part, "t"), float_column(part, "s")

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


