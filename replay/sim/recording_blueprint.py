"""The layout (blueprint) a replay recording opens with, built for a person reading it.

Tabs:

* **Compare**: one world view per planner that follows its ego (`VIEW_AHEAD_M` ahead,
  `VIEW_BEHIND_M` behind, forward to the right), the logged drive as a grey ghost in each; a
  route overview; four plots overlaying every driver: speed (the only legend: the colours are
  fixed per driver), acceleration with the regen band shaded, battery power, cumulative energy.
* **Planner stages**: per planner, its path stage in the SL space and its speed stage in the ST
  space, large, with axes drawn as guides.
* **More series**: jerk, cumulative regen, gap to lead, motion phase, cycle and stage times.
* **Summary**: acceleration histograms, the comparison table, event logs.

Side panels start collapsed (the views get the screen); the time panel starts paused.
"""

from __future__ import annotations

from typing import Any, Sequence

import rerun.blueprint as rrb

from replay.sim.recording_style import (COLOR_NAMES, COMPARE_SERIES, DRIVER_TITLES, GHOST_NOTES,
                                        PLANNER_DRIVERS, SERIES, SL_L_SCALE, SL_VIEW_L_M, SL_VIEW_S_M, ST_T_SCALE,
                                        ST_VIEW_S_M, ST_VIEW_T_S, VIEW_AHEAD_M, VIEW_BEHIND_M, VIEW_HALF_WIDTH_M,
                                        Series)

TABS = ("Compare", "Planner stages", "More series", "Summary")
ACCEL_RANGE = (-3.5, 2.5)  # initial y range of the acceleration plot: the whole regen band shows


def _title(d: str) -> str:
    return DRIVER_TITLES.get(d, d)


def _key(d: str) -> str:
    """``EHMPP (green)``: the driver's title and colour."""
    color = COLOR_NAMES.get(d)
    return f"{_title(d)} ({color})" if color else _title(d)


def world_view(d: str, reference: Sequence[str]) -> rrb.Spatial2DView:
    """The world as driver ``d``'s ego sees it, following it; ``reference`` drivers (the logged
    drive) appear as ghosts."""
    contents = ["/world/**", f"/{d}/follow/**", f"/{d}/ego/**", f"/{d}/plan/**", f"/{d}/ahead"]
    contents += [f"/{r}/ego/footprint" for r in reference]
    ghosts = ", ".join(f"{_key(r)}: {GHOST_NOTES.get(r, 'reference')}" for r in reference)
    return rrb.Spatial2DView(
        origin=f"/{d}/follow", contents=contents,
        name=f"{_key(d)}: following the ego, forward →" + (f"  ·  {ghosts}" if ghosts else ""),
        visual_bounds=rrb.VisualBounds2D(x_range=[-VIEW_BEHIND_M, VIEW_AHEAD_M],
                                         y_range=[-VIEW_HALF_WIDTH_M, VIEW_HALF_WIDTH_M]))


def overview_view(drivers: Sequence[str]) -> rrb.Spatial2DView:
    """The whole route with a dot per ego."""
    return rrb.Spatial2DView(origin="/", contents=["/world/route/**", "/overview/**"],
                             name="route overview (north up): " + ", ".join(_key(d) for d in drivers))


def sl_view(d: str) -> rrb.Spatial2DView:
    """Driver ``d``'s path stage: lattice, DP path, corridor, QP path, in (s from the ego, l)."""
    lmax = SL_VIEW_L_M * SL_L_SCALE
    return rrb.Spatial2DView(
        origin=f"/{d}/sl", contents=[f"/{d}/sl/**", "/guides/sl/**"],
        name=f"{_key(d)}: path SL (s from the ego →, l left ↑, l ×{SL_L_SCALE:g})",
        visual_bounds=rrb.VisualBounds2D(x_range=[SL_VIEW_S_M[0] - 2.0, SL_VIEW_S_M[1] + 2.0],
                                         y_range=[-lmax - 3.0, lmax + 4.0]))


