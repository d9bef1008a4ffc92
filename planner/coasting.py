"""Coasting: rolling with no traction and no regeneration (wheel power 0), the road load alone
slowing the car, a = -F_resist(v, grade) / m_i.

A slowdown by coasting spends the kinetic energy on the road load that has to be overcome
anyway (efficiency 1), where braking by regen returns at best ~0.8 of it to the battery and the
drive train loses part of that again when it is spent; under the paper's scoring a deceleration
gentler than the regen band (0.5 m/s^2) is friction loss, so coasting is the only free slowdown.
It is slow (about 0.1-0.2 m/s^2 for a car at city speeds), so it pays when it starts early: a
signal known to be red on arrival (`planner.spat`), or a lower speed limit or curve ahead
(`coast_into_limits`). Example, the Bolt from 70 to 50 km/h on the flat: holding 70 km/h and
braking in the regen band at the sign costs about 20 Wh more than lifting off ~600 m before it
(the road load of those metres paid from the battery at ~0.9 efficiency, while regen returns
only ~0.8 of the kinetic energy shed), for ~5 s of trip time.

Used by the speed stage with ``strategy.coast = true``: the knots before ``StGraph.coast_until_d``
aim at the coasting deceleration instead of the regen band's (`qp_targets`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from planner.config import PlannerConfig
from planner.energy import resist_force
from planner.route import Route
from planner.speed_targets import v_target
from planner.st_graph import PathGeom, StGraph, curvature_speed_limit
from planner.vehicle import Vehicle
from planner.interp1d import interp as _interp

V_GRID = np.linspace(0.0, 60.0, 1201)  # speed grid of the coasting tables, m/s
GRADE_STEP = 0.005  # grade quantum of the table cache
LIMIT_STEP_M = 5.0  # sampling of the route's limits beyond the path (`coast_into_limits`)


def coast_accel(v: np.ndarray | float, grade: np.ndarray | float, vehicle: Vehicle) -> np.ndarray:
    """Acceleration of a coasting car (m/s^2; negative on the flat, positive down a steep hill)."""
    v = np.maximum(np.asarray(v, float), 0.0)
    return -np.asarray(resist_force(v, grade, vehicle), float) / vehicle.inertial_mass_kg


@lru_cache(maxsize=64)
def _tables(vehicle: Vehicle, grade_key: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Time T(v) and distance X(v) of coasting from ``V_GRID`` speed v down to standstill on the
    grade ``grade_key * GRADE_STEP`` (cumulative from v = 0; trapezoids in v). None where a
    coasting car does not slow at every speed (a steep downhill): no coasting there."""
    a = coast_accel(V_GRID, grade_key * GRADE_STEP, vehicle)
    if np.any(a >= -1e-6):
        return None
    inv = -1.0 / a
    dv = np.diff(V_GRID)
    T = np.concatenate([[0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * dv)])
    X = np.concatenate([[0.0], np.cumsum(0.5 * (V_GRID[1:] * inv[1:] + V_GRID[:-1] * inv[:-1]) * dv)])
    return T, X


def _key(grade: float) -> int:
    return int(round(float(grade) / GRADE_STEP))


def coast_profile(d: np.ndarray, v0: float, grade: float, vehicle: Vehicle, v_floor: float = 0.0) -> np.ndarray:
    """Speed at path distances ``d`` (>= 0) of a car coasting from ``v0`` at d = 0 on the grade
    ``grade``, held at ``v_floor`` once it has slowed to it (v dv/dd = a_coast(v), from cached
    tables). Where coasting does not slow the car (steep downhill): ``v0`` throughout."""
    d = np.maximum(np.asarray(d, float), 0.0)
    tab = _tables(vehicle, _key(grade))
    v0 = max(float(v0), 0.0)
    if tab is None:
        return np.full(d.shape, v0)
    _, X = tab
    v = _interp(float(_interp(v0, V_GRID, X)) - d, X, V_GRID)
    return np.maximum(v, min(v_floor, v0))


def coast_state_after(t: float, v0: float, grade: float, vehicle: Vehicle, v_floor: float = 0.0) -> tuple[float, float]:
    """(distance, speed) after coasting ``t`` seconds from ``v0`` (held at ``v_floor`` once
    slowed to it), from cached tables; at constant speed where coasting does not slow the car."""
    v0, t = max(float(v0), 0.0), max(float(t), 0.0)
    tab = _tables(vehicle, _key(grade))
    if tab is None or v0 <= v_floor:
        return v0 * t, v0
    T, X = tab
    t0, x0 = float(_interp(v0, V_GRID, T)), float(_interp(v0, V_GRID, X))
    t_floor = t0 - float(_interp(v_floor, V_GRID, T))
    if t >= t_floor:  # slowed to the floor, then held there
        return x0 - float(_interp(v_floor, V_GRID, X)) + v_floor * (t - t_floor), v_floor
    v = float(_interp(t0 - t, T, V_GRID))
    return x0 - float(_interp(v, V_GRID, X)), v


