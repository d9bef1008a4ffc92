"""Path DP (paper IV-A): a lattice of lateral samples at stations ahead, joined by quintics.

Stations every ``clip(v * level_time_s, level_min_m, level_max_m)`` metres (``n_levels`` of them);
lateral samples spread uniformly across the usable road (road edge + half ego width + margin),
plus every lane centre in range. Nodes have l' = l'' = 0 except the start (the ego's l, l', l'').
After the last station the path keeps its l to the end of the path horizon (that tail is costed
too, so obstacles beyond the lattice still count).

Edge cost (eq. 16): W_Obs C_obs + W_Sm C_sm + W_Re C_re, with C_sm, C_re integrated exactly
(Gauss-Legendre, 6 nodes: exact for the degree <= 10 integrands of a quintic) and C_obs
integrated by the trapezoid rule over samples every ``dp_sample_ds``. Collision and off-road are
compared FIRST (lexicographic, as Apollo): the DP minimises the number of violating samples,
then the cost; so a path always comes out, and ``ok`` says whether it is collision-free.

Only static (and slow, |v| < ``static_speed_mps``) obstacles are considered here; moving ones are
left to the speed planner (ST graph), as Apollo does: a path cannot dodge a car that is moving
along it, the speed profile can.

Ego footprint: a box of ``length`` x 2 ``half_width`` centred on the path point, aligned with the
reference line (the (x, y) of the ego is taken as its footprint centre).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from planner.kernels import path_dp_levels, path_obstacle_cost, path_quintic
from planner.path_config import PathConfig
from planner.route import Route
from planner.sl_obstacles import SLBoxes

__all__ = ["PathDPResult", "plan_path_dp", "quintic_coeffs", "eval_quintic", "obstacle_cost",
           "path_knots", "lattice_stations", "lateral_samples"]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)


@dataclass
class PathDPResult:
    """Output of :func:`plan_path_dp`. Arrays in the reference line's frame (s = route arc length)."""

    ok: bool  # the chosen path is collision-free and on the road
    lattice_s: np.ndarray  # (K,) stations
    lattice_l: np.ndarray  # (K, M) lateral samples per station
    node_index: np.ndarray  # (K,) chosen sample per station
    s: np.ndarray  # dense path at the QP knots
    l: np.ndarray
    dl: np.ndarray
    ddl: np.ndarray
    cost: float  # eq. 16 total of the chosen path
    violations: int  # samples of the chosen path in collision or off the road
    kinematic_violations: int  # samples of the chosen path beyond the QP's l''/l''' bounds (if checked)
    n_edges: int
    n_collision_edges: int  # edges (incl. tails) with at least one sample in collision
    n_offroad_edges: int  # edges with at least one sample off the road
    n_kinematic_edges: int  # edges with a sample beyond the l''/l''' bounds (0 if not checked)
    blocking_ids: list[str] = field(default_factory=list)  # static obstacles the path hits
    level_step_m: float = 0.0
    length_m: float = 0.0
    dp_ms: float = 0.0
    reason: str | None = None  # why ok is False


def quintic_coeffs(l0: np.ndarray, dl0: np.ndarray, ddl0: np.ndarray, l1: np.ndarray,
                   length: float) -> np.ndarray:
    """Coefficients a0..a5 (last axis) of l(u), u in [0, length], from (l0, l0', l0'') to (l1, 0, 0)."""
    return path_quintic.quintic_reference(l0, dl0, ddl0, l1, length)


