"""Foxglove logs (written with the Foxglove SDK's typed protobuf channels) read as drives.

The ego drives the first 200 s of the EPA UDDS trace on a straight road heading 30 degrees;
a lead car (SceneUpdate cube entity) drives 40 m ahead at the same speed.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import foxglove
import numpy as np
import pytest
from foxglove.channels import OdometryChannel, PoseInFrameChannel, SceneUpdateChannel
from foxglove.messages import (CubePrimitive, KeyValuePair, Odometry, Pose, PoseInFrame,
                               Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector3)

from planner.errors import UserError
from replay.logs.reader import read_drive

ROOT = Path(__file__).resolve().parents[1]
UDDS = ROOT / "data" / "drive_cycles" / "udds.csv"
T0_NS = 1_750_000_000_000_000_000
HEADING = math.radians(30.0)
DT = 0.1


def udds(duration_s: float = 200.0, dt: float = DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, v, s) of UDDS at ``dt``: speed linear between the 1 Hz samples, s its integral."""
    d = np.loadtxt(UDDS, delimiter=",", skiprows=1)
    t = np.arange(0.0, duration_s + 1e-9, dt)
    v = np.interp(t, d[:, 0], d[:, 1])
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return t, v, s


def pose(s: float) -> Pose:
    return Pose(position=Vector3(x=100.0 + s * math.cos(HEADING), y=-50.0 + s * math.sin(HEADING), z=0.0),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(HEADING / 2), w=math.cos(HEADING / 2)))


