"""The paper's acceleration targets a_acc_opt (eq. 7) and a_dec_opt (eq. 8) over an array of
speeds, for the speed DP and QP (`planner.phases.accel_targets`) and the cycle's diagnostics.

The reference is `planner.targets` itself (the definition: numpy over arrays, with road load,
the regen band and the clamps of its docstrings). The compiled version does the same float
operations element by element in the same order; the grade's trigonometry (cos and sin of
arctan(grade)) is computed in numpy first and passed in, because numpy's vectorised arctan, cos
and sin and libm's (which numba calls) differ in the last bit for about 1 grade in 140: with
the angles computed once by numpy both versions are bit-identical (tests/test_kernels.py).
One call replaces about 40 small numpy operations (~18 us -> ~2 us for a_dec_opt on 81 knots).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from planner import kernels, targets
from planner.vehicle import G, Vehicle

__all__ = ["a_acc_opt", "a_dec_opt", "a_opt_pair", "phase_targets", "vehicle_constants"]


@lru_cache(maxsize=32)
def vehicle_constants(vehicle: Vehicle) -> np.ndarray:
    """The vehicle's numbers the kernels use, as one float array, each formed by the same
    products as in `planner.energy` / `planner.targets` (left to right):
    [0.5 rho cd A, crr m G, m G, m_i, P2, P_m, a_acc_hi, m a_regen_min, m a_regen_max,
    P_regen_max, a_regen_max]."""
    v = vehicle
    return np.array([0.5 * v.air_density * v.cd * v.frontal_area_m2, v.crr * v.mass_kg * G, v.mass_kg * G,
                     v.inertial_mass_kg, v.p2_w, v.p_m_w, min(v.comfort_accel_mps2, v.max_accel_mps2),
                     v.mass_kg * v.regen_min_decel_mps2, v.mass_kg * v.regen_max_decel_mps2, v.max_regen_power_w,
                     v.regen_max_decel_mps2], dtype=np.float64)


def _trig(v: np.ndarray, grade) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the grade angle, broadcast to ``v``'s shape (numpy's, as the reference)."""
    theta = np.arctan(np.asarray(grade, dtype=float))
    c, s = np.cos(theta), np.sin(theta)
    if c.shape != v.shape:
        c, s = np.broadcast_to(c, v.shape), np.broadcast_to(s, v.shape)
    return np.ascontiguousarray(c), np.ascontiguousarray(s)


@kernels.jit
def _acc_compiled(v, cos_t, sin_t, k):  # pragma: no cover - compiled
    out = np.empty(v.shape[0])
    k_air, crr_mg, mg, mi, p2, hi = k[0], k[1], k[2], k[3], k[4], k[6]
    for i in range(v.shape[0]):
        vv = max(v[i], targets.V_EPS)
        air = k_air * vv * vv
        f = air + crr_mg * cos_t[i] + mg * sin_t[i]
        raw = (p2 / vv - f) / mi
        out[i] = min(max(raw, targets.A_ACC_OPT_MIN), hi)
    return out


@kernels.jit
def _dec_compiled(v, cos_t, sin_t, k):  # pragma: no cover - compiled
    out = np.empty(v.shape[0])
    k_air, crr_mg, mg, mi, pm = k[0], k[1], k[2], k[3], k[5]
    f_lo, m_rmax, p_regen, rmax = k[7], k[8], k[9], k[10]
    for i in range(v.shape[0]):
        vv = max(v[i], targets.V_EPS)
        air = k_air * vv * vv
        f = air + crr_mg * cos_t[i] + mg * sin_t[i]
        raw = (pm / vv + f) / mi
        cap = p_regen / vv if vv > 0.0 else np.inf
        f_hi = min(m_rmax, cap)
        lo = max((f_lo + f) / mi, targets.A_DEC_OPT_MIN)
        hi = min((f_hi + f) / mi, rmax)
        out[i] = min(max(raw, lo), max(hi, lo))
    return out


