"""The speed QP's per-knot assembly loops (`planner.speed_qp.build_speed_qp`): the decelerate
zone along the DP profile (`planner.phases.knot_decel_zone`), the zone's extension where the
profile is above its target, and the progress reference s_ref(t).

- `decel_zone`: per constraint ``i`` (stop / follow / yield) and knot ``k``, the knot is in the
  constraint's zone when its bound exists (``lo[i, k]`` finite), the gap ``lo - hard_gap - s``
  is at most d1 (from the knot's speed v down to the constraint's final speed vf) and
  v > vf + 0.2; ``vfin`` is the lowest such vf (inf where none). d1 is `planner.phases`'
  `trigger_distance`: energy aware max(D1(max(v, 0)) - D1(max(vf, 0)), 0) with D1 the cached
  regen stop-distance table, else max(v^2 - vf^2, 0) / (2 b).
- `extend_zone`: the zone held from its first knot on, its final speed the running minimum
  (0 where none), then also every knot above the (drop-anticipating) target, which aims at the
  lowest target ahead (`planner.speed_qp`'s docstring).
- `progress_reference`: min(s_hi, dt x cumsum([0, v_tar[:-1]])).
- `traction_cap`: the acceleration bound max(min(a_cap, (P / vv - F_resist(vv)) / m_i), 0.1),
  vv = max(v, 1), along the DP profile.
- `dp_profile`: the DP's s(t) and edge speeds (placed at the edge midpoints) at the QP knots.
- `knot_weights`: per knot the decelerate or the base phase's acceleration target and weights.

Each reference is the numpy code the planner ran; the compiled loops do the same float
operations per element in the same order (a cumulative sum is numpy's sequential order,
np.minimum / np.maximum keep their NaN rule, the table lookup is numpy's interp written out as in
`planner.kernels.reference_cap`), so both give the same numbers bit for bit
(tests/test_kernels_qp_build.py).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels.interp_at import interp_at
from planner.kernels.interp_many import interp_many
from planner.kernels.np_minmax import np_maximum, np_minimum
from planner.energy import resist_force
from planner.kernels.ev_targets import vehicle_constants
from planner.vehicle import Vehicle

__all__ = ["decel_zone", "decel_zone_reference", "dp_profile", "dp_profile_reference", "extend_zone",
           "extend_zone_reference", "progress_reference", "progress_reference_reference",
           "knot_targets", "knot_targets_reference", "knot_weights", "knot_weights_reference", "traction_cap",
           "traction_cap_kernel", "traction_cap_reference"]


def decel_zone_reference(lo: np.ndarray, hard_gap: np.ndarray, vf: np.ndarray, s: np.ndarray, v: np.ndarray,
                         energy: bool, d1t: np.ndarray, vtab: np.ndarray, two_b: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The numpy definition: ``lo`` (R, K) bounds of the R constraints at the K knots,
    ``hard_gap`` / ``vf`` (R,) their gaps and final speeds, ``s`` / ``v`` (K,) the profile,
    ``d1t`` the D1 table over ``vtab`` (energy aware), ``two_b`` = 2 x the trigger deceleration."""
    from planner.interp1d import interp

    zone = np.zeros(np.shape(s), bool)
    vfin = np.full(np.shape(s), np.inf)
    vp = np.maximum(np.asarray(v, float), 0.0)
    for i in range(lo.shape[0]):
        ok = np.isfinite(lo[i])
        if not np.any(ok):
            continue
        v_f = float(vf[i])
        gap = np.where(ok, lo[i] - hard_gap[i], np.inf) - s
        vfp = np.maximum(np.full(np.shape(v), v_f), 0.0)
        if energy:
            d1 = np.maximum(interp(vp, vtab, d1t) - interp(vfp, vtab, d1t), 0.0)
        else:
            d1 = np.maximum(vp * vp - vfp * vfp, 0.0) / two_b
        z = ok & (gap <= d1) & (v > v_f + 0.2)
        zone |= z
        vfin = np.where(z, np.minimum(vfin, v_f), vfin)
    return zone, vfin