def st_view(d: str) -> rrb.Spatial2DView:
    """Driver ``d``'s speed stage: ST regions, DP and QP profiles, in (t, s)."""
    return rrb.Spatial2DView(
        origin=f"/{d}/st", contents=[f"/{d}/st/**", "/guides/st/**"],
        name=f"{_key(d)}: speed ST (t →, s ↑)",
        visual_bounds=rrb.VisualBounds2D(x_range=[-10.0, ST_VIEW_T_S * ST_T_SCALE + 2.0],
                                         y_range=[-ST_VIEW_S_M - 4.0, 8.0]))


def whole_drive() -> rrb.TimeAxis:
    """A time axis showing the whole drive (not a window around the time cursor)."""
    everything = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeAxis(view_range=everything)


def series_view(s: Series, drivers: Sequence[str], legend: bool = False, extra: Sequence[str] = (),
                name: str | None = None, **kwargs: Any) -> rrb.TimeSeriesView:
    """One series overlaid for every driver over the whole drive; the legend hidden unless
    ``legend``."""
    return rrb.TimeSeriesView(
        origin="/", contents=[*extra, *(f"/{d}/series/{s.name}" for d in drivers)],
        name=name or f"{s.label} [{s.unit}]", axis_x=whole_drive(),
        plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftTop, visible=legend), **kwargs)


def build_blueprint(drivers: Sequence[str], active_tab: str | None = None) -> rrb.Blueprint:
    """The layout of the module docstring for ``drivers`` (in order); ``active_tab`` (one of
    `TABS`) is the tab shown first (default: Compare)."""
    if active_tab is not None and active_tab not in TABS:
        raise ValueError(f"unknown tab {active_tab!r}; expected one of {', '.join(TABS)}")
    planners = [d for d in drivers if d in PLANNER_DRIVERS] or list(drivers)[:1]
    reference = [d for d in drivers if d not in planners]
    by_name = {s.name: s for s in SERIES}

    plots = []
    for name in COMPARE_SERIES:
        s = by_name[name]
        if name == "acceleration":
            plots.append(series_view(s, drivers, extra=["/guides/regen_band"],
                                     name=f"{s.label} [{s.unit}], regen band shaded",
                                     axis_y=rrb.ScalarAxis(range=ACCEL_RANGE)))
        else:
            plots.append(series_view(s, drivers, legend=name == "speed"))
    worlds = [world_view(d, reference) for d in planners]
    compare = rrb.Horizontal(
        rrb.Vertical(*worlds, overview_view(drivers), row_shares=[3] * len(worlds) + [2], name="world"),
        rrb.Vertical(*plots, name="plots"),
        column_shares=[3, 2], name=TABS[0])
    stages = rrb.Vertical(*[rrb.Horizontal(sl_view(d), st_view(d), column_shares=[5, 2])
                            for d in planners if d in PLANNER_DRIVERS] or [world_view(planners[0], reference)],
                          name=TABS[1])
    more = rrb.Grid(*[series_view(s, drivers) for s in SERIES if s.name not in COMPARE_SERIES],
                    *[rrb.TimeSeriesView(origin="/", contents=[f"/{d}/series/stage_ms/**"],
                                         name=f"{_title(d)}: planner stage times [ms]", axis_x=whole_drive(),
                                         plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftTop, visible=True))
                      for d in planners if d in PLANNER_DRIVERS],
                    name=TABS[2])
    summary = rrb.Vertical(
        rrb.Horizontal(*[rrb.BarChartView(origin=f"/summary/accel_histogram/{d}",
                                          name=f"{_key(d)}: acceleration histogram (% of time)")
                         for d in drivers]),
        rrb.Horizontal(rrb.TextDocumentView(origin="/summary/comparison", name="comparison"),
                       *[rrb.TextLogView(origin=f"/{d}/events", name=f"{_title(d)}: events") for d in drivers]),
        name=TABS[3])
    return rrb.Blueprint(
        rrb.Tabs(compare, stages, more, summary, active_tab=TABS.index(active_tab or TABS[0])),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="drive_time", state="collapsed", play_state="paused"))
