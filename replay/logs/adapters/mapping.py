"""Topic mapping and inference settings for third-party logs: a TOML file and/or CLI flags.

The reader (``replay.logs.reader.read_drive``) takes ``mapping`` (role -> topic for the roles route,
ego, obstacles, signals). Everything else the adapters need (supplementary twist/accel/IMU
topics, a given speed limit, stop inference on or off, lane width) travels in
:class:`AdapterSettings`, made current with :func:`use_settings` around the read, so the reader
needs no new parameters. :func:`read_setup` builds both from the options; :func:`read_with`
reads a log with them.

Mapping file (every table and key optional)::

    [topics]
    ego = "/localization/kinematic_state"
    obstacles = "/perception/object_recognition/objects"
    imu = "/sensing/imu/imu_data"          # supplementary: acceleration
    twist = "/vehicle/twist"               # supplementary: speed
    accel = "/localization/acceleration"   # supplementary: acceleration

    [route]
    speed_limit_kmh = 50                   # or speed_limit_mps; else inferred from the speeds
    lane_width_m = 3.5

    [infer]
    stops = true                           # false = do not infer stops (--no-infer-stops)

Flags given on the command line win over the file.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from planner.errors import UserError
from planner.toml_file import read_toml
from replay.logs.decoders import ROLES

SUPPLEMENT_ROLES = ("twist", "accel", "imu")


@dataclass(frozen=True)
class AdapterSettings:
    """What the adapters' post-processing may use besides the log itself."""

    speed_limit_mps: float | None = None  # None: infer from the logged speeds
    infer_stops: bool = True
    lane_width_m: float | None = None  # None: 3.5 m
    supplements: dict[str, str] = field(default_factory=dict)  # twist/accel/imu -> topic
    source: str | None = None  # mapping file, for messages


@dataclass(frozen=True)
class ReadSetup:
    """The reader's ``mapping`` plus the adapters' settings."""

    mapping: dict[str, str] | None
    settings: AdapterSettings


_CURRENT: contextvars.ContextVar[AdapterSettings] = contextvars.ContextVar(
    "ehmpp_adapter_settings", default=AdapterSettings())


def current_settings() -> AdapterSettings:
    """The settings in force (defaults outside :func:`use_settings`)."""
    return _CURRENT.get()


@contextlib.contextmanager
def use_settings(settings: AdapterSettings) -> Iterator[AdapterSettings]:
    """Make ``settings`` current for reads inside the ``with`` block."""
    token = _CURRENT.set(settings)
    try:
        yield settings
    finally:
        _CURRENT.reset(token)


def _positive(source: Any, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        raise UserError(source, f"{name} must be a positive number, got {value!r}")
    return float(value)


def load_mapping_file(path: str | Path) -> tuple[dict[str, str], dict[str, Any]]:
    """Parse a mapping file: (role/supplement -> topic, settings keys). UserError on bad input."""
    p = Path(path)
    data = read_toml(p, "topic mapping file")
    unknown = set(data) - {"topics", "route", "infer"}
    if unknown:
        raise UserError(p, f"unknown table(s) {', '.join(sorted(unknown))}; expected [topics], "
                           f"[route], [infer]")
    topics: dict[str, str] = {}
    table = data.get("topics", {})
    if not isinstance(table, dict):
        raise UserError(p, "[topics] must be a table of role = \"topic\"")
    for role, topic in table.items():
        if role not in ROLES + SUPPLEMENT_ROLES:
            raise UserError(p, f"unknown role {role!r} in [topics]; roles: "
                               f"{', '.join(ROLES + SUPPLEMENT_ROLES)}")
        if not isinstance(topic, str) or not topic:
            raise UserError(p, f"[topics] {role} must be a topic name string")
        topics[role] = topic
    settings: dict[str, Any] = {}
    route = data.get("route", {})
    infer = data.get("infer", {})
    if not isinstance(route, dict) or not isinstance(infer, dict):
        raise UserError(p, "[route] and [infer] must be tables")
    for key in route:
        if key not in ("speed_limit_kmh", "speed_limit_mps", "lane_width_m"):
            raise UserError(p, f"unknown key {key!r} in [route]; keys: speed_limit_kmh, "
                               f"speed_limit_mps, lane_width_m")
    if "speed_limit_kmh" in route and "speed_limit_mps" in route:
        raise UserError(p, "[route] gives both speed_limit_kmh and speed_limit_mps; give one")
    if "speed_limit_kmh" in route:
        settings["speed_limit_mps"] = _positive(p, "[route] speed_limit_kmh", route["speed_limit_kmh"]) / 3.6
    if "speed_limit_mps" in route:
        settings["speed_limit_mps"] = _positive(p, "[route] speed_limit_mps", route["speed_limit_mps"])
    if "lane_width_m" in route:
        settings["lane_width_m"] = _positive(p, "[route] lane_width_m", route["lane_width_m"])
    for key, value in infer.items():
        if key != "stops":
            raise UserError(p, f"unknown key {key!r} in [infer]; keys: stops")
        if not isinstance(value, bool):
            raise UserError(p, f"[infer] stops must be true or false, got {value!r}")
        settings["infer_stops"] = value
    return topics, settings


def read_setup(mapping_file: str | Path | None = None, *, ego_topic: str | None = None,
               obstacles_topic: str | None = None, route_topic: str | None = None,
               signals_topic: str | None = None, speed_limit_kmh: float | None = None,
               infer_stops: bool | None = None, lane_width_m: float | None = None) -> ReadSetup:
    """The reader mapping and adapter settings from a mapping file and CLI flags (flags win).

    ``infer_stops``: ``None`` keeps the file's (default on); ``False`` is ``--no-infer-stops``.
    """
    topics: dict[str, str] = {}
    values: dict[str, Any] = {}
    source = None
    if mapping_file is not None:
        topics, values = load_mapping_file(mapping_file)
        source = str(mapping_file)
    for role, flag in (("ego", ego_topic), ("obstacles", obstacles_topic), ("route", route_topic),
                       ("signals", signals_topic)):
        if flag:
            topics[role] = flag
    if speed_limit_kmh is not None:
        values["speed_limit_mps"] = _positive("--speed-limit", "--speed-limit (km/h)", speed_limit_kmh) / 3.6
    if lane_width_m is not None:
        values["lane_width_m"] = _positive("--lane-width", "--lane-width (m)", lane_width_m)
    if infer_stops is not None:
        values["infer_stops"] = bool(infer_stops) and values.get("infer_stops", True)
    mapping = {r: t for r, t in topics.items() if r in ROLES} or None
    supplements = {r: t for r, t in topics.items() if r in SUPPLEMENT_ROLES}
    return ReadSetup(mapping=mapping, settings=AdapterSettings(supplements=supplements,
                                                               source=source, **values))


def read_with(path: str | Path, setup: ReadSetup, *, details: bool = False, **read_kwargs: Any):
    """``replay.logs.reader.read_drive`` (or ``read_drive_details`` with ``details=True``) with the
    setup's mapping and settings in force. ``read_kwargs``: start_s, end_s, topics, recover."""
    from replay.logs import reader

    fn = reader.read_drive_details if details else reader.read_drive
    with use_settings(setup.settings):
        return fn(path, mapping=setup.mapping, **read_kwargs)


def validate_with(path: str | Path, setup: ReadSetup) -> list:
    """``replay.logs.validate.validate_log`` with the setup's mapping and settings in force."""
    from replay.logs.validate import validate_log

    with use_settings(setup.settings):
        return validate_log(path, mapping=setup.mapping)
