"""Decoders for other people's MCAP schemas (ROS 2, Foxglove) and inference of what they lack.

Importing this package registers the ROS 2 and Foxglove adapters with ``replay.logs.decoders``; the
reader then calls :func:`postprocess` on what it read. For a log whose ego state comes from a
third-party schema, postprocess fills (and lists in ``parts.inferred``, in plain words):

- ego speed: from a twist topic, else derived from the poses (``kinematics.speed_from_poses``);
- ego acceleration: from an accel topic, else an IMU (gravity removed), else derived from speed;
- ego yaw: from the direction of motion when the log's orientations are all unset;
- the route (when there is no /route): the logged ego path, resampled at 1 m and smoothed, with
  speed limits from ``--speed-limit``/the mapping file or inferred from the logged speeds;
- obstacle speeds where the log gives none: differenced between snapshots by id;
- stops (unless switched off): a stop line ahead of every standstill >= 3 s, red until the
  logged departure, as /signals.

Format-v1 logs are left untouched. Settings come from ``replay.logs.adapters.mapping``.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import polars as pl

from replay.logs.adapters import foxglove as _foxglove
from replay.logs.adapters import infer, kinematics, ros2
from replay.logs.adapters.mapping import AdapterSettings, current_settings
from replay.logs.decoders import V1_SCHEMAS, is_third_party, register_adapter
from replay.logs.drive import SIGNAL_SCHEMA

for _adapter in ros2.ADAPTERS + _foxglove.ADAPTERS:
    register_adapter(_adapter)

MOVED_M = 5.0  # a pose track spanning more than this has really moved
OBSTACLE_TRACK_GAP_S = 1.0  # an id unseen this long starts a new track (no differencing across)


def postprocess(parts: Any, options: Any) -> None:
    """Fill what a third-party log lacks (see the module docstring); no-op for format v1.

    ``parts`` is a ``replay.logs.decoders.DriveParts``, ``options`` the ``ReadOptions`` of the read.
    """
    settings = current_settings()
    _inferred_from_metadata(parts)
    ego_topic = parts.topics.get("ego")
    if is_third_party(parts) and parts.ego.height:
        _fill_ego(parts, settings, ego_topic)
    obs_topic = parts.topics.get("obstacles")
    if obs_topic and parts.schemas.get(obs_topic) not in V1_SCHEMAS and parts.obstacles.height:
        _fill_obstacle_speeds(parts, obs_topic)
    # A format-v1 log without /route stays an error (the reader says so); only third-party
    # logs get the route inferred.
    if parts.route is None and parts.ego.height and is_third_party(parts):
        s_ego = _infer_route(parts, settings, ego_topic)
        if settings.infer_stops and "signals" not in parts.topics:
            _infer_stops(parts, s_ego)


def _inferred_from_metadata(parts: Any) -> None:
    """A log written by ``ehmpp convert`` lists what it inferred in its metadata (JSON list)."""
    text = parts.metadata.get("inferred") if isinstance(parts.metadata, dict) else None
    if not text:
        return
    try:
        items = json.loads(text)
    except (TypeError, ValueError):
        items = [str(text)]
    if isinstance(items, list):
        parts.inferred.extend(str(i) for i in items if i not in parts.inferred)


# --- ego ------------------------------------------------------------------------------------------

def _fill_ego(parts: Any, settings: AdapterSettings, ego_topic: str) -> None:
    ego = parts.ego
    t = ego["t"].to_numpy()
    x, y = ego["x"].to_numpy(), ego["y"].to_numpy()
    yaw = ego["yaw"].to_numpy().copy()
    v = ego["v"].to_numpy().copy()
    a = ego["a"].to_numpy().copy()
    span = float(np.hypot(x.max() - x.min(), y.max() - y.min())) if len(x) else 0.0
    moved = span > MOVED_M
    notes: list[str] = []
    wanted: dict[str, str] = {}
    # Speed: missing when NaN, or all zero although the poses moved (twist left unfilled).
    v_missing = np.isnan(v)
    if moved and np.all(np.nan_to_num(v) == 0.0):
        v_missing[:] = True
    if v_missing.any():
        topic, note = ros2.pick_supplement("twist", parts.schemas, settings.supplements.get("twist"))
        if topic:
            wanted["twist"] = topic
        elif note:
            notes.append(note)
    if np.isnan(a).any():
        for kind in ("accel", "imu"):
            topic, note = ros2.pick_supplement(kind, parts.schemas, settings.supplements.get(kind))
            if topic:
                wanted[kind] = topic
                break
            if note:
                notes.append(note)
    series = ros2.read_supplements(parts.path, parts.start_time_ns, wanted, parts.schemas) if wanted else {}

    if v_missing.any():
        filled = _from_series(series.get("twist"), t, v_missing, v)
        if filled is not None:
            parts.inferred.append(f"ego speed on {ego_topic} taken from {series['twist'].topic} "
                                  f"({parts.schemas[series['twist'].topic]})")
            v_missing = np.isnan(v)
        if v_missing.any():
            vp = kinematics.speed_from_poses(t, x, y)
            v[v_missing] = vp[v_missing]
            share = "" if v_missing.all() else f" for {int(v_missing.sum())} of {len(v)} samples"
            parts.inferred.append(
                f"ego speed derived from the poses on {ego_topic}{share} (the log gives none): "
                f"central difference over {2 * kinematics.SPEED_HALF_WINDOW_S:g} s")
    v = np.abs(v)

    a_missing = np.isnan(a)
    if a_missing.any():
        src = series.get("accel") or series.get("imu")
        if src is not None and src.note == "raw":
            src = ros2.remove_imu_offset(src, t, v)
        filled = _from_series(src, t, a_missing, a)
        if filled is not None:
            how = f"; {src.note}" if src.note else ""
            parts.inferred.append(f"ego acceleration taken from {src.topic} "
                                  f"({parts.schemas[src.topic]}{how})")
            a_missing = np.isnan(a)
        if a_missing.any():
            ad = kinematics.accel_from_speed(t, v)
            a[a_missing] = ad[a_missing]
            share = "" if a_missing.all() else f" for {int(a_missing.sum())} of {len(a)} samples"
            parts.inferred.append(
                f"ego acceleration derived from the speed{share} (the log gives none): "
                f"least-squares slope over {2 * kinematics.ACCEL_HALF_WINDOW_S:g} s windows")

    if moved and np.all(yaw == 0.0):
        yaw = _yaw_from_motion(x, y)
        parts.inferred.append(f"ego heading on {ego_topic} taken from the direction of motion "
                              f"(the log's orientations are unset)")
    parts.inferred.extend(notes)
    parts.ego = ego.with_columns(pl.Series("v", v), pl.Series("a", a), pl.Series("yaw", yaw))


def _from_series(series: Any, t: np.ndarray, missing: np.ndarray, out: np.ndarray) -> bool | None:
    """Fill ``out[missing]`` from a series interpolated at ``t`` (inside its time span only)."""
    if series is None or len(series.t) == 0:
        return None
    inside = missing & (t >= series.t[0] - 0.05) & (t <= series.t[-1] + 0.05)
    if not inside.any():
        return None
    out[inside] = np.interp(t[inside], series.t, series.value)
    return True


def _yaw_from_motion(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Heading of the displacement to the next pose >= 0.5 m away; held while standing."""
    yaw = np.zeros(len(x))
    j = 0
    last = 0.0
    for i in range(len(x)):
        j = max(j, i)
        while j < len(x) and math.hypot(x[j] - x[i], y[j] - y[i]) < infer.GATE_M:
            j += 1
        if j < len(x):
            last = math.atan2(y[j] - y[i], x[j] - x[i])
        yaw[i] = last
    return yaw


