"""Stage 2b: obstacles and signals into the ST graph along the chosen path.

Everything here is in the speed planner's frame: ``d`` is arc length ALONG THE CHOSEN PATH
measured from the ego's projection on it (ego at d = 0), ``t`` is time from the planning time.
An ST region is, for each time knot, the interval of ego-CENTRE positions ``d`` at which the
ego's footprint would overlap the obstacle's footprint: the obstacle box is projected on the
path (centre -> (d_c, l_c), half extents along/across the path from its relative heading); it
overlaps at that time when its lateral interval meets [-(w/2 + margin), w/2 + margin] (ego half
width + margin), and then occupies d in [d_c - lon_half - L/2, d_c + lon_half + L/2] (L the ego
length): bumpers touch at the region's edges.

Moving obstacles are predicted with constant velocity along their heading (the log's future is
never read). Stop lines are static walls at the line from t = 0 (front bumper at the line, so
the region starts at s_line - L/2). Yellow: stop if the ego can stop comfortably before the line
(v^2 / (2 b_comfort) <= distance, b_comfort = ``safety.yellow_comfort_decel_mps2``), otherwise go
through. Red: stop, unless even the vehicle's maximum braking cannot stop before the line (the
front is already at/over it or v^2 / (2 a_max) > distance): then the line is ignored and the
decision says so (braking would only leave the car standing in the junction).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from planner.config import PlannerConfig
from planner.interp1d import interp as _interp
from planner import kernels
from planner.cruise import parse_cruise
from planner.kernels import path_stations, polyline_projection, st_maybe_near, st_path_geom, st_target
from planner.kernels.st_path_geom import unwrap_yaw  # noqa: F401 - re-exported (replay.sim.closed_loop)
from planner.obstacle_tracks import travel
from planner.route import Route
from planner.speed_targets import V_TAB, dist_tables, profile_grade_key, target_profile, v_opt_table
from planner.types import EgoState, Obstacle, Signal
from planner.vehicle import Vehicle


@dataclass
class PathGeom:
    """The chosen path as a dense polyline. ``d`` is arc length from the ego's projection
    (negative behind the ego); ``s`` route arc length; ``l`` lateral offset from the reference."""

    d: np.ndarray
    s: np.ndarray
    l: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    kappa: np.ndarray

    @classmethod
    def from_arrays(cls, s: np.ndarray, l: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
                    kappa: np.ndarray, ego_xy: tuple[float, float]) -> "PathGeom":
        """Build from station arrays; ``d`` is measured from the ego's projection on the path."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        d = st_path_geom.anchored_arc_length(x, y, ego_xy[0], ego_xy[1])  # arc length less the ego's foot point's
        return cls(d, np.asarray(s, float), np.asarray(l, float), x, y, np.asarray(yaw, float), np.asarray(kappa, float))

    @property
    def length_ahead(self) -> float:
        """Path length ahead of the ego, m."""
        return float(self.d[-1])

    def interp(self, d: np.ndarray) -> dict[str, np.ndarray]:
        """Route s, l, x, y, yaw, kappa at path positions ``d`` (linear; extrapolated past the end
        along the last heading). One kernel call (`planner.kernels.path_stations`)."""
        out = path_stations.path_stations(np.asarray(d, float), self.d, self.s, self.l, self.x, self.y, self.kappa,
                                          self.yaw)
        return {"s": out[0], "l": out[1], "x": out[2], "y": out[3], "kappa": out[4], "yaw": out[5]}