@kernels.jit
def _decel_zone_compiled(lo, hard_gap, vf, s, v, energy, d1t, vtab, two_b):  # pragma: no cover - compiled
    n_reg, K = lo.shape
    zone = np.zeros(K, np.bool_)
    vfin = np.full(K, np.inf)
    # The table lookups: D1 at max(v_k, 0) for every knot, then at max(vf_i, 0) per constraint.
    xq = np.empty(K + n_reg)
    for k in range(K):
        x = v[k]
        xq[k] = np_maximum(x, 0.0)
    for i in range(n_reg):
        x = vf[i]
        xq[K + i] = np_maximum(x, 0.0)
    d = np.empty(K + n_reg)
    if energy:
        for q in range(K + n_reg):
            d[q] = interp_at(xq[q], vtab, d1t)  # numpy's interp
    for i in range(n_reg):
        any_ok = False
        for k in range(K):
            if np.isfinite(lo[i, k]):
                any_ok = True
                break
        if not any_ok:
            continue
        v_f = vf[i]
        for k in range(K):
            bk = lo[i, k]
            if not np.isfinite(bk):
                continue
            gap = (bk - hard_gap[i]) - s[k]
            if energy:
                diff = d[k] - d[K + i]
            else:
                diff = xq[k] * xq[k] - xq[K + i] * xq[K + i]
            d1 = np_maximum(diff, 0.0)
            if not energy:
                d1 = d1 / two_b
            if gap <= d1 and v[k] > v_f + 0.2:
                zone[k] = True
                cur = vfin[k]
                vfin[k] = np_minimum(cur, v_f)
    return zone, vfin


def decel_zone(lo: np.ndarray, hard_gap: np.ndarray, vf: np.ndarray, s: np.ndarray, v: np.ndarray,
               energy: bool, d1t: np.ndarray, vtab: np.ndarray, two_b: float) -> tuple[np.ndarray, np.ndarray]:
    """(zone (K,) bool, vfin (K,)): compiled when `planner.kernels.enabled`, else the reference."""
    args = (np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hard_gap, dtype=np.float64),
            np.ascontiguousarray(vf, dtype=np.float64), np.ascontiguousarray(s, dtype=np.float64),
            np.ascontiguousarray(v, dtype=np.float64), bool(energy), np.ascontiguousarray(d1t, dtype=np.float64),
            np.ascontiguousarray(vtab, dtype=np.float64), float(two_b))
    lo, s, v = args[0], args[3], args[4]
    if not kernels.enabled() or lo.ndim != 2 or s.shape != (lo.shape[1],) or v.shape != s.shape:
        return decel_zone_reference(*args)
    return _decel_zone_compiled(*args)


def extend_zone_reference(zone: np.ndarray, vfin: np.ndarray, v_dp: np.ndarray, v_ref0: np.ndarray,
                          v_raw: np.ndarray, over_speed: bool, v_final: float) -> tuple[np.ndarray, np.ndarray]:
    """The numpy definition (`planner.speed_qp`): the zone from its first knot on with the
    running-minimum final speed (0 where none), extended to the knots above the target
    (v_dp > v_ref0 + 0.3, v_ref0 < v_raw - 0.05, or an over-speed above v_final + 0.3), where
    the final speed is the lowest target ahead (at most v_final in an over-speed)."""
    zone = np.maximum.accumulate(zone)
    vfin = np.minimum.accumulate(vfin)
    vfin = np.where(np.isfinite(vfin), vfin, 0.0)
    low_ahead = np.minimum.accumulate(v_ref0[::-1])[::-1]  # lowest target still ahead
    above = (v_dp > v_ref0 + 0.3) | (v_ref0 < v_raw - 0.05) | (over_speed & (v_dp > v_final + 0.3))
    vfin = np.where(above & ~zone, np.minimum(low_ahead, v_final if over_speed else np.inf), vfin)
    return zone | above, vfin


