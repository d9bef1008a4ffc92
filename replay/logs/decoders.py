"""Decoders keyed by schema name: each MCAP schema that can feed a drive has one adapter that
turns a decoded message into a record of one role (route, ego, obstacles, signals).

The format-v1 adapters for the four ``ehmpp.*`` schemas are registered at import. Other modules
(``replay.logs.adapters``: ROS 2, Foxglove) register more with :func:`register_adapter`; the reader
never needs to change for that.

Records by role:

- route: dict in the format-v1 /route message shape (centerline, lane_width_m, lanes_left,
  lanes_right, speed_limits, grade)
- ego: dict {x, y, yaw, v, a} (v or a may be ``float('nan')`` when the source lacks them)
- obstacles: list of dicts {id, kind, x, y, yaw, v, length, width} (v nan if unknown)
- signals: list of dicts {id, s_m, state}

An adapter's ``decode`` raises :class:`RecordError` (or any ValueError/KeyError/TypeError) for a
message it cannot use; the reader reports it with the topic and message index.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import polars as pl
from mcap.decoder import DecoderFactory

from replay.logs import format as lf

ROLES = ("route", "ego", "obstacles", "signals")


class RecordError(ValueError):
    """A message cannot be turned into a record; the text says why (without location)."""


@dataclass(frozen=True)
class SchemaAdapter:
    """How messages of one schema become records of one role."""

    schema_name: str  # e.g. "ehmpp.EgoState", "nav_msgs/msg/Odometry", "foxglove.SceneUpdate"
    role: str  # one of ROLES
    decode: Callable[[Any, int], Any]  # (decoded message, log_time_ns) -> record
    priority: int = 0  # to rank candidates when several topics fit one role

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"adapter for {self.schema_name}: role {self.role!r} is not one of {ROLES}")


_ADAPTERS: dict[str, SchemaAdapter] = {}


def register_adapter(adapter: SchemaAdapter) -> None:
    """Register (or replace) the adapter for ``adapter.schema_name``."""
    if not isinstance(adapter, SchemaAdapter):
        raise TypeError(f"expected a SchemaAdapter, got {type(adapter).__name__}")
    _ADAPTERS[adapter.schema_name] = adapter


def adapter_for(schema_name: str) -> SchemaAdapter | None:
    """The adapter registered for ``schema_name``, or ``None``."""
    return _ADAPTERS.get(schema_name)


def registered_adapters() -> list[SchemaAdapter]:
    """All registered adapters (for messages that list what is supported)."""
    return list(_ADAPTERS.values())


try:  # orjson is 3-4x faster when present; json (stdlib) is the reference behaviour
    import orjson as _orjson
except ImportError:  # pragma: no cover - depends on the environment
    _orjson = None


def _json_loads(data: bytes) -> Any:
    """Decode JSON bytes; falls back to the stdlib for what orjson refuses (e.g. NaN literals,
    which the schema check then reports as non-finite numbers)."""
    if _orjson is not None:
        try:
            return _orjson.loads(data)
        except _orjson.JSONDecodeError:
            pass
    return json.loads(data)


class JsonDecoderFactory(DecoderFactory):
    """mcap has no JSON decoder factory: this one decodes ``message_encoding == "json"``."""

    def decoder_for(self, message_encoding: str, schema: Any) -> Callable[[bytes], Any] | None:
        if message_encoding != lf.MESSAGE_ENCODING:
            return None
        return _json_loads


def decoder_factories() -> list:
    """mcap DecoderFactory instances: our JSON one, then ROS 2 (CDR) and protobuf when installed."""
    factories: list = [JsonDecoderFactory()]
    try:
        from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory
        factories.append(Ros2DecoderFactory())
    except ImportError:  # optional at runtime; declared as a dependency in pyproject.toml
        pass
    try:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
        factories.append(ProtobufDecoderFactory())
    except ImportError:
        pass
    return factories


# --- what the reader hands to replay.logs.adapters.postprocess ---------------------------------

@dataclass
class ReadOptions:
    """The options :func:`replay.logs.reader.read_drive` was called with."""

    start_s: float | None = None
    end_s: float | None = None
    topics: list[str] | None = None
    recover: bool = False
    mapping: dict[str, str] | None = None


@dataclass
class DriveParts:
    """A drive as read, before it becomes a :class:`replay.logs.drive.Drive`.

    ``replay.logs.adapters.postprocess(parts, options)`` may fill what a third-party log lacks
    (``route`` from the ego path, ``ego["v"]`` from poses, stops) and must append a plain-words
    line to ``inferred`` for each thing it fills. Frames follow ``replay.logs.drive`` schemas; ``t`` is
    seconds from ``start_time_ns``.
    """

    path: Path
    route: dict[str, Any] | None
    ego: pl.DataFrame
    obstacles: pl.DataFrame
    obstacle_times: np.ndarray
    signals: pl.DataFrame
    signal_times: np.ndarray
    start_time_ns: int
    metadata: dict[str, Any] = field(default_factory=dict)
    topic_counts: dict[str, int] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)  # role -> topic read for it
    schemas: dict[str, str] = field(default_factory=dict)  # topic -> schema name (all channels)
    inferred: list[str] = field(default_factory=list)


V1_SCHEMAS = frozenset({lf.SCHEMA_ROUTE, lf.SCHEMA_EGO, lf.SCHEMA_OBSTACLES, lf.SCHEMA_SIGNALS})


def is_third_party(parts: DriveParts) -> bool:
    """Whether ``parts`` came from a third-party log: its ego topic has a non-format-v1 schema.
    Format-v1-only checks (the "ehmpp" metadata record, a logged /route) do not apply to such a
    log; the route is inferred instead."""
    topic = parts.topics.get("ego")
    return bool(topic) and parts.schemas.get(topic, "") not in V1_SCHEMAS


# --- format-v1 adapters -------------------------------------------------------------------------

_NUMT = frozenset((float, int))


def _checked(schema: dict[str, Any], msg: Any) -> None:
    errors = lf.schema_errors(schema, msg, limit=3)
    if errors:
        raise RecordError("; ".join(errors))


def _decode_route(msg: Any, log_time_ns: int) -> dict[str, Any]:
    # The centerline can have thousands of points: check it with numpy, the rest with the schema.
    cl = msg.get("centerline") if isinstance(msg, dict) else None
    try:
        arr = np.array(cl, dtype=float) if type(cl) is list and cl and all(
            type(p) is list and len(p) == 2 and type(p[0]) in _NUMT and type(p[1]) in _NUMT for p in cl) else None
    except (TypeError, ValueError):
        arr = None
    if arr is not None and arr.ndim == 2 and len(arr) >= 2 and np.isfinite(arr).all():
        _checked(_ROUTE_WITHOUT_CENTERLINE, msg)
    else:
        _checked(lf.ROUTE_JSON_SCHEMA, msg)
    return {
        "centerline": [[float(p[0]), float(p[1])] for p in msg["centerline"]],
        "lane_width_m": float(msg["lane_width_m"]),
        "lanes_left": int(msg["lanes_left"]),
        "lanes_right": int(msg["lanes_right"]),
        "speed_limits": [{"s_m": float(e["s_m"]), "limit_mps": float(e["limit_mps"])}
                         for e in msg["speed_limits"]],
        "grade": [{"s_m": float(e["s_m"]), "grade": float(e["grade"])} for e in msg.get("grade") or []],
    }


_ROUTE_WITHOUT_CENTERLINE = {**lf.ROUTE_JSON_SCHEMA, "properties": {
    k: v for k, v in lf.ROUTE_JSON_SCHEMA["properties"].items() if k != "centerline"}}


def _decode_ego(msg: Any, log_time_ns: int) -> dict[str, float]:
    # Fast path for the common well-formed message; the full checker explains anything else.
    try:
        x, y, yaw, v = msg["x"], msg["y"], msg["yaw"], msg["v"]
        a = msg.get("a", math.nan)
        ok = (all(type(q) in (float, int) for q in (x, y, yaw, v))
              and math.isfinite(x + y + yaw + v) and v >= 0
              and ("a" not in msg or (type(a) in (float, int) and math.isfinite(a))))
    except (KeyError, TypeError, AttributeError):
        ok = False
    if not ok:
        _checked(lf.EGO_JSON_SCHEMA, msg)
    return {"x": float(x), "y": float(y), "yaw": float(yaw), "v": float(v), "a": float(a)}


_KINDS = frozenset(lf.OBSTACLE_KINDS)


def _object_ok(o: Any) -> bool:
    """Fast check of one well-formed obstacle object (the full checker explains failures)."""
    try:
        x, y, yaw, v, ln, w = o["x"], o["y"], o["yaw"], o["v"], o["length"], o["width"]
        return (type(o["id"]) is str and o["kind"] in _KINDS and type(x) in _NUMT
                and type(y) in _NUMT and type(yaw) in _NUMT and type(v) in _NUMT
                and type(ln) in _NUMT and type(w) in _NUMT and v >= 0 and ln > 0 and w > 0
                and math.isfinite(x + y + yaw + v + ln + w))
    except (KeyError, TypeError):
        return False


def _decode_obstacles(msg: Any, log_time_ns: int) -> list[dict[str, Any]]:
    objects = msg.get("objects") if isinstance(msg, dict) else None
    if type(objects) is list and all(_object_ok(o) for o in objects):
        return objects  # the decoded dicts already have the record shape (numbers may be ints)
    _checked(lf.OBSTACLES_JSON_SCHEMA, msg)
    return [{"id": o["id"], "kind": o["kind"], "x": float(o["x"]), "y": float(o["y"]),
             "yaw": float(o["yaw"]), "v": float(o["v"]), "length": float(o["length"]),
             "width": float(o["width"])} for o in msg["objects"]]


_STATES = frozenset(lf.SIGNAL_STATES)


def _signal_ok(sig: Any) -> bool:
    """Fast check of one well-formed signal entry (the full checker explains failures): what
    `SIGNALS_JSON_SCHEMA` asks, a snapshot of 22 signals checked in ~10 us instead of ~0.5 ms."""
    try:
        s_m = sig["s_m"]
        if not (type(sig["id"]) is str and sig["state"] in _STATES and type(s_m) in _NUMT
                and math.isfinite(s_m) and s_m >= 0):
            return False
        for key in lf.SPAT_FIELDS:
            if key in sig:
                val = sig[key]
                if not (type(val) in _NUMT and math.isfinite(val) and val >= 0):
                    return False
        return True
    except (KeyError, TypeError, OverflowError):
        return False


def _decode_signals(msg: Any, log_time_ns: int) -> list[dict[str, Any]]:
    signals = msg.get("signals") if isinstance(msg, dict) else None
    if not (type(signals) is list and all(_signal_ok(s) for s in signals)):
        _checked(lf.SIGNALS_JSON_SCHEMA, msg)
    return [lf.spat_fields({"id": s["id"], "s_m": float(s["s_m"]), "state": s["state"]}, s) for s in msg["signals"]]


# Format v1 ranks above any adapter of a third-party schema for the same role.
V1_PRIORITY = 100
for _schema, _role, _fn in ((lf.SCHEMA_ROUTE, "route", _decode_route),
                            (lf.SCHEMA_EGO, "ego", _decode_ego),
                            (lf.SCHEMA_OBSTACLES, "obstacles", _decode_obstacles),
                            (lf.SCHEMA_SIGNALS, "signals", _decode_signals)):
    register_adapter(SchemaAdapter(_schema, _role, _fn, priority=V1_PRIORITY))