def write_foxglove_log(path: Path, *, odometry: bool = True, pose_in_frame: bool = False,
                       scene: bool = True, pose_topics: tuple[str, ...] = ("/pose",)) -> dict:
    """Write a Foxglove MCAP with the SDK (own context, explicit log times); return the truth."""
    t, v, s = udds()
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=ctx)
    odom_ch = OdometryChannel("/odom", context=ctx) if odometry else None
    pose_chs = [PoseInFrameChannel(tp, context=ctx) for tp in pose_topics] if pose_in_frame else []
    scene_ch = SceneUpdateChannel("/scene", context=ctx) if scene else None
    for i, ti in enumerate(t):
        lt = T0_NS + int(round(ti * 1e9))
        ts = Timestamp(sec=lt // 10**9, nsec=lt % 10**9)
        if odom_ch is not None:
            odom_ch.log(Odometry(timestamp=ts, frame_id="map", body_frame_id="base_link",
                                 pose=pose(float(s[i])), linear_velocity=Vector3(x=float(v[i]), y=0.0, z=0.0),
                                 angular_velocity=Vector3(x=0.0, y=0.0, z=0.0)), log_time=lt)
        for ch in pose_chs:
            ch.log(PoseInFrame(timestamp=ts, frame_id="map", pose=pose(float(s[i]))), log_time=lt)
        if scene_ch is not None and i % 2 == 0:
            lead = SceneEntity(timestamp=ts, frame_id="map", id="lead",
                               metadata=[KeyValuePair(key="class", value="car")],
                               cubes=[CubePrimitive(pose=pose(float(s[i]) + 40.0),
                                                    size=Vector3(x=4.4, y=1.8, z=1.5))])
            ped = SceneEntity(timestamp=ts, frame_id="map", id="walker_1",
                              metadata=[KeyValuePair(key="class", value="pedestrian")],
                              cubes=[CubePrimitive(pose=pose(5000.0), size=Vector3(x=0.5, y=0.5, z=1.7))])
            scene_ch.log(SceneUpdate(entities=[lead, ped]), log_time=lt)
    writer.close()
    return {"t": t, "v": v, "s": s}


def ehmpp(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    d = tmp_path_factory.mktemp("foxglove")
    out = {}
    for name, kw in {"odom": {}, "pose": {"odometry": False, "pose_in_frame": True},
                     "both": {"pose_in_frame": True},
                     "two_poses": {"odometry": False, "pose_in_frame": True,
                                   "pose_topics": ("/pose", "/pose_gnss")},
                     "no_ego": {"odometry": False}}.items():
        p = d / f"{name}.mcap"
        out[name] = (p, write_foxglove_log(p, **kw))
    return out


def test_sdk_writes_protobuf_schemas(logs):
    from mcap.reader import make_reader
    path, _ = logs["both"]
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    names = {s.name: s.encoding for s in summary.schemas.values()}
    assert names == {"foxglove.Odometry": "protobuf", "foxglove.PoseInFrame": "protobuf",
                     "foxglove.SceneUpdate": "protobuf"}


def test_odometry_pose_speed_yaw(logs):
    path, truth = logs["odom"]
    drive = read_drive(path)
    ego = drive.ego
    np.testing.assert_allclose(ego["v"].to_numpy(), truth["v"], atol=1e-9)
    np.testing.assert_allclose(ego["yaw"].to_numpy(), HEADING, atol=1e-9)
    np.testing.assert_allclose(ego["x"].to_numpy(), 100.0 + truth["s"] * math.cos(HEADING), atol=1e-9)
    assert drive.route.length_m == pytest.approx(truth["s"][-1] + 210.0, abs=1.5)


def test_pose_in_frame_speed_from_poses(logs):
    path, truth = logs["pose"]
    drive = read_drive(path)
    v = drive.ego["v"].to_numpy()
    # noise-free poses: the 0.5 s central difference is exact where the speed is linear over the
    # window and errs by at most |da| * 0.25 / 2 ~ 0.19 m/s at UDDS's 1 Hz acceleration kinks
    err = np.abs(v - truth["v"])
    assert err.max() < 0.2 and np.median(err) < 1e-6
    assert any("ego speed derived from the poses on /pose" in s for s in drive.inferred)


def test_odometry_ranks_above_pose_in_frame(logs):
    path, _ = logs["both"]
    drive = read_drive(path)
    assert any("/odom" in s for s in drive.inferred if s.startswith("route inferred"))
    assert not any("derived from the poses" in s for s in drive.inferred)


def test_scene_update_cubes_become_obstacles(logs):
    path, truth = logs["odom"]
    drive = read_drive(path)
    obs = {o.id: o for o in drive.obstacles_at(100.0)}
    assert set(obs) == {"lead", "walker_1"}
    lead, ped = obs["lead"], obs["walker_1"]
    assert lead.kind == "vehicle" and ped.kind == "pedestrian"
    assert (lead.length, lead.width) == pytest.approx((4.4, 1.8))
    s_lead = float(truth["s"][1000]) + 40.0  # snapshot at t=100.0 exactly (even index)
    assert (lead.x, lead.y, lead.yaw) == pytest.approx(
        (100.0 + s_lead * math.cos(HEADING), -50.0 + s_lead * math.sin(HEADING), HEADING), abs=1e-6)
    # differenced by id between 5 Hz snapshots (central difference over 0.4 s)
    assert lead.v == pytest.approx(float(truth["v"][1000]), abs=0.1)
    assert ped.v == pytest.approx(0.0, abs=1e-9)


def test_inferred_stops(logs):
    path, truth = logs["odom"]
    drive = read_drive(path)
    lines = {r["id"]: r["s_m"] for r in drive.signals.iter_rows(named=True)}
    s2 = float(np.interp(125.0, truth["t"], truth["s"]))
    assert lines == pytest.approx({"inferred_stop_1": 10.0 + 4.0, "inferred_stop_2": 10.0 + s2 + 4.0},
                                  abs=0.05)


def test_json_encoded_foxglove_schemas_are_read_too(tmp_path):
    """A generic SDK channel with a named JSON schema writes JSON messages; same adapters."""
    t, v, s = udds(60.0)
    path = tmp_path / "json.mcap"
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(path, context=ctx)
    schema = foxglove.Schema(name="foxglove.PoseInFrame", encoding="jsonschema", data=b"{}")
    ch = foxglove.Channel("/pose_json", schema=schema, message_encoding="json", context=ctx)
    for i, ti in enumerate(t):
        lt = T0_NS + int(round(ti * 1e9))
        x, y = 100.0 + s[i] * math.cos(HEADING), -50.0 + s[i] * math.sin(HEADING)
        ch.log({"timestamp": {"sec": lt // 10**9, "nsec": lt % 10**9}, "frame_id": "map",
                "pose": {"position": {"x": float(x), "y": float(y), "z": 0.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(HEADING / 2),
                                         "w": math.cos(HEADING / 2)}}}, log_time=lt)
    writer.close()
    drive = read_drive(path)
    np.testing.assert_allclose(drive.ego["yaw"].to_numpy(), HEADING, atol=1e-9)
    assert np.abs(drive.ego["v"].to_numpy() - v).max() < 0.2  # derived from poses, as above


def test_ambiguous_and_missing_ego_are_clean_errors(logs):
    path, _ = logs["two_poses"]
    with pytest.raises(UserError) as exc:
        read_drive(path)
    assert "/pose (foxglove.PoseInFrame)" in str(exc.value) and "/pose_gnss" in str(exc.value)
    r = ehmpp("validate", str(path))
    assert r.returncode != 0 and "/pose_gnss" in r.stdout + r.stderr
    path, _ = logs["no_ego"]
    with pytest.raises(UserError) as exc:
        read_drive(path)
    assert "/scene (foxglove.SceneUpdate)" in str(exc.value)
    r = ehmpp("info", str(path))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "/scene (foxglove.SceneUpdate)" in r.stderr


def test_cli_info_validate_replay_on_a_foxglove_log(logs, tmp_path):
    path, _ = logs["pose"]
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
        assert m["drivers"][d]["safety"]["red_violations"] == 0
        assert m["drivers"][d]["energy"]["distance_m"] > 100
