"""Foxglove schemas (protobuf, as the Foxglove SDK writes them; decoded by mcap-protobuf-support
from the FileDescriptorSet stored in the file, so no Foxglove package is needed at runtime).

Ego: ``foxglove.Odometry`` (pose + linear_velocity in the body frame) and ``foxglove.PoseInFrame``
(pose only: speed derived from poses). Obstacles: ``foxglove.SceneUpdate`` cube entities.
JSON-encoded Foxglove channels decode to dicts and go through the same functions.

Time: every record is stamped with the MCAP log_time (as format v1 is), not ``timestamp``.
"""

from __future__ import annotations

import math
from typing import Any

from replay.logs.adapters.common import NAN, field, kind_from_text, size_or_default, xy, yaw_of
from replay.logs.decoders import SchemaAdapter

ODOMETRY = "foxglove.Odometry"
POSE_IN_FRAME = "foxglove.PoseInFrame"
SCENE_UPDATE = "foxglove.SceneUpdate"

_KIND_KEYS = ("kind", "class", "category", "label", "type")


def _pose_record(pose: Any) -> tuple[float, float, float]:
    x, y = xy(field(pose, "position"))
    return x, y, yaw_of(field(pose, "orientation"))


def _has(msg: Any, name: str) -> bool:
    """Whether a (protobuf or dict) message has sub-message ``name`` set."""
    if isinstance(msg, dict):
        return msg.get(name) is not None
    try:
        return bool(msg.HasField(name))
    except (AttributeError, ValueError):
        return getattr(msg, name, None) is not None


def decode_odometry(msg: Any, log_time_ns: int) -> dict[str, float]:
    """foxglove.Odometry -> ego record (v from linear_velocity when set, a unknown)."""
    x, y, yaw = _pose_record(field(msg, "pose"))
    if _has(msg, "linear_velocity"):
        vx, vy = xy(field(msg, "linear_velocity"))
        v = math.hypot(vx, vy)
    else:
        v = NAN
    return {"x": x, "y": y, "yaw": yaw, "v": v, "a": NAN}


def decode_pose_in_frame(msg: Any, log_time_ns: int) -> dict[str, float]:
    """foxglove.PoseInFrame -> ego record (no speed)."""
    x, y, yaw = _pose_record(field(msg, "pose"))
    return {"x": x, "y": y, "yaw": yaw, "v": NAN, "a": NAN}


def _entity_kind(entity: Any) -> str:
    meta = field(entity, "metadata", default=[]) or []
    for kv in meta:
        if str(field(kv, "key", default="")).lower() in _KIND_KEYS:
            return kind_from_text(str(field(kv, "value", default="")))
    return kind_from_text(str(field(entity, "id", default="")))


def decode_scene_update(msg: Any, log_time_ns: int) -> list[dict[str, Any]]:
    """foxglove.SceneUpdate -> snapshot of its entities' cubes (speed unknown).

    Each message is taken as a full snapshot of the scene (deletions and lifetimes are not
    tracked across messages). An entity with one cube is one object (id = entity id); with
    several, each cube is one (id = ``entity#k``). Kind from a metadata key kind/class/category/
    label/type, else from the entity id, else vehicle. Cube size x = length, y = width.
    """
    out = []
    for i, entity in enumerate(field(msg, "entities", default=[]) or []):
        cubes = list(field(entity, "cubes", default=[]) or [])
        eid = str(field(entity, "id", default="")) or f"entity_{i}"
        kind = _entity_kind(entity)
        for k, cube in enumerate(cubes):
            x, y, yaw = _pose_record(field(cube, "pose"))
            sx, sy = xy(field(cube, "size"))
            length, width = size_or_default(sx, sy)
            out.append({"id": eid if len(cubes) == 1 else f"{eid}#{k}", "kind": kind, "x": x,
                        "y": y, "yaw": yaw, "v": NAN, "length": length, "width": width})
    return out


ADAPTERS = (
    SchemaAdapter(ODOMETRY, "ego", decode_odometry, priority=20),
    SchemaAdapter(POSE_IN_FRAME, "ego", decode_pose_in_frame, priority=10),
    SchemaAdapter(SCENE_UPDATE, "obstacles", decode_scene_update, priority=10),
)
