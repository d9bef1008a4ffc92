"""A drive log read into memory: typed, columnar, independent of the file format it came from."""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from planner.route import Route
from planner.types import Obstacle, Signal
from replay.fast_construct import instances, paused_gc, require_plain

require_plain(Obstacle, Signal)
_new = object.__new__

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
        t_snap = _latest_at_or_before(self.obstacle_times, self._time_list("_obs_times"), t)
        if t_snap is None:
            return []
        snap = self._obstacle_groups().get(t_snap)
        return [] if snap is None else snap

    def signals_at(self, t: float) -> list[Signal]:
        """Signal states of the latest snapshot at or before ``t``. SPaT timing (``min_end_s``,
        ``likely_end_s``) counts down from the snapshot to ``t``, as a SPaT receiver's would, and
        stops at 0 (a state that outlasts its promised end reads 0 until it changes)."""
        t_snap = _latest_at_or_before(self.signal_times, self._time_list("_sig_times"), t)
        if t_snap is None:
            return []
        snap = self._signal_groups().get(t_snap, [])
        elapsed = float(t) - t_snap
        if elapsed <= 0.0:
            return snap
        timed = self.__dict__.setdefault("_sig_timed", {})
        prepared = timed.get(t_snap)
        if prepared is None:
            prepared = timed[t_snap] = _timing_of(snap)
        return _counted_down(prepared, elapsed)

    def _time_list(self, key: str) -> list[float] | None:
        """The snapshot times (``key``: ``_obs_times`` or ``_sig_times``) as a Python list for
        `bisect`, or None when they are not sorted or hold NaN (then `np.searchsorted` decides,
        as it always did). Cached in the instance dict under ``key``."""
        try:
            return self.__dict__[key]
        except KeyError:
            times = np.asarray(self.obstacle_times if key == "_obs_times" else self.signal_times, float)
            ok = times.ndim == 1 and not np.isnan(times).any() and bool(np.all(times[1:] >= times[:-1]))
            self.__dict__[key] = times.tolist() if ok else None
            return self.__dict__[key]

    def _obstacle_groups(self) -> dict[float, list[Obstacle]]:
        cache = self.__dict__.get("_obs_cache")
        if cache is None:
            cache = {}
            # Column lists zipped, not iter_rows(named=True): a dict per row cost ~0.7 s a log.
            cols = [self.obstacles[c].to_list() for c in ("id", "kind", "x", "y", "yaw", "v", "length", "width")]
            cols[0] = [str(oid) for oid in cols[0]]
            # ~10^5 objects a drive: built as pickle builds them (`replay.fast_construct`), equal
            # to Obstacle(...) in half the time
            with paused_gc():
                for t, obstacle in zip(self.obstacles["t"].to_list(), instances(Obstacle, zip(*cols))):
                    cache.setdefault(float(t), []).append(obstacle)
            self.__dict__["_obs_cache"] = cache
        return cache

    def _signal_groups(self) -> dict[float, list[Signal]]:
        cache = self.__dict__.get("_sig_cache")
        if cache is None:
            cache = {}
            sig = self.signals
            n = sig.height
            cols = [sig[c].to_list() if c in sig.columns else [None] * n
                    for c in ("id", "s_m", "state", "min_end_s", "likely_end_s")]
            cols[0] = [str(sid) for sid in cols[0]]
            with paused_gc():
                for t, signal in zip(sig["t"].to_list(), instances(Signal, zip(*cols))):
                    cache.setdefault(float(t), []).append(signal)
            self.__dict__["_sig_cache"] = cache
        return cache


def _latest_at_or_before(times: np.ndarray, as_list: list[float] | None, t: float) -> float | None:
    """The last of the sorted snapshot ``times`` at or before ``t`` (None: none), as a float:
    ``bisect`` on their list (no numpy call per tick), which finds what
    ``np.searchsorted(side="right") - 1`` finds for sorted times without NaN; ``as_list`` None:
    the numpy call itself."""
    if as_list is None:
        i = int(np.searchsorted(times, t, side="right")) - 1
        return float(times[i]) if i >= 0 else None
    i = bisect_right(as_list, t) - 1
    return as_list[i] if i >= 0 else None


def _timing_of(snap: list[Signal]) -> list[tuple[Signal, dict[str, Any] | None, float | None, float | None]]:
    """Per signal of a snapshot: (the signal, None) when it has no SPaT timing, else (the signal,
    its fields, min_end_s and likely_end_s as floats or None), for `_counted_down`."""
    out = []
    for s in snap:
        m, l = s.min_end_s, s.likely_end_s
        if m is None and l is None:
            out.append((s, None, None, None))
        else:
            out.append((s, dict(s.__dict__), None if m is None else float(m), None if l is None else float(l)))
    return out


def _counted_down(prepared: list[tuple], elapsed: float) -> list[Signal]:
    """The signals of `_timing_of` with their timing counted down by ``elapsed`` s and stopped
    at 0: equal to ``Signal(id, s_m, state, max(min_end_s - elapsed, 0.0), max(likely_end_s -
    elapsed, 0.0))`` (None stays None; ``0.0 if 0.0 > x else x`` is what ``max(x, 0.0)`` does,
    NaN and -0.0 included), built as `replay.fast_construct.instance` does: this runs every tick
    for every timed signal."""
    out = []
    append = out.append
    for s, fields, m, l in prepared:
        if fields is None:
            append(s)
            continue
        if m is not None:
            m -= elapsed
            m = 0.0 if 0.0 > m else m
        if l is not None:
            l -= elapsed
            l = 0.0 if 0.0 > l else l
        # `replay.fast_construct.instance` inlined: the fields copied, then the two counted down
        signal = _new(Signal)
        state = signal.__dict__
        state.update(fields)
        state["min_end_s"] = m
        state["likely_end_s"] = l
        append(signal)
    return out
