"""Drive-log format v1: topics, schema names, JSON Schemas, the metadata record, and a small
JSON Schema checker (the subset our schemas use; no extra dependency).

Everything here is plain data so that the writer, the reader, the validator and the docs agree.
The human-readable description of the format is docs/log_format.md.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

FORMAT_NAME = "ehmpp.drive_log"
FORMAT_VERSION = "1"
METADATA_NAME = "ehmpp"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"

TOPIC_ROUTE = "/route"
TOPIC_EGO = "/ego/state"
TOPIC_OBSTACLES = "/obstacles"
TOPIC_SIGNALS = "/signals"

SCHEMA_ROUTE = "ehmpp.Route"
SCHEMA_EGO = "ehmpp.EgoState"
SCHEMA_OBSTACLES = "ehmpp.Obstacles"
SCHEMA_SIGNALS = "ehmpp.Signals"

OBSTACLE_KINDS = ("vehicle", "pedestrian", "cyclist", "static")
SIGNAL_STATES = ("red", "yellow", "green")
SPAT_FIELDS = ("min_end_s", "likely_end_s")  # optional signal timing (SPaT), seconds from the snapshot

# Ego must be logged at >= 1 Hz; a gap longer than this is a validation problem.
MAX_EGO_GAP_S = 1.0 + 1e-6

_DRAFT = "https://json-schema.org/draft/2020-12/schema"
_NUM = {"type": "number"}

ROUTE_JSON_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": SCHEMA_ROUTE,
    "description": "The global route, logged once at the start of the drive. SI units.",
    "type": "object",
    "required": ["centerline", "lane_width_m", "lanes_left", "lanes_right", "speed_limits"],
    "properties": {
        "centerline": {
            "description": "Route centerline [[x, y], ...] in metres, world frame, >= 2 points.",
            "type": "array", "minItems": 2,
            "items": {"type": "array", "minItems": 2, "maxItems": 2, "items": _NUM},
        },
        "lane_width_m": {"type": "number", "exclusiveMinimum": 0},
        "lanes_left": {"description": "Extra lanes left of the ego lane usable for avoidance.",
                       "type": "integer", "minimum": 0},
        "lanes_right": {"description": "Extra lanes right of the ego lane usable for avoidance.",
                        "type": "integer", "minimum": 0},
        "speed_limits": {
            "description": "Piecewise-constant speed limit from each s_m (arc length, m) on.",
            "type": "array", "minItems": 1,
            "items": {"type": "object", "required": ["s_m", "limit_mps"],
                      "properties": {"s_m": {"type": "number", "minimum": 0},
                                     "limit_mps": {"type": "number", "exclusiveMinimum": 0}}},
        },
        "grade": {
            "description": "Optional road grade (rise over run) at s_m, interpolated linearly.",
            "type": "array",
            "items": {"type": "object", "required": ["s_m", "grade"],
                      "properties": {"s_m": {"type": "number", "minimum": 0},
                                     "grade": {"type": "number", "minimum": -0.5,
                                               "maximum": 0.5}}},
        },
    },
}

EGO_JSON_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": SCHEMA_EGO,
    "description": "Recorded ego state (>= 1 Hz): pose in the world frame, speed, acceleration.",
    "type": "object",
    "required": ["x", "y", "yaw", "v"],
    "properties": {
        "x": _NUM, "y": _NUM,
        "yaw": {"description": "Heading, rad, counter-clockwise from +x.", "type": "number"},
        "v": {"description": "Speed, m/s.", "type": "number", "minimum": 0},
        "a": {"description": "Optional longitudinal acceleration, m/s^2.", "type": "number"},
    },
}

_OBJECT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["id", "kind", "x", "y", "yaw", "v", "length", "width"],
    "properties": {
        "id": {"type": "string"},
        "kind": {"type": "string", "enum": list(OBSTACLE_KINDS)},
        "x": _NUM, "y": _NUM, "yaw": _NUM,
        "v": {"description": "Speed along yaw, m/s.", "type": "number", "minimum": 0},
        "length": {"type": "number", "exclusiveMinimum": 0},
        "width": {"type": "number", "exclusiveMinimum": 0},
    },
}

OBSTACLES_JSON_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": SCHEMA_OBSTACLES,
    "description": "Full snapshot of the perceived objects; an object missing from a snapshot is gone.",
    "type": "object",
    "required": ["objects"],
    "properties": {"objects": {"type": "array", "items": _OBJECT_SCHEMA}},
}

SIGNALS_JSON_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "title": SCHEMA_SIGNALS,
    "description": "Snapshot of all signal states, logged on every change.",
    "type": "object",
    "required": ["signals"],
    "properties": {"signals": {"type": "array", "items": {
        "type": "object", "required": ["id", "s_m", "state"],
        "properties": {"id": {"type": "string"},
                       "s_m": {"description": "Stop line, arc length along the route, m.",
                               "type": "number", "minimum": 0},
                       "state": {"type": "string", "enum": list(SIGNAL_STATES)},
                       "min_end_s": {"description": "SPaT (SAE J2735 minEndTime), optional: seconds "
                                                    "from this message to the earliest end of the "
                                                    "current state.",
                                     "type": "number", "minimum": 0},
                       "likely_end_s": {"description": "SPaT (SAE J2735 likelyTime), optional: "
                                                       "seconds from this message to the likely end "
                                                       "of the current state (>= min_end_s).",
                                        "type": "number", "minimum": 0}}}}},
}



def spat_fields(out: dict[str, Any], src: Any) -> dict[str, Any]:
    """``out`` plus the optional SPaT timing keys (`SPAT_FIELDS`) that ``src`` holds (not None),
    as floats: a snapshot without them stays as it was (format v1 is backward compatible)."""
    for key in SPAT_FIELDS:
        val = src.get(key)
        if val is not None:
            out[key] = float(val)
    return out


# role -> (topic, schema name, JSON Schema)
TOPICS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "route": (TOPIC_ROUTE, SCHEMA_ROUTE, ROUTE_JSON_SCHEMA),
    "ego": (TOPIC_EGO, SCHEMA_EGO, EGO_JSON_SCHEMA),
    "obstacles": (TOPIC_OBSTACLES, SCHEMA_OBSTACLES, OBSTACLES_JSON_SCHEMA),
    "signals": (TOPIC_SIGNALS, SCHEMA_SIGNALS, SIGNALS_JSON_SCHEMA),
}
SCHEMAS: dict[str, dict[str, Any]] = {name: schema for _, name, schema in TOPICS.values()}
TOPIC_OF_SCHEMA: dict[str, str] = {name: topic for topic, name, _ in TOPICS.values()}


def schema_bytes(schema_name: str) -> bytes:
    """The JSON Schema of a format-v1 schema name, as the bytes stored in the MCAP Schema record."""
    return json.dumps(SCHEMAS[schema_name], indent=None, separators=(",", ":")).encode()


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a log: where (topic and message index within that topic, when they
    apply) and what."""

    topic: str | None
    index: int | None
    message: str

    def __str__(self) -> str:
        where = []
        if self.topic:
            where.append(f"topic {self.topic}" + (f" message {self.index}" if self.index is not None else ""))
        elif self.index is not None:
            where.append(f"message {self.index}")
        return ": ".join(where + [self.message])


