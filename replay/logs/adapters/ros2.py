"""ROS 2 schemas (ros2msg definitions stored in the file, CDR data decoded by mcap-ros2-support).

Ego pose sources (role ``ego``, ranked by ``priority`` when a log has several):
``nav_msgs/msg/Odometry`` (pose + twist in the child frame), ``geometry_msgs/msg/PoseWithCovarianceStamped``
and ``geometry_msgs/msg/PoseStamped`` (pose only: speed derived from poses).

Supplementary ego signals (not a role of their own; read by :func:`read_supplements` only for
what the pose source lacks): ``geometry_msgs/msg/TwistStamped`` /
``TwistWithCovarianceStamped`` (speed), ``geometry_msgs/msg/AccelWithCovarianceStamped`` /
``AccelStamped`` (acceleration, gravity-free by convention) and ``sensor_msgs/msg/Imu``
(specific force: gravity removed with the IMU orientation, see ``kinematics``).

Obstacles: ``autoware_perception_msgs/msg/PredictedObjects`` and ``TrackedObjects`` (id, class,
pose, twist, shape) and ``visualization_msgs/msg/MarkerArray`` (CUBE markers; no velocity).

Time: every record is stamped with the MCAP log_time (as format v1 is), not header.stamp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from replay.logs.adapters.common import NAN, field, kind_from_text, size_or_default, xy, yaw_of
from replay.logs.adapters.kinematics import (ACCEL_HALF_WINDOW_S, imu_bias_from_speed,
                                        longitudinal_accel_from_imu)
from replay.logs.decoders import SchemaAdapter

ODOMETRY = "nav_msgs/msg/Odometry"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TWIST_COV_STAMPED = "geometry_msgs/msg/TwistWithCovarianceStamped"
ACCEL_COV_STAMPED = "geometry_msgs/msg/AccelWithCovarianceStamped"
ACCEL_STAMPED = "geometry_msgs/msg/AccelStamped"
IMU = "sensor_msgs/msg/Imu"
PREDICTED_OBJECTS = "autoware_perception_msgs/msg/PredictedObjects"
TRACKED_OBJECTS = "autoware_perception_msgs/msg/TrackedObjects"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"

# Autoware ObjectClassification labels -> our kinds.
_AUTOWARE_KIND = {0: "vehicle", 1: "vehicle", 2: "vehicle", 3: "vehicle", 4: "vehicle",
                  5: "cyclist", 6: "cyclist", 7: "pedestrian", 8: "pedestrian"}
_MARKER_CUBE = 1
_MARKER_ADD = 0


# --- ego ----------------------------------------------------------------------------------------

def _twist_speed(twist_cov: Any) -> float:
    """Speed from a TwistWithCovariance; NaN when the covariance marks it unknown (cov[0] = -1)."""
    cov = field(twist_cov, "covariance", default=None)
    if cov is not None and len(cov) and float(cov[0]) == -1.0:
        return NAN
    lin = field(field(twist_cov, "twist"), "linear")
    vx, vy = xy(lin)
    return math.hypot(vx, vy)  # |v|: robust to publishers that put the twist in the parent frame


def decode_odometry(msg: Any, log_time_ns: int) -> dict[str, float]:
    """nav_msgs/Odometry -> ego record (v from the twist, a unknown)."""
    pose = msg.pose.pose
    x, y = xy(pose.position)
    return {"x": x, "y": y, "yaw": yaw_of(pose.orientation), "v": _twist_speed(msg.twist),
            "a": NAN}


def decode_pose_cov_stamped(msg: Any, log_time_ns: int) -> dict[str, float]:
    """geometry_msgs/PoseWithCovarianceStamped -> ego record (no speed)."""
    pose = msg.pose.pose
    x, y = xy(pose.position)
    return {"x": x, "y": y, "yaw": yaw_of(pose.orientation), "v": NAN, "a": NAN}


def decode_pose_stamped(msg: Any, log_time_ns: int) -> dict[str, float]:
    """geometry_msgs/PoseStamped -> ego record (no speed)."""
    x, y = xy(msg.pose.position)
    return {"x": x, "y": y, "yaw": yaw_of(msg.pose.orientation), "v": NAN, "a": NAN}


# --- obstacles ----------------------------------------------------------------------------------

def _uuid_hex(uuid: Any) -> str:
    data = field(uuid, "uuid", default=uuid)
    if isinstance(data, (bytes, bytearray)):
        return bytes(data).hex()
    return bytes(int(b) & 0xFF for b in data).hex()


def _autoware_kind(classification: Any) -> str:
    items = classification if isinstance(classification, (list, tuple)) else [classification]
    items = [c for c in items if c is not None]
    if not items:
        return "vehicle"
    best = max(items, key=lambda c: float(field(c, "probability", default=0.0) or 0.0))
    return _AUTOWARE_KIND.get(int(field(best, "label", default=0)), "static")


def _shape_size(shape: Any) -> tuple[float, float]:
    dims = field(shape, "dimensions")
    length, width = xy(dims) if dims is not None else (NAN, NAN)
    if int(field(shape, "type", default=0)) == 2:  # POLYGON: bounding box of the footprint
        pts = field(field(shape, "footprint"), "points", default=[]) or []
        if len(pts) >= 3:
            px = [float(p.x) for p in pts]
            py = [float(p.y) for p in pts]
            length, width = max(px) - min(px), max(py) - min(py)
    return size_or_default(length, width)


def _autoware_objects(msg: Any, pose_field: str, twist_field: str) -> list[dict[str, Any]]:
    out = []
    for k, obj in enumerate(msg.objects):
        kin = obj.kinematics
        pose = field(kin, pose_field).pose
        x, y = xy(pose.position)
        twist = field(kin, twist_field)
        vx, vy = xy(twist.twist.linear)
        uuid = field(obj, "object_id", "id")
        oid = _uuid_hex(uuid) if uuid is not None else f"object_{k}"
        length, width = _shape_size(obj.shape)
        out.append({"id": oid, "kind": _autoware_kind(field(obj, "classification")),
                    "x": x, "y": y, "yaw": yaw_of(pose.orientation),
                    "v": math.hypot(vx, vy), "length": length, "width": width})
    return out


def decode_predicted_objects(msg: Any, log_time_ns: int) -> list[dict[str, Any]]:
    """autoware_perception_msgs/PredictedObjects -> obstacle snapshot (twist in the object frame)."""
    return _autoware_objects(msg, "initial_pose_with_covariance", "initial_twist_with_covariance")


def decode_tracked_objects(msg: Any, log_time_ns: int) -> list[dict[str, Any]]:
    """autoware_perception_msgs/TrackedObjects -> obstacle snapshot."""
    return _autoware_objects(msg, "pose_with_covariance", "twist_with_covariance")


def decode_marker_array(msg: Any, log_time_ns: int) -> list[dict[str, Any]]:
    """visualization_msgs/MarkerArray -> snapshot of its added CUBE markers (speed unknown).

    Each message is taken as a full snapshot (how perception visualisers publish: DELETEALL
    plus the current objects); other marker types are ignored. Id = ``ns/id``, kind from ``ns``.
    """
    out = []
    for m in msg.markers:
        if int(m.type) != _MARKER_CUBE or int(m.action) != _MARKER_ADD:
            continue
        x, y = xy(m.pose.position)
        length, width = size_or_default(float(m.scale.x), float(m.scale.y))
        out.append({"id": f"{m.ns}/{int(m.id)}", "kind": kind_from_text(m.ns), "x": x, "y": y,
                    "yaw": yaw_of(m.pose.orientation), "v": NAN, "length": length, "width": width})
    return out


ADAPTERS = (
    SchemaAdapter(ODOMETRY, "ego", decode_odometry, priority=20),
    SchemaAdapter(POSE_COV_STAMPED, "ego", decode_pose_cov_stamped, priority=10),
    SchemaAdapter(POSE_STAMPED, "ego", decode_pose_stamped, priority=5),
    SchemaAdapter(PREDICTED_OBJECTS, "obstacles", decode_predicted_objects, priority=20),
    SchemaAdapter(TRACKED_OBJECTS, "obstacles", decode_tracked_objects, priority=15),
    SchemaAdapter(MARKER_ARRAY, "obstacles", decode_marker_array, priority=5),
)


# --- supplementary speed / acceleration topics --------------------------------------------------

SPEED_SCHEMAS = (TWIST_STAMPED, TWIST_COV_STAMPED)
ACCEL_SCHEMAS = (ACCEL_COV_STAMPED, ACCEL_STAMPED)
IMU_SCHEMAS = (IMU,)
SUPPLEMENT_KINDS = {"twist": SPEED_SCHEMAS, "accel": ACCEL_SCHEMAS, "imu": IMU_SCHEMAS}


@dataclass
class Series:
    """A time series read from one supplementary topic (t in s from the log start)."""

    topic: str
    t: np.ndarray
    value: np.ndarray
    note: str = ""


def _twist_value(schema: str, msg: Any) -> float:
    tw = msg.twist.twist if schema == TWIST_COV_STAMPED else msg.twist
    return math.hypot(*xy(tw.linear))


def _accel_value(schema: str, msg: Any) -> float:
    acc = msg.accel.accel if schema == ACCEL_COV_STAMPED else msg.accel
    return float(acc.linear.x)


def pick_supplement(kind: str, schemas: dict[str, str], chosen: str | None) -> tuple[str | None, str | None]:
    """(topic, note): the topic of ``kind`` (twist/accel/imu) to use, or None with a reason.

    A topic chosen in the mapping wins; otherwise a unique candidate is used; several candidates
    are not guessed between (the note says so and lists them).
    """
    wanted = SUPPLEMENT_KINDS[kind]
    if chosen:
        return (chosen, None) if chosen in schemas else (None, f"{kind} topic {chosen} is not in the log")
    cands = sorted(t for t, s in schemas.items() if s in wanted)
    if len(cands) == 1:
        return cands[0], None
    if len(cands) > 1:
        return None, (f"several {kind} topics ({', '.join(cands)}) and none chosen "
                      f"([topics] {kind} = \"...\" in the mapping file)")
    return None, None


def read_supplements(path: Path, start_ns: int, topics: dict[str, str],
                     schemas: dict[str, str]) -> dict[str, Series]:
    """Read the chosen supplementary topics (kind -> topic) into series keyed by kind.

    IMU series hold the gravity-free longitudinal acceleration when the IMU gives an orientation
    (covariance[0] != -1 and a non-zero quaternion); otherwise the raw x specific force with
    ``note = "raw"`` (the caller removes the offset against the speed derivative).
    """
    from mcap.reader import make_reader

    from replay.logs.decoders import decoder_factories

    if not topics:
        return {}
    by_topic = {topic: kind for kind, topic in topics.items()}
    cols: dict[str, dict[str, list]] = {k: {"t": [], "v": [], "ax": [], "ay": [], "az": [],
                                            "q": []} for k in topics}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=decoder_factories())
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=list(by_topic), log_time_order=False):
            kind = by_topic[channel.topic]
            c = cols[kind]
            c["t"].append((message.log_time - start_ns) / 1e9)
            schema = schemas[channel.topic]
            if kind == "twist":
                c["v"].append(_twist_value(schema, decoded))
            elif kind == "accel":
                c["v"].append(_accel_value(schema, decoded))
            else:
                la = decoded.linear_acceleration
                c["ax"].append(float(la.x))
                c["ay"].append(float(la.y))
                c["az"].append(float(la.z))
                o = decoded.orientation
                cov = list(decoded.orientation_covariance)
                known = not (cov and float(cov[0]) == -1.0) and any(
                    float(getattr(o, k)) != 0.0 for k in ("x", "y", "z", "w"))
                c["q"].append((float(o.x), float(o.y), float(o.z), float(o.w)) if known else None)
    out: dict[str, Series] = {}
    for kind, c in cols.items():
        if not c["t"]:
            continue
        t = np.asarray(c["t"])
        order = np.argsort(t, kind="stable")
        t = t[order]
        if kind == "imu":
            have_q = all(q is not None for q in c["q"])
            ax, ay, az = (np.asarray(c[k])[order] for k in ("ax", "ay", "az"))
            if have_q:
                q = np.asarray(c["q"], dtype=float)[order]
                a = longitudinal_accel_from_imu(ax, ay, az, (q[:, 0], q[:, 1], q[:, 2], q[:, 3]))
                note = "gravity removed with the IMU orientation"
            else:
                a = ax
                note = "raw"
            out[kind] = Series(topics[kind], t, _moving_average(t, a, ACCEL_HALF_WINDOW_S), note)
        else:
            out[kind] = Series(topics[kind], t, np.asarray(c["v"], dtype=float)[order])
    return out


def _moving_average(t: np.ndarray, a: np.ndarray, half_window_s: float) -> np.ndarray:
    """Centered moving average over +-half_window_s (IMU vibration noise)."""
    lo = np.searchsorted(t, t - half_window_s - 1e-9, side="left")
    hi = np.searchsorted(t, t + half_window_s + 1e-9, side="right")
    c = np.concatenate([[0.0], np.cumsum(a)])
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def remove_imu_offset(series: Series, t_v: np.ndarray, v: np.ndarray) -> Series:
    """For an IMU without orientation: subtract the median offset against dv/dt (gravity
    component of the mounting pitch and mean grade)."""
    bias = imu_bias_from_speed(series.t, series.value, t_v, v)
    return Series(series.topic, series.t, series.value - bias,
                  f"no IMU orientation: offset {bias:+.2f} m/s^2 against the speed derivative removed")
