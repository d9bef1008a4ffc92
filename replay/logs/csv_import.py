"""Speed traces from CSV (fleet GPS loggers, OBD dumps, drive cycles) to format-v1 drive logs.

The trace (time and speed columns; optional grade or elevation) becomes a logged ego driving
it along a straight route or a given route (a JSON file in the /route message shape), sampled
at ``RATE_HZ``. Speed is linear between the CSV rows and position its exact integral. Stops are
inferred as for third-party logs (``replay.logs.adapters.infer``): a stop line 4 m ahead of every
standstill of >= 3 s, red on /signals until the logged departure. What is inferred is listed
in the log's "ehmpp" metadata (key ``inferred``, a JSON list), which the reader reports.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import UserError
from replay.logs import format as lf
from replay.logs.adapters import infer

RATE_HZ = 10.0
UNITS = {"m/s": 1.0, "km/h": 1.0 / 3.6, "mph": 0.44704}
GRADE_UNITS = ("ratio", "percent")
GRADE_ENTRY_STEP_M = 5.0  # one grade entry per this much distance
ELEVATION_STEP_M = 10.0  # elevation resampled on this distance grid; grade over +-1 step


@dataclass
class SpeedTrace:
    """A speed trace read from CSV: time (s, from the first row), speed (m/s), optional grade
    (rise over run) or elevation (m) per row."""

    source: Path
    t: np.ndarray
    v: np.ndarray
    grade: np.ndarray | None = None
    elevation: np.ndarray | None = None
    t0: float = 0.0  # the first row's time as written


@dataclass
class ConvertSummary:
    """What ``convert_trace`` wrote."""

    out: Path
    duration_s: float
    distance_m: float
    samples: int
    stops: list[infer.InferredStop] = field(default_factory=list)
    speed_limits: list[dict[str, float]] = field(default_factory=list)
    inferred: list[str] = field(default_factory=list)


def _number(path: Path, row: int, line: int, col: str, text: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise UserError(path, f"row {row} (line {line}): column {col!r} value {text!r} is not a number") from None
    if not math.isfinite(value):
        raise UserError(path, f"row {row} (line {line}): column {col!r} value {text!r} is not a finite number")
    return value


def read_speed_trace(path: str | Path, *, time_col: str = "time_s", speed_col: str = "speed_mps",
                     units: str = "m/s", grade_col: str | None = None,
                     elevation_col: str | None = None, grade_units: str = "ratio") -> SpeedTrace:
    """Read and check a speed-trace CSV (header row, comma-separated). UserError names the file
    and the row (data rows count from 1; the line number includes the header)."""
    path = Path(path)
    if units not in UNITS:
        raise UserError("--units", f"unknown speed unit {units!r}; choose one of {', '.join(UNITS)}")
    if grade_units not in GRADE_UNITS:
        raise UserError("--grade-units", f"unknown grade unit {grade_units!r}; choose ratio or percent")
    if grade_col and elevation_col:
        raise UserError(path, "give either --grade-col or --elevation-col, not both")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise UserError(path, "no such file") from None
    except IsADirectoryError:
        raise UserError(path, "is a directory, not a CSV file") from None
    except UnicodeDecodeError:
        raise UserError(path, "not a text (UTF-8) CSV file") from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if not header or not any(h.strip() for h in header):
        raise UserError(path, "empty CSV file (no header row)")
    header = [h.strip() for h in header]
    wanted = [("time", time_col), ("speed", speed_col)]
    if grade_col:
        wanted.append(("grade", grade_col))
    if elevation_col:
        wanted.append(("elevation", elevation_col))
    idx: dict[str, int] = {}
    for what, col in wanted:
        if col not in header:
            raise UserError(path, f"no column {col!r} (the {what} column); columns: {', '.join(header)}")
        idx[what] = header.index(col)
    cols: dict[str, list[float]] = {k: [] for k in idx}
    row = 0
    for line, fields in enumerate(reader, start=2):
        if not fields or all(not f.strip() for f in fields):
            continue  # blank lines
        row += 1
        if len(fields) < len(header):
            raise UserError(path, f"row {row} (line {line}): {len(fields)} fields, the header has {len(header)}")
        for what, j in idx.items():
            cols[what].append(_number(path, row, line, header[j], fields[j].strip()))
        if cols["speed"][-1] < 0:
            raise UserError(path, f"row {row} (line {line}): speed {cols['speed'][-1]:g} is negative")
        if row > 1 and not cols["time"][-1] > cols["time"][-2]:
            raise UserError(path, f"row {row} (line {line}): time {cols['time'][-1]:g} does not increase "
                                  f"(previous row: {cols['time'][-2]:g})")
        if "grade" in cols:
            g = cols["grade"][-1] / (100.0 if grade_units == "percent" else 1.0)
            if abs(g) > 0.5:
                raise UserError(path, f"row {row} (line {line}): grade {g:g} (rise over run) is beyond +-0.5; "
                                      f"is it in percent (--grade-units percent)?")
    if row < 2:
        raise UserError(path, f"needs at least 2 data rows, has {row}")
    t = np.asarray(cols["time"])
    grade = None
    if "grade" in cols:
        grade = np.asarray(cols["grade"]) / (100.0 if grade_units == "percent" else 1.0)
    return SpeedTrace(source=path, t=t - t[0], v=np.asarray(cols["speed"]) * UNITS[units],
                      grade=grade, elevation=np.asarray(cols["elevation"]) if "elevation" in cols else None,
                      t0=float(t[0]))


def load_route_file(path: str | Path) -> dict[str, Any]:
    """A route JSON file in the /route message shape (docs/log_format.md), checked."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(path, "no such route file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise UserError(path, f"not a valid JSON route file: {err}") from None
    errors = lf.schema_errors(lf.ROUTE_JSON_SCHEMA, data, limit=3)
    if errors:
        raise UserError(path, "not a /route message: " + "; ".join(errors))
    problems = lf.route_problems(data)
    if problems:
        raise UserError(path, problems[0])
    return data


