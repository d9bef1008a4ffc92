"""Every kind of bad input is one clear UserError naming the file (and topic + message index)."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from mcap.writer import CompressionType

from conftest import T0_NS, good_messages, good_route, write_raw_log
from planner.errors import UserError
from replay.logs.reader import read_drive


def error_of(path: Path, **kw) -> UserError:
    with pytest.raises(UserError) as exc:
        read_drive(path, **kw)
    err = exc.value
    line = err.one_line()
    assert "\n" not in line and str(path) in line
    return err


def replace_message(msgs, topic, index, payload):
    """Replace the index-th message (0-based, within topic) of a message list."""
    k = -1
    out = []
    for m in msgs:
        if m[0] == topic:
            k += 1
            if k == index:
                m = (m[0], m[1], payload)
        out.append(m)
    return out


def test_valid_log_reads(raw_log):
    d = read_drive(raw_log())
    assert d.ego.height == 20 and d.route.length_m == 500.0


def test_missing_file(tmp_path):
    err = error_of(tmp_path / "nope.mcap")
    assert "no such file" in err.problem


def test_empty_file(tmp_path):
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    assert "empty file" in error_of(p).problem


def test_not_an_mcap(tmp_path):
    p = tmp_path / "notes.mcap"
    p.write_text("time_s,speed_mps\n0,0\n")
    assert "not an MCAP file" in error_of(p).problem


def test_directory(tmp_path):
    assert "directory" in error_of(tmp_path).problem


def _long_log(tmp_path: Path, name: str, **kw) -> Path:
    # Many small chunks so that cutting the file loses some, not all, of the data.
    return write_raw_log(tmp_path / name, good_messages(n=600), chunk_size=4096, **kw)


def test_truncated_file_says_so_and_suggests_recover(tmp_path):
    full = _long_log(tmp_path, "full.mcap")
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    err = error_of(cut)
    assert "truncated" in err.problem and "--recover" in err.problem


def test_recover_salvages_the_readable_part(tmp_path):
    full = _long_log(tmp_path, "full.mcap")
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    d = read_drive(cut, recover=True)
    n_full = read_drive(full).ego.height
    assert 50 < d.ego.height < n_full  # some, not all
    # What was salvaged is exactly the start of the full drive.
    full_ego = read_drive(full).ego.head(d.ego.height)
    assert d.ego.equals(full_ego)
    assert "recovered" in d.metadata and "linear pass" in d.metadata["recovered"]


def _first_chunk_data_offset(data: bytes, k: int = 0) -> tuple[int, int]:
    """Byte offset and length of the compressed payload of the k-th Chunk record."""
    pos = 8  # magic
    while True:
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        body = pos + 9
        if op == 0x06:  # Chunk: start(8) end(8) uncompressed_size(8) crc(4) compression(str) records(len8 + bytes)
            clen = struct.unpack_from("<I", data, body + 28)[0]
            rec_len_at = body + 32 + clen
            rlen = struct.unpack_from("<Q", data, rec_len_at)[0]
            if k == 0:
                return rec_len_at + 8, rlen
            k -= 1
        pos = body + length


def test_damaged_compressed_chunk(tmp_path):
    p = _long_log(tmp_path, "dmg.mcap")
    data = bytearray(p.read_bytes())
    off, n = _first_chunk_data_offset(bytes(data))
    for k in range(off + n // 3, off + n // 3 + 16):
        data[k] ^= 0xFF
    p.write_bytes(bytes(data))
    err = error_of(p)
    assert "damaged chunk" in err.problem and "byte" in err.problem


def test_crc_mismatch_in_uncompressed_chunk(tmp_path):
    p = write_raw_log(tmp_path / "crc.mcap", good_messages(n=50), compression=CompressionType.NONE)
    data = bytearray(p.read_bytes())
    off, n = _first_chunk_data_offset(bytes(data))
    i = bytes(data).index(b'"v": 5.0', off)  # change one digit of a JSON payload: still valid JSON
    data[i + 6] = ord("7")
    p.write_bytes(bytes(data))
    err = error_of(p)
    assert "damaged chunk" in err.problem and "crc" in err.problem.lower()


def test_missing_route(raw_log):
    msgs = [m for m in good_messages() if m[0] != "/route"]
    err = error_of(raw_log(msgs, topics={k: v for k, v in
                                         {"/ego/state": "ehmpp.EgoState", "/obstacles": "ehmpp.Obstacles",
                                          "/signals": "ehmpp.Signals"}.items()}))
    assert err.problem.startswith("missing /route")


def test_missing_ego(raw_log):
    msgs = [m for m in good_messages() if m[0] != "/ego/state"]
    err = error_of(raw_log(msgs, topics={"/route": "ehmpp.Route", "/obstacles": "ehmpp.Obstacles"}))
    assert err.problem.startswith("missing /ego/state")


def test_ego_channel_without_messages_is_missing_too(raw_log):
    msgs = [m for m in good_messages() if m[0] != "/ego/state"]
    assert error_of(raw_log(msgs)).problem.startswith("missing /ego/state")


def test_unknown_format_version(raw_log):
    err = error_of(raw_log(metadata={"format": "ehmpp.drive_log", "version": "2"}))
    assert "unknown drive-log format version '2'" in err.problem


def test_message_failing_its_schema_names_topic_and_index(raw_log):
    msgs = replace_message(good_messages(), "/ego/state", 3, {"x": 0.3, "y": 0.0, "yaw": 0.0})
    err = error_of(raw_log(msgs))
    assert (err.topic, err.index) == ("/ego/state", 3)
    assert "missing required key 'v'" in err.problem
    assert "topic /ego/state message 3" in err.one_line()


def test_wrong_enum_and_type(raw_log):
    bad = {"objects": [{"id": "o1", "kind": "truck", "x": 1.0, "y": 0.0, "yaw": 0.0, "v": 1.0,
                        "length": 4.5, "width": 1.8}]}
    err = error_of(raw_log(replace_message(good_messages(), "/obstacles", 5, bad)))
    assert (err.topic, err.index) == ("/obstacles", 5)
    assert 'objects[0].kind: "truck" is not one of vehicle, pedestrian, cyclist, static' in err.problem
    bad2 = {"signals": [{"id": "s1", "s_m": "400", "state": "green"}]}
    err2 = error_of(raw_log(replace_message(good_messages(), "/signals", 0, bad2), name="b.mcap"))
    assert "signals[0].s_m: expected number" in err2.problem


def test_nan_value(raw_log):
    msgs = replace_message(good_messages(), "/ego/state", 7,
                           {"x": float("nan"), "y": 0.0, "yaw": 0.0, "v": 5.0})
    err = error_of(raw_log(msgs))
    assert (err.topic, err.index) == ("/ego/state", 7) and "x: nan is not a finite number" in err.problem


def test_infinite_value(raw_log):
    bad = {"objects": [{"id": "o1", "kind": "vehicle", "x": 1.0, "y": float("inf"), "yaw": 0.0,
                        "v": 1.0, "length": 4.5, "width": 1.8}]}
    err = error_of(raw_log(replace_message(good_messages(), "/obstacles", 2, bad)))
    assert (err.topic, err.index) == ("/obstacles", 2) and "inf is not a finite number" in err.problem


def test_timestamps_going_backwards(raw_log):
    msgs = good_messages()
    ego = [i for i, m in enumerate(msgs) if m[0] == "/ego/state"]
    j = ego[6]
    msgs[j] = (msgs[j][0], T0_NS + 300_000_000, msgs[j][2])  # 0.3 s after 0.5 s
    err = error_of(raw_log(msgs))
    assert (err.topic, err.index) == ("/ego/state", 6)
    assert "timestamp goes backwards: t=0.300 s after t=0.500 s" in err.problem


def test_not_json(raw_log):
    msgs = replace_message(good_messages(), "/ego/state", 4, b"{not json")
    err = error_of(raw_log(msgs))
    assert (err.topic, err.index) == ("/ego/state", 4) and "cannot decode" in err.problem


def test_inconsistent_route(raw_log):
    route = good_route()
    route["speed_limits"] = [{"s_m": 0.0, "limit_mps": 10.0}, {"s_m": 300.0, "limit_mps": 13.9},
                             {"s_m": 200.0, "limit_mps": 8.0}]
    err = error_of(raw_log(replace_message(good_messages(), "/route", 0, route)))
    assert err.topic == "/route" and "not sorted" in err.problem


def test_zero_length_route(raw_log):
    route = good_route()
    route["centerline"] = [[1.0, 1.0], [1.0, 1.0]]
    err = error_of(raw_log(replace_message(good_messages(), "/route", 0, route)))
    assert "zero length" in err.problem


def test_signal_outside_route(raw_log):
    sig = {"signals": [{"id": "s9", "s_m": 900.0, "state": "red"}]}
    err = error_of(raw_log(replace_message(good_messages(), "/signals", 0, sig)))
    assert err.topic == "/signals" and "'s9'" in err.problem and "outside the route" in err.problem


def test_duplicate_obstacle_ids(raw_log):
    o = {"id": "o1", "kind": "vehicle", "x": 1.0, "y": 0.0, "yaw": 0.0, "v": 1.0, "length": 4.5, "width": 1.8}
    err = error_of(raw_log(replace_message(good_messages(), "/obstacles", 9, {"objects": [o, dict(o, x=9.0)]})))
    assert (err.topic, err.index) == ("/obstacles", 9) and "appears twice" in err.problem


def test_bad_window(raw_log):
    p = raw_log()
    assert "must be after" in error_of(p, start_s=5.0, end_s=1.0).problem
    assert "no /ego/state messages in the chosen time window" in error_of(p, start_s=100.0).problem


def test_mapping_to_a_missing_topic(raw_log):
    err = error_of(raw_log(), mapping={"ego": "/odom"})
    assert "/odom is not in this log" in err.problem and "/ego/state" in err.problem


def test_unknown_topic_in_selection(raw_log):
    err = error_of(raw_log(), topics=["/route", "/ego/state", "/lidar"])
    assert "/lidar not in this log" in err.problem


def _damage_a_middle_chunk(p: Path) -> None:
    data = bytearray(p.read_bytes())
    off, n = _first_chunk_data_offset(bytes(data), k=3)
    for k in range(off + n // 3, off + n // 3 + 16):
        data[k] ^= 0xFF
    p.write_bytes(bytes(data))


def test_recover_skips_a_damaged_chunk_and_reads_the_rest(tmp_path):
    p = _long_log(tmp_path, "dmg.mcap")
    n_full = read_drive(p).ego.height
    _damage_a_middle_chunk(p)
    d = read_drive(p, recover=True)
    assert 0.5 * n_full < d.ego.height < n_full
    assert "skipped damaged chunk" in d.metadata["recovered"]


def test_validate_reports_a_damaged_chunk_and_keeps_checking(tmp_path):
    from replay.logs.validate import validate_log
    msgs = replace_message(good_messages(n=600), "/ego/state", 590, {"x": 1.0, "y": 0.0, "yaw": 0.0, "v": -3.0})
    p = write_raw_log(tmp_path / "dv.mcap", msgs, chunk_size=4096)
    _damage_a_middle_chunk(p)
    problems = validate_log(p)
    assert any(pr.message.startswith("damaged chunk at byte") for pr in problems)
    assert any((pr.topic, pr.index) == ("/ego/state", 590) for pr in problems)
