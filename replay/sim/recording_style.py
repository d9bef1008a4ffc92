"""What the recording looks like, shared by the data (`replay.sim.recording`) and its layout
(`replay.sim.recording_blueprint`): driver colours and titles, the series, the display scales of the
SL and ST spaces, and the extent of the ego-following world views.

One colour per driver everywhere (world, SL/ST, every plot), explained once in the Compare tab.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.config import PlannerConfig  # planner is below replay: allowed

APPLICATION_ID = "ehmpp"
DRIVER_ORDER = ("ehmpp", "ehmpp_spat", "baseline", "logged", "oracle")
PLANNER_DRIVERS = ("ehmpp", "ehmpp_spat", "baseline")
DRIVER_COLORS: dict[str, tuple[int, int, int]] = {
    "ehmpp": (46, 160, 67),  # green
    "ehmpp_spat": (148, 103, 189),  # purple: EHMPP with SPaT and coasting
    "baseline": (255, 127, 14),  # orange
    "logged": (140, 140, 140),  # grey
    "oracle": (30, 30, 30),  # near black: the clairvoyant energy-optimal bound
}
OTHER_COLOR = (31, 119, 180)
DRIVER_TITLES = {"ehmpp": "EHMPP", "ehmpp_spat": "EHMPP + SPaT", "baseline": "Baseline", "logged": "Logged",
                 "oracle": "Oracle"}
COLOR_NAMES = {"ehmpp": "green", "ehmpp_spat": "purple", "baseline": "orange", "logged": "grey", "oracle": "black"}
# What a reference driver drawn as a ghost in the planners' world views is.
GHOST_NOTES = {"logged": "recorded drive", "oracle": "energy-optimal bound"}

# The world views follow their ego (its frame: forward is right, left of travel is up) and show
# this much of the road around it.
VIEW_AHEAD_M = 150.0
VIEW_BEHIND_M = 50.0
VIEW_HALF_WIDTH_M = 25.0
# Signals and obstacles are labelled only within the planning horizon ahead of the ego: the
# planner's path length, max(path_length_min_m, v * horizon_s) with the default configuration.
LABEL_MIN_AHEAD_M = float(PlannerConfig.path_length_min_m)
LABEL_HORIZON_S = float(PlannerConfig.horizon_s)

ST_T_SCALE = 20.0  # display units per second of plan time: an 8 s, 160 m ST view is square
# SL display stretches the lateral offset: a 0.5 m lattice step beside 100 m of station would be
# a hair at 1:1 (the 2D view keeps its aspect ratio).
SL_L_SCALE = 4.0
SL_VIEW_S_M = (-10.0, 130.0)  # station range of the SL views, metres from the ego
SL_VIEW_L_M = 6.0  # lateral half-range, metres (before SL_L_SCALE)
ST_VIEW_T_S = 8.5  # time range of the ST views, seconds
ST_VIEW_S_M = 160.0  # distance range of the ST views, metres

KIND_COLORS = {"vehicle": (31, 119, 180), "pedestrian": (214, 39, 40), "cyclist": (148, 103, 189),
               "static": (127, 127, 127)}
STATE_COLORS = {"red": (220, 30, 30), "yellow": (240, 200, 0), "green": (40, 180, 40)}
DECISION_COLORS = {"stop": (214, 39, 40), "follow": (31, 119, 180), "yield": (255, 187, 120),
                   "overtake": (148, 103, 189), "ignore": (180, 180, 180)}
REGEN_BAND_COLOR = (31, 119, 180, 60)  # translucent blue: the band the motor regenerates in
GUIDE_COLOR = (200, 200, 200)  # distance marks and axes: light, behind the data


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
# The four on the Compare tab; the others have a tab of their own.
COMPARE_SERIES = ("speed", "acceleration", "battery_power", "net_energy")
STAGE_SERIES = (("path_dp_ms", "path DP"), ("path_qp_ms", "path QP"),
                ("speed_dp_ms", "speed DP"), ("speed_qp_ms", "speed QP"))
# Stage times are plotted per planner, one colour per stage (series key ``stage_ms/<stage>``).
STAGE_COLORS = {"path_dp": (148, 103, 189), "path_qp": (197, 176, 213), "speed_dp": (140, 86, 75),
                "speed_qp": (227, 119, 194)}
