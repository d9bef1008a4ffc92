"""Format v1: the schema checker, the writer round trip, the reader's options, the adapter
registry, validate_log, and the plain-mcap example of docs/log_format.md."""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, T0_NS, V1_TOPICS, good_messages, good_route, write_raw_log
from planner.errors import UserError
from replay.logs import decoders
from replay.logs import format as lf
from replay.logs.decoders import ROLES, SchemaAdapter, adapter_for, decoder_factories, register_adapter
from replay.logs.reader import read_drive, read_drive_details
from replay.logs.validate import validate_log
from replay.logs.writer import DriveLogWriter

DOC = ROOT / "docs" / "log_format.md"


# --- schema checker ----------------------------------------------------------------------------

def test_schema_checker_accepts_valid_and_explains_invalid():
    ok = {"x": 1, "y": 2.5, "yaw": 0.0, "v": 3.0}
    assert lf.schema_errors(lf.EGO_JSON_SCHEMA, ok) == []
    assert lf.schema_errors(lf.EGO_JSON_SCHEMA, {"x": 1, "y": 2, "yaw": 0}) == ["message: missing required key 'v'"]
    assert lf.schema_errors(lf.EGO_JSON_SCHEMA, dict(ok, v=-1.0)) == ["v: -1.0 is below the minimum 0"]
    assert lf.schema_errors(lf.EGO_JSON_SCHEMA, dict(ok, x=True)) == ["x: expected number, got true"]
    assert lf.schema_errors(lf.EGO_JSON_SCHEMA, dict(ok, a=math.inf)) == ["a: inf is not a finite number"]
    assert lf.schema_errors(lf.EGO_JSON_SCHEMA, [1, 2]) == ["message: expected object, got list"]
    route = good_route()
    assert lf.schema_errors(lf.ROUTE_JSON_SCHEMA, route) == []
    assert lf.schema_errors(lf.ROUTE_JSON_SCHEMA, dict(route, lanes_left=1.5)) == ["lanes_left: expected integer, got 1.5"]
    assert lf.schema_errors(lf.ROUTE_JSON_SCHEMA, dict(route, lanes_left=2.0)) == []  # JSON integer-valued number
    assert lf.schema_errors(lf.ROUTE_JSON_SCHEMA, dict(route, centerline=[[0, 0]])) == [
        "centerline: needs at least 2 items, has 1"]
    assert lf.schema_errors(lf.ROUTE_JSON_SCHEMA, dict(route, centerline=[[0, 0], [1, 2, 3]])) == [
        "centerline[1]: allows at most 2 items, has 3"]
    sig = {"signals": [{"id": "a", "s_m": 1.0, "state": "blue"}]}
    assert lf.schema_errors(lf.SIGNALS_JSON_SCHEMA, sig) == [
        'signals[0].state: "blue" is not one of red, yellow, green']


def test_route_consistency_rules():
    r = good_route()
    assert lf.route_problems(r) == []
    assert any("start at s_m=5" in p for p in lf.route_problems(dict(r, speed_limits=[{"s_m": 5.0, "limit_mps": 9.0}])))
    assert any("repeats a point" in p for p in lf.route_problems(dict(r, centerline=[[0, 0], [0, 0], [5, 0]])))
    assert lf.route_length(dict(r, centerline=[[0, 0], [3, 4], [3, 10]])) == 11.0


def test_doc_appendix_schemas_match_the_code():
    text = DOC.read_text()
    for name, schema in lf.SCHEMAS.items():
        block = re.search(rf"### `{re.escape(name)}`\n\n```json\n(.*?)```", text, re.S)
        assert block, name
        assert json.loads(block.group(1)) == schema
        assert json.loads(lf.schema_bytes(name)) == schema


# --- writer round trip -------------------------------------------------------------------------