# --- a small JSON Schema checker ---------------------------------------------------------------
# Supports what our schemas use: type, required, properties, items, minItems, maxItems, enum,
# minimum, maximum, exclusiveMinimum, exclusiveMaximum. Numbers must be finite (JSON has no NaN,
# but Python's json module reads and writes NaN/Infinity, so they can reach a log).

def _describe(value: Any) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, (dict, list)):
        return type(value).__name__ if isinstance(value, list) else "object"
    text = json.dumps(value) if isinstance(value, (str, int, float, bool)) or value is None else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _type_ok(value: Any, kind: str) -> bool:
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "integer":
        if isinstance(value, bool):
            return False
        return isinstance(value, int) or (isinstance(value, float) and value.is_integer())
    if kind == "string":
        return isinstance(value, str)
    if kind == "object":
        return isinstance(value, dict)
    if kind == "array":
        return isinstance(value, list)
    if kind == "boolean":
        return isinstance(value, bool)
    if kind == "null":
        return value is None
    return True


def schema_errors(schema: dict[str, Any], value: Any, path: str = "", limit: int = 10) -> list[str]:
    """Every way ``value`` fails ``schema`` (up to ``limit``), as ``"path: problem"`` strings.

    An empty list means the value is valid.
    """
    errors: list[str] = []
    _check(schema, value, path, errors, limit)
    return errors


