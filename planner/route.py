"""The global route a planner is given: centerline, lanes, speed limits and grade along arc length."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.interp1d import interp as _interp


@dataclass(frozen=True, eq=False)
class Route:
    """A route along which the ego drives.

    ``centerline`` is an (N, 2) array of x, y in metres (N >= 2). Arc length ``s`` is measured
    along the polyline from its first point. ``speed_limit_s``/``speed_limit_mps`` are piecewise
    constant from each ``s``; ``grade_s``/``grade`` (rise over run) are interpolated linearly.
    """

    centerline: np.ndarray
    lane_width_m: float = 3.5
    lanes_left: int = 0
    lanes_right: int = 0
    speed_limit_s: np.ndarray = field(default_factory=lambda: np.array([0.0]))
    speed_limit_mps: np.ndarray = field(default_factory=lambda: np.array([13.9]))
    grade_s: np.ndarray = field(default_factory=lambda: np.array([0.0]))
    grade: np.ndarray = field(default_factory=lambda: np.array([0.0]))

    def __post_init__(self) -> None:
        pts = np.asarray(self.centerline, dtype=float)
        object.__setattr__(self, "centerline", pts)
        seg = np.hypot(*np.diff(pts, axis=0).T)
        object.__setattr__(self, "_s", np.concatenate([[0.0], np.cumsum(seg)]))
        for name in ("speed_limit_s", "speed_limit_mps", "grade_s", "grade"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))

    @property
    def s(self) -> np.ndarray:
        """Arc length of each centerline point, metres."""
        return self._s  # type: ignore[attr-defined]

    @property
    def length_m(self) -> float:
        """Total arc length of the centerline, metres."""
        return float(self.s[-1])

    def speed_limit_at(self, s: np.ndarray | float) -> np.ndarray:
        """Speed limit (m/s) in force at arc length ``s`` (piecewise constant from each entry)."""
        idx = self.speed_limit_s.searchsorted(np.asarray(s, dtype=float), side="right") - 1
        # np.clip without its Python-level overhead (exact for integers)
        return self.speed_limit_mps[np.minimum(np.maximum(idx, 0), len(self.speed_limit_mps) - 1)]

    def grade_at(self, s: np.ndarray | float) -> np.ndarray:
        """Road grade (rise over run) at arc length ``s``, linearly interpolated, held at the ends."""
        return _interp(np.asarray(s, dtype=float), self.grade_s, self.grade)

    @property
    def left_bound_m(self) -> float:
        """Lateral offset (positive left) of the left edge of the usable road."""
        return self.lane_width_m * (0.5 + self.lanes_left)

    @property
    def right_bound_m(self) -> float:
        """Lateral offset (negative) of the right edge of the usable road."""
        return -self.lane_width_m * (0.5 + self.lanes_right)
