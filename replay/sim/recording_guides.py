"""Reading aids of the Rerun recording: static geometry that carries no data of its own but makes
the data readable (2D views in Rerun have no axes).

* ``/guides/regen_band`` the regen band on the acceleration plot: decelerations between the
  vehicle's lowest and highest regenerating deceleration, drawn as a dense zigzag between the two
  edges with min/max aggregation, which the plot renders as a shaded band;
* ``/guides/sl/{grid,labels,road}`` station and lateral grid of the SL views, road edges;
* ``/guides/st/{grid,labels}`` time and distance grid of the ST views;
* ``/D/follow/ruler`` distance marks ahead of and behind the ego in its world view (children
  of ``/D/follow``, so drawn in the ego's frame).

All are static, in display coordinates (see `replay.sim.recording_columns`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import rerun as rr

from replay.logs.drive import Drive
from replay.sim.recording_columns import send_chunked
from replay.sim.recording_style import (GUIDE_COLOR, REGEN_BAND_COLOR, SL_L_SCALE, SL_VIEW_L_M, SL_VIEW_S_M,
                                    ST_T_SCALE, ST_VIEW_S_M, ST_VIEW_T_S, VIEW_AHEAD_M, VIEW_BEHIND_M,
                                    VIEW_HALF_WIDTH_M)

REGEN_BAND_STEP_S = 0.05  # zigzag spacing: several points per pixel at any whole-drive zoom
_LABEL_COLOR = (110, 110, 110)
_ROAD_COLOR = (60, 60, 60)
_GRID_RADIUS = rr.components.Radius.ui_points([0.6])
_ORDER_GUIDES = -10.0  # below every data entity


def log_guides(rec: rr.RecordingStream, drive: Drive, drivers: Sequence[str],
               window: tuple[float, float], regen_band: tuple[float, float]) -> None:
    """Every guide of the module docstring; ``window`` is the drive's (first, last) time,
    ``regen_band`` the (lowest, highest) regenerating deceleration in m/s²."""
    log_regen_band(rec, window, regen_band)
    _log_sl_axes(rec, drive)
    _log_st_axes(rec)
    for d in drivers:
        _log_ruler(rec, d)


def log_regen_band(rec: rr.RecordingStream, window: tuple[float, float], band: tuple[float, float]) -> None:
    """``/guides/regen_band``: accelerations from ``-band[1]`` to ``-band[0]`` over ``window``."""
    t0, t1 = window
    lo, hi = sorted(float(b) for b in band)
    n = max(2, int(np.ceil((t1 - t0) / REGEN_BAND_STEP_S)) + 1)
    t = t0 + np.arange(n) * REGEN_BAND_STEP_S
    values = np.where(np.arange(n) % 2 == 0, -lo, -hi)
    rec.log("/guides/regen_band",
            rr.SeriesLines(colors=[REGEN_BAND_COLOR], widths=[1.0],
                           names=[f"regen band ({lo:g} to {hi:g} m/s² deceleration)"],
                           aggregation_policy=rr.components.AggregationPolicy.MinMax), static=True)
    send_chunked(rec, "/guides/regen_band", rr.Scalars, t, None, None, 8.0, scalars=values)


def _lines(rec: rr.RecordingStream, entity: str, strips: list[list[tuple[float, float]]],
           color: Sequence[int] = GUIDE_COLOR, radius: object = _GRID_RADIUS) -> None:
    rec.log(entity, rr.LineStrips2D(strips, colors=[color], radii=radius, draw_order=_ORDER_GUIDES),
            static=True)


def _labels(rec: rr.RecordingStream, entity: str, points: list[tuple[float, float]], text: list[str]) -> None:
    rec.log(entity, rr.Points2D(points, labels=text, colors=[_LABEL_COLOR], radii=[0.0], show_labels=True,
                                draw_order=_ORDER_GUIDES), static=True)


def _log_sl_axes(rec: rr.RecordingStream, drive: Drive) -> None:
    """Stations every 20 m from the ego (x = s - s_ego), lateral offsets every 2 m (y = -l x
    SL_L_SCALE), the reference line, and the road edges of the route."""
    s0, s1 = SL_VIEW_S_M
    lmax = SL_VIEW_L_M * SL_L_SCALE
    stations = np.arange(0.0, s1 + 1e-9, 20.0)
    offsets = np.arange(-SL_VIEW_L_M, SL_VIEW_L_M + 1e-9, 2.0)
    grid = [[(s, -lmax), (s, lmax)] for s in stations] + \
        [[(s0, -l * SL_L_SCALE), (s1, -l * SL_L_SCALE)] for l in offsets]
    _lines(rec, "/guides/sl/grid", grid)
    text = [f"{s:.0f} m" for s in stations] + [f"l {l:+.0f} m" if l else "ref line" for l in offsets]
    pts = [(s, lmax + 1.5) for s in stations] + [(s0 + 1.0, -l * SL_L_SCALE) for l in offsets]
    _labels(rec, "/guides/sl/labels", pts, text)
    route = drive.route
    _lines(rec, "/guides/sl/road", [[(s0, -b * SL_L_SCALE), (s1, -b * SL_L_SCALE)]
                                    for b in (route.left_bound_m, route.right_bound_m)],
           color=_ROAD_COLOR, radius=rr.components.Radius.ui_points([1.5]))


def _log_st_axes(rec: rr.RecordingStream) -> None:
    """Seconds of plan time (x = t x ST_T_SCALE) and metres along the path from the ego (y = -s)."""
    times = np.arange(0.0, ST_VIEW_T_S + 1e-9, 1.0)
    dists = np.arange(0.0, ST_VIEW_S_M + 1e-9, 20.0)
    x1 = times[-1] * ST_T_SCALE
    grid = [[(t * ST_T_SCALE, 0.0), (t * ST_T_SCALE, -dists[-1])] for t in times] + \
        [[(0.0, -s), (x1, -s)] for s in dists]
    _lines(rec, "/guides/st/grid", grid)
    text = [f"{t:.0f} s" for t in times] + [f"{s:.0f} m" for s in dists[1:]]
    pts = [(t * ST_T_SCALE, 4.0) for t in times] + [(-4.0, -s) for s in dists[1:]]
    _labels(rec, "/guides/st/labels", pts, text)


def _log_ruler(rec: rr.RecordingStream, d: str) -> None:
    """Marks every 25 m from the ego inside the view, across it (ego frame: x forward, y = -left)."""
    marks = np.arange(-VIEW_BEHIND_M, VIEW_AHEAD_M + 1e-9, 25.0)
    marks = marks[(marks != 0.0) & (marks > -VIEW_BEHIND_M) & (marks < VIEW_AHEAD_M)]
    h = VIEW_HALF_WIDTH_M * 0.8
    _lines(rec, f"/{d}/follow/ruler", [[(m, -h), (m, h)] for m in marks])
    _labels(rec, f"/{d}/follow/ruler/labels", [(m, -h - 1.5) for m in marks],
            [f"{m:+.0f} m" for m in marks])
