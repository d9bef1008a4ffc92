"""Shared test fixtures (keep small and additive)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

ROOT = Path(__file__).resolve().parents[1]
T0_NS = 1_704_067_200_000_000_000  # 2024-01-01T00:00:00Z

V1_TOPICS = {"/route": "ehmpp.Route", "/ego/state": "ehmpp.EgoState",
             "/obstacles": "ehmpp.Obstacles", "/signals": "ehmpp.Signals"}
V1_METADATA = {"format": "ehmpp.drive_log", "version": "1"}


def same_bits(a: Any, b: Any) -> bool:
    """Bitwise equality of results (arrays, or tuples / lists / dicts of them): shapes and dtypes
    equal, floats bit for bit (NaN == NaN, -0.0 != 0.0)."""
    if isinstance(a, (tuple, list)):
        return isinstance(b, (tuple, list)) and len(a) == len(b) and all(same_bits(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same_bits(a[k], b[k]) for k in a)
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind == "f":
        return bool(np.all((a.view(np.int64) == b.view(np.int64)) | (np.isnan(a) & np.isnan(b))))
    return bool(np.array_equal(a, b))


def good_route(length: float = 500.0) -> dict[str, Any]:
    """A straight /route message along +x."""
    return {"centerline": [[0.0, 0.0], [length, 0.0]], "lane_width_m": 3.5, "lanes_left": 0,
            "lanes_right": 0, "speed_limits": [{"s_m": 0.0, "limit_mps": 13.9}]}


def good_messages(n: int = 20, v: float = 5.0) -> list[tuple[str, int, Any]]:
    """(topic, log_time_ns, payload) of a small valid drive at 10 Hz along +x."""
    msgs: list[tuple[str, int, Any]] = [("/route", T0_NS, good_route())]
    msgs.append(("/signals", T0_NS, {"signals": [{"id": "s1", "s_m": 400.0, "state": "green"}]}))
    for i in range(n):
        t = T0_NS + i * 100_000_000
        msgs.append(("/ego/state", t, {"x": v * 0.1 * i, "y": 0.0, "yaw": 0.0, "v": v, "a": 0.0}))
        msgs.append(("/obstacles", t, {"objects": [{"id": "o1", "kind": "vehicle", "x": 50.0 + 0.5 * i,
                                                    "y": 0.0, "yaw": 0.0, "v": 5.0, "length": 4.5,
                                                    "width": 1.8}]}))
    return msgs


def write_raw_log(path: Path, messages: list[tuple[str, int, Any]], *,
                  metadata: dict[str, str] | None = V1_METADATA,
                  topics: dict[str, str] | None = None,
                  compression: CompressionType = CompressionType.ZSTD,
                  chunk_size: int = 1024 * 1024) -> Path:
    """Write messages with the plain mcap Writer: payload dicts are JSON-encoded with Python's
    json (so NaN/Infinity get through), bytes are written as they are. Use it to make bad logs."""
    topics = dict(V1_TOPICS if topics is None else topics)
    for topic, _, _ in messages:
        topics.setdefault(topic, "test.Unknown")
    with path.open("wb") as f:
        w = Writer(f, compression=compression, chunk_size=chunk_size)
        w.start(profile="", library="tests")
        if metadata is not None:
            w.add_metadata("ehmpp", metadata)
        ch = {}
        for topic, schema in topics.items():
            sid = w.register_schema(name=schema, encoding="jsonschema", data=b'{"type": "object"}')
            ch[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        for topic, t, payload in messages:
            data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
            w.add_message(ch[topic], log_time=t, publish_time=t, data=data)
        w.finish()
    return path


@pytest.fixture
def raw_log(tmp_path: Path) -> Callable[..., Path]:
    """``raw_log(messages=None, name="log.mcap", **kw)``: write a log (default: a small valid one)."""
    def make(messages: list[tuple[str, int, Any]] | None = None, name: str = "log.mcap", **kw: Any) -> Path:
        return write_raw_log(tmp_path / name, good_messages() if messages is None else messages, **kw)
    return make
