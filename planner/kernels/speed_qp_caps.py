"""The speed QP's speed and acceleration bounds along the DP profile in one call
(`planner.speed_qp.build_speed_qp`, its docstring has the rules):

- lim = limit (+1 in the relaxed retry), a set cruise speed (+1 relaxed) capping it;
- the jerk-limited slowdown from (v0, a0) at the middle of the regen band
  (`planner.kernels.slowdown`): where it stays above lim, lim is lifted onto it + 0.02;
- clearance caps: lim = min(lim, max(cap, v_full + 0.02)) with v_full the speed after full
  braking from v0 (only what full braking cannot reach is lifted);
- v_hi = lim with v_hi[0] >= v0; v_limit = min(lim, v_hi) (the diagnostics' speed limit);
- a_hi: the traction cap (`planner.kernels.speed_qp_build.traction_cap`); a_lo: -decel.

The reference `speed_caps_reference` is the numpy code `build_speed_qp` ran (some fifteen
numpy calls and two kernel calls); the compiled loop does the same float operations per element
and calls the same compiled slowdown and traction loops, so both give the same numbers bit for
bit (tests/test_kernels_speedqp.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planner import kernels
from planner.kernels.np_minmax import np_maximum, np_minimum
from planner.kernels.slowdown import slowdown, slowdown_kernel
from planner.kernels.speed_qp_build import traction_cap, traction_cap_kernel
from planner.kernels.ev_targets import vehicle_constants
from planner.vehicle import Vehicle

__all__ = ["SpeedCaps", "speed_caps", "speed_caps_reference"]


class SpeedCaps(NamedTuple):
    """The bounds: v_hi, v_limit, a_lo, a_hi (K,); whether the slowdown lifted the limit and
    the limit at t = 0 before that (for the note)."""

    v_hi: np.ndarray
    v_limit: np.ndarray
    a_lo: np.ndarray
    a_hi: np.ndarray
    lifted: bool
    lim0: float


def speed_caps_reference(lim_route: np.ndarray, v_raw: np.ndarray, add: float, cruise_cap: bool, v0c: float,
                         a0: float, t: np.ndarray, dt: float, ramp: float, jerk: float, cap: np.ndarray | None,
                         max_decel: float, v_dp: np.ndarray, grade: np.ndarray, vehicle: Vehicle, a_cap: float,
                         decel: float) -> SpeedCaps:
    """The numpy definition: ``add`` 1 in the relaxed retry (else 0), ``cruise_cap`` whether
    ``v_raw`` (the cruise policy's speed) caps the limit, (``v0c``, ``a0``) the clipped initial
    state, ``ramp`` / ``jerk`` the slowdown's deceleration and jerk, ``cap`` the clearance caps
    along the profile (None: none), ``decel`` the braking bound (a_lo = -decel)."""
    lim = lim_route + add
    if cruise_cap:
        lim = np.minimum(lim, v_raw + add)
    v_path = slowdown(v0c, a0, t, dt, ramp, jerk)[1]
    lim0 = float(lim[0])
    lifted = bool((v_path > lim + 1e-9).any())
    if lifted:
        lim = np.maximum(lim, v_path + 0.02)
    if cap is not None:
        v_full = np.maximum(v0c - max_decel * np.maximum(t - dt, 0.0), 0.0)
        lim = np.minimum(lim, np.maximum(cap, v_full + 0.02))
    v_hi = lim.copy()
    v_hi[0] = max(v_hi[0], v0c)
    a_lo = np.full(t.shape, -decel)
    return SpeedCaps(v_hi, np.minimum(lim, v_hi), a_lo, traction_cap(v_dp, grade, vehicle, a_cap), lifted, lim0)


@kernels.jit
def _speed_caps_compiled(lim_route, v_raw, add, cruise_cap, v0c, a0, t, dt, ramp, jerk, cap, has_cap, max_decel,
                         v_dp, cos_t, sin_t, k, p_wheel, a_cap, decel):  # pragma: no cover - compiled
    K = t.shape[0]
    lim = np.empty(K)
    for i in range(K):
        x = lim_route[i] + add
        if cruise_cap:
            y = v_raw[i] + add
            x = np_minimum(x, y)
        lim[i] = x
    v_path = slowdown_kernel(v0c, a0, t, dt, ramp, jerk, False)[1]
    lim0 = lim[0]
    lifted = False
    for i in range(K):
        if v_path[i] > lim[i] + 1e-9:
            lifted = True
            break
    out = np.empty((4, K))
    for i in range(K):
        x = lim[i]
        if lifted:
            y = v_path[i] + 0.02
            x = np_maximum(x, y)
        if has_cap:
            tk = t[i] - dt
            tk = np_maximum(tk, 0.0)
            vf = v0c - max_decel * tk
            vf = np_maximum(vf, 0.0)
            c = cap[i]
            c = np_maximum(c, vf + 0.02)
            x = np_minimum(x, c)
        lim[i] = x
        out[0, i] = x
        out[2, i] = -decel
    if K > 0:
        x = out[0, 0]
        out[0, 0] = v0c if v0c > x else x  # Python's max(x, v0c)
    for i in range(K):
        x = lim[i]
        y = out[0, i]
        out[1, i] = np_minimum(x, y)
    out[3, :] = traction_cap_kernel(v_dp, cos_t, sin_t, k, p_wheel, a_cap)
    return out, lifted, lim0


_VEHICLE: list = [None, None]  # the last vehicle (frozen, compared by identity) and its constants


def _constants(vehicle: Vehicle) -> np.ndarray:
    if _VEHICLE[0] is not vehicle:
        k = np.array(vehicle_constants(vehicle))
        k.flags.writeable = False
        _VEHICLE[0], _VEHICLE[1] = vehicle, k
    return _VEHICLE[1]


def _vec(a: object, K: int) -> bool:
    """A float64 vector of K entries (any K when K < 0)."""
    return type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == 1 and (K < 0 or a.shape[0] == K)


def speed_caps(lim_route: np.ndarray, v_raw: np.ndarray, add: float, cruise_cap: bool, v0c: float, a0: float,
               t: np.ndarray, dt: float, ramp: float, jerk: float, cap: np.ndarray | None, max_decel: float,
               v_dp: np.ndarray, grade: np.ndarray, vehicle: Vehicle, a_cap: float, decel: float) -> SpeedCaps:
    """`speed_caps_reference` (compiled when `planner.kernels.enabled` and every array is float64
    (K,); the grade's arctan, cos and sin stay numpy's, as in `traction_cap`)."""
    args = (lim_route, v_raw, float(add), bool(cruise_cap), float(v0c), float(a0), t, float(dt), float(ramp),
            float(jerk), cap, float(max_decel), v_dp, grade, vehicle, float(a_cap), float(decel))
    K = t.shape[0] if _vec(t, -1) else -1
    if not (kernels.enabled() and K >= 1 and _vec(lim_route, K) and _vec(v_raw, K) and _vec(v_dp, K)
            and _vec(grade, K) and (cap is None or _vec(cap, K))):
        return speed_caps_reference(*args)
    c = np.ascontiguousarray
    theta = np.arctan(grade)
    out, lifted, lim0 = _speed_caps_compiled(
        c(lim_route), c(v_raw), args[2], args[3], args[4], args[5], c(t), args[7], args[8], args[9],
        c(t if cap is None else cap), cap is not None, args[11], c(v_dp), np.cos(theta), np.sin(theta),
        _constants(vehicle), float(vehicle.peak_wheel_power_w), args[15], args[16])
    return SpeedCaps(out[0], out[1], out[2], out[3], bool(lifted), float(lim0))
