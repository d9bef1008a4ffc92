"""ROS 2 logs (written with mcap-ros2-support's Writer from real .msg definitions) read as drives.

The ego drives the first 200 s of the EPA UDDS speed trace (two standstills: 0-20 s and
125-163 s) along an arc of radius 800 m; a lead car drives 30 m ahead at the same speed.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.writer import Writer

from planner.errors import UserError
from replay.logs.adapters import mapping as amap
from replay.logs.reader import read_drive

ROOT = Path(__file__).resolve().parents[1]
UDDS = ROOT / "data" / "drive_cycles" / "udds.csv"
T0_NS = 1_700_000_000_000_000_000
RADIUS = 800.0
DT = 0.1  # 10 Hz odometry, as typical localisation output

# --- ROS 2 message definitions (ROS 2 Humble common_interfaces; autoware_msgs), concatenated the
# way rosbag2 stores them in an MCAP ros2msg schema: the type's own text, then each dependency
# after a line of '=' and "MSG: pkg/Type". Comments dropped.
SEP = "\n" + "=" * 80 + "\n"
DEFS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Point32": "float32 x\nfloat32 y\nfloat32 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance",
    "geometry_msgs/Twist": "Vector3  linear\nVector3  angular",
    "geometry_msgs/TwistWithCovariance": "Twist twist\nfloat64[36] covariance",
    "geometry_msgs/Accel": "Vector3  linear\nVector3  angular",
    "geometry_msgs/AccelWithCovariance": "Accel accel\nfloat64[36] covariance",
    "geometry_msgs/AccelWithCovarianceStamped": "std_msgs/Header header\nAccelWithCovariance accel",
    "geometry_msgs/TwistStamped": "std_msgs/Header header\nTwist twist",
    "geometry_msgs/Polygon": "Point32[] points",
    "nav_msgs/Odometry": ("std_msgs/Header header\nstring child_frame_id\n"
                          "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist"),
    "sensor_msgs/Imu": ("std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
                        "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
                        "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
                        "float64[9] linear_acceleration_covariance"),
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data",
    "visualization_msgs/UVCoordinate": "float64 u\nfloat64 v",
    "visualization_msgs/MeshFile": "string filename\nuint8[] data",
    "visualization_msgs/Marker": (
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n"
        "int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n"
        "int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n"
        "int32 ARROW_STRIP=12\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
        "builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n"
        "std_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\n"
        "UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nMeshFile mesh_file\n"
        "bool mesh_use_embedded_materials"),
    "visualization_msgs/MarkerArray": "Marker[] markers",
    "unique_identifier_msgs/UUID": "uint8[16] uuid",
    "autoware_perception_msgs/ObjectClassification": (
        "uint8 UNKNOWN = 0\nuint8 CAR = 1\nuint8 TRUCK = 2\nuint8 BUS = 3\nuint8 TRAILER = 4\n"
        "uint8 MOTORCYCLE = 5\nuint8 BICYCLE = 6\nuint8 PEDESTRIAN = 7\nuint8 ANIMAL = 8\n"
        "uint8 HAZARD = 9\nuint8 OVER_DRIVABLE = 10\nuint8 UNDER_DRIVABLE = 11\n"
        "uint8 label\nfloat32 probability"),
    "autoware_perception_msgs/PredictedPath": (
        "geometry_msgs/Pose[] path\nbuiltin_interfaces/Duration time_step\nfloat32 confidence"),
    "autoware_perception_msgs/PredictedObjectKinematics": (
        "geometry_msgs/PoseWithCovariance initial_pose_with_covariance\n"
        "geometry_msgs/TwistWithCovariance initial_twist_with_covariance\n"
        "geometry_msgs/AccelWithCovariance initial_acceleration_with_covariance\n"
        "PredictedPath[] predicted_paths"),
    "autoware_perception_msgs/Shape": (
        "uint8 BOUNDING_BOX=0\nuint8 CYLINDER=1\nuint8 POLYGON=2\nuint8 type\n"
        "geometry_msgs/Polygon footprint\ngeometry_msgs/Vector3 dimensions"),
    "autoware_perception_msgs/PredictedObject": (
        "unique_identifier_msgs/UUID object_id\nfloat32 existence_probability\n"
        "ObjectClassification[] classification\nPredictedObjectKinematics kinematics\nShape shape"),
    "autoware_perception_msgs/PredictedObjects": "std_msgs/Header header\nPredictedObject[] objects",
}
DEPS = {
    "nav_msgs/Odometry": ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/PoseWithCovariance",
                          "geometry_msgs/TwistWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point",
                          "geometry_msgs/Quaternion", "geometry_msgs/Twist", "geometry_msgs/Vector3"],
    "sensor_msgs/Imu": ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Quaternion",
                        "geometry_msgs/Vector3"],
    "geometry_msgs/TwistStamped": ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Twist",
                                   "geometry_msgs/Vector3"],
    "geometry_msgs/AccelWithCovarianceStamped": [
        "std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/AccelWithCovariance",
        "geometry_msgs/Accel", "geometry_msgs/Vector3"],
    "visualization_msgs/MarkerArray": [
        "visualization_msgs/Marker", "std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose",
        "geometry_msgs/Point", "geometry_msgs/Quaternion", "geometry_msgs/Vector3", "std_msgs/ColorRGBA",
        "builtin_interfaces/Duration", "sensor_msgs/CompressedImage", "visualization_msgs/UVCoordinate",
        "visualization_msgs/MeshFile"],
    "autoware_perception_msgs/PredictedObjects": [
        "std_msgs/Header", "autoware_perception_msgs/PredictedObject", "builtin_interfaces/Time",
        "unique_identifier_msgs/UUID", "autoware_perception_msgs/ObjectClassification",
        "autoware_perception_msgs/PredictedObjectKinematics", "autoware_perception_msgs/Shape",
        "geometry_msgs/PoseWithCovariance", "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/AccelWithCovariance", "autoware_perception_msgs/PredictedPath",
        "geometry_msgs/Polygon", "geometry_msgs/Vector3", "geometry_msgs/Pose", "geometry_msgs/Twist",
        "geometry_msgs/Accel", "builtin_interfaces/Duration", "geometry_msgs/Point32",
        "geometry_msgs/Point", "geometry_msgs/Quaternion"],
}


def msgdef(short: str) -> str:
    """The concatenated definition of ``short`` (pkg/Type) with its dependencies."""
    return DEFS[short] + "".join(f"{SEP}MSG: {d}\n{DEFS[d]}" for d in DEPS[short])


def full(short: str) -> str:
    pkg, name = short.split("/")
    return f"{pkg}/msg/{name}"


# --- the drive ------------------------------------------------------------------------------

def udds(duration_s: float = 200.0, dt: float = DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, v, s) of the first ``duration_s`` of UDDS at ``dt`` (speed linear between the 1 Hz
    samples, distance its exact integral)."""
    d = np.loadtxt(UDDS, delimiter=",", skiprows=1)
    t = np.arange(0.0, duration_s + 1e-9, dt)
    v = np.interp(t, d[:, 0], d[:, 1])
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return t, v, s


