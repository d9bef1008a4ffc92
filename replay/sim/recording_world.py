"""The recorded world in the Rerun recording, and how each driver's ego sees it.

Shared by every driver (logged once):

* ``/world/route/{centerline,lane_edges,lane_dividers}`` static road geometry;
* ``/world/obstacles`` oriented box outlines per obstacle snapshot, coloured by kind, unlabelled
  (a route's worth of labels piles up; the labels that matter are per driver, below);
* ``/world/signals`` the stop line of each signal across the road, coloured by its state.

Per driver ``D`` (one function each):

* ``/D/follow`` the ego's pose per tick as a transform (`log_follow_frame`): a view whose origin
  is ``/D/follow`` draws the world in the ego's frame, forward to the right and left of travel up,
  so it follows the ego without a hand on the mouse;
* ``/D/ahead`` labels of the obstacles and signals within the planning horizon ahead of the ego
  (`log_ahead_labels`), at every tick;
* ``/overview/D`` the ego's position as a dot of fixed screen size for the route overview
  (`log_overview_marker`: at route scale a footprint is a speck).

World data has no tick of its own: each snapshot gets the first tick of the reference driver (the
first planner present) at or after its time, the tick whose planning request first saw it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
import polars as pl
import rerun as rr

from replay.logs.drive import Drive
from replay.sim.recording_columns import box_outlines, float_column, send_chunked, strips_array, to_display
from replay.sim.recording_style import (DRIVER_COLORS, KIND_COLORS, LABEL_HORIZON_S, LABEL_MIN_AHEAD_M,
                                    OTHER_COLOR, PLANNER_DRIVERS, STATE_COLORS)

# Obstacles this far beyond the road edges are still labelled (parked cars sit just outside it).
LABEL_LATERAL_MARGIN_M = 3.0
# Signal labels sit beside the road, left of it, so they do not cover the ego's path.
SIGNAL_LABEL_OFFSET_M = 4.0
_UNKNOWN_COLOR = (128, 128, 128)

# Draw order (higher on top): road below everything, then signals, obstacles, plans, egos.
ORDER_ROAD, ORDER_SIGNALS, ORDER_OBSTACLES, ORDER_EGO, ORDER_LABELS = 0.0, 10.0, 20.0, 40.0, 50.0


# ---------------------------------------------------------------------------------------------
# Snapshots

@dataclass(frozen=True)
class Snapshots:
    """Rows of one snapshot table (obstacles or signals) sorted by time: snapshot ``k`` holds
    rows ``start[k] : start[k] + count[k]``."""

    times: np.ndarray
    rows: pl.DataFrame
    count: np.ndarray
    start: np.ndarray

    @classmethod
    def of(cls, frame: pl.DataFrame, times: np.ndarray) -> "Snapshots":
        """Group ``frame`` (column ``t``) into the snapshots at ``times``."""
        times = np.asarray(times, float)
        frame = frame.sort("t", maintain_order=True)
        if times.size == 0:
            z = np.zeros(0, np.int64)
            return cls(times, frame.head(0), z, z)
        snap = np.clip(np.searchsorted(times, frame["t"].to_numpy().astype(float) - 1e-9, side="left"),
                       0, times.size - 1)
        count = np.bincount(snap, minlength=times.size)
        return cls(times, frame, count, np.concatenate([[0], np.cumsum(count)[:-1]]))

    def pairs_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(query index, row) of every row of the latest snapshot at or before each ``t[i]``."""
        if self.times.size == 0:
            z = np.zeros(0, np.int64)
            return z, z
        k = np.searchsorted(self.times, np.asarray(t, float) + 1e-9, side="right") - 1
        n = np.where(k >= 0, self.count[np.clip(k, 0, None)], 0)
        q = np.repeat(np.arange(len(t)), n)
        first = np.repeat(np.where(k >= 0, self.start[np.clip(k, 0, None)], 0), n)
        within = np.arange(q.size) - np.repeat(np.cumsum(n) - n, n)
        return q, first + within


@dataclass(frozen=True)
class WorldIndex:
    """The drive's obstacle and signal snapshots with where each row sits along the route."""

    obstacles: Snapshots
    obstacle_s: np.ndarray  # route station of each obstacle row
    obstacle_l: np.ndarray  # lateral offset (left positive) of each obstacle row
    signals: Snapshots
    signal_xy: np.ndarray  # (n, 2) stop line centre of each signal row
    signal_nrm: np.ndarray  # (n, 2) left normal of the route there