def qp_targets(a_tar: np.ndarray, w_acc: np.ndarray, s_dp: np.ndarray, v_dp: np.ndarray, grade: np.ndarray,
               coast_until_d: float, w_coast: float, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Speed-QP acceleration targets and weights with coasting on the knots whose DP position is
    before ``coast_until_d`` and whose target is a slowdown (a_tar < 0): there the target is the
    coasting deceleration at the DP speed, weighted ``w_coast``."""
    coast = (np.asarray(s_dp) < coast_until_d) & (np.asarray(a_tar) < 0.0)
    if not np.any(coast):
        return a_tar, w_acc
    a_c = np.minimum(coast_accel(v_dp, grade, vehicle), 0.0)
    return np.where(coast, a_c, a_tar), np.where(coast, w_coast, w_acc)


def coast_envelope(d: np.ndarray, v_t: np.ndarray, grade: float, vehicle: Vehicle) -> np.ndarray | None:
    """The highest speed at each position ``d`` (increasing) from which coasting reaches every
    later position no faster than its target ``v_t``: env(d) = X^-1(min over d' >= d of
    (X(v_t(d')) + d') - d), X the coasting distance from standstill (`_tables`). None where a
    coasting car does not slow (steep downhill)."""
    tab = _tables(vehicle, _key(grade))
    if tab is None:
        return None
    _, X = tab
    d = np.asarray(d, float)
    reach = np.minimum.accumulate((_interp(np.asarray(v_t, float), V_GRID, X) + d)[::-1])[::-1] - d
    return _interp(reach, X, V_GRID)


def coast_into_limits(graph: StGraph, route: Route, geom: PathGeom, v0: float, vehicle: Vehicle,
                      cfg: PlannerConfig) -> tuple[float, float] | None:
    """Lift off early for a lower target ahead (a lower speed limit, a curve, a lower V_OPT),
    up to ``spat.limit_lookahead_m`` ahead (on the path: the route's limit and the path's
    curvature limit, not the clearance caps; beyond it: the route's limits): cap the graph's
    reference speed by the coasting envelope (`coast_envelope`) of the targets ahead, so that the
    ego rolls down to each lower target by its start instead of holding its speed and braking
    in the regen band just before it, and, once the ego is on the envelope, mark the knots up to
    the drop for coasting (``coast_until_d``, `qp_targets`) and cap the phase rule's target at
    the ego (``spat_cap_mps``). In place on ``graph``; returns (distance to the drop, the target
    there) when the ego coasts now, else None. The regen
    envelope of `planner.speed_targets.target_profile` stays underneath (the cap is a minimum),
    so a drop the coast cannot meet in time is still braked for."""
    look = cfg.spat.limit_lookahead_m
    if look <= 0.0 or graph.target_v is None:
        return None
    grade0 = float(graph.grade_at(0.0))
    # The route's limits and the path's curvature limit only: not the clearance caps folded into
    # graph.limit_v (`planner.clearance`), which belong to this cycle's path past a parked car
    # and vanish once the path steers around it; coasting hundreds of metres down to one (2 m/s
    # 250 m ahead on urban_udds) crawled.
    ahead = geom.d >= 0.0
    d_in = geom.d[ahead]
    lim_in = np.minimum(route.speed_limit_at(geom.s[ahead]),
                        curvature_speed_limit(geom.kappa, cfg.safety.a_lat_max_mps2)[ahead])
    vt_in = v_target(lim_in, route.grade_at(geom.s[ahead]), vehicle, cfg)
    d_far = np.arange(float(geom.d[-1]) + LIMIT_STEP_M, look + LIMIT_STEP_M, LIMIT_STEP_M)
    s_far = float(geom.s[-1]) + (d_far - float(geom.d[-1]))
    s_far = s_far[s_far <= route.length_m]
    d_far = d_far[: s_far.size]
    vt_far = v_target(route.speed_limit_at(s_far), route.grade_at(s_far), vehicle, cfg)
    d_all, vt_all = np.concatenate([d_in, d_far]), np.concatenate([vt_in, vt_far])
    if d_all.size < 2:
        return None
    env = coast_envelope(d_all, vt_all, grade0, vehicle)
    if env is None:
        return None
    binds = env < vt_all - 0.05
    if not binds.any() or max(float(v0), float(env[0])) < cfg.spat.min_speed_mps:
        return None
    # the first lower target the envelope leads into: where its binding stretch ends
    first = int(np.argmax(binds))
    after = np.nonzero(~binds[first:])[0]
    j = first + int(after[0]) if after.size else d_all.size - 1
    graph.target_v = np.minimum(graph.target_v, _interp(graph.limit_d, d_all, env))
    if not binds[0]:
        return None  # cruise on until the envelope is reached (a later cycle coasts)
    # coasting from here to the drop; only once the ego is on the envelope, so that a stop before
    # the envelope's start is braked for as without coasting
    graph.coast_until_d = max(graph.coast_until_d, float(d_all[j]))
    c0 = float(env[0])
    graph.spat_cap_mps = c0 if graph.spat_cap_mps is None else min(graph.spat_cap_mps, c0)
    return float(d_all[j]), float(vt_all[j])