def a_acc_opt(v: np.ndarray, vehicle: Vehicle, grade=0.0) -> np.ndarray:
    """`planner.targets.a_acc_opt` over a 1-D array of speeds (compiled when kernels are on)."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    if not kernels.enabled() or v.ndim != 1:
        return np.asarray(targets.a_acc_opt(v, vehicle, grade), float)
    return _acc_compiled(v, *_trig(v, grade), vehicle_constants(vehicle))


def a_dec_opt(v: np.ndarray, vehicle: Vehicle, grade=0.0) -> np.ndarray:
    """`planner.targets.a_dec_opt` over a 1-D array of speeds (compiled when kernels are on)."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    if not kernels.enabled() or v.ndim != 1:
        return np.asarray(targets.a_dec_opt(v, vehicle, grade), float)
    return _dec_compiled(v, *_trig(v, grade), vehicle_constants(vehicle))


def a_opt_pair(v: np.ndarray, vehicle: Vehicle, grade=0.0) -> tuple[np.ndarray, np.ndarray]:
    """(`a_acc_opt`, `a_dec_opt`) of the same speeds and grade, the grade's cos / sin computed
    once (the pipeline's diagnostics at the ego, every cycle; the same numbers as the two calls)."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    if not kernels.enabled() or v.ndim != 1:
        return a_acc_opt(v, vehicle, grade), a_dec_opt(v, vehicle, grade)
    cos_t, sin_t = _trig(v, grade)
    k = vehicle_constants(vehicle)
    return _acc_compiled(v, cos_t, sin_t, k), _dec_compiled(v, cos_t, sin_t, k)


@kernels.jit
def _phase_targets_compiled(v, v_tar0, v_final, cos1, sin1, k, base_code, energy):  # pragma: no cover - compiled
    n = v.shape[0]
    out = np.empty((4, n))
    c, s = np.full(n, cos1), np.full(n, sin1)
    a_acc = _acc_compiled(v, c, s, k) if base_code == 1 else np.empty(0)
    a_dec = _dec_compiled(v, c, s, k) if energy else np.empty(0)
    for i in range(n):
        if base_code == 1:  # accelerate: a_acc_opt while below v_target - 0.3
            active = v[i] < v_tar0 - 0.3
            out[0, i] = a_acc[i] if active else 0.0
            out[1, i] = 1.0 if active else 0.3
        else:
            out[0, i] = 0.0
            out[1, i] = 1.0
        if energy:  # decelerate: -a_dec_opt while above v_final + 0.3
            active = v[i] > v_final + 0.3
            out[2, i] = -a_dec[i] if active else 0.0
            out[3, i] = 1.0 if active else 0.3
        else:
            out[2, i] = 0.0
            out[3, i] = 1.0
    return out


def phase_targets(v: np.ndarray, v_tar0: float, v_final: float, grade: float, vehicle: Vehicle, accelerate: bool,
                  energy: bool) -> np.ndarray:
    """Compiled only (`planner.phases.dp_accel_targets` runs `planner.phases.accel_targets` when
    kernels are off): `accel_targets` of the base phase (ACCELERATE when ``accelerate``, else
    CRUISE) and of DECELERATE toward ``v_final``, at speeds ``v`` with one v_target ``v_tar0`` and
    one ``grade``, as a (4, n) array [target, mask, decelerate target, decelerate mask]. The grade's
    cos / sin are numpy's (`_grade_trig`, cached; element-wise, so one value serves all)."""
    g = float(grade)
    c, s = _grade_trig(g, math.copysign(1.0, g))
    return _phase_targets_compiled(np.ascontiguousarray(v, dtype=np.float64), float(v_tar0), float(v_final), c, s,
                                   vehicle_constants(vehicle), 1 if accelerate else 0, bool(energy))


@lru_cache(maxsize=1024)
def _grade_trig(grade: float, sign: float) -> tuple[float, float]:
    """numpy's cos and sin of arctan(grade) (as `_trig`; numpy's scalar loops give its array
    loops' numbers), cached: the grade at the ego repeats along a road. ``sign`` keys -0.0 apart
    from 0.0 (equal as keys, different sines)."""
    theta = np.arctan(np.float64(grade))
    return float(np.cos(theta)), float(np.sin(theta))
