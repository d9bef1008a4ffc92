"""Reference speeds the phase rule and the ST graph share: cached V_OPT and stop-distance tables,
`v_target` (the reference speed at a knot) and `target_profile` (that speed made reachable by
slowing ahead of every drop along the path).

Below both `planner.phases` (which decides the motion phase from them) and `planner.st_graph`
(which stores the target profile on the graph), so neither imports the other for it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from planner import targets
from planner.kernels import st_target
from planner.interp1d import interp as _interp
from planner.config import PlannerConfig
from planner.cruise import parse_cruise
from planner.vehicle import Vehicle

V_TAB = np.linspace(0.0, 60.0, 241)  # speed grid of the cached distance tables, m/s
GRADE_STEP = 0.005  # grade quantum of the distance-table cache (0.5 %)


@lru_cache(maxsize=256)
def dist_tables(vehicle: Vehicle, grade_key: int) -> tuple[np.ndarray, np.ndarray]:
    """D1(v), D2(v): distance to stop from v following a_dec_opt / a_dec_max on the grade
    ``grade_key * GRADE_STEP`` (`targets.stop_distances`, cached: the integral is additive, so
    the distance from v to v_f is D(v) - D(v_f))."""
    d1, d2 = targets.stop_distances(V_TAB, vehicle, grade_key * GRADE_STEP, 0.0)
    return np.asarray(d1, float), np.asarray(d2, float)


_G_TAB = np.linspace(-0.4, 0.4, 801)  # grade grid of the V_OPT table (0.1 % steps)


@lru_cache(maxsize=16)
def _v_opt_table(vehicle: Vehicle) -> np.ndarray:
    """V_OPT over `_G_TAB` (one vectorised `targets.v_opt` call per vehicle)."""
    return np.asarray(targets.v_opt(vehicle, _G_TAB), float)


def v_opt_table(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray, float]:
    """The V_OPT table of `v_opt_fast` for compiled kernels: (grade grid, V_OPT, flat-road V_OPT)."""
    return _G_TAB, _v_opt_table(vehicle), float(_v_opt_flat(vehicle))


def v_opt_fast(vehicle: Vehicle, grade: np.ndarray | float) -> np.ndarray:
    """V_OPT(grade) interpolated in a per-vehicle table (0.1 % grade steps, |grade| <= 40 %)."""
    return _interp(np.asarray(grade, float), _G_TAB, _v_opt_table(vehicle))


@lru_cache(maxsize=16)
def _v_opt_flat(vehicle: Vehicle) -> np.float64:
    """`v_opt_fast` on a flat road (the floor of V_OPT on climbs), once per vehicle."""
    return v_opt_fast(vehicle, 0.0)


def stop_distances_fast(v: np.ndarray | float, v_final: np.ndarray | float, grade: float,
                        vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """`targets.stop_distances(v, vehicle, grade, v_final)` via the cached tables (one grade)."""
    d1t, d2t = dist_tables(vehicle, int(round(float(grade) / GRADE_STEP)))
    if type(v) is float and type(v_final) is float and v >= 0.0 and v_final >= 0.0:
        # Two plain non-negative floats (the phase rule's and the pipeline's calls): the same
        # interpolations without the array round trips (np.maximum(x, 0) is x here).
        d1 = _interp(v, V_TAB, d1t) - _interp(v_final, V_TAB, d1t)
        d2 = _interp(v, V_TAB, d2t) - _interp(v_final, V_TAB, d2t)
        return np.maximum(d1, 0.0), np.maximum(d2, 0.0)
    v = np.maximum(np.asarray(v, float), 0.0)
    vf = np.maximum(np.asarray(v_final, float), 0.0)
    d1 = _interp(v, V_TAB, d1t) - _interp(vf, V_TAB, d1t)
    d2 = _interp(v, V_TAB, d2t) - _interp(vf, V_TAB, d2t)
    return np.maximum(d1, 0.0), np.maximum(d2, 0.0)


def v_target(v_limit: np.ndarray, grade: np.ndarray, vehicle: Vehicle, cfg: PlannerConfig) -> np.ndarray:
    """Reference speed from the cruise policy ``strategy.cruise`` (`planner.cruise`), never above
    the limit: ``"v_opt"`` is min(V_OPT(grade), limit) (V_OPT floored at its flat-road value on
    climbs unless ``strategy.climb_at_flat_v_opt`` is off), ``"limit"`` the limit, a speed
    min(speed, limit), a fraction that share of the limit; then floored at
    ``strategy.v_target_floor_frac`` x limit when that is set."""
    v_limit = np.asarray(v_limit, float)
    policy = parse_cruise(cfg.strategy.cruise)
    v_opt = None
    if policy.kind == "v_opt":
        grade = np.asarray(grade, float)
        v_opt = v_opt_fast(vehicle, grade if grade.shape == v_limit.shape else np.broadcast_to(grade, v_limit.shape))
        if cfg.strategy.climb_at_flat_v_opt:  # see StrategyConfig: no crawling up hills
            v_opt = np.maximum(v_opt, _v_opt_flat(vehicle))
    vt = policy.speed(v_limit, v_opt)
    f = min(cfg.strategy.v_target_floor_frac, 1.0)
    return np.maximum(vt, f * v_limit) if f > 0 else vt


def target_profile(d: np.ndarray, v_limit: np.ndarray, grade: np.ndarray, vehicle: Vehicle,
                   cfg: PlannerConfig) -> np.ndarray:
    """The reference speed along the path (positions ``d``, increasing): `v_target` made
    reachable by slowing ahead of every drop (a lower limit or curve ahead, a lower V_OPT on a
    downhill): v(d) = min over d' >= d of the speed from which one slows to v_target(d') within
    d' - d, following a_dec_opt (EHMPP: D1 tables, regen only) or the fixed comfort deceleration
    (baseline). In "distance to stop" space D this is a reverse running minimum of D(v_t(d')) + d'.
    """
    d = np.asarray(d, float)
    vt = v_target(v_limit, grade, vehicle, cfg)
    d1t = dist_tables(vehicle, profile_grade_key(grade))[0] if cfg.strategy.energy_aware else V_TAB
    return st_target.envelope(d, vt, d1t, V_TAB, bool(cfg.strategy.energy_aware), cfg.phase.trigger_decel_mps2)


def profile_grade_key(grade: np.ndarray) -> int:
    """The distance-table grade key (`dist_tables`) of `target_profile`: the mean grade over the
    first quarter of the path (np.mean's own sum and division, without its Python wrapper)."""
    g = grade[: max(len(grade) // 4, 1)]
    return int(round(float(np.add.reduce(g)) / len(g) / GRADE_STEP))