@lru_cache(maxsize=16)
def _power_basis(derivs: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mask, factor, power) arrays (len(derivs), 6, 1) of d^deriv u^k / du^deriv, k = 0..5."""
    k = np.arange(6)
    rows = []
    for deriv in derivs:
        fac = np.ones(6)
        for j in range(deriv):
            fac = fac * np.maximum(k - j, 0)
        rows.append((k >= deriv, fac, np.maximum(k - deriv, 0)))
    return tuple(np.stack([r[i] for r in rows])[:, :, None] for i in range(3))


def _basis_matrices(u: np.ndarray, derivs: tuple[int, ...]) -> np.ndarray:
    """(len(derivs), 6, len(u)): for each deriv the matrix B with c @ B = d^deriv l / du^deriv at u."""
    mask, fac, pw = _power_basis(derivs)
    return np.where(mask, fac * u[None, None, :] ** pw, 0.0)


def eval_quintic(c: np.ndarray, u: np.ndarray, deriv: int = 0) -> np.ndarray:
    """d^deriv l / du^deriv at u for coefficients c (..., 6): result (..., len(u))."""
    return c @ _basis_matrices(np.asarray(u, dtype=float), (deriv,))[0]


def _clip(x: float, lo: float, hi: float) -> float:
    """``float(np.clip(x, lo, hi))`` of scalars, as numpy's clip loop does it (NaN x stays NaN)."""
    x = x if (x != x or x >= lo) else lo
    return float(x if (x != x or x <= hi) else hi)


def lattice_stations(v: float, config: PathConfig) -> tuple[float, float]:
    """(station spacing, path length) at ego speed v."""
    step = _clip(v * config.level_time_s, config.level_min_m, config.level_max_m)
    length = _clip(v * config.horizon_time_s, config.path_min_length_m, config.path_max_length_m)
    return step, max(length, step * config.n_levels + config.dp_sample_ds)


def lateral_samples(route: Route, half_width: float, config: PathConfig) -> np.ndarray:
    """Sorted lateral samples: ``n_lateral`` uniform across the usable road plus lane centres."""
    return _lateral_samples(route.right_bound_m, route.left_bound_m, route.lane_width_m, route.lanes_left,
                            route.lanes_right, half_width, config.road_margin_m, config.n_lateral).copy()


@lru_cache(maxsize=64)
def _lateral_samples(right_bound: float, left_bound: float, lane_width: float, lanes_left: int, lanes_right: int,
                     half_width: float, road_margin: float, n_lateral: int) -> np.ndarray:
    """`lateral_samples` of a road (its bounds and lanes) and an ego width: the same every cycle,
    so cached on exactly those inputs (read-only)."""
    lo = right_bound + half_width + road_margin
    hi = left_bound - half_width - road_margin
    if hi < lo:  # road narrower than the car + margins: only the middle of it
        return _read_only(np.array([0.5 * (lo + hi)]))
    uni = np.linspace(lo, hi, max(n_lateral, 1)) if n_lateral > 1 else np.array([0.5 * (lo + hi)])
    centres = lane_width * np.arange(-lanes_right, lanes_left + 1)
    centres = centres[(centres >= lo - 1e-9) & (centres <= hi + 1e-9)]
    # A uniform sample within 5 cm of a lane centre is replaced by the centre.
    keep = np.all(np.abs(uni[:, None] - centres[None, :]) > 0.05, axis=1) if centres.size else np.ones(uni.size, bool)
    return _read_only(np.unique(np.concatenate([uni[keep], centres])))


def _read_only(*arrays: np.ndarray | None) -> np.ndarray | None:
    """Mark the cached arrays read-only (a caller writing into one raises instead of corrupting
    the cache); returns the first."""
    for a in arrays:
        if a is not None:
            a.setflags(write=False)
    return arrays[0]


def path_knots(s0: float, length: float, config: PathConfig) -> np.ndarray:
    """QP knots from s0 over ``length`` at ``qp_ds`` (coarser if more than qp_max_knots)."""
    ds = max(config.qp_ds, length / max(config.qp_max_knots - 1, 1))
    n = int(np.floor(length / ds + 1e-9)) + 1
    return s0 + ds * np.arange(n)


