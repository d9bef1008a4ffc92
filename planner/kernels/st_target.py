"""The ST graph's speed limit and reference-speed profile along the path in one compiled pass
(`planner.st_graph.build_st_graph`): the route's piecewise-constant limit at the path's stations
(`planner.route.Route.speed_limit_at`), capped by the curvature limit and the clearance caps,
then `planner.speed_targets.v_target` at every point and `planner.speed_targets.target_profile`'s
envelope (v_target made reachable by slowing ahead of every drop).

Replaces ~25 numpy calls on ~300-point vectors per cycle with one call. The references are the
planner's own numpy code: `envelope_reference` here (the envelope step of `target_profile`,
which calls it) and, for the limit and `v_target`, the functions named above (the dispatcher
`planner.st_graph` runs them when kernels are off). Every step is element-wise (comparisons,
products, `interp_many` = np.interp, numpy's NaN-propagating min/max) or the running minimum in
index order that np.minimum.accumulate makes, so the compiled numbers are the same bit for bit
(tests/test_kernels_speeddp.py).

Cruise policies (`planner.cruise.CruisePolicy.kind`) are passed as codes: `POLICY_CODES`.
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.interp_many import interp_many
from planner.kernels.np_minmax import np_maximum, np_minimum
from planner.kernels.searchsorted import searchsorted_right
from planner.interp1d import interp

__all__ = ["POLICY_CODES", "envelope", "envelope_reference", "limit_and_target"]

POLICY_CODES = {"limit": 0, "fraction": 1, "speed": 2, "v_opt": 3}


def envelope_reference(d: np.ndarray, vt: np.ndarray, d1t: np.ndarray, v_tab: np.ndarray, energy: bool,
                       b: float) -> np.ndarray:
    """min(vt, the speed from which one slows to vt(d') within d' - d for every d' >= d): in
    "distance to stop" space D a reverse running minimum of D(vt(d')) + d'. EHMPP (``energy``):
    D from the a_dec_opt table ``d1t`` on ``v_tab``; baseline: D = v^2 / (2 b)."""
    if energy:
        D = interp(vt, v_tab, d1t)
        U = np.minimum.accumulate((D + d)[::-1])[::-1] - d
        env = interp(U, d1t, v_tab)
    else:
        D = vt * vt / (2.0 * b)
        U = np.minimum.accumulate((D + d)[::-1])[::-1] - d
        env = np.sqrt(2.0 * b * np.maximum(U, 0.0))
    return np.minimum(vt, env)


@kernels.jit
def _envelope_into(d, vt, d1t, v_tab, energy, b, out):  # pragma: no cover - compiled
    """`envelope_reference` written into ``out`` (a new array, not ``vt``)."""
    n = d.shape[0]
    U = np.empty(n)
    if energy:
        interp_many(vt, v_tab, d1t, U)
    else:
        for i in range(n):
            U[i] = vt[i] * vt[i] / (2.0 * b)
    for i in range(n):
        U[i] = U[i] + d[i]
    for i in range(n - 2, -1, -1):  # np.minimum.accumulate over the reversed array
        U[i] = np_minimum(U[i + 1], U[i])
    for i in range(n):
        U[i] = U[i] - d[i]
    if energy:
        interp_many(U, d1t, v_tab, out)
    else:
        for i in range(n):
            out[i] = np.sqrt(2.0 * b * np_maximum(U[i], 0.0))
    for i in range(n):
        out[i] = np_minimum(vt[i], out[i])


@kernels.jit
def _envelope_compiled(d, vt, d1t, v_tab, energy, b):  # pragma: no cover - compiled
    out = np.empty(d.shape[0])
    _envelope_into(d, vt, d1t, v_tab, energy, b, out)
    return out


def envelope(d: np.ndarray, vt: np.ndarray, d1t: np.ndarray, v_tab: np.ndarray, energy: bool,
             b: float) -> np.ndarray:
    """`envelope_reference` (compiled when `planner.kernels.enabled`)."""
    if not kernels.enabled():
        return envelope_reference(d, vt, d1t, v_tab, energy, b)
    f8 = np.float64
    return _envelope_compiled(np.ascontiguousarray(d, dtype=f8), np.ascontiguousarray(vt, dtype=f8),
                              np.ascontiguousarray(d1t, dtype=f8), np.ascontiguousarray(v_tab, dtype=f8),
                              bool(energy), float(b))


@kernels.jit
def _limit_and_target_compiled(s, v_curve, lim_s, lim_v, caps, has_caps, d, grade, g_tab, vopt_tab, vopt_flat,
                               kind, value, climb, floor_f, d1t, v_tab, energy, b):  # pragma: no cover
    n = s.shape[0]
    m = lim_s.shape[0]
    lv = np.empty(n)
    vt = np.empty(n)
    vo = np.empty(n)
    if kind == 3:
        interp_many(grade, g_tab, vopt_tab, vo)
    for i in range(n):
        j = min(max(searchsorted_right(lim_s, s[i]) - 1, 0), m - 1)  # Route.speed_limit_at
        v = np_minimum(lim_v[j], v_curve[i])
        if has_caps:
            v = np_minimum(v, caps[i])
        lv[i] = v
        # v_target
        if kind == 0:
            t = v
        elif kind == 1:
            t = value * v
        elif kind == 2:
            t = np_minimum(value, v)
        else:
            o = np_maximum(vo[i], vopt_flat) if climb else vo[i]
            t = np_minimum(o, v)
        if floor_f > 0:
            t = np_maximum(t, floor_f * v)
        vt[i] = t
    out = np.empty(n)
    _envelope_into(d, vt, d1t, v_tab, energy, b, out)
    return lv, out


def limit_and_target(s: np.ndarray, v_curve: np.ndarray, lim_s: np.ndarray, lim_v: np.ndarray,
                     caps: np.ndarray | None, d: np.ndarray, grade: np.ndarray, g_tab: np.ndarray,
                     vopt_tab: np.ndarray, vopt_flat: float, kind: int, value: float, climb: bool, floor_f: float,
                     d1t: np.ndarray, v_tab: np.ndarray, energy: bool, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Compiled only (the dispatcher in `planner.st_graph` runs the numpy functions when kernels
    are off): (limit, target profile) at the path points. ``s`` route stations, ``v_curve`` the
    curvature limit, ``lim_s``/``lim_v`` the route's limit table, ``caps`` the clearance caps
    (None: none), ``d``/``grade`` positions and grade, ``g_tab``/``vopt_tab``/``vopt_flat`` the
    V_OPT table and its flat-road value, ``kind``/``value``/``climb``/``floor_f`` the cruise
    policy (`POLICY_CODES`), ``d1t``/``v_tab``/``energy``/``b`` as in `envelope_reference`."""
    def f8(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64)

    c = f8(caps) if caps is not None else np.empty(0)
    return _limit_and_target_compiled(f8(s), f8(v_curve), f8(lim_s), f8(lim_v), c, caps is not None, f8(d), f8(grade),
                                      f8(g_tab), f8(vopt_tab), float(vopt_flat), int(kind), float(value), bool(climb),
                                      float(floor_f), f8(d1t), f8(v_tab), bool(energy), float(b))