def test_writer_round_trip(tmp_path):
    p = tmp_path / "w.mcap"
    with DriveLogWriter(p, description="round trip", vehicle="bolt_2020", start_ns=T0_NS) as w:
        w.write_route([[0, 0], [300, 0], [300, 400]], speed_limits=[{"s_m": 0, "limit_mps": 10},
                                                                     {"s_m": 200, "limit_mps": 15}],
                      lanes_left=1, grade=[{"s_m": 0, "grade": 0.0}, {"s_m": 100, "grade": 0.04}])
        w.write_signals(0.0, [{"id": "L1", "s_m": 250.0, "state": "green"}])
        for i in range(11):
            w.write_ego(0.5 + i * 0.1, x=float(i), y=0.0, yaw=0.0, v=2.0, a=None if i == 0 else 0.25)
        w.write_obstacles(0.5, [{"id": 7, "kind": "cyclist", "x": 20, "y": 1, "yaw": 0, "v": 4,
                                 "length": 1.8, "width": 0.6}])
        w.write_obstacles(0.8, [])  # everything gone
        w.write_signals(None, [{"id": "L1", "s_m": 250.0, "state": "red"}], t_ns=T0_NS + 1_000_000_000)
    assert oct(p.stat().st_mode & 0o777) != "0o600"  # a normal file mode, not mkstemp's
    d = read_drive(p)
    assert d.start_time_ns == T0_NS  # the route sits at the first message time (t_s=0 signals)
    assert d.metadata == {"format": "ehmpp.drive_log", "version": "1", "description": "round trip",
                          "vehicle": "bolt_2020"}
    assert d.route.length_m == 700.0 and d.route.lanes_left == 1
    assert d.route.speed_limit_at(199.0) == 10 and d.route.speed_limit_at(200.0) == 15
    assert d.route.grade_at(50.0) == pytest.approx(0.02)
    assert d.ego["t"].to_list() == pytest.approx([0.5 + 0.1 * i for i in range(11)])
    a = d.ego["a"].to_numpy()
    assert math.isnan(a[0]) and (a[1:] == 0.25).all()
    assert [o.id for o in d.obstacles_at(0.6)] == ["7"] and d.obstacles_at(0.6)[0].kind == "cyclist"
    assert d.obstacles_at(0.9) == [] and d.obstacles_at(0.4) == []
    assert list(d.obstacle_times) == pytest.approx([0.5, 0.8])
    assert d.signals_at(0.99)[0].state == "green" and d.signals_at(1.0)[0].state == "red"
    assert d.topic_counts == {"/route": 1, "/ego/state": 11, "/obstacles": 2, "/signals": 2}
    assert validate_log(p) == []


def test_writer_refuses_bad_data_and_leaves_no_file(tmp_path):
    p = tmp_path / "bad.mcap"
    with pytest.raises(ValueError, match="x: nan is not a finite number"):
        with DriveLogWriter(p) as w:
            w.write_route([[0, 0], [10, 0]], speed_limits=[{"s_m": 0, "limit_mps": 5}])
            w.write_ego(0.0, x=float("nan"), y=0, yaw=0, v=1)
    assert not p.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="before the previous message"):
        with DriveLogWriter(p) as w:
            w.write_route([[0, 0], [10, 0]], speed_limits=[{"s_m": 0, "limit_mps": 5}])
            w.write_ego(1.0, 0, 0, 0, 1)
            w.write_ego(0.5, 0, 0, 0, 1)
    with pytest.raises(ValueError, match="write_route"):
        with DriveLogWriter(p) as w:
            w.write_ego(0.0, 0, 0, 0, 1)
    with pytest.raises(ValueError, match="never called"):
        with DriveLogWriter(p):
            pass
    with pytest.raises(ValueError, match="not sorted"):
        with DriveLogWriter(p) as w:
            w.write_route([[0, 0], [10, 0]], speed_limits=[{"s_m": 0, "limit_mps": 5}, {"s_m": 0, "limit_mps": 6}])
    with pytest.raises(ValueError, match="exactly one of t_s"):
        with DriveLogWriter(p) as w:
            w.write_route([[0, 0], [10, 0]], speed_limits=[{"s_m": 0, "limit_mps": 5}])
            w.write_ego(0.0, 0, 0, 0, 1, t_ns=5)
    assert not p.exists()


def test_writer_output_is_zstd_chunked(tmp_path):
    from mcap.reader import make_reader
    p = tmp_path / "z.mcap"
    with DriveLogWriter(p) as w:
        w.write_route([[0, 0], [10, 0]], speed_limits=[{"s_m": 0, "limit_mps": 5}])
        w.write_ego(0.0, 0, 0, 0, 1)
    with p.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}


# --- doc example -------------------------------------------------------------------------------