def arc(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose on a left-turning arc of radius RADIUS starting at the origin heading +x."""
    th = s / RADIUS
    return RADIUS * np.sin(th), RADIUS * (1 - np.cos(th)), th


def stamp(t: float) -> dict:
    ns = T0_NS + int(round(t * 1e9))
    return {"sec": ns // 10**9, "nanosec": ns % 10**9}


def quat(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def write_ros2_log(path: Path, *, twist: bool = True, imu: bool = False, accel: bool = False,
                   objects: str | None = None, odom_topics: tuple[str, ...] = ("/odom",),
                   pitch: float = 0.0, noise_m: float = 0.0, duration_s: float = 200.0,
                   imu_topics: tuple[str, ...] = ("/imu",)) -> dict:
    """Write a ROS 2 MCAP with the real writer; return the truth arrays."""
    t, v, s = udds(duration_s)
    a = np.gradient(v, t)
    x, y, yaw = arc(s)
    rng = np.random.default_rng(7)
    xn = x + rng.normal(0.0, noise_m, len(x)) if noise_m else x
    yn = y + rng.normal(0.0, noise_m, len(y)) if noise_m else y
    with open(path, "wb") as f, Writer(f) as w:
        sch = {k: w.register_msgdef(full(k), msgdef(k)) for k in DEPS}
        for i, ti in enumerate(t):
            lt = T0_NS + int(round(ti * 1e9))
            hdr = {"stamp": stamp(ti), "frame_id": "map"}
            tw = {"linear": {"x": float(v[i]) if twist else 0.0, "y": 0.0, "z": 0.0},
                  "angular": {"x": 0.0, "y": 0.0, "z": float(v[i] / RADIUS) if twist else 0.0}}
            odom = {"header": hdr, "child_frame_id": "base_link",
                    "pose": {"pose": {"position": {"x": float(xn[i]), "y": float(yn[i]), "z": 0.0},
                                      "orientation": quat(float(yaw[i]))}, "covariance": [0.0] * 36},
                    "twist": {"twist": tw, "covariance": [0.0] * 36}}
            for topic in odom_topics:
                w.write_message(topic, sch["nav_msgs/Odometry"], odom, log_time=lt, publish_time=lt)
            if imu:
                # specific force of a car pitched nose-up by `pitch` (e.g. on a grade): gravity
                # reaction (0, 0, g) in the world, seen in the body frame, plus the true acceleration
                g = 9.80665
                # nose-up pitch = rotation by -pitch about y (x forward, y left, z up); yaw does
                # not change the gravity seen by the IMU, so a pitch-only orientation suffices
                q = {"x": 0.0, "y": -math.sin(pitch / 2), "z": 0.0, "w": math.cos(pitch / 2)}
                lin = {"x": float(a[i]) + g * math.sin(pitch), "y": 0.0, "z": g * math.cos(pitch)}
                for k, topic in enumerate(imu_topics):
                    w.write_message(topic, sch["sensor_msgs/Imu"], {
                        "header": {"stamp": stamp(ti), "frame_id": "imu_link"}, "orientation": q,
                        "orientation_covariance": [0.0] * 9,
                        "angular_velocity": {"x": 0.0, "y": 0.0, "z": 0.0},
                        "angular_velocity_covariance": [0.0] * 9,
                        "linear_acceleration": {**lin, "x": lin["x"] + 5.0 * k},  # the 2nd one is off
                        "linear_acceleration_covariance": [0.0] * 9}, log_time=lt, publish_time=lt)
            if accel:
                w.write_message("/accel", sch["geometry_msgs/AccelWithCovarianceStamped"], {
                    "header": hdr, "accel": {"accel": {"linear": {"x": float(a[i]), "y": 0.0, "z": 0.0},
                                                       "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                                             "covariance": [0.0] * 36}}, log_time=lt, publish_time=lt)
            if objects and i % 2 == 0:  # 5 Hz perception
                sl = s[i] + 30.0
                lx, ly, lyaw = arc(np.array([sl]))
                if objects == "predicted":
                    obj = {"object_id": {"uuid": list(range(16))}, "existence_probability": 0.9,
                           "classification": [{"label": 1, "probability": 0.9}],
                           "kinematics": {
                               "initial_pose_with_covariance": {
                                   "pose": {"position": {"x": float(lx[0]), "y": float(ly[0]), "z": 0.0},
                                            "orientation": quat(float(lyaw[0]))}, "covariance": [0.0] * 36},
                               "initial_twist_with_covariance": {
                                   "twist": {"linear": {"x": float(v[i]), "y": 0.0, "z": 0.0},
                                             "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                                   "covariance": [0.0] * 36},
                               "initial_acceleration_with_covariance": {
                                   "accel": {"linear": {"x": 0.0, "y": 0.0, "z": 0.0},
                                             "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                                   "covariance": [0.0] * 36},
                               "predicted_paths": []},
                           "shape": {"type": 0, "footprint": {"points": []},
                                     "dimensions": {"x": 4.6, "y": 1.9, "z": 1.5}}}
                    w.write_message("/perception/objects", sch["autoware_perception_msgs/PredictedObjects"],
                                    {"header": hdr, "objects": [obj]}, log_time=lt, publish_time=lt)
                else:
                    marker = {"header": hdr, "ns": "cars", "id": 7, "type": 1, "action": 0,
                              "pose": {"position": {"x": float(lx[0]), "y": float(ly[0]), "z": 0.0},
                                       "orientation": quat(float(lyaw[0]))},
                              "scale": {"x": 4.6, "y": 1.9, "z": 1.5},
                              "color": {"r": 1.0, "g": 0.0, "b": 0.0, "a": 1.0},
                              "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": False,
                              "points": [], "colors": [], "texture_resource": "",
                              "texture": {"header": hdr, "format": "", "data": b""},
                              "uv_coordinates": [], "text": "", "mesh_resource": "",
                              "mesh_file": {"filename": "", "data": b""},
                              "mesh_use_embedded_materials": False}
                    w.write_message("/markers", sch["visualization_msgs/MarkerArray"],
                                    {"markers": [marker]}, log_time=lt, publish_time=lt)
    return {"t": t, "v": v, "a": a, "s": s, "x": x, "y": y, "yaw": yaw}


def ehmpp(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    d = tmp_path_factory.mktemp("ros2")
    out = {}
    for name, kw in {"odom": {}, "odom_notwist": {"twist": False, "noise_m": 0.02},
                     "imu": {"twist": True, "imu": True, "pitch": 0.05},
                     "predicted": {"objects": "predicted"}, "markers": {"objects": "markers"},
                     "two_odom": {"odom_topics": ("/odom", "/odom_raw")},
                     "two_imu": {"imu": True, "imu_topics": ("/imu", "/imu_bad"), "duration_s": 60.0},
                     "accel": {"imu": True, "accel": True, "pitch": 0.05, "duration_s": 60.0}}.items():
        p = d / f"{name}.mcap"
        out[name] = (p, write_ros2_log(p, **kw))
    return out


# --- reading ---------------------------------------------------------------------------------

def test_odometry_only_reads_pose_speed_and_infers_route(logs):
    path, truth = logs["odom"]
    drive = read_drive(path)
    ego = drive.ego
    assert ego.height == len(truth["t"])
    np.testing.assert_allclose(ego["t"].to_numpy(), truth["t"], atol=1e-9)
    np.testing.assert_allclose(ego["x"].to_numpy(), truth["x"], atol=1e-9)
    dyaw = np.angle(np.exp(1j * (ego["yaw"].to_numpy() - truth["yaw"])))
    assert np.abs(dyaw).max() < 1e-9  # yaw from the quaternions
    np.testing.assert_allclose(ego["v"].to_numpy(), truth["v"], atol=1e-9)  # twist.linear.x
    # acceleration derived from speed: the 1 s least-squares slope is exact where the speed is
    # linear over the window; at UDDS's 1 Hz kinks it averages the two slopes (|da| <= ~1.5).
    err = np.abs(ego["a"].to_numpy() - truth["a"])
    assert np.median(err) < 0.05 and err.max() < 1.6
    assert any("acceleration derived from the speed" in s for s in drive.inferred)
    # route = the path: every ego pose lies on it (the arc is smooth, the smoothing bias is tiny)
    route = drive.route
    assert route.length_m == pytest.approx(truth["s"][-1] + 210.0, abs=2.0)
    d = np.min(np.hypot(route.centerline[:, None, 0] - truth["x"][None, ::50],
                        route.centerline[:, None, 1] - truth["y"][None, ::50]), axis=0)
    assert d.max() < 0.6  # 1 m resampling of an 800 m arc: chord sag 0.3 mm; plus the nearest-vertex gap
    assert any(s.startswith("route inferred from the logged ego path on /odom") for s in drive.inferred)


def test_inferred_stops_sit_where_the_trace_stops(logs):
    path, truth = logs["odom"]
    drive = read_drive(path)
    sig = drive.signals
    ids = sorted(set(sig["id"].to_list()))
    assert ids == ["inferred_stop_1", "inferred_stop_2"]
    # UDDS stands still 0..20 s at s = 0 and 124.9..163.0 s at s = s(125)
    s_stop2 = float(np.interp(125.0, truth["t"], truth["s"]))
    lines = {r["id"]: r["s_m"] for r in sig.iter_rows(named=True)}
    lead_in = 10.0  # the inferred route starts 10 m behind the first pose
    # 5 cm: 1 m chords of an 800 m arc shorten it by ~1e-7 relative; the standing position is
    # the median over the standstill, so the few creeping samples (v < 0.3) do not move it
    assert lines["inferred_stop_1"] == pytest.approx(lead_in + 0.0 + 4.0, abs=0.05)
    assert lines["inferred_stop_2"] == pytest.approx(lead_in + s_stop2 + 4.0, abs=0.05)
    # red until the logged departure (last sample below 0.3 m/s), then green
    states = lambda t: {s.id: s.state for s in drive.signals_at(t)}  # noqa: E731
    assert states(5.0) == {"inferred_stop_1": "red", "inferred_stop_2": "red"}
    assert states(21.0)["inferred_stop_1"] == "green" and states(150.0)["inferred_stop_2"] == "red"
    assert states(164.0)["inferred_stop_2"] == "green"
    dep = [s for s in drive.inferred if s.startswith("stop inferred_stop_2")][0]
    # UDDS at 10 Hz: v(124.7) = 0.295 and v(163.2) = 0.295 are the first/last samples < 0.3 m/s
    assert "from t=124.7 s" in dep and "departure at t=163.2 s" in dep


def test_odometry_without_twist_speed_from_poses(logs):
    path, truth = logs["odom_notwist"]
    drive = read_drive(path)
    v = drive.ego["v"].to_numpy()
    # Tolerance: the 0.5 s central difference is exact for linear speed; at UDDS's acceleration
    # kinks (|da| up to 1.5 m/s^2) it errs by up to |da| * 0.25 s / 2 ~ 0.19 m/s; 2 cm pose noise
    # adds sqrt(2) * 0.02 / 0.5 ~ 0.06 m/s (1 sigma).
    err = np.abs(v - truth["v"])
    assert np.percentile(err, 95) < 0.15 and err.max() < 0.35
    assert any("ego speed derived from the poses on /odom" in s for s in drive.inferred)
    # standstill jitter reads as standing: both stops still found
    assert sorted(set(drive.signals["id"].to_list())) == ["inferred_stop_1", "inferred_stop_2"]


def test_imu_acceleration_with_gravity_removed(logs):
    path, truth = logs["imu"]
    drive = read_drive(path)
    a = drive.ego["a"].to_numpy()
    # Without removing gravity the IMU x would read a + g sin(0.05) = a + 0.49 m/s^2.
    # With it removed, only the 1 s moving average's smoothing of the UDDS kinks remains.
    err = a - truth["a"]
    assert abs(np.median(err)) < 0.02 and np.percentile(np.abs(err), 95) < 0.4
    assert any("ego acceleration taken from /imu" in s and "gravity removed" in s for s in drive.inferred)


def test_several_imus_are_not_guessed_between_unless_mapped(logs, tmp_path):
    path, truth = logs["two_imu"]
    drive = read_drive(path)
    assert any("several imu topics (/imu, /imu_bad)" in s for s in drive.inferred)
    assert any("acceleration derived from the speed" in s for s in drive.inferred)
    toml = tmp_path / "imu.toml"
    toml.write_text('[topics]\nimu = "/imu"\n')
    drive = amap.read_with(path, amap.read_setup(toml))
    assert any("ego acceleration taken from /imu " in s for s in drive.inferred)
    assert abs(np.median(drive.ego["a"].to_numpy() - truth["a"])) < 0.02


def test_accel_topic_ranks_above_the_imu(logs):
    path, truth = logs["accel"]
    drive = read_drive(path)
    assert any("ego acceleration taken from /accel" in s for s in drive.inferred)
    # the accel topic holds the true acceleration (1 s moving average applies to IMUs only)
    np.testing.assert_allclose(drive.ego["a"].to_numpy(), truth["a"], atol=1e-9)


@pytest.mark.parametrize("name", ["predicted", "markers"])
def test_obstacles_from_predicted_objects_and_markers(logs, name):
    path, truth = logs[name]
    drive = read_drive(path)
    assert len(drive.obstacle_times) == len(truth["t"][::2])
    obs = drive.obstacles_at(100.0)
    assert len(obs) == 1
    o = obs[0]
    assert o.kind == "vehicle" and o.length == pytest.approx(4.6) and o.width == pytest.approx(1.9)
    s_lead = float(np.interp(100.0, truth["t"], truth["s"])) + 30.0
    lx, ly, lyaw = arc(np.array([s_lead]))
    assert (o.x, o.y, o.yaw) == pytest.approx((lx[0], ly[0], lyaw[0]), abs=1e-6)
    v_true = float(np.interp(100.0, truth["t"], truth["v"]))
    if name == "predicted":
        assert o.id == bytes(range(16)).hex()
        assert o.v == pytest.approx(v_true, abs=1e-9)
    else:
        assert o.id == "cars/7"
        # differenced between 5 Hz snapshots: central difference over 0.4 s of a chord
        assert o.v == pytest.approx(v_true, abs=0.1)
        assert any("obstacle speeds on /markers differenced" in s for s in drive.inferred)


# --- mapping, flags and errors -----------------------------------------------------------------

def test_ambiguous_ego_topics_are_a_clean_error_listing_candidates(logs):
    path, _ = logs["two_odom"]
    with pytest.raises(UserError) as exc:
        read_drive(path)
    msg = exc.value.one_line()
    assert "/odom (nav_msgs/msg/Odometry)" in msg and "/odom_raw (nav_msgs/msg/Odometry)" in msg
    r = ehmpp("info", str(path))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "/odom_raw" in lines[0] and "--ego-topic" in lines[0]
    r = ehmpp("info", str(path), "--ego-topic", "/odom_raw", "--json")
    assert r.returncode == 0, r.stderr
    assert "/odom_raw" in r.stdout


def test_mapping_file_and_flags_choose_the_topic(logs, tmp_path):
    path, _ = logs["two_odom"]
    toml = tmp_path / "map.toml"
    toml.write_text('[topics]\nego = "/odom_raw"\n[route]\nspeed_limit_kmh = 50\n[infer]\nstops = false\n')
    setup = amap.read_setup(toml)
    drive = amap.read_with(path, setup)
    assert drive.route.speed_limit_mps.tolist() == [pytest.approx(50 / 3.6)]
    assert drive.signals.height == 0
    assert any("speed limit 50 km/h everywhere" in s for s in drive.inferred)
    setup = amap.read_setup(toml, ego_topic="/odom", infer_stops=True, speed_limit_kmh=None)
    assert setup.mapping == {"ego": "/odom"} and setup.settings.infer_stops is False
    setup = amap.read_setup(None, ego_topic="/odom")
    drive = amap.read_with(path, setup)
    assert drive.signals.height > 0  # stops on by default
    problems = [str(p) for p in amap.validate_with(path, amap.read_setup(None))]
    assert len(problems) == 1 and "several topics could be the ego input" in problems[0]
    assert amap.validate_with(path, setup) == []


def test_missing_ego_is_a_clean_error(tmp_path):
    p = tmp_path / "imu_only.mcap"
    with open(p, "wb") as f, Writer(f) as w:
        sch = w.register_msgdef(full("sensor_msgs/Imu"), msgdef("sensor_msgs/Imu"))
        for i in range(5):
            w.write_message("/imu", sch, {"header": {"stamp": stamp(i), "frame_id": "imu"}},
                            log_time=T0_NS + i * 10**8)
    r = ehmpp("validate", str(p))
    assert r.returncode == 2 or "ego" in (r.stdout + r.stderr)
    with pytest.raises(UserError) as exc:
        read_drive(p)
    assert "/imu (sensor_msgs/msg/Imu)" in exc.value.one_line()


def test_bad_mapping_file_is_a_user_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[topics]\nwheels = "/x"\n')
    with pytest.raises(UserError, match="unknown role 'wheels'"):
        amap.read_setup(bad)
    bad.write_text('[route]\nspeed_limit_kmh = -5\n')
    with pytest.raises(UserError, match="positive"):
        amap.read_setup(bad)


# --- CLI ---------------------------------------------------------------------------------------

def test_cli_info_validate_replay_on_a_ros2_log(logs, tmp_path):
    path, _ = logs["predicted"]
    r = ehmpp("info", str(path))
    assert r.returncode == 0, r.stderr
    assert "inferred" in r.stdout.lower()
    r = ehmpp("validate", str(path))
    assert r.returncode == 0, r.stdout + r.stderr
    out = tmp_path / "replay_out"
    r = ehmpp("replay", str(path), "--start", "0", "--end", "60", "--out", str(out), "--json", "--no-rrd",
              timeout=600)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    for d in ("ehmpp", "baseline", "logged"):
        assert m["drivers"][d]["safety"]["collisions"] == 0
        assert m["drivers"][d]["safety"]["red_violations"] == 0  # both inferred stops respected
        assert m["drivers"][d]["energy"]["distance_m"] > 100


def test_replay_takes_the_topic_and_inference_flags(logs, tmp_path):
    path, _ = logs["two_odom"]
    r = ehmpp("replay", str(path), "--end", "30", "--out", str(tmp_path / "a"), "--no-rrd")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "--ego-topic" in r.stderr
    r = ehmpp("replay", str(path), "--end", "30", "--out", str(tmp_path / "b"), "--no-rrd", "--json",
              "--ego-topic", "/odom_raw", "--speed-limit", "40", "--no-infer-stops", timeout=600)
    assert r.returncode == 0, r.stderr
    run = json.loads((tmp_path / "b" / "two_odom" / "run.json").read_text())
    assert run["options"]["mapping"] == {"ego": "/odom_raw"}
    assert any("40 km/h" in s for s in run["inferred"])
    assert not any("stop" in s.lower() for s in run["inferred"])
    m = json.loads(r.stdout)
    assert m["drivers"]["ehmpp"]["safety"]["red_violations"] == 0
