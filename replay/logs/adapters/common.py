"""Small helpers shared by the ROS 2 and Foxglove adapters (field access, kinds, sizes)."""

from __future__ import annotations

import math
import re
from typing import Any

from replay.logs.adapters.kinematics import yaw_from_quaternion

NAN = float("nan")
# Default footprint when a source gives no (or a degenerate) size: a mid-size car.
DEFAULT_LENGTH_M = 4.5
DEFAULT_WIDTH_M = 1.8
MIN_SIZE_M = 0.1


def field(obj: Any, *names: str, default: Any = None) -> Any:
    """First present attribute (or key) of ``names`` on ``obj`` (decoded ROS 2 / protobuf / dict)."""
    for name in names:
        if isinstance(obj, dict):
            if name in obj:
                return obj[name]
        elif hasattr(obj, name):
            return getattr(obj, name)
    return default


def yaw_of(q: Any) -> float:
    """Yaw of a quaternion message (x, y, z, w); an unset (all-zero) quaternion is identity."""
    x, y, z, w = (float(field(q, k, default=0.0) or 0.0) for k in ("x", "y", "z", "w"))
    if x == y == z == w == 0.0:
        return 0.0
    return float(yaw_from_quaternion(x, y, z, w))


def xy(p: Any) -> tuple[float, float]:
    """x, y of a point/vector message."""
    return float(field(p, "x", default=0.0)), float(field(p, "y", default=0.0))


def size_or_default(length: float, width: float) -> tuple[float, float]:
    """Length and width, with degenerate (zero, negative, NaN) values replaced by defaults."""
    ok = lambda v: math.isfinite(v) and v >= MIN_SIZE_M  # noqa: E731
    return (length if ok(length) else DEFAULT_LENGTH_M, width if ok(width) else DEFAULT_WIDTH_M)


_KIND_WORDS = (
    ("pedestrian", ("pedestrian", "person", "ped", "walker", "human")),
    ("cyclist", ("cyclist", "bicycle", "bike", "motorcycle", "motorbike", "rider")),
    ("static", ("static", "cone", "barrier", "parked")),
    ("vehicle", ("vehicle", "car", "truck", "bus", "van", "trailer")),
)


def kind_from_text(text: str | None, default: str = "vehicle") -> str:
    """Obstacle kind (vehicle/pedestrian/cyclist/static) from a free-text label or namespace."""
    if not text:
        return default
    tokens = {tok.rstrip("s") if len(tok) > 3 else tok
              for tok in re.split(r"[^a-z0-9]+", text.lower()) if tok}
    for kind, words in _KIND_WORDS:
        if tokens & set(words):
            return kind
    return default