def index_world(drive: Drive) -> WorldIndex:
    """Snapshots of ``drive`` and the route stations of its obstacles (each distinct position
    projected once: static obstacles repeat in every snapshot)."""
    obs = Snapshots.of(drive.obstacles, drive.obstacle_times)
    s = l = np.zeros(0)
    if obs.rows.height:
        from planner import kernels  # planner is below replay: allowed
        from planner.reference_line import ReferenceLine

        xy = np.column_stack([obs.rows["x"].to_numpy(), obs.rows["y"].to_numpy()]).astype(float)
        # Distinct positions as complex numbers (x + iy, the same 16 bytes a row): a 1-D unique,
        # ~10x faster than unique(axis=0) on 10^5 rows and the same rows in the same order.
        uniq_c, inv = np.unique(xy.view(np.complex128).ravel(), return_inverse=True)
        uniq = uniq_c.view(np.float64).reshape(-1, 2)
        # With the numpy references (bitwise the kernels' results): one projection per recording
        # is not worth importing numba and loading its kernels into the writing process (~0.5 s).
        previous = kernels.set_enabled(False)
        try:
            us, ul = ReferenceLine.for_route(drive.route).to_frenet(uniq[:, 0], uniq[:, 1])
        finally:
            kernels.set_enabled(previous)
        inv = np.ravel(inv)
        s, l = np.asarray(us)[inv], np.asarray(ul)[inv]
    sig = Snapshots.of(drive.signals, drive.signal_times)
    xy, nrm = point_on_route(drive, sig.rows["s_m"].to_numpy().astype(float)) if sig.rows.height \
        else (np.zeros((0, 2)), np.zeros((0, 2)))
    return WorldIndex(obs, s, l, sig, xy, nrm)


def reference_grid(parts: Mapping[str, pl.DataFrame]) -> tuple[np.ndarray, np.ndarray] | None:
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


