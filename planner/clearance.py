"""Speed-dependent lateral clearance: ``clearance_m(v) = c0 + c1 * v`` between footprints.

Passing an obstacle at speed v keeps at least that much between the ego's footprint and the
obstacle's (defaults 0.4 m + 0.04 s * v: 0.4 m at walking pace, 1.2 m at 72 km/h; Apollo nudges
static obstacles with at least 0.3 m, moving ones 0.4 m, and slows down while nudging). Static
and moving obstacles have their own (c0, c1). The same rule for both planners: it is
`PlannerConfig.clearance` (TOML table ``[clearance]``), identical in both default configs.

How the pipeline applies it:

* moving obstacles (speed stage): an obstacle whose footprint comes within ``clearance_m(v_ego)``
  of the ego's path footprint is in the ego's way (an ST region), so the ego follows or yields
  instead of squeezing past (`planner.st_graph`);
* static obstacles (path stage): the path QP's corridor keeps ``clearance_m(v_ego)`` from them
  where the road is wide enough (the corridor narrows back to the path config's margin where it
  is not), and `pass_speed_caps` then caps the speed along the chosen path wherever the
  clearance it actually leaves is narrower: ``v <= (c - c0) / c1`` alongside (never below
  ``creep_mps`` while any clearance is left: the ego slows to pass, it does not refuse to).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from planner.kernels import clearance_caps
from planner.kernels.box_distance import box_distance_to_one
from planner.types import Obstacle


@dataclass(frozen=True)
class ClearanceConfig:
    """Footprint-to-footprint clearance kept when passing: c0 (m) + c1 (s) * ego speed."""

    static_m: float = 0.4  # c0 for static (or stopped) obstacles
    static_s: float = 0.04  # c1 for static obstacles
    dynamic_m: float = 0.4  # c0 for moving obstacles
    dynamic_s: float = 0.04  # c1 for moving obstacles
    creep_mps: float = 2.0  # pass speed where less than c0 is left (but no contact)
    buffer_m: float = 0.1  # planned on top of the rule (tracking and snapshot timing eat into it)
    zone_before_m: float = 5.0  # the speed cap starts this far before the narrow stretch ...
    zone_time_s: float = 0.5  # ... plus this many seconds at the current speed

    def clearance_m(self, v: float | np.ndarray, static: bool) -> float | np.ndarray:
        """Clearance to keep at speed ``v`` (m/s)."""
        v = np.maximum(v, 0.0)
        return (self.static_m + self.static_s * v) if static else (self.dynamic_m + self.dynamic_s * v)

    def keep_m(self, v: float | np.ndarray, static: bool) -> float | np.ndarray:
        """What the planner aims to keep at speed ``v``: the rule plus ``buffer_m``."""
        return self.clearance_m(v, static) + self.buffer_m

    def pass_speed(self, c: np.ndarray, static: bool) -> np.ndarray:
        """Highest speed at which clearance ``c`` (m) is enough with ``buffer_m`` to spare
        (>= creep_mps while c > 0)."""
        c0, c1 = (self.static_m, self.static_s) if static else (self.dynamic_m, self.dynamic_s)
        c0 = c0 + self.buffer_m
        c = np.asarray(c, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = (c - c0) / c1 if c1 > 0 else np.where(c >= c0, np.inf, 0.0)
        return np.where(c > 0.0, np.maximum(v, self.creep_mps), 0.0)


def pass_speed_caps(d: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                    obstacles: Sequence[Obstacle], ego_length: float, ego_width: float,
                    cfg: ClearanceConfig, v_ego: float, reach_m: float = 4.0) -> np.ndarray | None:
    """Speed cap (m/s) at each path point ``d`` (inf where none) from the clearance the path
    leaves to each static obstacle: the ego footprint placed at every path point (path heading),
    `planner.footprint.box_distance` to each obstacle (compiled: `planner.kernels.box_distance`),
    `ClearanceConfig.pass_speed` of it. The cap of a narrow stretch reaches back
    ``zone_before_m + zone_time_s * v_ego`` along the path (so the planned slowdown is done
    before the ego's front is alongside). None if no cap."""
    if not obstacles or len(d) < 2:
        return None
    # Which path points each obstacle is near, for all obstacles at once (one (n_obs, n_pts)
    # matrix, the same element-wise hypot as one obstacle at a time); the footprint distances
    # only for the obstacles near some point.
    ox, oy, ol, ow = np.array([(o.x, o.y, o.length, o.width) for o in obstacles], float).T.copy()
    reach = 0.5 * (ego_length + np.hypot(ol, ow)) + reach_m
    near_all = clearance_caps.near_matrix(x, y, ox, oy, reach)
    rows = np.flatnonzero(near_all.any(axis=1))
    if rows.size == 0:
        return None  # no obstacle near any point: no cap (what `reach_caps_back` gives for all inf)
    cap = np.full(len(d), np.inf)
    for k in rows:
        o = obstacles[k]
        idx = np.flatnonzero(near_all[k])
        c = box_distance_to_one(x[idx], y[idx], yaw[idx], ego_length, ego_width, o.x, o.y, o.yaw, o.length, o.width)
        v = cfg.pass_speed(c, static=True)
        np.minimum.at(cap, idx, v)
    return reach_caps_back(cap, d, cfg, v_ego)


def reach_caps_back(cap: np.ndarray, d: np.ndarray, cfg: ClearanceConfig, v_ego: float) -> np.ndarray | None:
    """Per-point caps ``cap`` (inf where none) with each finite cap reaching back
    ``zone_before_m + zone_time_s * v_ego`` along ``d``; None if no point has a cap."""
    finite = np.isfinite(cap)
    if finite.any() and not finite.all():
        back = cfg.zone_before_m + cfg.zone_time_s * max(v_ego, 0.0)
        return clearance_caps.reach_back(cap, d, back)
    return cap if finite.any() else None
