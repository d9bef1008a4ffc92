"""`ehmpp convert`: CSV speed traces to format-v1 logs, read back with the real reader."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from planner.errors import UserError
from replay.logs.csv_import import convert_trace, read_speed_trace
from replay.logs.reader import read_drive

ROOT = Path(__file__).resolve().parents[1]
UDDS = ROOT / "data" / "drive_cycles" / "udds.csv"


def ehmpp(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


@pytest.fixture(scope="module")
def udds_200(tmp_path_factory) -> Path:
    """The first 200 s of UDDS as a CSV in km/h with an elevation column (a 2 % climb)."""
    d = np.loadtxt(UDDS, delimiter=",", skiprows=1)[:201]
    s = np.concatenate([[0.0], np.cumsum(0.5 * (d[1:, 1] + d[:-1, 1]))])  # 1 Hz trapezoid
    p = tmp_path_factory.mktemp("csv") / "udds200.csv"
    rows = ["t,kmh,elev_m"] + [f"{t:g},{v * 3.6:.6f},{100 + 0.02 * si:.4f}" for t, v, si in zip(d[:, 0], d[:, 1], s)]
    p.write_text("\n".join(rows) + "\n")
    return p


def test_convert_udds_reads_back(udds_200, tmp_path):
    out = tmp_path / "udds.mcap"
    r = ehmpp("convert", str(udds_200), str(out), "--time-col", "t", "--speed-col", "kmh",
              "--units", "km/h", "--elevation-col", "elev_m")
    assert r.returncode == 0, r.stderr
    assert "2 stops inferred" in r.stdout
    drive = read_drive(out)
    d = np.loadtxt(UDDS, delimiter=",", skiprows=1)[:201]
    ego = drive.ego
    assert ego.height == 2001  # 10 Hz over 200 s
    # speed linear between rows; km/h -> m/s round trip within the 6 written decimals
    np.testing.assert_allclose(ego["v"].to_numpy()[::10], d[:, 1], atol=1e-6)
    # distance: exact integral of the linear speed = the 1 Hz trapezoid sum
    dist = float(np.sum(0.5 * (d[1:, 1] + d[:-1, 1])))
    assert ego["x"][-1] == pytest.approx(dist, abs=1e-3)
    assert np.all(ego["y"].to_numpy() == 0.0) and np.all(ego["yaw"].to_numpy() == 0.0)
    # acceleration: the slope of each 1 s interval
    assert ego["a"][15] == pytest.approx(d[2, 1] - d[1, 1], abs=1e-6)  # t=1.5 s (standing: 0)
    assert ego["a"][215] == pytest.approx(d[22, 1] - d[21, 1], abs=1e-6)  # t=21.5 s
    # grade from elevation: 2 % everywhere
    np.testing.assert_allclose(drive.route.grade_at(np.array([50.0, 500.0, 1000.0])), 0.02, atol=1e-3)
    # stops: s = 0 (0..20 s) and s(125); lines 4 m ahead, red until departure
    lines = {r_["id"]: r_["s_m"] for r_ in drive.signals.iter_rows(named=True)}
    s125 = float(np.sum(0.5 * (d[1:126, 1] + d[:125, 1])))
    assert lines == pytest.approx({"inferred_stop_1": 4.0, "inferred_stop_2": s125 + 4.0}, abs=1e-6)
    assert {s.id: s.state for s in drive.signals_at(100.0)} == {"inferred_stop_1": "green",
                                                                 "inferred_stop_2": "red"}
    assert any(x.startswith("speed limits inferred") for x in drive.inferred)
    assert any(x.startswith("stop inferred_stop_2") for x in drive.inferred)


def test_convert_given_route_speed_limit_and_no_stops(udds_200, tmp_path):
    # an L-shaped route: 1 km east then 1 km north
    route = {"centerline": [[0.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0]], "lane_width_m": 3.2,
             "lanes_left": 1, "lanes_right": 0, "speed_limits": [{"s_m": 0.0, "limit_mps": 15.0}]}
    rf = tmp_path / "route.json"
    rf.write_text(json.dumps(route))
    out = tmp_path / "given.mcap"
    r = ehmpp("convert", str(udds_200), str(out), "--time-col", "t", "--speed-col", "kmh",
              "--units", "km/h", "--route", str(rf), "--speed-limit", "40", "--no-infer-stops")
    assert r.returncode == 0, r.stderr
    drive = read_drive(out)
    assert drive.signals.height == 0
    assert drive.route.lane_width_m == pytest.approx(3.2) and drive.route.lanes_left == 1
    assert drive.route.speed_limit_mps.tolist() == [pytest.approx(40 / 3.6)]
    ego = drive.ego
    x_end, y_end = ego["x"][-1], ego["y"][-1]
    d = np.loadtxt(UDDS, delimiter=",", skiprows=1)[:201]
    dist = float(np.sum(0.5 * (d[1:, 1] + d[:-1, 1])))
    assert dist > 1000  # the trace turns the corner
    assert (x_end, y_end) == pytest.approx((1000.0, dist - 1000.0), abs=1e-3)
    assert ego["yaw"][-1] == pytest.approx(math.pi / 2)


def test_written_log_is_valid_mcap_with_metadata(udds_200, tmp_path):
    out = tmp_path / "m.mcap"
    convert_trace(read_speed_trace(udds_200, time_col="t", speed_col="kmh", units="km/h"), out)
    with open(out, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        counts = reader.get_summary().statistics.channel_message_counts
    assert meta["ehmpp"]["format"] == "ehmpp.drive_log"
    assert isinstance(json.loads(meta["ehmpp"]["inferred"]), list)
    assert sum(counts.values()) == 1 + 2001 + 3  # route, ego, 3 signal snapshots (start + 2 departures)


@pytest.mark.parametrize("body, where", [
    ("time_s,speed_mps\n0,1\n1,abc\n", "row 2 (line 3): column 'speed_mps' value 'abc' is not a number"),
    ("time_s,speed_mps\n0,1\n1,nan\n", "row 2 (line 3): column 'speed_mps' value 'nan' is not a finite number"),
    ("time_s,speed_mps\n0,1\n2,1\n2,3\n", "row 3 (line 4): time 2 does not increase (previous row: 2)"),
    ("time_s,speed_mps\n0,1\n1,-2\n", "row 2 (line 3): speed -2 is negative"),
    ("time,speed_mps\n0,1\n1,2\n", "no column 'time_s' (the time column); columns: time, speed_mps"),
    ("time_s,speed_mps\n0,1\n", "needs at least 2 data rows, has 1"),
    ("", "empty CSV file (no header row)"),
])
def test_bad_csv_is_a_one_line_user_error(tmp_path, body, where):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    with pytest.raises(UserError) as exc:
        read_speed_trace(p)
    assert str(exc.value) == f"{p}: {where}"


@pytest.mark.parametrize("body", ["time_s,speed_mps\n0,1\n1,abc\n", "time_s,speed_mps\n0,1\n0,2\n"])
def test_bad_csv_on_the_cli_is_one_line_exit_2_and_writes_nothing(tmp_path, body):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    with pytest.raises(UserError) as exc:
        read_speed_trace(p)
    out = tmp_path / "bad.mcap"
    r = ehmpp("convert", str(p), str(out))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"ehmpp: error: {exc.value.one_line()}"]
    assert not out.exists() and not list(tmp_path.glob(".bad.mcap*"))


def test_convert_refuses_to_overwrite_and_rejects_too_short_route(udds_200, tmp_path):
    out = tmp_path / "x.mcap"
    out.write_bytes(b"keep")
    r = ehmpp("convert", str(udds_200), str(out), "--time-col", "t", "--speed-col", "kmh")
    assert r.returncode == 2 and "already exists" in r.stderr and out.read_bytes() == b"keep"
    rf = tmp_path / "short.json"
    rf.write_text(json.dumps({"centerline": [[0, 0], [100, 0]], "lane_width_m": 3.5, "lanes_left": 0,
                              "lanes_right": 0, "speed_limits": [{"s_m": 0, "limit_mps": 10}]}))
    with pytest.raises(UserError, match="only 100 m long"):
        convert_trace(read_speed_trace(udds_200, time_col="t", speed_col="kmh", units="km/h"),
                      tmp_path / "y.mcap", route=rf)
    assert not (tmp_path / "y.mcap").exists()


def test_converted_log_info_validate_replay(udds_200, tmp_path):
    out = tmp_path / "r.mcap"
    convert_trace(read_speed_trace(udds_200, time_col="t", speed_col="kmh", units="km/h"), out)
    r = ehmpp("info", str(out))
    assert r.returncode == 0, r.stderr
    r = ehmpp("validate", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    r = ehmpp("replay", str(out), "--start", "0", "--end", "30", "--out", str(tmp_path / "o"), "--no-rrd",
              "--json", timeout=600)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    # the trace stands still for the first 20 s at a red inferred stop: nobody runs it
    assert all(m["drivers"][d]["safety"]["red_violations"] == 0 for d in ("ehmpp", "baseline"))
