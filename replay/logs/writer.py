"""`DriveLogWriter`: write a format-v1 drive log (MCAP, JSON messages, ZSTD chunks), atomically.

Example::

    with DriveLogWriter("my_drive.mcap", description="commute", vehicle="bolt_2020") as w:
        w.write_route([[0, 0], [500, 0]], speed_limits=[{"s_m": 0, "limit_mps": 13.9}])
        for i in range(600):
            w.write_ego(i * 0.1, x=i * 0.8, y=0.0, yaw=0.0, v=8.0)
        w.write_obstacles(0.0, [])

Every message is checked against its JSON Schema before it is written (ValueError otherwise),
so the writer cannot produce a log the reader rejects. The /route message is written at the log
time of the first other message (the log start), whatever order the calls come in, as long as
``write_route`` is called before the writer closes.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from mcap.writer import CompressionType, Writer

from replay.logs import format as lf
from replay.atomic import atomic_path

_LIBRARY = "ehmpp replay.writer (format v1)"


def _dumps(obj: Any) -> bytes:
    # allow_nan=False: NaN/Infinity are not JSON; the schema check already rejects them.
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


class DriveLogWriter:
    """Context manager writing one drive log. Times are either ``t_s`` (seconds after
    ``start_ns``) or ``t_ns`` (absolute MCAP log time, ns); give exactly one.

    ``metadata`` holds the "ehmpp" metadata record (format, version, description, vehicle, and
    any extra string keys you add before the first message is written).
    """

    def __init__(self, path: str | Path, *, description: str | None = None,
                 vehicle: str | None = None, start_ns: int = 0,
                 chunk_size: int = 1024 * 1024) -> None:
        self.path = Path(path)
        self.start_ns = int(start_ns)
        self.chunk_size = chunk_size
        self.metadata: dict[str, str] = {"format": lf.FORMAT_NAME, "version": lf.FORMAT_VERSION}
        if description is not None:
            self.metadata["description"] = str(description)
        if vehicle is not None:
            self.metadata["vehicle"] = str(vehicle)
        self._ctx = None
        self._file = None
        self._mcap: Writer | None = None
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self._last_t: dict[str, int] = {}
        self._route: dict[str, Any] | None = None
        self._route_written = False
        self._started = False
        self.counts: dict[str, int] = {}

    # --- context manager ---
    def __enter__(self) -> "DriveLogWriter":
        self._ctx = atomic_path(self.path)
        tmp = self._ctx.__enter__()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # a normal file mode (the temporary file starts at 0600)
        self._file = open(tmp, "wb")
        self._mcap = Writer(self._file, chunk_size=self.chunk_size, compression=CompressionType.ZSTD)
        self._mcap.start(profile="", library=_LIBRARY)
        for role in lf.TOPICS:
            topic, schema_name, _ = lf.TOPICS[role]
            sid = self._mcap.register_schema(schema_name, lf.SCHEMA_ENCODING, lf.schema_bytes(schema_name))
            self._channels[topic] = self._mcap.register_channel(topic, lf.MESSAGE_ENCODING, sid)
            self._seq[topic] = 0
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        assert self._ctx is not None and self._file is not None and self._mcap is not None
        try:
            if exc_type is None:
                self._finish_checks()
                self._mcap.finish()
            self._file.close()
        except BaseException as err:
            self._file.close()
            self._ctx.__exit__(type(err), err, err.__traceback__)
            raise
        self._ctx.__exit__(exc_type, exc, tb)
        return False

    def _finish_checks(self) -> None:
        if self._route is None:
            raise ValueError(f"{self.path}: write_route(...) was never called; a drive log needs /route")
        if self.counts.get(lf.TOPIC_EGO, 0) == 0:
            raise ValueError(f"{self.path}: no write_ego(...) call; a drive log needs /ego/state")
        if not self._route_written:
            self._emit_route(self.start_ns)

    # --- messages ---
    def write_route(self, centerline: Sequence[Sequence[float]], *, speed_limits: Iterable[Mapping[str, float]],
                    lane_width_m: float = 3.5, lanes_left: int = 0, lanes_right: int = 0,
                    grade: Iterable[Mapping[str, float]] | None = None) -> None:
        """Set the route (written once, at the log start). ``speed_limits``: [{s_m, limit_mps}],
        ``grade``: [{s_m, grade}] (rise over run), arc lengths in metres along the centerline."""
        if self._route is not None:
            raise ValueError("write_route called twice; the format has one /route message")
        if self._started:
            raise ValueError("write_route must be called before any other write_* call")
        msg: dict[str, Any] = {
            "centerline": [[float(p[0]), float(p[1])] for p in centerline],
            "lane_width_m": float(lane_width_m), "lanes_left": int(lanes_left),
            "lanes_right": int(lanes_right),
            "speed_limits": [{"s_m": float(e["s_m"]), "limit_mps": float(e["limit_mps"])} for e in speed_limits],
        }
        if grade is not None:
            msg["grade"] = [{"s_m": float(e["s_m"]), "grade": float(e["grade"])} for e in grade]
        self._check(lf.ROUTE_JSON_SCHEMA, msg, "route")
        problems = lf.route_problems(msg)
        if problems:
            raise ValueError("route: " + "; ".join(problems))
        self._route = msg

    def write_ego(self, t_s: float | None, x: float, y: float, yaw: float, v: float,
                  a: float | None = None, *, t_ns: int | None = None) -> None:
        """One ego state: pose (m, rad), speed (m/s) and optional acceleration (m/s^2)."""
        msg: dict[str, Any] = {"x": float(x), "y": float(y), "yaw": float(yaw), "v": float(v)}
        if a is not None:
            msg["a"] = float(a)
        self._write(lf.TOPIC_EGO, self._time(t_s, t_ns), msg, lf.EGO_JSON_SCHEMA)

    def write_obstacles(self, t_s: float | None, objects: Iterable[Mapping[str, Any]], *,
                        t_ns: int | None = None) -> None:
        """A full snapshot of objects [{id, kind, x, y, yaw, v, length, width}] (may be empty)."""
        objs = [{"id": str(o["id"]), "kind": o["kind"], "x": float(o["x"]), "y": float(o["y"]),
                 "yaw": float(o["yaw"]), "v": float(o["v"]), "length": float(o["length"]),
                 "width": float(o["width"])} for o in objects]
        self._write(lf.TOPIC_OBSTACLES, self._time(t_s, t_ns), {"objects": objs}, lf.OBSTACLES_JSON_SCHEMA)

    def write_signals(self, t_s: float | None, signals: Iterable[Mapping[str, Any]], *,
                      t_ns: int | None = None) -> None:
        """A snapshot of all signals [{id, s_m, state}, optionally min_end_s and likely_end_s
        (SPaT timing: seconds from this snapshot to the earliest / likely end of the state)],
        written whenever one changes."""
        sigs = [lf.spat_fields({"id": str(s["id"]), "s_m": float(s["s_m"]), "state": s["state"]}, s)
                for s in signals]
        self._write(lf.TOPIC_SIGNALS, self._time(t_s, t_ns), {"signals": sigs}, lf.SIGNALS_JSON_SCHEMA)

    # --- internals ---
    def _time(self, t_s: float | None, t_ns: int | None) -> int:
        if (t_s is None) == (t_ns is None):
            raise ValueError("give exactly one of t_s (seconds after start_ns) and t_ns (absolute ns)")
        if t_ns is not None:
            return int(t_ns)
        if not math.isfinite(t_s):
            raise ValueError(f"time {t_s!r} is not finite")
        return self.start_ns + int(round(float(t_s) * 1e9))

    @staticmethod
    def _check(schema: dict[str, Any], msg: Any, what: str) -> None:
        errors = lf.schema_errors(schema, msg, limit=3)
        if errors:
            raise ValueError(f"{what}: " + "; ".join(errors))

    def _emit_route(self, t: int) -> None:
        self._route_written = True
        self._add(lf.TOPIC_ROUTE, t, self._route)

    def _write(self, topic: str, t: int, msg: dict[str, Any], schema: dict[str, Any]) -> None:
        if self._mcap is None:
            raise RuntimeError("use DriveLogWriter as a context manager (with DriveLogWriter(...) as w:)")
        self._check(schema, msg, topic)
        last = self._last_t.get(topic)
        if last is not None and t < last:
            raise ValueError(f"{topic}: time {t} ns is before the previous message ({last} ns)")
        if not self._started:
            if self._route is None:
                raise ValueError("call write_route(...) before any other write_* call")
            self._mcap.add_metadata(lf.METADATA_NAME, dict(self.metadata))
            self._started = True
            self._emit_route(t)
        elif t < self._last_t[lf.TOPIC_ROUTE]:
            raise ValueError(f"{topic}: time {t} ns is before the log start (the /route message)")
        self._add(topic, t, msg)

    def _add(self, topic: str, t: int, msg: dict[str, Any]) -> None:
        assert self._mcap is not None
        if not self._started:  # route only (a log whose only message is the route): metadata first
            self._mcap.add_metadata(lf.METADATA_NAME, dict(self.metadata))
            self._started = True
        self._mcap.add_message(self._channels[topic], log_time=t, publish_time=t,
                               sequence=self._seq[topic], data=_dumps(msg))
        self._seq[topic] += 1
        self._last_t[topic] = t
        self.counts[topic] = self.counts.get(topic, 0) + 1