# --- obstacles ------------------------------------------------------------------------------------

def _fill_obstacle_speeds(parts: Any, topic: str) -> None:
    obs = parts.obstacles
    if not obs["v"].is_nan().any():
        return
    obs = obs.with_row_index("_row")
    v_out = obs["v"].to_numpy().copy()
    for (oid,), grp in obs.group_by(["id"], maintain_order=True):
        g = grp.sort("t")
        rows = g["_row"].to_numpy()
        vv = g["v"].to_numpy()
        if not np.isnan(vv).any():
            continue
        t = g["t"].to_numpy()
        gx, gy, gyaw = g["x"].to_numpy(), g["y"].to_numpy(), g["yaw"].to_numpy()
        est = np.zeros(len(t))
        # split into tracks at gaps, then central differences projected on the heading
        cuts = np.flatnonzero(np.diff(t) > OBSTACLE_TRACK_GAP_S) + 1
        for seg in np.split(np.arange(len(t)), cuts):
            if len(seg) < 2:
                continue
            st = t[seg]
            dx = np.gradient(gx[seg], st)
            dy = np.gradient(gy[seg], st)
            est[seg] = np.abs(dx * np.cos(gyaw[seg]) + dy * np.sin(gyaw[seg]))
        fill = np.isnan(vv)
        v_out[rows[fill]] = est[fill]
    parts.obstacles = obs.with_columns(pl.Series("v", v_out)).drop("_row")
    parts.inferred.append(f"obstacle speeds on {topic} differenced between snapshots by id "
                          f"(the log gives none)")