def point_on_route(drive: Drive, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(xy, left normal) at arc lengths ``s``."""
    route = drive.route
    pts = route.centerline
    x = np.interp(s, route.s, pts[:, 0])
    y = np.interp(s, route.s, pts[:, 1])
    seg = np.diff(pts, axis=0)
    k = np.clip(np.searchsorted(route.s, s, side="right") - 1, 0, len(seg) - 1)
    h = np.arctan2(seg[k, 1], seg[k, 0])
    return np.column_stack([x, y]), np.column_stack([-np.sin(h), np.cos(h)])


# ---------------------------------------------------------------------------------------------
# Shared world

def log_world(rec: rr.RecordingStream, drive: Drive, world: WorldIndex,
              grid: tuple[np.ndarray, np.ndarray] | None) -> None:
    """Route, obstacles and stop lines (see the module docstring)."""
    _log_route(rec, drive)
    _log_obstacles(rec, world.obstacles, grid)
    _log_signals(rec, drive, world, grid)


def _log_route(rec: rr.RecordingStream, drive: Drive) -> None:
    route = drive.route
    pts, nrm = _route_frame(drive)
    rec.log("/world/route/centerline",
            rr.LineStrips2D([to_display(pts[:, 0], pts[:, 1])], colors=[(150, 150, 150)], radii=[0.08],
                            draw_order=ORDER_ROAD), static=True)
    edges = [to_display(*(pts + off * nrm).T) for off in (route.left_bound_m, route.right_bound_m)]
    rec.log("/world/route/lane_edges", rr.LineStrips2D(edges, colors=[(40, 40, 40)], radii=[0.15],
                                                       draw_order=ORDER_ROAD), static=True)
    w = route.lane_width_m
    offs = [w * (k + 0.5) for k in range(-route.lanes_right, route.lanes_left)]
    offs = [o for o in offs if abs(o) > 1e-9 and route.right_bound_m < o < route.left_bound_m]
    if offs:
        rec.log("/world/route/lane_dividers",
                rr.LineStrips2D([to_display(*(pts + o * nrm).T) for o in offs], colors=[(170, 170, 170)],
                                radii=[0.07], draw_order=ORDER_ROAD), static=True)


def _log_obstacles(rec: rr.RecordingStream, obs: Snapshots, grid: tuple[np.ndarray, np.ndarray] | None) -> None:
    if obs.times.size == 0:
        return
    rows = obs.rows
    outlines = box_outlines(rows["x"].to_numpy(), rows["y"].to_numpy(), rows["yaw"].to_numpy(),
                            rows["length"].to_numpy(), rows["width"].to_numpy())
    colors = np.asarray([KIND_COLORS.get(k, OTHER_COLOR) for k in rows["kind"].to_list()],
                        np.uint8).reshape(-1, 3)
    # static radius and draw order only: a static colour would shadow the per-row colours
    rec.log("/world/obstacles", rr.LineStrips2D.from_fields(radii=[0.15], draw_order=ORDER_OBSTACLES),
            static=True)
    send_chunked(rec, "/world/obstacles", rr.LineStrips2D, obs.times, _world_ticks(obs.times, grid),
                 obs.count, 44.0, strips=strips_array(outlines), colors=colors)


def _log_signals(rec: rr.RecordingStream, drive: Drive, world: WorldIndex,
                 grid: tuple[np.ndarray, np.ndarray] | None) -> None:
    sig = world.signals
    if sig.times.size == 0:
        return
    colors = np.asarray([STATE_COLORS.get(str(s), _UNKNOWN_COLOR) for s in sig.rows["state"].to_list()],
                        np.uint8).reshape(-1, 3)
    route = drive.route
    a = world.signal_xy + route.left_bound_m * world.signal_nrm
    b = world.signal_xy + route.right_bound_m * world.signal_nrm
    lines = np.stack([to_display(a[:, 0], a[:, 1]), to_display(b[:, 0], b[:, 1])], axis=1)
    rec.log("/world/signals", rr.LineStrips2D.from_fields(radii=[0.6], draw_order=ORDER_SIGNALS), static=True)
    send_chunked(rec, "/world/signals", rr.LineStrips2D, sig.times, _world_ticks(sig.times, grid),
                 sig.count, 20.0, strips=strips_array(lines), colors=colors)


# ---------------------------------------------------------------------------------------------
# Per driver: how its ego sees the world

def log_follow_frame(rec: rr.RecordingStream, d: str, part: pl.DataFrame) -> None:
    """``/D/follow``: the ego's pose per tick, ego frame -> display frame.

    Display coordinates are ``(x, -y)``, so a world heading ``yaw`` is the display angle ``-yaw``:
    the transform rotates by ``-yaw`` about z and translates to ``(x, -y)``. The ego frame's +x is
    its forward and its -y (up on screen) its left.
    """
    t, x, y, yaw = float_column(part, "t"), float_column(part, "x"), float_column(part, "y"), float_column(part, "yaw")
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return
    tick = part["tick"].to_numpy()[ok]
    half = -np.nan_to_num(yaw[ok]) / 2.0
    zero = np.zeros(half.size, np.float32)
    quat = np.column_stack([zero, zero, np.sin(half), np.cos(half)]).astype(np.float32)
    trans = np.column_stack([x[ok], -y[ok], zero]).astype(np.float32)
    send_chunked(rec, f"/{d}/follow", rr.Transform3D, t[ok], tick, None, 28.0,
                 translation=trans, quaternion=quat)


def log_overview_marker(rec: rr.RecordingStream, d: str, part: pl.DataFrame) -> None:
    """``/overview/D``: the ego's position per tick, a dot of fixed screen size."""
    t, x, y = float_column(part, "t"), float_column(part, "x"), float_column(part, "y")
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return
    rec.log(f"/overview/{d}", rr.Points2D.from_fields(colors=[DRIVER_COLORS.get(d, OTHER_COLOR)],
                                                      radii=rr.components.Radius.ui_points([6.0]),
                                                      draw_order=ORDER_LABELS), static=True)
    send_chunked(rec, f"/overview/{d}", rr.Points2D, t[ok], part["tick"].to_numpy()[ok], None, 8.0,
                 positions=to_display(x[ok], y[ok]))


def ahead_horizon_m(v: np.ndarray) -> np.ndarray:
    """The planning horizon ahead of an ego at speed ``v``: max(path_length_min_m, v * horizon_s)
    of the default planner configuration (`LABEL_MIN_AHEAD_M`, `LABEL_HORIZON_S`)."""
    return np.maximum(LABEL_MIN_AHEAD_M, np.nan_to_num(np.asarray(v, float)) * LABEL_HORIZON_S)


# Ticks paired with snapshot rows at a time: every tick of a long drive with every signal of
# its route would be millions of pairs at once, most of them out of reach and dropped.
PAIR_WINDOW = 4096


def kept_pairs(snaps: Snapshots, t: np.ndarray, keep: Callable[[np.ndarray, np.ndarray], np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray]:
    """`Snapshots.pairs_at` of ``t`` filtered by ``keep(q, r)`` (a mask), `PAIR_WINDOW` ticks at a
    time, so memory holds the kept pairs, not all of them; same pairs in the same order."""
    qs, rs = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for i0 in range(0, len(t), PAIR_WINDOW):
        q, r = snaps.pairs_at(t[i0:i0 + PAIR_WINDOW])
        q = q + i0
        k = keep(q, r)
        qs.append(q[k])
        rs.append(r[k])
    return np.concatenate(qs), np.concatenate(rs)


def log_ahead_labels(rec: rr.RecordingStream, d: str, part: pl.DataFrame, drive: Drive,
                     world: WorldIndex) -> None:
    """``/D/ahead``: at every tick of ``D``, a label on each obstacle and signal between the ego
    and its planning horizon (`ahead_horizon_m`) along the route: ``id, distance`` (plus speed
    for a moving obstacle, state for a signal), coloured like the thing it names."""
    if part.height == 0:
        return
    t, s_ego = float_column(part, "t"), float_column(part, "s")
    reach = ahead_horizon_m(float_column(part, "v"))
    route = drive.route
    pos, labels, colors, row_of = [], [], [], []

    def obstacle_near(q: np.ndarray, r: np.ndarray) -> np.ndarray:
        ds, lat = world.obstacle_s[r] - s_ego[q], world.obstacle_l[r]
        return (ds >= 0.0) & (ds <= reach[q]) & (lat <= route.left_bound_m + LABEL_LATERAL_MARGIN_M) \
            & (lat >= route.right_bound_m - LABEL_LATERAL_MARGIN_M)

    q, r = kept_pairs(world.obstacles, t, obstacle_near)
    if q.size:
        ds = world.obstacle_s[r] - s_ego[q]
        rows = world.obstacles.rows
        ids, kinds = rows["id"].to_numpy()[r], rows["kind"].to_numpy()[r]
        speed = rows["v"].cast(pl.Float64).fill_null(0.0).to_numpy()[r]
        pos.append(np.column_stack([rows["x"].to_numpy()[r], rows["y"].to_numpy()[r]]))
        labels += [f"{i} {v:.0f} m/s, {g:.0f} m" if v >= 0.5 else f"{i}, {g:.0f} m"
                   for i, v, g in zip(ids, speed, ds)]
        colors += [KIND_COLORS.get(k, OTHER_COLOR) for k in kinds]
        row_of.append(q)

    s_signal = world.signals.rows["s_m"].to_numpy().astype(float)

    def signal_near(q: np.ndarray, r: np.ndarray) -> np.ndarray:
        ds = s_signal[r] - s_ego[q]
        return (ds >= 0.0) & (ds <= reach[q])

    q, r = kept_pairs(world.signals, t, signal_near)
    if q.size:
        ds = s_signal[r] - s_ego[q]
        rows = world.signals.rows
        ids, states = rows["id"].to_numpy()[r], rows["state"].to_numpy()[r]
        pos.append(world.signal_xy[r] + (route.left_bound_m + SIGNAL_LABEL_OFFSET_M) * world.signal_nrm[r])
        labels += [f"{i} {st}, {g:.0f} m" for i, st, g in zip(ids, states, ds)]
        colors += [STATE_COLORS.get(str(st), _UNKNOWN_COLOR) for st in states]
        row_of.append(q)

    q_all = np.concatenate(row_of) if row_of else np.zeros(0, np.int64)
    order = np.argsort(q_all, kind="stable")  # rows in tick order, obstacles before signals
    xy = np.concatenate(pos)[order] if pos else np.zeros((0, 2))
    counts = np.bincount(q_all, minlength=part.height)
    rec.log(f"/{d}/ahead", rr.Points2D.from_fields(radii=[0.3], show_labels=True, draw_order=ORDER_LABELS),
            static=True)
    send_chunked(rec, f"/{d}/ahead", rr.Points2D, t, part["tick"].to_numpy(), counts, 40.0,
                 positions=to_display(xy[:, 0], xy[:, 1]), labels=[labels[i] for i in order],
                 colors=np.asarray([colors[i] for i in order], np.uint8).reshape(-1, 3))