@kernels.jit
def _extend_zone_compiled(zone, vfin, v_dp, v_ref0, v_raw, over_speed, v_final):  # pragma: no cover - compiled
    K = zone.shape[0]
    z_out = np.empty(K, np.bool_)
    f_out = np.empty(K)
    low = np.empty(K)
    for k in range(K - 1, -1, -1):  # np.minimum.accumulate from the end
        x = v_ref0[k]
        if k == K - 1:
            low[k] = x
        else:
            m = low[k + 1]
            low[k] = np_minimum(m, x)
    cap = v_final if over_speed else np.inf
    held = False
    run = np.inf
    for k in range(K):
        held = held or zone[k]
        x = vfin[k]
        if k == 0:
            run = x
        else:
            run = np_minimum(run, x)
        f = run if np.isfinite(run) else 0.0
        above = (v_dp[k] > v_ref0[k] + 0.3) or (v_ref0[k] < v_raw[k] - 0.05) or (
            over_speed and (v_dp[k] > v_final + 0.3))
        if above and not held:
            m = low[k]
            f = np_minimum(m, cap)
        z_out[k] = held or above
        f_out[k] = f
    return z_out, f_out


def extend_zone(zone: np.ndarray, vfin: np.ndarray, v_dp: np.ndarray, v_ref0: np.ndarray, v_raw: np.ndarray,
                over_speed: bool, v_final: float) -> tuple[np.ndarray, np.ndarray]:
    """(zone, vfin) extended (`extend_zone_reference`; compiled when kernels are enabled)."""
    args = (np.ascontiguousarray(zone, dtype=np.bool_), np.ascontiguousarray(vfin, dtype=np.float64),
            np.ascontiguousarray(v_dp, dtype=np.float64), np.ascontiguousarray(v_ref0, dtype=np.float64),
            np.ascontiguousarray(v_raw, dtype=np.float64), bool(over_speed), float(v_final))
    if not kernels.enabled() or args[0].shape[0] == 0:
        return extend_zone_reference(*args)
    return _extend_zone_compiled(*args)


def progress_reference_reference(s_hi: np.ndarray, v_tar: np.ndarray, dt: float) -> np.ndarray:
    """The numpy definition: s_ref = min(s_hi, dt x cumsum([0, v_tar[0], ..., v_tar[-2]]))."""
    return np.minimum(s_hi, np.cumsum(np.concatenate([[0.0], v_tar[:-1]])) * dt)


@kernels.jit
def _progress_compiled(s_hi, v_tar, dt):  # pragma: no cover - compiled
    K = s_hi.shape[0]
    out = np.empty(K)
    acc = 0.0
    for k in range(K):
        if k > 0:
            acc = acc + v_tar[k - 1]  # np.cumsum: sequential
        x = acc * dt
        h = s_hi[k]
        out[k] = np_minimum(h, x)
    return out


def progress_reference(s_hi: np.ndarray, v_tar: np.ndarray, dt: float) -> np.ndarray:
    """The QP's progress reference s_ref (compiled when kernels are enabled, else numpy)."""
    s_hi = np.ascontiguousarray(s_hi, dtype=np.float64)
    v_tar = np.ascontiguousarray(v_tar, dtype=np.float64)
    if not kernels.enabled() or s_hi.shape[0] == 0 or s_hi.shape != v_tar.shape:
        return progress_reference_reference(s_hi, v_tar, float(dt))
    return _progress_compiled(s_hi, v_tar, float(dt))


def traction_cap_reference(v_dp: np.ndarray, grade: np.ndarray, vehicle: Vehicle, a_cap: float) -> np.ndarray:
    """The numpy definition of the QP's acceleration upper bound along the DP profile:
    max(min(a_cap, (P / vv - F_resist(vv)) / m_i), 0.1) with vv = max(v_dp, 1), P the peak
    wheel power and F_resist `planner.energy.resist_force`."""
    vv = np.maximum(v_dp, 1.0)
    a_hi = np.minimum(a_cap, (vehicle.peak_wheel_power_w / vv - resist_force(vv, grade, vehicle))
                      / vehicle.inertial_mass_kg)
    return np.maximum(a_hi, 0.1)