# --- route and stops ------------------------------------------------------------------------------

def _infer_route(parts: Any, settings: AdapterSettings, ego_topic: str | None) -> np.ndarray:
    """Set ``parts.route`` from the ego path; return the ego's arc length along it."""
    ego = parts.ego
    x, y = ego["x"].to_numpy(), ego["y"].to_numpy()
    v = ego["v"].to_numpy()
    centerline = infer.route_centerline_from_path(x, y, float(ego["yaw"][0]))
    length = float(np.hypot(*np.diff(centerline, axis=0).T).sum())
    s_ego = infer.project_track(centerline, x, y)
    parts.inferred.append(
        f"route inferred from the logged ego path on {ego_topic}: resampled at "
        f"{infer.ROUTE_SPACING_M:g} m, smoothed over {infer.SMOOTH_WINDOW_M:g} m, extended "
        f"{infer.EXTEND_AHEAD_M:g} m straight past the last pose ({length:.0f} m)")
    if settings.speed_limit_mps is not None:
        limits = [{"s_m": 0.0, "limit_mps": float(settings.speed_limit_mps)}]
        src = f" from {settings.source}" if settings.source else ""
        parts.inferred.append(f"speed limit {settings.speed_limit_mps * 3.6:g} km/h everywhere "
                              f"(given{src}, not in the log)")
    else:
        limits = infer.infer_speed_limits(s_ego, v, length)
        listed = ", ".join(f"{e['limit_mps'] * 3.6:.0f} km/h from {e['s_m']:.0f} m" for e in limits)
        parts.inferred.append(
            f"speed limits inferred from the logged speeds (per {infer.LIMIT_SEGMENT_M:g} m, the "
            f"{infer.LIMIT_PERCENTILE:g}th percentile rounded up to 10 km/h, at least "
            f"{infer.LIMIT_MIN_KMH:g} km/h): {listed}")
    parts.route = {"centerline": centerline.tolist(),
                   "lane_width_m": float(settings.lane_width_m or 3.5),
                   "lanes_left": 0, "lanes_right": 0, "speed_limits": limits, "grade": []}
    return s_ego


def _infer_stops(parts: Any, s_ego: np.ndarray) -> None:
    t, v = parts.ego["t"].to_numpy(), parts.ego["v"].to_numpy()
    stops = infer.infer_stops(t, v, s_ego)
    add_stop_signals(parts, stops, float(t[0]))


def add_stop_signals(parts: Any, stops: list[infer.InferredStop], t0: float) -> None:
    """Put inferred stops into ``parts.signals``/``signal_times`` and list them in ``inferred``."""
    snaps = infer.stop_signal_snapshots(stops, t0)
    if not snaps:
        return
    rows: dict[str, list] = {k: [] for k in SIGNAL_SCHEMA}
    for ts, states in snaps:
        for s in states:
            rows["t"].append(ts)
            rows["id"].append(s["id"])
            rows["s_m"].append(s["s_m"])
            rows["state"].append(s["state"])
    parts.signals = pl.DataFrame(rows, schema=SIGNAL_SCHEMA)
    parts.signal_times = np.asarray([ts for ts, _ in snaps], dtype=float)
    for k, st in enumerate(stops):
        until = f"until the logged departure at t={st.t_depart:.1f} s" if st.t_depart is not None \
            else "to the end of the log (the ego never left)"
        parts.inferred.append(
            f"stop inferred_stop_{k + 1}: the logged ego stood still (v < {infer.STANDSTILL_MPS:g} m/s) "
            f"from t={st.t_stop:.1f} s at s={st.s_ego_m:.1f} m; stop line at s={st.s_m:.1f} m, red "
            f"{until}")
