"""Obstacles in the reference line's frame: oriented world boxes -> SL boxes, and prediction.

An :class:`planner.types.Obstacle` is a box of ``length`` x ``width`` centred on (x, y) with
heading ``yaw``, moving at speed ``v`` along its heading. Prediction is constant velocity along the
heading; obstacles of kind ``"static"`` or with |v| below ``static_speed_mps`` do not move.

Contract with the speed planner: :func:`predict_obstacles` gives world corners over time,
``(n_obs, n_t, 4, 2)``; :func:`sl_boxes` with a time vector gives the same obstacles as SL boxes
``(n_obs, n_t)`` (s = route arc length of the reference line), from which the ST graph is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from planner.reference_line import ReferenceLine
from planner.types import Obstacle

__all__ = ["SLBoxes", "obstacle_arrays", "predict_obstacles", "sl_boxes", "STATIC_SPEED_MPS"]

STATIC_SPEED_MPS = 0.5  # below this an obstacle is treated as static (path planner's obstacle)

# Corner order (local frame, +x forward, +y left): front-left, front-right, rear-right, rear-left.
_CORNER_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])


@dataclass
class SLBoxes:
    """Axis-aligned SL boxes of obstacles (the projections of their 4 corners).

    ``s_min`` ... ``l_max`` have shape (n_obs,) for a snapshot or (n_obs, n_t) with a time vector.
    ``static`` marks obstacles the path planner must steer around (kind "static" or slow).
    """

    ids: list[str]
    kinds: list[str]
    v: np.ndarray  # (n_obs,) speed along own heading, m/s
    static: np.ndarray  # (n_obs,) bool
    s_min: np.ndarray
    s_max: np.ndarray
    l_min: np.ndarray
    l_max: np.ndarray
    t: np.ndarray | None = None  # the time vector of the second axis, if any

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, mask: np.ndarray) -> "SLBoxes":
        """The subset of obstacles where ``mask`` (n_obs,) is true."""
        mask = np.asarray(mask, dtype=bool)
        idx = np.flatnonzero(mask)
        return SLBoxes([self.ids[i] for i in idx], [self.kinds[i] for i in idx], self.v[mask],
                       self.static[mask], self.s_min[mask], self.s_max[mask], self.l_min[mask],
                       self.l_max[mask], self.t)


def obstacle_arrays(obstacles: Sequence[Obstacle]) -> dict[str, np.ndarray]:
    """Columns x, y, yaw, v, length, width (n_obs,) of a list of obstacles."""
    cols = ("x", "y", "yaw", "v", "length", "width")
    if not obstacles:
        return {c: np.zeros(0) for c in cols}
    return {c: np.array([float(getattr(o, c)) for o in obstacles]) for c in cols}


def _static_mask(obstacles: Sequence[Obstacle], v: np.ndarray, static_speed_mps: float) -> np.ndarray:
    kinds = np.array([o.kind == "static" for o in obstacles], dtype=bool)
    return kinds | (np.abs(v) < static_speed_mps)


def predict_obstacles(obstacles: Sequence[Obstacle], t: np.ndarray | float,
                      static_speed_mps: float = STATIC_SPEED_MPS) -> np.ndarray:
    """World corners of each obstacle at times ``t`` (s from now): array (n_obs, n_t, 4, 2).

    Constant speed along the obstacle's heading; static/slow obstacles stay where they are.
    Corners are ordered front-left, front-right, rear-right, rear-left.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    a = obstacle_arrays(obstacles)
    n = len(a["x"])
    if n == 0:
        return np.zeros((0, len(t), 4, 2))
    v = np.where(_static_mask(obstacles, a["v"], static_speed_mps), 0.0, a["v"])
    c, s = np.cos(a["yaw"]), np.sin(a["yaw"])
    cx = a["x"][:, None] + v[:, None] * c[:, None] * t[None, :]  # (n, n_t)
    cy = a["y"][:, None] + v[:, None] * s[:, None] * t[None, :]
    hx = 0.5 * a["length"][:, None] * _CORNER_SIGNS[None, :, 0]  # (n, 4) local offsets
    hy = 0.5 * a["width"][:, None] * _CORNER_SIGNS[None, :, 1]
    ox = hx * c[:, None] - hy * s[:, None]
    oy = hx * s[:, None] + hy * c[:, None]
    out = np.empty((n, len(t), 4, 2))
    out[..., 0] = cx[:, :, None] + ox[:, None, :]
    out[..., 1] = cy[:, :, None] + oy[:, None, :]
    return out


def sl_boxes(ref_line: ReferenceLine, obstacles: Sequence[Obstacle], t: np.ndarray | None = None,
             s_hint: float | np.ndarray | None = None, hint_radius_m: float = 250.0,
             static_speed_mps: float = STATIC_SPEED_MPS) -> SLBoxes:
    """SL boxes of ``obstacles`` on ``ref_line``: now (t=None, arrays (n_obs,)) or at each time of
    ``t`` under :func:`predict_obstacles` (arrays (n_obs, n_t)). All corners are projected in one
    vectorised call. ``s_hint`` (e.g. the ego's s) keeps projections on the right branch of a
    route that comes back near itself.
    """
    a = obstacle_arrays(obstacles)
    n = len(a["x"])
    times = np.zeros(1) if t is None else np.atleast_1d(np.asarray(t, dtype=float))
    corners = predict_obstacles(obstacles, times, static_speed_mps)  # (n, n_t, 4, 2)
    if n:
        s, l = ref_line.to_frenet(corners[..., 0], corners[..., 1], s_hint=s_hint, hint_radius_m=hint_radius_m)
    else:
        s = l = np.zeros((0, len(times), 4))
    s_min, s_max, l_min, l_max = s.min(-1), s.max(-1), l.min(-1), l.max(-1)
    if t is None:
        s_min, s_max, l_min, l_max = s_min[:, 0], s_max[:, 0], l_min[:, 0], l_max[:, 0]
    static = _static_mask(obstacles, a["v"], static_speed_mps) if n else np.zeros(0, dtype=bool)
    return SLBoxes([o.id for o in obstacles], [o.kind for o in obstacles], a["v"], static,
                   s_min, s_max, l_min, l_max, None if t is None else times)
