"""The ST graph's cheap obstacle reject for all obstacles at once (`planner.st_graph`:
`_maybe_near`), in one pass.

Obstacle i (row ``obs[i] = (x, y, v, yaw, length, width)``) moves, when it counts as moving
(``|v| >= static_speed`` and ``not_static[i]``), at ``(v cos yaw, v sin yaw)``, else not at all;
its three probes are its positions at the times ``tp`` (start, middle and end of the horizon).
It is kept (may come near the path) unless

    sqrt(min over probes and path points of the squared distance)
        > reach + span + 2.0 + 1e-6,   reach = 0.5 hypot(length, width) + half_w + margin,

``span`` half the distance between the first and the last probe. The reference is the numpy
definition (arrays per obstacle, the probe matrix through `planner.kernels.probe_distance`); the
compiled loop does the same float operations per obstacle in the same order, with numpy's NaN
propagation in the minimum, so the masks are identical (tests/test_kernels_st.py). The yaw's
cosine and sine come in computed by numpy (numpy's vectorised cos/sin and libm's, which numba
calls, can differ in the last bit).
"""

from __future__ import annotations

import numpy as np

from planner import kernels
from planner.kernels import probe_distance
from planner.kernels.probe_distance import min_sq_distance_to

__all__ = ["maybe_near", "maybe_near_reference"]


def maybe_near_reference(obs: np.ndarray, cos_yaw: np.ndarray, sin_yaw: np.ndarray, not_static: np.ndarray,
                         static_speed: float, tp: np.ndarray, half_w: float, margin: float,
                         gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """(n,) bool: False where obstacle i is certainly too far from the path points (gx, gy)."""
    n = obs.shape[0]
    ox, oy, v = obs[:, 0], obs[:, 1], obs[:, 2]
    moving = (np.abs(v) >= static_speed) & not_static
    reach = 0.5 * np.hypot(obs[:, 4], obs[:, 5]) + half_w + margin
    vx = np.where(moving, v * cos_yaw, 0.0)
    vy = np.where(moving, v * sin_yaw, 0.0)
    px = ox[:, None] + vx[:, None] * tp[None, :]  # (n, 3) probes: start, middle, end of the motion
    py = oy[:, None] + vy[:, None] * tp[None, :]
    span = 0.5 * np.hypot(px[:, 2] - px[:, 0], py[:, 2] - py[:, 0])
    dmin = probe_distance.min_sq_distance_reference(px.reshape(-1), py.reshape(-1), gx, gy).reshape(n, 3).min(axis=1)
    return ~(np.sqrt(dmin) > reach + span + 2.0 + 1e-6)


@kernels.jit
def _maybe_near_compiled(obs, cos_yaw, sin_yaw, not_static, static_speed, tp, half_w, margin, gx, gy):  # pragma: no cover - compiled
    n = obs.shape[0]
    out = np.empty(n, np.bool_)
    px = np.empty(3)
    py = np.empty(3)
    for i in range(n):
        v = obs[i, 2]
        moving = np.abs(v) >= static_speed and not_static[i]
        vx = v * cos_yaw[i] if moving else 0.0
        vy = v * sin_yaw[i] if moving else 0.0
        for k in range(3):
            px[k] = obs[i, 0] + vx * tp[k]
            py[k] = obs[i, 1] + vy * tp[k]
        span = 0.5 * np.hypot(px[2] - px[0], py[2] - py[0])
        reach = 0.5 * np.hypot(obs[i, 4], obs[i, 5]) + half_w + margin
        dmin = np.inf
        for k in range(3):
            dk = min_sq_distance_to(px[k], py[k], gx, gy)
            if dk < dmin or np.isnan(dk):
                dmin = dk  # numpy's min over the probes: a NaN wins (and NaN > x is False: kept)
                if np.isnan(dk):
                    break
        out[i] = not (np.sqrt(dmin) > reach + span + 2.0 + 1e-6)
    return out


def maybe_near(obs: np.ndarray, cos_yaw: np.ndarray, sin_yaw: np.ndarray, not_static: np.ndarray,
               static_speed: float, tp: np.ndarray, half_w: float, margin: float,
               gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """`maybe_near_reference`, compiled when `planner.kernels.enabled`."""
    obs = np.ascontiguousarray(obs, dtype=np.float64).reshape(-1, 6)
    cos_yaw, sin_yaw, tp, gx, gy = (np.ascontiguousarray(a, dtype=np.float64) for a in (cos_yaw, sin_yaw, tp, gx, gy))
    not_static = np.ascontiguousarray(not_static, dtype=np.bool_)
    args = (obs, cos_yaw, sin_yaw, not_static, float(static_speed), tp, float(half_w), float(margin), gx, gy)
    if not kernels.enabled():
        return maybe_near_reference(*args)
    return _maybe_near_compiled(*args)