def _check(schema: dict[str, Any], value: Any, path: str, errors: list[str], limit: int) -> None:
    if len(errors) >= limit:
        return
    where = path or "message"
    kind = schema.get("type")
    if kind is not None:
        kinds = kind if isinstance(kind, list) else [kind]
        if not any(_type_ok(value, k) for k in kinds):
            errors.append(f"{where}: expected {' or '.join(kinds)}, got {_describe(value)}")
            return
    if isinstance(value, float) and not math.isfinite(value):
        errors.append(f"{where}: {value} is not a finite number")
        return
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{where}: {_describe(value)} is not one of {', '.join(map(str, schema['enum']))}")
        return
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if "minimum" in schema and value < schema["minimum"]:
            errors.append(f"{where}: {value} is below the minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            errors.append(f"{where}: {value} is above the maximum {schema['maximum']}")
        if "exclusiveMinimum" in schema and value <= schema["exclusiveMinimum"]:
            errors.append(f"{where}: {value} must be greater than {schema['exclusiveMinimum']}")
        if "exclusiveMaximum" in schema and value >= schema["exclusiveMaximum"]:
            errors.append(f"{where}: {value} must be less than {schema['exclusiveMaximum']}")
    elif isinstance(value, dict):
        for key in schema.get("required", ()):
            if key not in value:
                errors.append(f"{where}: missing required key '{key}'")
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                _check(sub, value[key], f"{path}.{key}" if path else key, errors, limit)
    elif isinstance(value, list):
        if "minItems" in schema and len(value) < schema["minItems"]:
            errors.append(f"{where}: needs at least {schema['minItems']} items, has {len(value)}")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            errors.append(f"{where}: allows at most {schema['maxItems']} items, has {len(value)}")
        items = schema.get("items")
        if items is not None:
            for i, item in enumerate(value):
                if len(errors) >= limit:
                    return
                _check(items, item, f"{path}[{i}]", errors, limit)


# --- consistency checks shared by the reader and the validator -----------------------------------

def route_problems(route: dict[str, Any]) -> list[str]:
    """Consistency problems of a schema-valid /route record (empty list when consistent)."""
    problems: list[str] = []
    pts = route["centerline"]
    length = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts, pts[1:]))
    if not length > 0:
        problems.append("route centerline has zero length")
    for a, b in zip(pts, pts[1:]):
        if a[0] == b[0] and a[1] == b[1]:
            problems.append("route centerline repeats a point (consecutive points must differ)")
            break
    s_lim = [e["s_m"] for e in route["speed_limits"]]
    if any(b <= a for a, b in zip(s_lim, s_lim[1:])):
        problems.append("speed_limits are not sorted by strictly increasing s_m")
    if s_lim and s_lim[0] > 0:
        problems.append(f"speed_limits start at s_m={s_lim[0]:g}; the first entry must be at s_m=0")
    if s_lim and length > 0 and max(s_lim) > length:
        problems.append(f"a speed limit starts at s_m={max(s_lim):g}, beyond the route end ({length:.1f} m)")
    s_grade = [e["s_m"] for e in route.get("grade") or []]
    if any(b <= a for a, b in zip(s_grade, s_grade[1:])):
        problems.append("grade entries are not sorted by strictly increasing s_m")
    return problems


def route_length(route: dict[str, Any]) -> float:
    """Arc length (m) of a /route record's centerline."""
    pts = route["centerline"]
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts, pts[1:])))


def metadata_problems(record: dict[str, str] | None) -> list[str]:
    """Problems of the "ehmpp" metadata record (``None`` when the log has none)."""
    if record is None:
        return [f"missing metadata record '{METADATA_NAME}' (format={FORMAT_NAME}, version={FORMAT_VERSION})"]
    problems = []
    if record.get("format") != FORMAT_NAME:
        problems.append(f"metadata '{METADATA_NAME}': format is {record.get('format')!r}, expected {FORMAT_NAME!r}")
    if record.get("version") != FORMAT_VERSION:
        problems.append(unknown_version_message(record.get("version")))
    return problems


def unknown_version_message(version: str | None) -> str:
    """The one wording of the unknown-version error."""
    return (f"unknown drive-log format version {version!r} in metadata '{METADATA_NAME}' "
            f"(this ehmpp reads version {FORMAT_VERSION})")
