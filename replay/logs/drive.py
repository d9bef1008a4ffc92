"""A drive log read into memory: typed, columnar, independent of the file format it came from."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from planner.route import Route
from planner.types import Obstacle, Signal

# Column schemas of the per-topic frames (time ``t`` in seconds from the log start).
EGO_SCHEMA = {"t": pl.Float64, "x": pl.Float64, "y": pl.Float64, "yaw": pl.Float64,
              "v": pl.Float64, "a": pl.Float64}  # a is NaN where the log has none
OBSTACLE_SCHEMA = {"t": pl.Float64, "id": pl.Utf8, "kind": pl.Utf8, "x": pl.Float64,
                   "y": pl.Float64, "yaw": pl.Float64, "v": pl.Float64,
                   "length": pl.Float64, "width": pl.Float64}
SIGNAL_SCHEMA = {"t": pl.Float64, "id": pl.Utf8, "s_m": pl.Float64, "state": pl.Utf8}
# What the reader adds: the optional SPaT timing (null where the log has none), seconds from the
# snapshot's time ``t`` to the earliest / likely end of the state. A signals frame without these
# columns (built by hand, or by an adapter) means "no timing".
SIGNAL_SPAT_SCHEMA = {**SIGNAL_SCHEMA, "min_end_s": pl.Float64, "likely_end_s": pl.Float64}


@dataclass(frozen=True, eq=False)
class Drive:
    """One recorded drive.

    ``obstacle_times`` holds the time of every obstacle snapshot, including empty ones, so that
    "an object missing from a snapshot is gone" survives the long-table representation.
    ``signal_times`` likewise for signal snapshots. ``inferred`` lists, in plain words, everything
    that was inferred rather than read (route from the ego path, stops from standstills, ...).
    """

    path: Path
    route: Route
    ego: pl.DataFrame
    obstacles: pl.DataFrame
    obstacle_times: np.ndarray
    signals: pl.DataFrame
    signal_times: np.ndarray
    start_time_ns: int
    metadata: dict[str, Any] = field(default_factory=dict)
    topic_counts: dict[str, int] = field(default_factory=dict)
    inferred: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        """Log name (file stem), used for output folders."""
        return self.path.stem

    @property
    def duration_s(self) -> float:
        """Time from the first to the last ego sample."""
        t = self.ego["t"]
        return float(t[-1] - t[0]) if len(t) else 0.0

    def obstacles_at(self, t: float) -> list[Obstacle]:
        """Objects of the latest snapshot at or before ``t`` (none before the first snapshot)."""
        i = int(np.searchsorted(self.obstacle_times, t, side="right")) - 1
        if i < 0:
            return []
        snap = self._obstacle_groups().get(float(self.obstacle_times[i]))
        return [] if snap is None else snap

    def signals_at(self, t: float) -> list[Signal]:
        """Signal states of the latest snapshot at or before ``t``. SPaT timing (``min_end_s``,
        ``likely_end_s``) counts down from the snapshot to ``t``, as a SPaT receiver's would, and
        stops at 0 (a state that outlasts its promised end reads 0 until it changes)."""
        i = int(np.searchsorted(self.signal_times, t, side="right")) - 1
        if i < 0:
            return []
        t_snap = float(self.signal_times[i])
        snap = self._signal_groups().get(t_snap, [])
        elapsed = float(t) - t_snap
        if elapsed <= 0.0:
            return snap
        # The constructor directly, not dataclasses.replace: this runs every tick for every signal.
        return [s if s.min_end_s is None and s.likely_end_s is None else Signal(
            s.id, s.s_m, s.state, _count_down(s.min_end_s, elapsed), _count_down(s.likely_end_s, elapsed))
            for s in snap]

    def _obstacle_groups(self) -> dict[float, list[Obstacle]]:
        cache = self.__dict__.get("_obs_cache")
        if cache is None:
            cache = {}
            # Column lists zipped, not iter_rows(named=True): a dict per row cost ~0.7 s a log.
            cols = [self.obstacles[c].to_list() for c in ("t", "id", "kind", "x", "y", "yaw", "v", "length", "width")]
            for t, oid, kind, x, y, yaw, v, length, width in zip(*cols):
                cache.setdefault(float(t), []).append(Obstacle(str(oid), kind, x, y, yaw, v, length, width))
            self.__dict__["_obs_cache"] = cache
        return cache

    def _signal_groups(self) -> dict[float, list[Signal]]:
        cache = self.__dict__.get("_sig_cache")
        if cache is None:
            cache = {}
            sig = self.signals
            n = sig.height
            cols = [sig[c].to_list() if c in sig.columns else [None] * n
                    for c in ("t", "id", "s_m", "state", "min_end_s", "likely_end_s")]
            for t, sid, s_m, state, min_end, likely_end in zip(*cols):
                cache.setdefault(float(t), []).append(Signal(str(sid), s_m, state, min_end, likely_end))
            self.__dict__["_sig_cache"] = cache
        return cache


def _count_down(remaining: float | None, elapsed: float) -> float | None:
    """Seconds left of a SPaT countdown ``elapsed`` s after it read ``remaining`` (None stays None)."""
    return None if remaining is None else max(float(remaining) - elapsed, 0.0)
