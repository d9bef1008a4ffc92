"""Data missing from a (recovered) log is stated, and events across a hole are not counted."""

from __future__ import annotations

import numpy as np

from conftest import T0_NS, good_route, write_raw_log
from replay.logs.coverage import coverage, data_warnings, ranges_and_gaps


def test_ranges_gaps_and_a_shortened_window_by_hand() -> None:
    t = np.concatenate([np.arange(580.0, 595.45, 0.1)])
    d = coverage(t, (580.0, 640.0), "truncated log recovered by a linear pass: 155 messages")
    assert d["salvaged_s"] == [[580.0, float(t[-1])]] and d["gaps_s"] == []
    assert d["window_shortened"].startswith(f"the requested window 580.0-640.0 s became 580.0-{t[-1]:.1f} s")
    assert "damaged or cut off" in d["window_shortened"]
    t2 = np.concatenate([np.arange(0.0, 10.05, 0.1), np.arange(148.0, 160.05, 0.1)])
    ranges, gaps = ranges_and_gaps(t2)
    assert [[round(a, 1), round(b, 1)] for a, b in ranges] == [[0.0, 10.0], [148.0, 160.0]]
    assert [[round(a, 1), round(b, 1)] for a, b in gaps] == [[10.0, 148.0]]
    lines = data_warnings(coverage(t2, (None, None), "log recovered by a linear pass"))
    assert len(lines) == 1 and "DATA MISSING" in lines[0] and "10.0-148.0 s (138.0 s)" in lines[0]
    assert data_warnings(coverage(np.arange(0.0, 5.0, 0.1), (None, 5.0), None)) == []


def _signal_log(path, hole: bool):
    """Ego at 10 m/s toward a stop line at s=400 whose signal is red all along; with ``hole``
    the ego samples between x=390 and x=410 are missing (a salvaged log)."""
    msgs = [("/route", T0_NS, good_route())]
    for i in range(60):
        t = T0_NS + i * 100_000_000
        x = 370.0 + i * 1.0
        msgs.append(("/signals", t, {"signals": [{"id": "s1", "s_m": 400.0, "state": "red"}]}))
        if hole and 390.0 < x < 420.0:
            continue
        msgs.append(("/ego/state", t, {"x": x, "y": 0.0, "yaw": 0.0, "v": 10.0, "a": 0.0}))
    return write_raw_log(path, msgs)


def test_a_jump_across_a_hole_is_not_a_red_violation(tmp_path) -> None:
    from planner.vehicle import load_vehicle
    from replay.logs.reader import read_drive
    from replay.sim.results import logged_trace, red_violations

    veh = load_vehicle(None)
    for hole, expected in ((False, 1), (True, 0)):
        drive = read_drive(_signal_log(tmp_path / f"h{hole}.mcap", hole))
        tr = logged_trace(drive)
        assert int(red_violations(drive, tr.t, tr.s, veh).sum()) == expected, hole


def test_replay_states_the_gap_in_metrics_report_and_console(tmp_path) -> None:
    import json
    import os
    import subprocess
    import sys

    from conftest import ROOT

    log = _signal_log(tmp_path / "holey.mcap", True)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "ehmpp_cli", "replay", str(log), "--out", str(out), "--no-rrd",
                           "--end", "600"], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "holey" / "metrics.json").read_text())
    assert len(m["data"]["gaps_s"]) == 1 and m["data"]["window_shortened"].startswith("the requested window")
    assert m["drivers"]["logged"]["safety"]["red_violations"] == 0
    md = (out / "holey" / "report.md").read_text()
    for text in (md, proc.stdout):
        assert "DATA MISSING" in text and "no data in 2.0-5.0 s" in text and "WINDOW SHORTENED" in text