def project_points(geom: PathGeom, qx: np.ndarray, qy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project points on the path polyline: (arc length of the foot point in ``geom.d`` units
    when called on a built geom (raw arc length while building), signed lateral distance, left +).

    Brute force over segments (paths are ~100-300 points and callers pass few points; the
    compiled kernel `planner.kernels.polyline_projection`); beyond either end the end segment is
    extended."""
    return polyline_projection.project(geom.x, geom.y, geom.d, np.asarray(qx, float), np.asarray(qy, float))


@dataclass
class StRegion:
    """One obstacle or stop line in the ST graph. ``lo``/``hi`` (shape of ``StGraph.t``) are the
    ego-centre d-interval occupied at each time (NaN where the obstacle is off the path).
    ``motion``: static | along | oncoming | crossing | stop_line. ``v_along``: obstacle speed
    along the path (m/s). ``decision``: stop | follow | yield | overtake | ignore (set by
    `classify` and refined after the speed DP)."""

    id: str
    kind: str
    motion: str
    lo: np.ndarray
    hi: np.ndarray
    v_along: float = 0.0
    decision: str = "ignore"
    reason: str = ""
    gap_speed: float | None = None  # speed the time gap is taken at (min of lead and ego speeds)
    d_now: float = float("nan")  # obstacle centre's projection on the path now (t = 0)
    vulnerable: bool = False  # a pedestrian or cyclist: passed ahead of only when clearly ahead (no DP flip)
    window_end_s: float | None = None  # SPaT (`planner.spat`): a red line that opens at this time

    @property
    def holds_ego(self) -> bool:
        """Whether the ego must slow for this region over the whole horizon (`slows_ego` and not a
        SPaT time window, which only keeps the ego behind the line until it opens): what the
        phase rule and the regen envelope brake for."""
        return self.slows_ego and self.window_end_s is None

    def exists(self) -> np.ndarray:
        """Mask of the time knots where the region is present."""
        return np.isfinite(self.lo)

    @property
    def slows_ego(self) -> bool:
        """Whether the ego must end up behind this region (stop, follow or yield)."""
        return self.decision in ("stop", "follow", "yield")

    def final_speed(self) -> float:
        """Speed the ego must be down to when it reaches the region: the lead's speed along the
        path when following, 0 for a stop or a yield."""
        return max(self.v_along, 0.0) if self.decision == "follow" else 0.0

    def hard_gap(self, cfg: PlannerConfig) -> float:
        """Bumper-to-bumper gap that must be kept behind this region (m): stop lines the stop
        buffer; obstacles min_gap + time_gap * min(v_obstacle, v_ego)."""
        if self.kind == "stop_line":
            return cfg.safety.stop_buffer_m
        v = max(self.v_along, 0.0) if self.gap_speed is None else self.gap_speed
        return cfg.safety.min_gap_m + cfg.safety.time_gap_s * v


@dataclass
class StGraph:
    """All ST regions plus the speed limit along the path (``limit_d``/``limit_v``)."""

    t: np.ndarray
    regions: list[StRegion]
    limit_d: np.ndarray
    limit_v: np.ndarray
    grade_d: np.ndarray
    path_end_d: float
    notes: list[str] = field(default_factory=list)
    target_v: np.ndarray | None = None  # `planner.speed_targets.target_profile` on limit_d
    coast_until_d: float = float("-inf")  # coast (`planner.coasting`) before this path position
    spat_cap_mps: float | None = None  # cap on the reference speed at the ego (`planner.spat`, `planner.coasting`)
    cap_v: np.ndarray | None = None  # clearance speed caps on limit_d (`planner.clearance`), inf = none

    def cap_at(self, d: np.ndarray) -> np.ndarray:
        """Clearance speed cap at path positions ``d`` (the lowest of the two samples around each
        position, so a cap is never interpolated away at the edge of its stretch)."""
        if self.cap_v is None:
            return np.full(np.shape(d), np.inf)
        i = np.minimum(np.maximum(self.limit_d.searchsorted(d), 1), len(self.limit_d) - 1)  # np.clip
        return np.minimum(self.cap_v[i - 1], self.cap_v[i])

    def target_at(self, d: np.ndarray) -> np.ndarray:
        """Reference speed (v_target made reachable ahead of drops) at path positions ``d``."""
        if self.target_v is None:
            return self.speed_limit_at(d)
        return _interp(d, self.limit_d, self.target_v)

    def speed_limit_at(self, d: np.ndarray) -> np.ndarray:
        """Speed limit (route and curvature) at path positions ``d`` (piecewise linear samples)."""
        return _interp(d, self.limit_d, self.limit_v)

    def grade_at(self, d: np.ndarray) -> np.ndarray:
        """Road grade at path positions ``d``."""
        return _interp(d, self.limit_d, self.grade_d)


_THIRDS = np.ones(3) / 3.0


def curvature_speed_limit(kappa: np.ndarray, a_lat_max_mps2: float) -> np.ndarray:
    """The planners' curvature speed limit v <= sqrt(a_lat / |kappa|) at curvature samples
    ``kappa`` (1/m). Curvature is smoothed over ~3 samples so a single noisy polyline vertex
    cannot stop the car. Also used by the oracle (`replay.sim.oracle`), so both obey one limit."""
    k = np.abs(np.asarray(kappa, dtype=float))
    if len(k) >= 3:
        k = np.convolve(np.concatenate((k[:1], k, k[-1:])), _THIRDS, mode="valid")  # edge-padded
    return np.sqrt(a_lat_max_mps2 / np.maximum(k, 1e-6))


def _limits(geom: PathGeom, route, cfg: PlannerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Route limit and curvature limit (`curvature_speed_limit`) along the path, plus grade."""
    v_route = route.speed_limit_at(geom.s)
    v_curve = curvature_speed_limit(geom.kappa, cfg.safety.a_lat_max_mps2)
    return geom.d, np.minimum(v_route, v_curve), route.grade_at(geom.s)


def _obstacle_region(o: Obstacle, geom: PathGeom, t: np.ndarray, vehicle: Vehicle,
                     cfg: PlannerConfig, accel: float = 0.0, margin: float | None = None) -> StRegion | None:
    """Project one obstacle into the ST graph; None if it never comes near the path within the
    horizon. Prediction along its heading: constant velocity, or braking on to a stop when its
    estimated acceleration ``accel`` says it brakes hard (`planner.obstacle_tracks.travel`).
    ``margin``: lateral margin for a moving obstacle (default ``safety.lateral_margin_m``)."""
    moving = abs(o.v) >= cfg.safety.static_speed_mps and o.kind != "static"
    margin = cfg.safety.lateral_margin_m if margin is None else margin
    tt = t if moving else t[:1]
    along = travel(o.v, accel, tt, cfg.emergency.brake_threshold_mps2)
    cx = o.x + np.cos(o.yaw) * along
    cy = o.y + np.sin(o.yaw) * along
    reach = 0.5 * np.hypot(o.length, o.width) + 0.5 * vehicle.width_m + margin
    # Cheap reject: the motion segment's endpoints and midpoint far from every path point.
    probe_x = np.array([cx[0], cx[len(cx) // 2], cx[-1]])
    probe_y = np.array([cy[0], cy[len(cy) // 2], cy[-1]])
    span = 0.5 * float(np.hypot(cx[-1] - cx[0], cy[-1] - cy[0]))
    dmin = np.min((geom.x[None, :] - probe_x[:, None]) ** 2 + (geom.y[None, :] - probe_y[:, None]) ** 2)
    if np.sqrt(dmin) > reach + span + 2.0:
        return None
    d_c, l_c = project_points(geom, cx, cy)
    j = np.minimum(np.maximum(geom.d.searchsorted(d_c), 0), len(geom.d) - 1)  # np.clip
    rel = o.yaw - geom.yaw[j]
    c, s = np.abs(np.cos(rel)), np.abs(np.sin(rel))
    lon_half = 0.5 * o.length * c + 0.5 * o.width * s
    lat_half = 0.5 * o.length * s + 0.5 * o.width * c
    half_w = 0.5 * vehicle.width_m + (margin if moving else cfg.safety.static_lateral_margin_m)
    overlap = (l_c - lat_half <= half_w) & (l_c + lat_half >= -half_w)
    overlap &= (d_c >= geom.d[0] - lon_half) & (d_c <= geom.d[-1] + lon_half)
    if not np.any(overlap):
        return None
    lo = np.where(overlap, d_c - lon_half - 0.5 * vehicle.length_m, np.nan)
    hi = np.where(overlap, d_c + lon_half + 0.5 * vehicle.length_m, np.nan)
    if not moving:
        lo = np.full(len(t), lo[0])
        hi = np.full(len(t), hi[0])
    k0 = int(np.argmax(overlap))
    cos_rel = float(np.cos(rel[k0]))
    v_along = float(o.v * cos_rel) if moving else 0.0
    if not moving:
        motion = "static"
    elif cos_rel > 0.7:
        motion = "along"
    elif cos_rel < -0.7:
        motion = "oncoming"
    else:
        motion = "crossing"
    return StRegion(o.id, "obstacle", motion, lo, hi, v_along, d_now=float(d_c[0]),
                    vulnerable=o.kind in ("pedestrian", "cyclist"))


def _passed_before_it_enters(reg: StRegion, o: Obstacle, v_ego: float, t: np.ndarray, vehicle: Vehicle,
                             margin: float) -> bool:
    """Whether a slower obstacle moving along the path, not on it now, is passed (the ego's rear
    ``margin`` ahead of its front) before its predicted footprint first reaches the path."""
    ex = reg.exists()
    dv = v_ego - max(reg.v_along, 0.0)
    if ex[0] or dv < 0.5 or not np.any(ex):
        return False
    t_enter = float(t[int(np.argmax(ex))])
    t_pass = (reg.d_now + 0.5 * (vehicle.length_m + o.length) + margin) / dv
    return t_pass < t_enter


def _maybe_near(obstacles: Sequence[Obstacle], geom: PathGeom, t: np.ndarray, vehicle: Vehicle,
                cfg: PlannerConfig, margin: float) -> np.ndarray:
    """The cheap reject of `_obstacle_region` for all obstacles at once (one distance matrix
    instead of one per obstacle): False where the obstacle is certainly rejected there. Kept
    conservative by 1e-6 m, so the per-obstacle test decides every borderline case exactly as
    before."""
    n = len(obstacles)
    if n <= 2:  # the per-obstacle test is as cheap as this set-up for one or two obstacles
        return np.ones(n, bool)
    obs = np.array([(o.x, o.y, o.v, o.yaw, o.length, o.width) for o in obstacles], float)
    yaw = np.ascontiguousarray(obs[:, 3])  # numpy's cos/sin on a contiguous array, as always
    not_static = np.array([o.kind != "static" for o in obstacles])
    tp = np.array([t[0], t[len(t) // 2], t[-1]])  # probes: start, middle, end of the motion
    return st_maybe_near.maybe_near(obs, np.cos(yaw), np.sin(yaw), not_static, cfg.safety.static_speed_mps, tp,
                                    0.5 * vehicle.width_m, margin, geom.x, geom.y)


def _stop_line_region(sig: Signal, geom: PathGeom, ego: EgoState, s_ego: float, t: np.ndarray,
                      vehicle: Vehicle, cfg: PlannerConfig) -> StRegion | None:
    """A red/yellow signal as a static wall at its line (see the module docstring for the rule)."""
    state = sig.state.lower()
    if state not in ("red", "yellow"):
        return None
    # Distance from the ego centre to the line along the path: route s -> path d.
    if not (geom.s[0] <= sig.s_m <= geom.s[-1] + 1e-6):
        return None if sig.s_m > geom.s[-1] or sig.s_m < s_ego else None
    d_line = float(_interp(sig.s_m, geom.s, geom.d))
    front_gap = d_line - 0.5 * vehicle.length_m  # front bumper to the line
    v = max(ego.v, 0.0)
    lo = np.full(len(t), d_line - 0.5 * vehicle.length_m)
    hi = np.full(len(t), d_line + 0.5 * vehicle.length_m)
    reg = StRegion(f"stop:{sig.id}", "stop_line", "stop_line", lo, hi, 0.0, "stop")
    a_max = vehicle.max_decel_mps2
    if front_gap <= 0.0:
        reg.decision, reg.reason = "ignore", "front already at/over the line"
    elif state == "yellow" and v * v / (2 * cfg.safety.yellow_comfort_decel_mps2) > front_gap - cfg.safety.stop_buffer_m:
        reg.decision, reg.reason = "ignore", "yellow: cannot stop comfortably, go through"
    elif v * v / (2 * a_max) > front_gap:
        reg.decision, reg.reason = "ignore", "red: cannot stop before the line even at max braking"
    else:
        reg.reason = state
    return reg


def classify(reg: StRegion) -> None:
    """Pre-DP decision from geometry: behind the ego (its region, or for traffic moving along the
    path its centre now) -> ignore; static/stop line -> stop; moving along the path ahead -> follow; crossing/oncoming -> yield (the speed DP may turn a yield into
    an overtake when passing ahead is clearly feasible)."""
    if reg.kind == "stop_line":
        return
    ex = reg.exists()
    k0 = int(np.argmax(ex))
    centre0 = 0.5 * (reg.lo[k0] + reg.hi[k0])
    if np.all(reg.hi[ex] < 0.0) or (reg.lo[k0] < 0.0 and centre0 < 0.0 and reg.motion != "crossing"):
        reg.decision, reg.reason = "ignore", "behind the ego"
    elif reg.motion in ("along", "static") and reg.d_now < 0.0:
        # Rear / overtaking traffic (its centre is behind ours now): not ours to follow, even if
        # its straight-line prediction enters our path ahead later (curves, merges ahead).
        reg.decision, reg.reason = "ignore", "behind the ego now (rear traffic)"
    elif reg.motion == "static":
        reg.decision, reg.reason = "stop", "static obstacle on the path"
    elif reg.motion == "along":
        reg.decision, reg.reason = "follow", "lead vehicle"
    elif reg.hi[k0] < 0.0:
        reg.decision, reg.reason = "ignore", "behind the ego"
    else:
        reg.decision, reg.reason = "yield", reg.motion


def _clearly_ahead(reg: StRegion, t: np.ndarray, v0: float, cfg: PlannerConfig) -> bool:
    """Overtake (pass ahead of a crossing/oncoming obstacle) is "clearly feasible" when holding
    the current speed puts the ego ``overtake_margin_m`` ahead of the region already
    ``overtake_time_s`` before each moment it exists."""
    ex = reg.exists()
    if not np.any(ex) or v0 <= 0.5:
        return False
    t_early = np.maximum(t[ex] - cfg.safety.overtake_time_s, 0.0)
    return bool(np.all(v0 * t_early >= reg.hi[ex] + cfg.safety.overtake_margin_m))


def build_st_graph(geom: PathGeom, route, ego: EgoState, s_ego: float, obstacles: Sequence[Obstacle],
                   signals: Sequence[Signal], vehicle: Vehicle, cfg: PlannerConfig,
                   accel: Mapping[str, float] | None = None, caps: np.ndarray | None = None) -> StGraph:
    """Regions of every obstacle and red/yellow stop line that touches the path within the
    horizon, with their pre-DP decisions, and the speed limit along the path. ``accel``: the
    obstacles' estimated accelerations by id (`planner.obstacle_tracks`); ``caps``: clearance
    speed caps at the path points (`planner.clearance.pass_speed_caps`), folded into the limit.
    Moving obstacles count as in the way within ``clearance.keep_m(v_ego)`` of the ego's
    footprint (never less than ``safety.lateral_margin_m``)."""
    t = np.arange(cfg.n_knots) * cfg.dt_s
    regions: list[StRegion] = []
    accel = accel or {}
    margin = max(cfg.safety.lateral_margin_m, float(cfg.clearance.keep_m(max(float(ego.v), 0.0), static=False)))
    maybe = _maybe_near(obstacles, geom, t, vehicle, cfg, margin)
    for o, keep in zip(obstacles, maybe):
        if not keep:
            continue
        reg = _obstacle_region(o, geom, t, vehicle, cfg, accel.get(o.id, 0.0), margin)
        if reg is not None:
            classify(reg)
            # Time headway at the slower of the two: a faster car that merges in ahead pulls
            # away, the gap it needs is the ego's headway, not the one at its own speed.
            reg.gap_speed = min(max(reg.v_along, 0.0), max(ego.v, 0.0))
            if reg.decision == "follow" and _passed_before_it_enters(reg, o, float(ego.v), t, vehicle, margin):
                # A slower car beside us or just ahead in the next lane that starts to come over:
                # the ego is past it before it reaches our path, and braking for it would only
                # keep it beside us while it moves over.
                reg.decision, reg.reason = "ignore", "the ego passes it before it comes over"
            regions.append(reg)
    for reg in regions:
        if reg.decision == "yield" and _clearly_ahead(reg, t, max(float(ego.v), 0.0), cfg):
            reg.decision, reg.reason = "overtake", reg.reason + "; passes ahead at constant speed with margin"
    for sig in signals:
        reg = _stop_line_region(sig, geom, ego, s_ego, t, vehicle, cfg)
        if reg is not None:
            regions.append(reg)
    cap_v = None
    if caps is not None and np.any(np.isfinite(caps)):
        cap_v = np.asarray(caps, float)
    ld, lv, lg, vt = _limits_and_target(geom, route, cap_v, vehicle, cfg)
    return StGraph(t, regions, ld, lv, lg, geom.length_ahead, target_v=vt, cap_v=cap_v)


def _limits_and_target(geom: PathGeom, route, cap_v: np.ndarray | None, vehicle: Vehicle, cfg: PlannerConfig
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(d, limit, grade, target profile) along the path: `_limits` capped by the clearance caps
    ``cap_v`` (None: none) and `planner.speed_targets.target_profile` on them. With kernels on
    and a `planner.route.Route`, the limit and the profile come from one compiled call
    (`planner.kernels.st_target`, the same numbers); otherwise from the numpy functions."""
    if not (kernels.enabled() and type(route) is Route):  # a subclass may override the look-ups
        ld, lv, lg = _limits(geom, route, cfg)
        if cap_v is not None:
            lv = np.minimum(lv, cap_v)
        return ld, lv, lg, target_profile(ld, lv, lg, vehicle, cfg)
    lg = route.grade_at(geom.s)
    v_curve = curvature_speed_limit(geom.kappa, cfg.safety.a_lat_max_mps2)
    policy = parse_cruise(cfg.strategy.cruise)
    energy = bool(cfg.strategy.energy_aware)
    d1t = dist_tables(vehicle, profile_grade_key(lg))[0] if energy else V_TAB
    lv, vt = st_target.limit_and_target(
        geom.s, v_curve, route.speed_limit_s, route.speed_limit_mps, cap_v, geom.d, lg, *v_opt_table(vehicle),
        st_target.POLICY_CODES[policy.kind], policy.value, bool(cfg.strategy.climb_at_flat_v_opt),
        min(cfg.strategy.v_target_floor_frac, 1.0), d1t, V_TAB, energy, cfg.phase.trigger_decel_mps2)
    return geom.d, lv, lg, vt
