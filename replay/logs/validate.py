"""`validate_log(path)`: every problem of a drive log, not just the first one.

It runs the reader's pass in collecting mode (schema, finite numbers, timestamps, damaged
chunks, route consistency, signals within the route) and adds the checks that only matter for
a format-v1 file (metadata record, one /route at the start, ego >= 1 Hz, encodings, topics).
A file that cannot be opened as MCAP at all (missing, empty, not MCAP) raises UserError.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.logs import format as lf
from replay.logs.decoders import ReadOptions, is_third_party
from replay.logs.format import Problem
from replay.logs.reader import ProblemSink, missing_message, scan_log

__all__ = ["Problem", "validate_log"]


def validate_log(path: str | Path, *, mapping: dict[str, str] | None = None) -> list[Problem]:
    """All problems of the log at ``path`` (empty list = valid). Raises UserError if unreadable."""
    path = Path(path)
    sink = ProblemSink(path, strict=False)
    scan = scan_log(path, sink, ReadOptions(mapping=mapping), validating=True)
    parts, raw, sel = scan.parts, scan.raw, scan.selection
    report = sink.report

    # A ROS 2 / Foxglove log (ego from a third-party schema) has no "ehmpp" metadata record
    # and no /route: the adapters infer the route (parts.route), so only check what applies.
    third_party = is_third_party(parts)
    ours = [m for m in raw.metadata if m.name == lf.METADATA_NAME]
    if ours or not third_party:
        for problem in lf.metadata_problems(dict(ours[0].metadata) if ours else None):
            report(problem)
    if len(ours) > 1:
        report(f"{len(ours)} metadata records named '{lf.METADATA_NAME}'; expected one")

    for role in ("route", "ego"):
        if role not in sel and not (role == "route" and third_party and parts.route is not None):
            report(missing_message(role, parts.schemas))

    # Channels of our schemas: right topic, right encodings.
    for ch in raw.channels.values():
        schema = raw.schemas.get(ch.schema_id)
        name = schema.name if schema is not None else ""
        if name not in lf.SCHEMAS:
            continue
        if ch.topic != lf.TOPIC_OF_SCHEMA[name]:
            report(f"schema {name} belongs on topic {lf.TOPIC_OF_SCHEMA[name]}", ch.topic)
        if ch.message_encoding != lf.MESSAGE_ENCODING:
            report(f"message_encoding is {ch.message_encoding!r}, expected {lf.MESSAGE_ENCODING!r}", ch.topic)
        if schema is not None and schema.encoding != lf.SCHEMA_ENCODING:
            report(f"schema encoding is {schema.encoding!r}, expected {lf.SCHEMA_ENCODING!r}", ch.topic)

    route_topic = sel.get("route")
    if route_topic is not None:
        msgs = raw.messages.get(route_topic, [])
        if len(msgs) != 1:
            report(f"expected exactly one route message, found {len(msgs)}", route_topic)
        if msgs and scan.start_ns is not None and msgs[0][0] > scan.start_ns:
            report(f"the route must be logged at the log start; it is at "
                   f"t={(msgs[0][0] - scan.start_ns) / 1e9:.3f} s", route_topic, 0)

    ego_topic = sel.get("ego")
    if ego_topic is not None and parts.ego.height >= 2:
        t = parts.ego["t"].to_numpy()
        gaps = np.diff(t)
        worst = int(np.argmax(gaps))
        if gaps[worst] > lf.MAX_EGO_GAP_S:
            n = int(np.count_nonzero(gaps > lf.MAX_EGO_GAP_S))
            report(f"ego state must be logged at >= 1 Hz: {n} gap(s) longer than 1 s, the longest "
                   f"{gaps[worst]:.2f} s after t={t[worst]:.2f} s", ego_topic, worst + 1)
    return sink.problems