@kernels.jit
def _traction_cap_compiled(v_dp, cos_t, sin_t, k, p_wheel, a_cap):  # pragma: no cover - compiled
    K = v_dp.shape[0]
    out = np.empty(K)
    for i in range(K):
        x = v_dp[i]
        vv = np_maximum(x, 1.0)
        f = np_maximum(vv, 0.0)
        f = k[0] * f * f + k[1] * cos_t[i] + k[2] * sin_t[i]
        a = (p_wheel / vv - f) / k[3]
        a = np_minimum(a_cap, a)
        out[i] = np_maximum(a, 0.1)
    return out


traction_cap_kernel = _traction_cap_compiled  # for other kernels to call (`speed_qp_caps`)


def traction_cap(v_dp: np.ndarray, grade: np.ndarray, vehicle: Vehicle, a_cap: float) -> np.ndarray:
    """`traction_cap_reference` (compiled when kernels are enabled; the grade's arctan, cos and
    sin stay numpy's, whose last bits libm's need not match; the road-load constants are
    `planner.kernels.ev_targets.vehicle_constants`, the same products as `planner.energy`'s)."""
    v_dp = np.ascontiguousarray(v_dp, dtype=np.float64)
    grade = np.asarray(grade, dtype=np.float64)
    if not kernels.enabled() or v_dp.ndim != 1 or grade.shape != v_dp.shape:
        return traction_cap_reference(v_dp, grade, vehicle, float(a_cap))
    theta = np.arctan(grade)
    return _traction_cap_compiled(v_dp, np.cos(theta), np.sin(theta), vehicle_constants(vehicle),
                                  float(vehicle.peak_wheel_power_w), float(a_cap))


