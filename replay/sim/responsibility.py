"""Whether a contact or a clearance shortfall was outside the replayed planner's control.

The replayed world is recorded, not reactive: a car in the next lane may change into the ego's
lane while the ego is beside it, a pedestrian may step out closer than the ego can stop. The rule
(used by `replay.sim.results` for ``collision_at_fault`` and by ``scripts/stress_check.py`` for
its clearance shortfalls):

    An event with an obstacle is *unavoidable (recorded traffic)* when the obstacle entered the
    ego's strip (the ego's width, plus ``extra_m`` on each side for a clearance shortfall, along
    the ego's heading) closer than the ego could stop relative to it, or from behind: at the
    first tick of the run of ticks before the event in which it is in the strip (or at its first
    perception, if it was in the strip from then on), its centre is behind the ego's centre, or
    its bumper-to-bumper gap ahead is below ``dv^2 / (2 max_decel) + dv * react_s`` (dv: the
    closing speed then, ego speed minus the obstacle's speed along the ego's heading; a negative
    gap is an entry beside the ego) -- unless the ego moved into it: over the ``lateral_s``
    before the entry the ego moved sideways toward the obstacle by more than the obstacle moved
    toward the ego (a swerve into a lane with traffic coming up from behind is the ego's doing).

Everything else (a lead that brakes, a car that was in the lane all along, a pedestrian who
stepped in far enough ahead) counts against the planner.
"""

from __future__ import annotations

import numpy as np

from planner.footprint import box_corners

REACT_S = 0.1  # one planning cycle


def entry_unavoidable(ex: np.ndarray, ey: np.ndarray, eyaw: np.ndarray, ev: np.ndarray,
                      ox: np.ndarray, oy: np.ndarray, oyaw: np.ndarray, ov: np.ndarray,
                      olen: np.ndarray, owid: np.ndarray, ego_length: float, ego_width: float,
                      max_decel: float, extra_m: np.ndarray | float = 0.0,
                      react_s: float = REACT_S, t: np.ndarray | None = None,
                      lateral_s: float = 1.0) -> tuple[bool, int]:
    """(unavoidable, entry index) for one obstacle over the ticks from its first perception to
    the event's first tick (the last element), ego and obstacle states per tick at times ``t``
    (default 0.1 s apart; module docstring for the rule)."""
    ex, ey, eyaw, ev = (np.atleast_1d(np.asarray(a, float)) for a in (ex, ey, eyaw, ev))
    tt = np.arange(len(ex)) * 0.1 if t is None else np.asarray(t, float)
    # an id reused by another object (the format allows it across snapshots): the history
    # starts after the last jump no motion at the recorded speeds explains
    oxa, oya, ova = (np.atleast_1d(np.asarray(a, float)) for a in (ox, oy, ov))
    step = np.hypot(np.diff(oxa), np.diff(oya))
    jump = np.flatnonzero(step > 10.0 + 2.0 * np.maximum(ova[1:], ova[:-1]) * np.diff(tt))
    k0 = int(jump[-1]) + 1 if jump.size else 0
    if k0:
        sl = slice(k0, None)
        ex, ey, eyaw, ev, tt = ex[sl], ey[sl], eyaw[sl], ev[sl], tt[sl]
        ox, oy, oyaw, ov, olen, owid = (np.atleast_1d(np.asarray(a, float))[sl] for a in (ox, oy, oyaw, ov, olen, owid))
        extra_m = np.broadcast_to(np.asarray(extra_m, float), oxa.shape)[sl]
        un, k = entry_unavoidable(ex, ey, eyaw, ev, ox, oy, oyaw, ov, olen, owid, ego_length, ego_width,
                                  max_decel, extra_m, react_s, tt, lateral_s)
        return un, k + k0
    c = box_corners(ox, oy, oyaw, olen, owid)  # (n, 4, 2)
    dx, dy = c[..., 0] - ex[:, None], c[..., 1] - ey[:, None]
    cs, sn = np.cos(eyaw)[:, None], np.sin(eyaw)[:, None]
    lon, lat = dx * cs + dy * sn, -dx * sn + dy * cs
    half = 0.5 * ego_width + np.broadcast_to(np.asarray(extra_m, float), ex.shape)
    in_strip = (lat.max(axis=1) >= -half) & (lat.min(axis=1) <= half)
    k = len(ex) - 1
    while k > 0 and in_strip[k - 1]:
        k -= 1
    ox, oy = np.atleast_1d(np.asarray(ox, float)), np.atleast_1d(np.asarray(oy, float))
    if k > 0:  # who moved sideways into whom over the lateral_s before the entry
        m = int(np.searchsorted(tt, tt[k] - lateral_s - 1e-9))
        nx, ny = -np.sin(eyaw[k]), np.cos(eyaw[k])
        side = np.sign((ox[k] - ex[k]) * nx + (oy[k] - ey[k]) * ny) or 1.0
        ego_in = side * ((ex[k] - ex[m]) * nx + (ey[k] - ey[m]) * ny)
        obj_in = -side * ((ox[k] - ox[m]) * nx + (oy[k] - oy[m]) * ny)
        if ego_in > max(obj_in, 0.1):
            return False, k
    centre_lon = (ox[k] - ex[k]) * np.cos(eyaw[k]) + (oy[k] - ey[k]) * np.sin(eyaw[k])
    if centre_lon < 0.0:
        return True, k
    gap = float(lon[k].min()) - 0.5 * ego_length
    dv = float(ev[k] - np.atleast_1d(ov)[k] * np.cos(np.atleast_1d(oyaw)[k] - eyaw[k]))
    need = dv * dv / (2.0 * max_decel) + dv * react_s if dv > 0 else 0.0
    return bool(gap < need), k
