"""`ehmpp info` and `ehmpp validate` through the real command line (subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, T0_NS, good_messages, write_raw_log
from replay.logs.reader import read_drive

URBAN = ROOT / "sample_logs" / "urban_udds.mcap"


def ehmpp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ehmpp_cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


@pytest.fixture(scope="module")
def urban_info() -> dict:
    r = ehmpp("info", str(URBAN), "--json")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # no progress noise when stderr is not a terminal
    return json.loads(r.stdout)


def test_info_json_matches_the_udds_trace(urban_info):
    cycle = np.loadtxt(ROOT / "data" / "drive_cycles" / "udds.csv", delimiter=",", skiprows=1)
    info = urban_info
    assert info["format"] == "ehmpp.drive_log" and info["format_version"] == "1"
    assert info["start_time"] == "2024-01-01T00:00:00Z"
    assert info["duration_s"] == pytest.approx(cycle[-1, 0])
    # Distance: the README's 11.99 km, both ways of measuring it.
    assert info["distance_m"]["speed_integral"] == pytest.approx(11990, abs=15)
    assert info["distance_m"]["path_length"] == pytest.approx(info["distance_m"]["speed_integral"], rel=1e-3)
    assert info["ego"]["speed_mps"]["max"] == pytest.approx(cycle[:, 1].max(), abs=0.05)
    assert info["ego"]["speed_mps"]["min"] == 0.0
    assert info["ego"]["speed_mps"]["mean"] == pytest.approx(cycle[:, 1].mean(), rel=0.01)
    assert info["ego"]["accel_mps2"]["source"] == "logged"
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/ego/state"]["messages"] == 13691 and topics["/ego/state"]["rate_hz"] == pytest.approx(10.0)
    assert topics["/obstacles"]["rate_hz"] == pytest.approx(10.0) and topics["/route"]["messages"] == 1
    assert topics["/ego/state"]["role"] == "ego"
    # Fixed-time cycles: count red onsets per signal from the decoded snapshots, independently.
    sig = read_drive(ROOT / "sample_logs" / "urban_udds.mcap").signals.sort(["id", "t"])
    onsets = 0
    for _, grp in sig.group_by("id", maintain_order=True):
        red = (grp["state"] == "red").to_numpy()
        onsets += int(red[0]) + int(np.count_nonzero(red[1:] & ~red[:-1]))
    assert info["signals"]["distinct_ids"] >= 10
    assert info["signals"]["red_phases"] == onsets >= 10 * info["signals"]["distinct_ids"]
    assert info["obstacles"]["by_kind"]["static"] >= 5 and info["obstacles"]["by_kind"]["vehicle"] >= 1
    assert info["route"]["lanes_left"] == 0 and info["route"]["lane_width_m"] == 3.5
    assert info["route"]["length_m"] > info["distance_m"]["path_length"]
    assert info["metadata"]["vehicle"] == "bolt_2020"
    assert info["inferred"] == [] and info["recovered"] is None


def test_info_text_has_the_essentials():
    r = ehmpp("info", str(URBAN))
    assert r.returncode == 0, r.stderr
    for needle in ("ehmpp.drive_log version 1", "duration    1369.0 s", "11.990 km", "/ego/state",
                   "red phases", "inferred    nothing", "vehicle=bolt_2020"):
        assert needle in r.stdout, needle


@pytest.mark.parametrize("cmd", ["info", "validate"])
def test_help_has_an_example(cmd):
    r = ehmpp(cmd, "--help")
    assert r.returncode == 0 and f"Example: ehmpp {cmd} sample_logs/urban_udds.mcap" in r.stdout


def test_validate_valid_log_exit_0():
    r = ehmpp("validate", str(URBAN))
    assert r.returncode == 0 and "valid" in r.stdout


def test_validate_invalid_log_exit_1_lists_problems(tmp_path):
    msgs = good_messages()
    msgs = [(t, ts, dict(p, v=-1.0) if t == "/ego/state" and ts == T0_NS + 300_000_000 else p) for t, ts, p in msgs]
    msgs.append(("/signals", T0_NS + 10**9, {"signals": [{"id": "s1", "s_m": 400.0, "state": "purple"}]}))
    p = write_raw_log(tmp_path / "bad.mcap", msgs)
    r = ehmpp("validate", str(p))
    assert r.returncode == 1
    lines = r.stdout.strip().splitlines()
    assert f"{p}: topic /ego/state message 3: does not match schema ehmpp.EgoState: v: -1.0 is below the minimum 0" in lines
    assert any("topic /signals message 1" in ln and "purple" in ln for ln in lines)
    rj = ehmpp("validate", str(p), "--json")
    assert rj.returncode == 1
    out = json.loads(rj.stdout)
    assert out["valid"] is False and {(q["topic"], q["index"]) for q in out["problems"]} == {
        ("/ego/state", 3), ("/signals", 1)}


def test_unreadable_is_exit_2_one_line_no_traceback(tmp_path):
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"\x00" * 100)
    for cmd in ("info", "validate"):
        r = ehmpp(cmd, str(p))
        assert r.returncode == 2
        assert r.stderr.strip().splitlines() == [f"ehmpp: error: {p}: not an MCAP file (it does not start with the MCAP magic bytes)"]
        assert "Traceback" not in r.stderr
    r = ehmpp("--debug", "info", str(p))
    assert r.returncode == 2 and "Traceback" in r.stderr


def test_info_bad_message_names_topic_and_index(tmp_path):
    msgs = good_messages()
    msgs = [(t, ts, {"objects": "none"} if t == "/obstacles" and ts == T0_NS + 500_000_000 else pl)
            for t, ts, pl in msgs]
    p = write_raw_log(tmp_path / "o.mcap", msgs)
    r = ehmpp("info", str(p))
    assert r.returncode == 2
    assert r.stderr.strip() == (f"ehmpp: error: {p}: topic /obstacles message 5: does not match schema "
                                f"ehmpp.Obstacles: objects: expected array, got \"none\"")


def test_info_recover_on_a_truncated_log(tmp_path):
    full = write_raw_log(tmp_path / "full.mcap", good_messages(n=400), chunk_size=4096)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    r = ehmpp("info", str(cut))
    assert r.returncode == 2 and "--recover" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = ehmpp("info", str(cut), "--recover", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert "linear pass" in info["recovered"] and 0 < info["ego"]["samples"] < 400
    r = ehmpp("validate", str(cut))
    assert r.returncode == 1 and "truncated" in r.stdout