def obstacle_cost(s: np.ndarray, l: np.ndarray, boxes: SLBoxes, *, d1: float, d2: float,
                  half_width: float, length: float, config: PathConfig
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle cost per metre and collision flags of ego footprints at (s, l).

    ``s`` has shape (U,), ``l`` (..., U); results (..., U) and the per-obstacle collision array
    (..., U, n_obs). Two terms per obstacle box:

    * lateral, while the ego is ALONGSIDE the box (longitudinal gap <= lon_buffer_m): with g the
      lateral body-to-box gap, 0 for g >= lat_d1_m, (lat_d1_m - g) / (g - lat_d2_m) in between
      (capped at obs_cost_cap), collision for g < lat_d2_m. So passing 0.3 m beside a parked car
      is allowed but costs more than 1 m beside, and 0.1 m is a collision.
    * longitudinal (weight w_obs_lon), while the box is AHEAD and in line (g < lat_d2_m, i.e.
      staying at this l would hit it): with g the bumper-to-box gap and d1 >= d2 the energy-optimal
      and shortest stop distances at the ego speed (planner.targets.stop_distances), 0 for g >= d1,
      ((d1 - g) / (d1 - d2))^2 below (1 at d2, growing to the cap): being lined up with an
      obstacle closer than the regen-only stop distance is what forces friction braking.

    Paper's eq. 10 writes C_obs = 2 d + b on [d2, d1], which GROWS with the distance d from the
    obstacle: physically wrong (it rewards getting closer). We use costs that are 0 beyond d1,
    rise as the gap shrinks, and are infinite (a collision, handled lexicographically) below d2.
    """
    return path_obstacle_cost.cost(s, l, boxes.s_min, boxes.s_max, boxes.l_min, boxes.l_max, d1, d2, half_width,
                                   length, config.lon_buffer_m, config.lat_d1_m, config.lat_d2_m, config.obs_cost_cap,
                                   config.w_obs_lon)


@dataclass(frozen=True)
class _EdgeGrid:
    """Samples along an edge of length ``step``: trapezoid samples ``u`` (obstacles, off-road)
    and Gauss-Legendre nodes ``ug`` (the exact smoothness / reference integrals), with weights
    and the bases of l (``bu``: derivatives 0, 2, 3 at u; ``bg``: derivatives 0..3 at ug)."""

    u: np.ndarray
    w_u: np.ndarray
    ug: np.ndarray
    wg: np.ndarray
    bu: tuple[np.ndarray, ...]
    bg: tuple[np.ndarray, ...]


@lru_cache(maxsize=64)
def _edge_grid(step: float, n_u: int) -> _EdgeGrid:
    """The grid of an edge: a function of the station spacing and the sample count only (the
    bases are those of the samples rounded to 1e-12 m). The arrays are read-only."""
    u = np.linspace(0.0, step, n_u)
    ug = 0.5 * step * (_GL_X + 1.0)
    u_r, ug_r = np.round(u, 12), np.round(ug, 12)
    grid = _EdgeGrid(u, _trapz_weights(n_u, step / (n_u - 1)), ug, 0.5 * step * _GL_W,
                     tuple(_basis_matrices(u_r, (0, 2, 3))), tuple(_basis_matrices(ug_r, (0, 1, 2, 3))))
    _read_only(grid.u, grid.w_u, grid.ug, grid.wg, *grid.bu, *grid.bg)
    return grid


def _edge_weights(config: PathConfig) -> tuple[float, float, float, float, float]:
    """(w_sm, w_re, w_dl, w_ddl, w_dddl): the weights `_edge_terms` uses."""
    return config.w_sm, config.w_re, config.w_dl, config.w_ddl, config.w_dddl


def _edge_terms(c: np.ndarray, grid: _EdgeGrid, half_width: float, road_lo: float, road_hi: float,
                weights: tuple[float, float, float, float, float], kin_check: bool):
    """Position-independent parts of edges c (..., 6): l at the samples, smoothness + reference
    cost, off-road flags per sample, and (if ``kin_check``, else None) the absolute second and
    third derivatives of l at the samples."""
    bu, bg, wg = grid.bu, grid.bg, grid.wg
    w_sm, w_re, w_dl, w_ddl, w_dddl = weights
    rows = c.reshape(-1, 6)  # one (rows, 6) @ (6, U) product, not one per leading index (same numbers)

    def at(basis: np.ndarray) -> np.ndarray:
        return (rows @ basis).reshape(c.shape[:-1] + basis.shape[-1:])

    l_s = at(bu[0])
    c_sm = ((w_dl * at(bg[1]) ** 2 + w_ddl * at(bg[2]) ** 2 + w_dddl * at(bg[3]) ** 2) * wg).sum(-1)
    c_re = (at(bg[0]) ** 2 * wg).sum(-1)
    off = (l_s - half_width < road_lo) | (l_s + half_width > road_hi)
    a_ddl = np.abs(at(bu[1])) if kin_check else None
    a_dddl = np.abs(at(bu[2])) if kin_check else None
    return l_s, w_sm * c_sm + w_re * c_re, off, a_ddl, a_dddl


def _kinematic_counts(a_ddl: np.ndarray | None, a_dddl: np.ndarray | None, shape: tuple[int, ...], kmax: float,
                      jerk_max: float) -> np.ndarray:
    """Samples per edge with |l''| or |l'''| beyond the DP's kinematic thresholds (0 unchecked)."""
    if a_ddl is None:
        return np.zeros(shape, dtype=np.int64)
    return ((a_ddl > kmax + 1e-9) | (a_dddl > jerk_max * (1 + 1e-9))).sum(-1)


@lru_cache(maxsize=64)
def _between_edges(lat_bytes: bytes, step: float, n_u: int, half_width: float, road_lo: float, road_hi: float,
                   weights: tuple[float, float, float, float, float], kin_check: bool):
    """The edges between consecutive stations, the same at every level: coefficients (M, M, 6)
    and their `_edge_terms` plus the count of edges with an off-road sample. They depend only on
    the lateral samples (``lat_bytes``), the station spacing and sample count, the ego width,
    the road bounds and the smoothness/reference weights, so are cached on exactly those (the
    kinematic thresholds, which vary with speed, are applied per call). The arrays are
    read-only."""
    lat = np.frombuffer(lat_bytes, dtype=float).copy()
    c = path_quintic.between(lat, step)
    l_b, cost_b, off_b, a_ddl, a_dddl = _edge_terms(c, _edge_grid(step, n_u), half_width, road_lo, road_hi,
                                                    weights, kin_check)
    _read_only(c, l_b, cost_b, off_b, a_ddl, a_dddl)
    return c, l_b, cost_b, off_b, int(off_b.any(-1).sum()), a_ddl, a_dddl


def _trapz_weights(n: int, step: float) -> np.ndarray:
    w = np.full(n, step)
    w[0] = w[-1] = 0.5 * step
    return w


def plan_path_dp(start: tuple[float, float, float, float], v: float, route: Route, boxes: SLBoxes, *,
                 d1: float, d2: float, half_width: float, length: float, config: PathConfig,
                 max_curvature: float | None = None, wheelbase: float | None = None) -> PathDPResult:
    """Run the path DP from the ego's Frenet state ``start`` = (s0, l0, l0', l0'') at speed ``v``.

    ``boxes`` are SL boxes of the obstacles now (:func:`planner.sl_obstacles.sl_boxes`, t=None);
    only static/slow ones are used. ``d1``, ``d2``: stop distances at the ego speed (m).
    ``half_width``/``length``: ego footprint. With ``max_curvature`` and ``wheelbase`` the DP also
    counts edge samples the path QP could hardly follow (|l''| or |l'''| above
    ``dp_kinematic_slack`` times the QP's bounds, :meth:`PathConfig.dddl_bound`) and prefers,
    among collision-free paths, those with fewest (lexicographic: collisions/off-road, then
    kinematic violations, then cost). Deterministic;
    never raises for a blocked road (``ok`` False and ``reason`` instead).
    """
    t0 = time.perf_counter()
    s0, l0, dl0, ddl0 = (float(x) for x in start)
    dl0 = _clip(dl0, -config.max_dl, config.max_dl)
    ddl0 = _clip(ddl0, -1.0, 1.0)
    statics = boxes
    if len(boxes):
        keep = boxes.static | (np.abs(boxes.v) < config.static_speed_mps)
        statics = boxes if keep.all() else boxes.select(keep)
    step, path_len = lattice_stations(v, config)
    K = max(int(config.n_levels), 1)
    lat = _lateral_samples(route.right_bound_m, route.left_bound_m, route.lane_width_m, route.lanes_left,
                           route.lanes_right, half_width, config.road_margin_m, config.n_lateral)
    M = lat.size
    stations = s0 + step * np.arange(1, K + 1)
    road_lo, road_hi = route.right_bound_m, route.left_bound_m
    kw = dict(d1=float(d1), d2=float(d2), half_width=half_width, length=length, config=config)
    # Obstacles within this reach of a stretch of path can affect its cost.
    reach = 0.5 * length + config.lon_buffer_m + (max(float(d1), 0.0) if config.w_obs_lon > 0 else 0.0)

    def obstacles_near(s_lo: float, s_hi: float) -> SLBoxes:
        if not len(statics):
            return statics
        return statics.select((statics.s_max >= s_lo - reach) & (statics.s_min <= s_hi + reach))

    n_u = max(int(np.ceil(step / config.dp_sample_ds)) + 1, 2)
    grid = _edge_grid(step, n_u)
    u, w_u = grid.u, grid.w_u
    kin_check = max_curvature is not None and wheelbase is not None
    # The QP smooths the lattice path, so only edges well beyond its bounds are flagged.
    jerk_max = config.dddl_bound(v, wheelbase) * config.dp_kinematic_slack if kin_check else np.inf
    kmax = float(max_curvature) * config.dp_kinematic_slack if kin_check else np.inf

    def moving_terms(l_s: np.ndarray, off: np.ndarray, s_from: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Obstacle cost, violation count (collision | off-road samples), any-collision flag."""
        near = obstacles_near(s_from, s_from + step)
        obs, coll = obstacle_cost(s_from + u, l_s, near, **kw)
        coll_any = coll.any(-1) if coll.shape[-1] else np.zeros(l_s.shape, bool)
        return config.w_obs * (obs * w_u).sum(-1), (coll_any | off).sum(-1), coll_any.any(-1)

    # Lexicographic key of the integer tiers: violations first, kinematic violations second.
    tier = 1_000_000
    c_first = path_quintic.first(l0, dl0, ddl0, lat, step)  # (M, 6)
    l_f, cost_f, off_f, a_ddl, a_dddl = _edge_terms(c_first, grid, half_width, road_lo, road_hi, _edge_weights(config),
                                                    kin_check)
    kin_f = _kinematic_counts(a_ddl, a_dddl, (M,), kmax, jerk_max)
    obs_f, viol_f, coll_f = moving_terms(l_f, off_f, s0)
    acc_c = cost_f + obs_f
    acc_v = viol_f.astype(np.int64) * tier + kin_f
    n_edges, n_coll, n_off, n_kin = M, int(coll_f.sum()), int(off_f.any(-1).sum()), int((kin_f > 0).sum())
    c_between, l_b, cost_b, off_b, n_off_b, a_ddl, a_dddl = _between_edges(  # (M, M, 6), same every level
        lat.tobytes(), step, n_u, half_width, road_lo, road_hi, _edge_weights(config), kin_check)
    kin_b = _kinematic_counts(a_ddl, a_dddl, (M, M), kmax, jerk_max)
    # Levels 1..K-1 (`planner.kernels.path_dp_levels`: compiled, same numbers as numpy).
    if len(statics):
        s_lo = stations[:-1, None]
        near = (statics.s_max[None, :] >= s_lo - reach) & (statics.s_min[None, :] <= s_lo + step + reach)
    else:
        near = np.zeros((max(K - 1, 0), 0), dtype=bool)
    back, acc_c, acc_v, n_coll_b = path_dp_levels.levels(
        l_b, off_b, cost_b, kin_b, acc_c, acc_v, stations, u, w_u, statics.s_min, statics.s_max, statics.l_min,
        statics.l_max, near, float(d1), float(d2), half_width, length, config.lon_buffer_m, config.lat_d1_m,
        config.lat_d2_m, config.obs_cost_cap, config.w_obs_lon, config.w_obs, tier)
    n_edges += (K - 1) * M * M
    n_coll += n_coll_b
    n_off += (K - 1) * n_off_b
    n_kin += (K - 1) * int((kin_b > 0).sum())
    # Tail at constant l from the last station to the end of the horizon.
    tail_len = s0 + path_len - stations[-1]
    if tail_len > 1e-6:
        n_t = max(int(np.ceil(tail_len / config.dp_sample_ds)) + 1, 2)
        st = np.linspace(stations[-1], s0 + path_len, n_t)
        lt = np.broadcast_to(lat[:, None], (M, n_t))
        obs, coll = obstacle_cost(st, lt, obstacles_near(stations[-1], s0 + path_len), **kw)
        coll_any = coll.any(-1) if coll.shape[-1] else np.zeros(lt.shape, bool)
        offroad = (lt - half_width < road_lo) | (lt + half_width > road_hi)
        w_t = _trapz_weights(n_t, tail_len / (n_t - 1))
        acc_c = acc_c + config.w_obs * (obs * w_t).sum(-1) + config.w_re * lat ** 2 * tail_len
        acc_v = acc_v + (coll_any | offroad).sum(-1).astype(np.int64) * tier
        n_edges += M
        n_coll += int(coll_any.any(-1).sum())
        n_off += int(offroad.any(-1).sum())
    best_v = acc_v.min()
    masked = np.where(acc_v == best_v, acc_c, np.inf)
    j = int(np.argmin(masked))
    nodes = np.zeros(K, dtype=np.int64)
    nodes[-1] = j
    for k in range(K - 1, 0, -1):
        nodes[k - 1] = back[k, nodes[k]]
    viol_best, kin_best = divmod(int(best_v), tier)

    # Dense path at the QP knots.
    knots = path_knots(s0, path_len, config)
    l_d = np.empty_like(knots)
    dl_d = np.zeros_like(knots)
    ddl_d = np.zeros_like(knots)
    seg = np.minimum(np.maximum(np.floor((knots - s0) / step).astype(int), 0), K)  # np.clip; K = tail
    # The knots increase, so seg does not decrease: segment k is the run bounds[k]:bounds[k + 1].
    bounds = [0] + np.cumsum(np.bincount(seg, minlength=K + 1)).tolist()
    for k in range(K + 1):
        a, b = bounds[k], bounds[k + 1]
        if a == b:
            continue
        if k == K:
            l_d[a:b] = lat[nodes[-1]]
            continue
        c = c_first[nodes[0]] if k == 0 else c_between[nodes[k - 1], nodes[k]]
        l_d[a:b], dl_d[a:b], ddl_d[a:b] = c @ _basis_matrices(knots[a:b] - (s0 + k * step), (0, 1, 2))
    # Obstacles the chosen path runs into (for the QP corridor and the speed planner).
    _, coll = obstacle_cost(knots, l_d, statics, **kw)
    blocking = [statics.ids[i] for i in np.flatnonzero(coll.any(axis=0))] if coll.shape[-1] else []
    ok = viol_best == 0
    reason = None
    if not ok:
        reason = (f"no collision-free path: {viol_best} samples in collision/off-road"
                  + (f"; blocked by {', '.join(blocking)}" if blocking else ""))
    return PathDPResult(
        ok=bool(ok), lattice_s=stations, lattice_l=np.broadcast_to(lat, (K, M)).copy(), node_index=nodes,
        s=knots, l=l_d, dl=dl_d, ddl=ddl_d, cost=float(acc_c[j]), violations=viol_best,
        kinematic_violations=kin_best, n_edges=n_edges, n_collision_edges=n_coll, n_offroad_edges=n_off,
        n_kinematic_edges=n_kin, blocking_ids=blocking, level_step_m=step, length_m=path_len,
        dp_ms=(time.perf_counter() - t0) * 1e3, reason=reason)