def _resample(trace: SpeedTrace, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, v, a, s) at ``rate_hz``: v linear between rows, s its exact integral, a the slope of
    the interval each sample lies in (the mean of both at a row)."""
    n = int(math.floor(trace.t[-1] * rate_hz + 1e-9)) + 1
    t = np.arange(n) / rate_hz
    grid = np.union1d(t, trace.t)
    vg = np.interp(grid, trace.t, trace.v)
    sg = np.concatenate([[0.0], np.cumsum(0.5 * (vg[1:] + vg[:-1]) * np.diff(grid))])
    s = np.interp(t, grid, sg)
    v = np.interp(t, trace.t, trace.v)
    slope = np.diff(trace.v) / np.diff(trace.t)
    k = np.clip(np.searchsorted(trace.t, t, side="right") - 1, 0, len(slope) - 1)
    a = slope[k]
    at_row = np.isin(t, trace.t) & (k > 0)
    a[at_row] = 0.5 * (slope[k[at_row]] + slope[k[at_row] - 1])
    return t, v, a, s


def _grade_entries(trace: SpeedTrace, s_rows: np.ndarray) -> list[dict[str, float]]:
    if trace.grade is not None:
        out, last = [], -math.inf
        for s, g in zip(s_rows, trace.grade):
            if s - last >= GRADE_ENTRY_STEP_M or not out:
                out.append({"s_m": float(s), "grade": float(g)})
                last = s
        out[0]["s_m"] = 0.0
        return out
    if trace.elevation is None:
        return []
    # elevation vs distance: keep the first row at each distance (standstills repeat s)
    s_u, first = np.unique(s_rows, return_index=True)
    if len(s_u) < 2 or s_u[-1] < 2 * ELEVATION_STEP_M:
        return [{"s_m": 0.0, "grade": 0.0}]
    grid = np.arange(0.0, s_u[-1] + 1e-9, ELEVATION_STEP_M)
    z = np.interp(grid, s_u, trace.elevation[first])
    g = np.clip(np.gradient(z, grid), -0.5, 0.5)
    return [{"s_m": float(s), "grade": float(x)} for s, x in zip(grid, g)]


def _pose_along(centerline: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    seg = np.diff(centerline, axis=0)
    s_nodes = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    x = np.interp(s, s_nodes, centerline[:, 0])
    y = np.interp(s, s_nodes, centerline[:, 1])
    k = np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, len(seg) - 1)
    yaw = np.arctan2(seg[k, 1], seg[k, 0])
    return x, y, yaw


def convert_trace(trace: SpeedTrace, out: str | Path, *, route: str | Path = "straight",
                  lane_width_m: float | None = None, speed_limit_kmh: float | None = None,
                  infer_stops: bool = True, rate_hz: float = RATE_HZ) -> ConvertSummary:
    """Write ``trace`` as a format-v1 log at ``out`` (atomically, via DriveLogWriter).

    ``route``: "straight" or a route JSON file; ``lane_width_m`` (default 3.5, or the file's)
    and ``speed_limit_kmh`` (default: the file's limits, else inferred) override the route's.
    """
    from replay.logs.writer import DriveLogWriter

    out = Path(out)
    if lane_width_m is not None and not (math.isfinite(lane_width_m) and lane_width_m > 0):
        raise UserError("--lane-width", f"must be a positive number of metres, got {lane_width_m!r}")
    if speed_limit_kmh is not None and not (math.isfinite(speed_limit_kmh) and speed_limit_kmh > 0):
        raise UserError("--speed-limit", f"must be a positive number of km/h, got {speed_limit_kmh!r}")
    t, v, a, s = _resample(trace, rate_hz)
    distance = float(s[-1])
    s_rows = np.interp(trace.t, t, s)
    inferred: list[str] = []
    if str(route) == "straight":
        length = distance + infer.EXTEND_AHEAD_M
        n = max(int(math.ceil(length / infer.ROUTE_SPACING_M)), 1)
        centerline = np.column_stack([np.linspace(0.0, n * infer.ROUTE_SPACING_M, n + 1), np.zeros(n + 1)])
        route_rec: dict[str, Any] = {"lane_width_m": lane_width_m or 3.5, "lanes_left": 0,
                                     "lanes_right": 0}
        inferred.append(f"route: a straight road along +x ({length:.0f} m: the trace's {distance:.0f} m "
                        f"plus {infer.EXTEND_AHEAD_M:g} m), lane width {route_rec['lane_width_m']:g} m")
    else:
        route_rec = load_route_file(route)
        centerline = np.asarray(route_rec["centerline"], dtype=float)
        length = lf.route_length(route_rec)
        if lane_width_m is not None:
            route_rec["lane_width_m"] = lane_width_m
        if distance > length:
            raise UserError(route, f"the trace drives {distance:.0f} m but the route is only "
                                   f"{length:.0f} m long")
    x, y, yaw = _pose_along(centerline, s)

    if speed_limit_kmh is not None:
        limits = [{"s_m": 0.0, "limit_mps": speed_limit_kmh / 3.6}]
        inferred.append(f"speed limit {speed_limit_kmh:g} km/h everywhere (given to convert)")
    elif str(route) != "straight":
        limits = route_rec["speed_limits"]
    else:
        limits = infer.infer_speed_limits(s, v, length)
        listed = ", ".join(f"{e['limit_mps'] * 3.6:.0f} km/h from {e['s_m']:.0f} m" for e in limits)
        inferred.append(f"speed limits inferred from the trace's speeds (per {infer.LIMIT_SEGMENT_M:g} m, "
                        f"the {infer.LIMIT_PERCENTILE:g}th percentile rounded up to 10 km/h, at least "
                        f"{infer.LIMIT_MIN_KMH:g} km/h): {listed}")
    grade = _grade_entries(trace, s_rows)
    if trace.elevation is not None:
        inferred.append(f"road grade from the elevation column (resampled every {ELEVATION_STEP_M:g} m "
                        f"of distance, central difference)")
    if not grade and str(route) != "straight":
        grade = route_rec.get("grade") or []

    stops = infer.infer_stops(t, v, s) if infer_stops else []
    snaps = infer.stop_signal_snapshots(stops, 0.0)
    for k, st in enumerate(stops):
        until = f"until the logged departure at t={st.t_depart:.1f} s" if st.t_depart is not None \
            else "to the end of the trace"
        inferred.append(f"stop inferred_stop_{k + 1}: the trace stands still (v < {infer.STANDSTILL_MPS:g} m/s) "
                        f"from t={st.t_stop:.1f} s at s={st.s_ego_m:.1f} m; stop line at s={st.s_m:.1f} m, "
                        f"red {until}")

    start_ns = int(round(trace.t0 * 1e9)) if trace.t0 > 0 else 0
    with DriveLogWriter(out, description=f"converted from {trace.source.name}", start_ns=start_ns) as w:
        w.metadata["converted_from"] = str(trace.source)
        w.metadata["inferred"] = json.dumps(inferred)
        w.write_route(centerline.tolist(), speed_limits=limits, lane_width_m=route_rec["lane_width_m"],
                      lanes_left=route_rec["lanes_left"], lanes_right=route_rec["lanes_right"],
                      grade=grade or None)
        sig_i = 0
        for i in range(len(t)):
            while sig_i < len(snaps) and snaps[sig_i][0] <= t[i] + 1e-9:
                w.write_signals(snaps[sig_i][0], snaps[sig_i][1])
                sig_i += 1
            w.write_ego(float(t[i]), float(x[i]), float(y[i]), float(yaw[i]), float(v[i]), float(a[i]))
    return ConvertSummary(out=out, duration_s=float(t[-1]), distance_m=distance, samples=len(t),
                          stops=stops, speed_limits=limits, inferred=inferred)