def test_the_docs_plain_mcap_example_is_read_and_validated(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    example = blocks[0]
    assert "from mcap.writer import" in example and "replay" not in example  # plain mcap only
    assert len(example.strip().splitlines()) <= 40
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        exec(compile(example, "log_format.md", "exec"), {})
    finally:
        os.chdir(cwd)
    p = tmp_path / "my_drive.mcap"
    assert validate_log(p) == []
    d = read_drive(p)
    assert d.ego.height == 601 and d.duration_s == pytest.approx(60.0)
    assert d.route.lanes_left == 1 and d.route.grade_at(400.0) == pytest.approx(0.03)
    assert [o.id for o in d.obstacles_at(30.0)] == ["car-7"]
    assert d.signals_at(44.9)[0].state == "green" and d.signals_at(45.0)[0].state == "red"
    assert d.inferred == []


def test_the_docs_writer_example_runs(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        exec(compile(blocks[1], "log_format.md", "exec"), {})
    finally:
        os.chdir(cwd)
    a = read_drive(tmp_path / "my_drive.mcap")
    assert validate_log(tmp_path / "my_drive.mcap") == [] and a.ego.height == 601


# --- reader options ----------------------------------------------------------------------------

def _cycling_log(tmp_path: Path) -> Path:
    msgs = [("/route", T0_NS, good_route())]
    for k, st in enumerate(["green", "red", "green"]):  # signal changes at 0, 3, 6 s
        msgs.append(("/signals", T0_NS + k * 3_000_000_000, {"signals": [{"id": "s", "s_m": 100.0, "state": st}]}))
    for i in range(100):
        t = T0_NS + i * 100_000_000
        msgs.append(("/ego/state", t, {"x": 0.1 * i, "y": 0.0, "yaw": 0.0, "v": 1.0}))
        msgs.append(("/obstacles", t, {"objects": []}))
    msgs.sort(key=lambda m: m[1])
    return write_raw_log(tmp_path / "c.mcap", msgs)


def test_time_window_keeps_the_state_in_force(tmp_path):
    d = read_drive(_cycling_log(tmp_path), start_s=4.0, end_s=5.0)
    t = d.ego["t"].to_numpy()
    assert t[0] == pytest.approx(4.0) and t[-1] == pytest.approx(4.9) and len(t) == 10
    assert d.signals_at(4.5)[0].state == "red"  # the snapshot from t=3 s is kept
    assert list(d.signal_times) == pytest.approx([3.0])
    assert d.obstacle_times[0] <= 4.0 and d.obstacle_times[-1] < 5.0
    assert d.route.length_m == 500.0  # the route is read whatever the window


def test_topic_selection(tmp_path):
    d = read_drive(_cycling_log(tmp_path), topics=["/route", "/ego/state"])
    assert d.obstacles.height == 0 and len(d.obstacle_times) == 0 and len(d.signal_times) == 0
    assert d.ego.height == 100


def test_details_give_rates_and_roles(tmp_path):
    r = read_drive_details(_cycling_log(tmp_path))
    assert r.topics == {"route": "/route", "ego": "/ego/state", "obstacles": "/obstacles", "signals": "/signals"}
    st = r.topic_stats["/ego/state"]
    assert st.count == 100 and (st.last_ns - st.first_ns) == 9_900_000_000


# --- adapter registry --------------------------------------------------------------------------

def test_v1_adapters_are_registered():
    assert ROLES == ("route", "ego", "obstacles", "signals")
    for role, (_, name, _) in lf.TOPICS.items():
        assert adapter_for(name).role == role
    assert adapter_for("no.such.Schema") is None
    kinds = {type(f).__module__.split(".")[0] for f in decoder_factories()}
    assert {"replay", "mcap_ros2", "mcap_protobuf"} <= kinds
    with pytest.raises(ValueError):
        SchemaAdapter("x.Y", "lidar", lambda m, t: m)


@pytest.fixture
def custom_pose_adapter():
    """A JSON pose schema with other key names, as another team might log it."""
    name = "test.PoseJson"
    register_adapter(SchemaAdapter(name, "ego", lambda m, t: {"x": m["px"], "y": m["py"], "yaw": m["h"],
                                                             "v": m.get("speed", float("nan")),
                                                             "a": float("nan")}, priority=5))
    yield name
    decoders._ADAPTERS.pop(name, None)


def _pose_log(tmp_path: Path, name: str, topics: dict[str, str]) -> Path:
    msgs = [("/route", T0_NS, good_route())]
    for i in range(10):
        t = T0_NS + i * 100_000_000
        for topic in topics:
            msgs.append((topic, t, {"px": 1.0 * i, "py": 0.0, "h": 0.0, "speed": 10.0}))
    return write_raw_log(tmp_path / name, msgs, topics={"/route": "ehmpp.Route", **topics})


def test_a_registered_adapter_is_used_without_touching_the_reader(tmp_path, custom_pose_adapter):
    d = read_drive(_pose_log(tmp_path, "a.mcap", {"/pose": custom_pose_adapter}))
    assert d.ego["x"].to_list() == [float(i) for i in range(10)] and (d.ego["v"] == 10.0).all()


def test_several_candidates_need_a_choice(tmp_path, custom_pose_adapter):
    p = _pose_log(tmp_path, "b.mcap", {"/pose_a": custom_pose_adapter, "/pose_b": custom_pose_adapter})
    with pytest.raises(UserError) as exc:
        read_drive(p)
    assert "/pose_a (test.PoseJson)" in exc.value.problem and "/pose_b" in exc.value.problem
    assert "--ego-topic" in exc.value.problem
    assert read_drive(p, mapping={"ego": "/pose_b"}).ego.height == 10


def test_priority_decides_between_candidates(tmp_path, custom_pose_adapter):
    # A v1 ego topic (priority 100) wins over the custom one (priority 5) without a mapping.
    msgs = good_messages() + [("/pose", T0_NS + 1, {"px": 99.0, "py": 0.0, "h": 0.0})]
    p = write_raw_log(tmp_path / "c.mcap", msgs, topics={**V1_TOPICS, "/pose": custom_pose_adapter})
    d = read_drive(p)
    assert d.ego["x"][0] == 0.0
    assert read_drive(p, mapping={"ego": "/pose"}).ego["x"].to_list() == [99.0]


def test_mapping_to_a_topic_of_another_role_is_refused(raw_log):
    with pytest.raises(UserError, match="holds obstacles data, not ego"):
        read_drive(raw_log(), mapping={"ego": "/obstacles"})


# --- validate_log lists every problem --------------------------------------------------------------

def test_validate_lists_every_problem(tmp_path):
    msgs = good_messages(n=30)
    bad = []
    k = 0
    for m in msgs:
        if m[0] == "/ego/state":
            if k == 2:
                m = (m[0], m[1], {"x": "0", "y": 0.0, "yaw": 0.0, "v": 5.0})
            elif k == 9:
                m = (m[0], m[1], {"x": 1.0, "y": float("nan"), "yaw": 0.0, "v": 5.0})
            elif k == 20:
                m = (m[0], T0_NS, m[2])  # backwards
            k += 1
        bad.append(m)
    bad.append(("/route", T0_NS + 2_000_000_000, good_route()))  # a second route, late
    p = write_raw_log(tmp_path / "v.mcap", bad, metadata={"format": "ehmpp.drive_log", "version": "7"})
    problems = validate_log(p)
    got = {(pr.topic, pr.index) for pr in problems}
    assert {("/ego/state", 2), ("/ego/state", 9), ("/ego/state", 20)} <= got
    text = "\n".join(str(pr) for pr in problems)
    assert "unknown drive-log format version '7'" in text
    assert "expected exactly one route message, found 2" in text
    assert "topic /ego/state message 2: does not match schema ehmpp.EgoState: x: expected number" in text


def test_validate_without_metadata_is_a_third_party_log_and_reports_slow_ego(tmp_path):
    # one rule with replay: no "ehmpp" record = a third-party log (not a problem, a note)
    msgs = [("/route", T0_NS, good_route())] + [
        ("/ego/state", T0_NS + i * 2_000_000_000, {"x": float(i), "y": 0.0, "yaw": 0.0, "v": 0.5}) for i in range(5)]
    notes: list[str] = []
    problems = validate_log(write_raw_log(tmp_path / "m.mcap", msgs, metadata=None), notes=notes)
    text = "\n".join(map(str, problems))
    assert "metadata" not in text and ">= 1 Hz" in text and "longest 2.00 s" in text
    assert notes and "checked as a third-party log" in notes[0]


def test_validate_unreadable_raises(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello")
    with pytest.raises(UserError, match="not an MCAP file"):
        validate_log(p)


def test_sample_frames_are_float64(raw_log):
    d = read_drive(raw_log())
    assert all(dt == np.float64 for dt in (d.ego["x"].to_numpy().dtype, d.obstacles["x"].to_numpy().dtype))


@pytest.mark.parametrize("sig", [
    {"id": "s1", "s_m": 10.0, "state": "red"},
    {"id": "s1", "s_m": 0, "state": "green", "min_end_s": 0.0, "likely_end_s": 3},
    {"id": "s1", "s_m": -1.0, "state": "red"},
    {"id": "s1", "s_m": float("nan"), "state": "red"},
    {"id": "s1", "s_m": 5.0, "state": "blue"},
    {"id": 7, "s_m": 5.0, "state": "red"},
    {"id": "s1", "s_m": True, "state": "red"},
    {"id": "s1", "s_m": 5.0, "state": "red", "min_end_s": None},
    {"id": "s1", "s_m": 5.0, "state": "red", "likely_end_s": -2.0},
    {"id": "s1", "s_m": 5.0, "state": "red", "min_end_s": float("inf")},
    {"id": "s1", "s_m": 5.0},
    "not an object",
])
def test_signal_fast_check_agrees_with_the_schema(sig):
    """The signals decoder's fast path accepts exactly what SIGNALS_JSON_SCHEMA accepts (it only
    skips the full checker for valid entries; the checker words every rejection)."""
    from replay.logs import decoders

    valid = not lf.schema_errors(lf.SIGNALS_JSON_SCHEMA, {"signals": [sig]})
    assert decoders._signal_ok(sig) == valid