def dp_profile_reference(t: np.ndarray, dp_t: np.ndarray, dp_s: np.ndarray, dp_v0: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The numpy definition (`planner.speed_qp.dp_profile_at`): the DP's s(t) interpolated at
    ``t``, and its edge speeds (v0 at t = 0) placed at the edge midpoints and interpolated."""
    from planner.interp1d import interp

    s = interp(t, dp_t, dp_s)
    mid = np.concatenate([[0.0], 0.5 * (dp_t[1:] + dp_t[:-1])])
    v_edges = np.concatenate([[dp_v0], (dp_s[1:] - dp_s[:-1]) / (dp_t[1:] - dp_t[:-1])])
    return s, interp(t, mid, v_edges)


@kernels.jit
def _dp_profile_compiled(t, dp_t, dp_s, dp_v0):  # pragma: no cover - compiled
    m = dp_t.shape[0]
    K = t.shape[0]
    s_out = np.empty(K)
    v_out = np.empty(K)
    if m < 2 or not dp_t[0] >= 0.0:
        return s_out, v_out, False
    for j in range(1, m):
        if not dp_t[j] > dp_t[j - 1]:  # numpy's index search and this one agree on increasing knots
            return s_out, v_out, False
    mid = np.empty(m)
    v_edges = np.empty(m)
    mid[0] = 0.0
    v_edges[0] = dp_v0
    for j in range(1, m):
        mid[j] = 0.5 * (dp_t[j] + dp_t[j - 1])
        v_edges[j] = (dp_s[j] - dp_s[j - 1]) / (dp_t[j] - dp_t[j - 1])
    interp_many(t, dp_t, dp_s, s_out)  # numpy's interp (the knot search walks along t)
    interp_many(t, mid, v_edges, v_out)
    return s_out, v_out, True


def dp_profile(t: np.ndarray, dp_t: np.ndarray, dp_s: np.ndarray, dp_v0: float) -> tuple[np.ndarray, np.ndarray]:
    """`dp_profile_reference` (compiled when kernels are enabled and the DP's times are >= 0
    and strictly increasing, where numpy's index search and the loop's agree; else numpy)."""
    args = (np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(dp_t, dtype=np.float64),
            np.ascontiguousarray(dp_s, dtype=np.float64), float(dp_v0))
    if not kernels.enabled() or args[0].ndim != 1 or args[1].ndim != 1 or args[1].shape != args[2].shape:
        return dp_profile_reference(*args)
    s, v, ok = _dp_profile_compiled(*args)
    return (s, v) if ok else dp_profile_reference(*args)


def knot_weights_reference(zone: np.ndarray, td: np.ndarray, md: np.ndarray, tb: np.ndarray, mb: np.ndarray,
                           w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The numpy definition: per knot the decelerate phase's (target ``td``, mask ``md``) inside
    the zone, the base phase's (``tb``, ``mb``) outside, and the weights of either phase's
    `SpeedWeights`, ``w`` = [decelerate w_acc, base w_acc, decelerate w_ref, base w_ref,
    decelerate w_progress, base w_progress]: (a_target, w_acc m, w_ref, w_progress)."""
    return (np.where(zone, td, tb), np.where(zone, w[0] * md, w[1] * mb), np.where(zone, w[2], w[3]),
            np.where(zone, w[4], w[5]))


@kernels.jit
def _knot_weights_compiled(zone, td, md, tb, mb, w):  # pragma: no cover - compiled
    K = zone.shape[0]
    a = np.empty(K)
    wa = np.empty(K)
    wr = np.empty(K)
    wp = np.empty(K)
    for k in range(K):
        if zone[k]:
            a[k], wa[k], wr[k], wp[k] = td[k], w[0] * md[k], w[2], w[4]
        else:
            a[k], wa[k], wr[k], wp[k] = tb[k], w[1] * mb[k], w[3], w[5]
    return a, wa, wr, wp


def knot_weights(zone: np.ndarray, td: np.ndarray, md: np.ndarray, tb: np.ndarray, mb: np.ndarray,
                 w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`knot_weights_reference` (compiled when kernels are enabled)."""
    c = np.ascontiguousarray
    args = (c(zone, dtype=np.bool_), c(td, dtype=np.float64), c(md, dtype=np.float64), c(tb, dtype=np.float64),
            c(mb, dtype=np.float64), c(w, dtype=np.float64))
    if not kernels.enabled() or any(x.shape != args[0].shape for x in args[1:5]) or args[0].ndim != 1:
        return knot_weights_reference(*args)
    return _knot_weights_compiled(*args)


def knot_targets_reference(zone: np.ndarray, td: np.ndarray, md: np.ndarray, tb: np.ndarray, mb: np.ndarray,
                           w: np.ndarray, s_hi: np.ndarray, v_tar: np.ndarray, dt: float
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`knot_weights_reference`'s four arrays and `progress_reference_reference`'s s_ref."""
    return (*knot_weights_reference(zone, td, md, tb, mb, w), progress_reference_reference(s_hi, v_tar, dt))


@kernels.jit
def _knot_targets_compiled(zone, td, md, tb, mb, w, s_hi, v_tar, dt):  # pragma: no cover - compiled
    K = zone.shape[0]
    out = np.empty((5, K))  # one array back to Python instead of five
    a, wa, wr, wp = _knot_weights_compiled(zone, td, md, tb, mb, w)
    out[0, :] = a
    out[1, :] = wa
    out[2, :] = wr
    out[3, :] = wp
    out[4, :] = _progress_compiled(s_hi, v_tar, dt)
    return out


def knot_targets(zone: np.ndarray, td: np.ndarray, md: np.ndarray, tb: np.ndarray, mb: np.ndarray, w: np.ndarray,
                 s_hi: np.ndarray, v_tar: np.ndarray, dt: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(a_target, w_acc m, w_ref, w_progress, s_ref): `knot_weights` and `progress_reference`
    in one call (compiled when kernels are enabled; rows of one array)."""
    c = np.ascontiguousarray
    args = (c(zone, dtype=np.bool_), c(td, dtype=np.float64), c(md, dtype=np.float64), c(tb, dtype=np.float64),
            c(mb, dtype=np.float64), c(w, dtype=np.float64), c(s_hi, dtype=np.float64), c(v_tar, dtype=np.float64),
            float(dt))
    zone, td, md, tb, mb, _, s_hi, v_tar, _ = args
    K = zone.shape[0] if zone.ndim == 1 else -1
    if not (kernels.enabled() and K > 0 and td.shape == md.shape == tb.shape == mb.shape == s_hi.shape == v_tar.shape
            == (K,)):
        return knot_targets_reference(*args)
    out = _knot_targets_compiled(*args)
    return out[0], out[1], out[2], out[3], out[4]
