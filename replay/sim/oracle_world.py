"""What the oracle knows about a drive, in advance: speed limits along the route, the whole
signal schedule and the lead vehicles' motion (the oracle is clairvoyant).

* `speed_cap(route, s, vehicle, a_lat)`: the route limit, the planners' curvature limit
  (`planner.st_graph.curvature_speed_limit` on the smoothed reference line) and the vehicle's
  top speed, the lowest of the three, at stations ``s``.
* `red_intervals(drive)`: every red phase of every stop line as ``(s_m, t_from, t_to)`` (a
  state holds from its snapshot to the next one; the last snapshot holds for ever).
* `lead_bound(drive, vehicle, min_gap_m)`: per obstacle snapshot, the highest station the ego's
  CENTRE may have so that its front stays ``min_gap_m`` behind the rear of every vehicle
  driving along the ego's lane (inf where there is none). Crossing and oncoming traffic and
  static objects are not bounds: the planners yield to or steer around those; a longitudinal
  oracle on the lane centre cannot. Nor is a vehicle that enters the lane BEHIND the ego
  (``floor``): the recorded world is placed around the recorded driver, and a replayed driver
  that has pulled ahead of it meets recorded cars appearing behind it; such a car is no lead
  (in the non-reactive replay it would drive through the ego, as the planners'
  ``contacts_by_recorded_traffic`` count), and bounding the oracle by it made every profile
  matched to such a driver infeasible.
* `ahead_of(drive, t, s)`: the drive with only the vehicle snapshots ahead of a reference
  driver (the one the oracle is matched to): the cars that driver had ahead of it, so that its
  own profile is one the oracle may drive (a car entering the lane between the earliest
  feasible station and the driver, or driving through it in the non-reactive replay, is no
  lead of it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import polars as pl

from planner.reference_line import ReferenceLine
from planner.route import Route
from planner.st_graph import curvature_speed_limit
from planner.vehicle import Vehicle
from replay.logs.drive import Drive
from replay.sim.results import project_path, route_heading

# An obstacle drives "along" the lane when its heading is within ~45 deg of the route's (the
# planners' ST graph uses the same cosine for its "along" class).
ALONG_COS = 0.7
STATIC_SPEED_MPS = 0.3  # slower than this: a static object, not a lead


def speed_cap(route: Route, s: np.ndarray, vehicle: Vehicle, a_lat_max_mps2: float) -> np.ndarray:
    """Lowest of route limit, curvature limit and vehicle top speed at stations ``s`` (m/s)."""
    ref = ReferenceLine.for_route(route)
    v_curve = np.interp(s, ref.s, curvature_speed_limit(ref.kappa, a_lat_max_mps2))
    return np.minimum(np.minimum(route.speed_limit_at(s), v_curve), vehicle.v_max_mps)


@dataclass(frozen=True)
class RedIntervals:
    """Red phases: stop line station ``s_m`` red during ``[t_from, t_to)`` (arrays, seconds)."""

    s_m: np.ndarray
    t_from: np.ndarray
    t_to: np.ndarray


def red_intervals(drive: Drive) -> RedIntervals:
    """All red phases of the drive's signal snapshots (a state holds until the next snapshot)."""
    sig, times = drive.signals, np.asarray(drive.signal_times, float)
    if sig.height == 0 or times.size == 0:
        z = np.zeros(0)
        return RedIntervals(z, z, z)
    red = sig.filter(pl.col("state").str.to_lowercase() == "red")
    t = red["t"].to_numpy().astype(float)
    i = np.searchsorted(times, t, side="left")
    nxt = np.where(i + 1 < times.size, times[np.minimum(i + 1, times.size - 1)], np.inf)
    return RedIntervals(red["s_m"].to_numpy().astype(float), t, nxt)


@dataclass(frozen=True)
class LeadBound:
    """Upper bound on the ego centre's station from the snapshot at ``t[i]`` on (inf = none)."""

    t: np.ndarray
    s_max: np.ndarray

    def at(self, t: np.ndarray) -> np.ndarray:
        """The bound in force at times ``t`` (the latest snapshot at or before; inf before any)."""
        t = np.asarray(t, float)
        if self.t.size == 0:
            return np.full(t.shape, np.inf)
        i = np.searchsorted(self.t, t, side="right") - 1
        return np.where(i >= 0, self.s_max[np.clip(i, 0, self.t.size - 1)], np.inf)


def lead_bound(drive: Drive, vehicle: Vehicle, min_gap_m: float,
               floor: Callable[[np.ndarray], np.ndarray] | None = None) -> LeadBound:
    """`LeadBound` from every moving obstacle that drives along the ego's lane (module doc).
    ``floor(t)``: the lowest station the ego centre can have at times ``t`` on any feasible
    profile (`replay.sim.oracle`: from the latest times to still arrive); a vehicle whose bound
    at its first in-lane snapshot is below it entered the lane behind the ego and is no lead."""
    times = np.asarray(drive.obstacle_times, float)
    bound = np.full(times.size, np.inf)
    obs = drive.obstacles
    if obs.height == 0 or times.size == 0:
        return LeadBound(times, bound)
    moving = obs.filter((pl.col("kind") != "static") & (pl.col("v").abs() >= STATIC_SPEED_MPS))
    route = drive.route
    for _, track in moving.sort("t").group_by("id", maintain_order=True):
        x, y = track["x"].to_numpy(), track["y"].to_numpy()
        s, l = project_path(route, x, y)  # followed along the track: loops cannot make it jump
        rel = track["yaw"].to_numpy() - route_heading(route, s)
        c, sn = np.abs(np.cos(rel)), np.abs(np.sin(rel))
        length, width = track["length"].to_numpy(), track["width"].to_numpy()
        half_long = 0.5 * (length * c + width * sn)
        half_lat = 0.5 * (length * sn + width * c)
        in_lane = (np.abs(l) < 0.5 * vehicle.width_m + half_lat) & (np.cos(rel) > ALONG_COS)
        if not in_lane.any():
            continue
        cap = s - half_long - 0.5 * vehicle.length_m - min_gap_m
        t_track = track["t"].to_numpy()
        if floor is not None:
            first = int(np.argmax(in_lane))
            if cap[first] < float(floor(t_track[first:first + 1])[0]):
                continue  # entered the lane behind the ego: not a lead
        k = np.searchsorted(times, t_track, side="left")
        k = np.clip(k, 0, times.size - 1)
        np.minimum.at(bound, k[in_lane], cap[in_lane])
    return LeadBound(times, bound)


def ahead_of(drive: Drive, t_ref: np.ndarray, s_ref: np.ndarray) -> Drive:
    """``drive`` without the obstacle snapshots whose centre is behind the reference driver's
    centre at that time (stations ``s_ref`` at times ``t_ref``, held at the ends; each track
    projected along itself as in `lead_bound`)."""
    obs = drive.obstacles
    if obs.height == 0 or len(t_ref) == 0:
        return drive
    rows = obs.with_row_index("_row")
    keep = np.ones(obs.height, bool)
    for _, track in rows.sort("t").group_by("id", maintain_order=True):
        s, _ = project_path(drive.route, track["x"].to_numpy(), track["y"].to_numpy())
        behind = s < np.interp(track["t"].to_numpy(), np.asarray(t_ref, float), np.asarray(s_ref, float))
        keep[track["_row"].to_numpy()[behind]] = False
    return drive if keep.all() else replace(drive, obstacles=obs.filter(pl.Series(keep)))
